//! A small element tree over `quick-xml`, keeping the byte offset of every element and
//! attribute so that OpenDRIVE errors can name `file:line:column`.
//!
//! quick-xml is a streaming reader; OpenDRIVE needs random access (roads refer to junctions
//! and to each other), so the events are gathered into [`Elem`]s. Text, comments and
//! processing instructions are dropped: OpenDRIVE keeps its data in attributes (`userData`
//! and `geoReference` text is not needed).

use quick_xml::Reader;
use quick_xml::events::{BytesStart, Event};

/// Deepest element nesting accepted (OpenDRIVE needs about 8; the limit keeps hostile input
/// from building a tree whose recursive drop would overflow the stack).
const MAX_DEPTH: usize = 64;

/// One attribute: name, unescaped value, byte offset of its name.
#[derive(Clone, Debug)]
pub(crate) struct Attr {
    pub(crate) key: String,
    pub(crate) value: String,
    pub(crate) pos: usize,
}

/// One element: name, attributes, child elements, byte offset of its `<`.
#[derive(Clone, Debug)]
pub(crate) struct Elem {
    pub(crate) name: String,
    pub(crate) attrs: Vec<Attr>,
    pub(crate) children: Vec<Elem>,
    pub(crate) pos: usize,
}

impl Elem {
    /// The value of attribute `key`, if present.
    pub(crate) fn attr(&self, key: &str) -> Option<&Attr> {
        self.attrs.iter().find(|a| a.key == key)
    }

    /// Child elements named `name`, in document order.
    pub(crate) fn all<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Elem> + 'a {
        self.children.iter().filter(move |c| c.name == name)
    }

    /// The first child element named `name`.
    pub(crate) fn first(&self, name: &str) -> Option<&Elem> {
        self.children.iter().find(|c| c.name == name)
    }
}

/// Parses `text` into its root element, or gives the byte offset and message of the first
/// syntax error.
pub(crate) fn parse(text: &str) -> Result<Elem, (usize, String)> {
    let mut reader = Reader::from_str(text);
    let mut stack: Vec<Elem> = Vec::new();
    let mut root: Option<Elem> = None;
    loop {
        let pos = reader.buffer_position() as usize;
        let ev = reader
            .read_event()
            .map_err(|e| (reader.error_position() as usize, e.to_string()))?;
        match ev {
            Event::Start(e) => {
                if stack.len() >= MAX_DEPTH {
                    return Err((pos, format!("elements nested deeper than {MAX_DEPTH}")));
                }
                stack.push(element(text, &e, pos)?);
            }
            Event::Empty(e) => {
                let el = element(text, &e, pos)?;
                attach(&mut stack, &mut root, el, pos)?;
            }
            Event::End(_) => {
                // quick-xml checks that end names match their start tags.
                let el = stack
                    .pop()
                    .ok_or((pos, "unexpected closing tag".to_string()))?;
                attach(&mut stack, &mut root, el, pos)?;
            }
            Event::Text(t) if stack.is_empty() && !t.iter().all(|b| b.is_ascii_whitespace()) => {
                return Err((pos, "text outside the root element".to_string()));
            }
            Event::Eof => break,
            _ => {}
        }
    }
    if let Some(open) = stack.first() {
        let inner = stack.last().unwrap_or(open);
        return Err((
            text.len(),
            format!(
                "unexpected end of file: element <{}> is not closed",
                inner.name
            ),
        ));
    }
    root.ok_or((0, "no root element (empty document?)".to_string()))
}

/// Appends a finished element to its parent, or makes it the root.
fn attach(
    stack: &mut [Elem],
    root: &mut Option<Elem>,
    el: Elem,
    pos: usize,
) -> Result<(), (usize, String)> {
    match stack.last_mut() {
        Some(parent) => parent.children.push(el),
        None if root.is_none() => *root = Some(el),
        None => return Err((pos, "a second root element".to_string())),
    }
    Ok(())
}

/// An element from a start tag at byte `pos`.
fn element(text: &str, e: &BytesStart<'_>, pos: usize) -> Result<Elem, (usize, String)> {
    let name = String::from_utf8_lossy(e.local_name().as_ref()).into_owned();
    let raw: &[u8] = e;
    let mut attrs = Vec::new();
    for a in e.attributes() {
        let a = a.map_err(|err| (pos, format!("<{name}>: malformed attribute: {err}")))?;
        let key = String::from_utf8_lossy(a.key.local_name().as_ref()).into_owned();
        let value = a
            .unescape_value()
            .map_err(|err| (pos, format!("<{name}> attribute `{key}`: {err}")))?
            .into_owned();
        // The attribute's offset: its name inside the tag (after `<`).
        let at = find_attr(raw, a.key.as_ref())
            .map(|k| pos + 1 + k)
            .unwrap_or(pos)
            .min(text.len());
        attrs.push(Attr {
            key,
            value,
            pos: at,
        });
    }
    Ok(Elem {
        name,
        attrs,
        children: Vec::new(),
        pos,
    })
}

/// Offset of attribute name `key` in a raw start tag (`name a="1" b="2"`): the first
/// occurrence preceded by whitespace and followed by optional whitespace and `=`.
fn find_attr(raw: &[u8], key: &[u8]) -> Option<usize> {
    if key.is_empty() || key.len() > raw.len() {
        return None;
    }
    (1..=raw.len() - key.len()).find(|&i| {
        raw[i - 1].is_ascii_whitespace()
            && &raw[i..i + key.len()] == key
            && raw[i + key.len()..]
                .iter()
                .find(|b| !b.is_ascii_whitespace())
                .is_some_and(|&b| b == b'=')
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tree_positions_and_errors() {
        let text = "<a x=\"1\">\n  <b  y = \"2\"/><c/>\n</a>";
        let root = parse(text).unwrap();
        assert_eq!(root.name, "a");
        assert_eq!(root.children.len(), 2);
        let b = root.first("b").unwrap();
        assert_eq!(b.pos, 12);
        assert_eq!(b.attr("y").unwrap().pos, 16);
        assert_eq!(b.attr("y").unwrap().value, "2");
        assert!(parse("<a><b></a>").is_err());
        assert!(parse("<a>").unwrap_err().1.contains("not closed"));
        assert!(parse("").is_err());
        assert!(parse("<a/><b/>").is_err());
        let deep = "<a>".repeat(100) + &"</a>".repeat(100);
        assert!(parse(&deep).unwrap_err().1.contains("deeper"));
    }
}
