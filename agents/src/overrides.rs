//! Dotted `--set a.b=v` overrides of any serde struct: `ocirl train --set` changes a
//! [`TrainConfig`](crate::train::TrainConfig), `ocirl reproduce --set` the study's profile.
//!
//! The struct is serialised to TOML, the key's value replaced (an absent optional section on
//! the way is created, e.g. `net.action_grid`), and the result parsed back, so that the
//! struct's own serde rules (`deny_unknown_fields`, types, enums) judge the key and the value.
//! The value is read as a TOML value (`3e-4`, `true`, `[64, 64]`, `{ steps = 2000 }`,
//! `"x"`), or as a plain string when it does not parse as one (`town2`).

use serde::Serialize;
use serde::de::DeserializeOwned;

/// Why an override was refused. The message names the key; the caller adds the override as
/// given.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SetError {
    /// No `=` in the override.
    #[error("expected KEY=VALUE")]
    NoEquals,
    /// An empty key or an empty part of one (`a..b`).
    #[error("`{0}` is not a dotted key")]
    NotDotted(String),
    /// A key part below a value that is not a table (`a2c.lr.x` where `a2c.lr` is a number).
    #[error("`{0}` is not a section")]
    NotSection(String),
    /// The struct does not take the new value (an unknown key, a value of the wrong type).
    #[error("{message} (is `{key}` a known key with a value of the right type?)")]
    Rejected {
        /// The dotted key.
        key: String,
        /// The deserialiser's message.
        message: String,
    },
    /// The struct does not serialise to TOML.
    #[error("cannot serialise to TOML: {0}")]
    Serialize(String),
}

/// The dotted key and the raw value of a `key=value` override, both trimmed: its form, which
/// [`set_dotted`] checks before it reads the value (and a caller that stores overrides checks
/// when it takes one).
pub fn split_override(key_eq_value: &str) -> Result<(&str, &str), SetError> {
    let (key, raw) = key_eq_value.split_once('=').ok_or(SetError::NoEquals)?;
    let (key, raw) = (key.trim(), raw.trim());
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(SetError::NotDotted(key.to_owned()));
    }
    Ok((key, raw))
}

/// `value` with one `key=value` override (`a2c.lr=3e-4`, `net.trunk.hidden=[64,64]`,
/// `eval.episodes=50`) applied; `value` itself is not changed. See the module docs for how
/// the key and the value are read. The result is not validated beyond its serde rules.
pub fn set_dotted<T: Serialize + DeserializeOwned>(
    value: &T,
    key_eq_value: &str,
) -> Result<T, SetError> {
    let (key, raw) = split_override(key_eq_value)?;
    let new = parse_value(raw);
    let mut root = toml::Value::try_from(value).map_err(|e| SetError::Serialize(e.to_string()))?;
    let parts: Vec<&str> = key.split('.').collect();
    let mut node = &mut root;
    for (i, part) in parts.iter().enumerate() {
        let table = node
            .as_table_mut()
            .ok_or_else(|| SetError::NotSection(parts[..i].join(".")))?;
        if i + 1 == parts.len() {
            table.insert((*part).to_owned(), new);
            break;
        }
        // An absent optional section: create it, and let deserialisation judge the key.
        node = table
            .entry(*part)
            .or_insert_with(|| toml::Value::Table(Default::default()));
    }
    // Through the text, as a file is read: the same rules and the same numbers.
    let text = toml::to_string(&root).map_err(|e| SetError::Serialize(e.to_string()))?;
    toml::from_str(&text).map_err(|e: toml::de::Error| SetError::Rejected {
        key: key.to_owned(),
        message: e.message().trim().to_owned(),
    })
}

/// Reads an override's value: TOML if it parses as one, else a plain string.
fn parse_value(raw: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_owned()))
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    use super::*;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Outer {
        name: String,
        n: u32,
        rate: f64,
        list: Vec<u32>,
        inner: Inner,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        extra: Option<Inner>,
        window: Window,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
    #[serde(default, deny_unknown_fields)]
    struct Inner {
        on: bool,
        k: i64,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(rename_all = "snake_case")]
    enum Window {
        Steps(u64),
        Episodes(u64),
    }

    fn outer() -> Outer {
        Outer {
            name: "a".into(),
            n: 1,
            rate: 0.5,
            list: vec![1, 2],
            inner: Inner { on: false, k: 3 },
            extra: None,
            window: Window::Steps(10),
        }
    }

    #[test]
    fn sets_values_of_every_kind() {
        let o = outer();
        let o = set_dotted(&o, "n=7").unwrap();
        let o = set_dotted(&o, " rate = 3e-4 ").unwrap();
        let o = set_dotted(&o, "list=[4, 5, 6]").unwrap();
        let o = set_dotted(&o, "inner.on=true").unwrap();
        // Not TOML: a plain string.
        let o = set_dotted(&o, "name=town2").unwrap();
        // A table value replaces the old one (an enum changes variant).
        let o = set_dotted(&o, "window={ episodes = 5 }").unwrap();
        assert_eq!(
            o,
            Outer {
                name: "town2".into(),
                n: 7,
                rate: 3e-4,
                list: vec![4, 5, 6],
                inner: Inner { on: true, k: 3 },
                extra: None,
                window: Window::Episodes(5),
            }
        );
        // A quoted string stays a string; `=` in the value is kept.
        assert_eq!(set_dotted(&o, "name=\"a=b\"").unwrap().name, "a=b");
    }

    #[test]
    fn creates_an_absent_optional_section() {
        let o = set_dotted(&outer(), "extra.k=9").unwrap();
        assert_eq!(o.extra, Some(Inner { on: false, k: 9 }));
    }

    #[test]
    fn errors_name_the_key_and_leave_the_value_alone() {
        let o = outer();
        for (input, err) in [
            ("n", SetError::NoEquals),
            ("a..b=1", SetError::NotDotted("a..b".into())),
            ("=1", SetError::NotDotted(String::new())),
            ("n.x=1", SetError::NotSection("n".into())),
        ] {
            assert_eq!(set_dotted(&o, input).unwrap_err(), err, "{input}");
        }
        assert_eq!(SetError::NoEquals.to_string(), "expected KEY=VALUE");
        assert!(
            SetError::NotDotted("a..b".into())
                .to_string()
                .contains("not a dotted key")
        );
        for (input, key) in [
            ("nn=1", "nn"),
            ("inner.kk=1", "inner.kk"),
            ("n=many", "n"),
            ("n=-1", "n"),
        ] {
            let e = set_dotted(&o, input).unwrap_err();
            assert!(matches!(e, SetError::Rejected { .. }), "{input}: {e}");
            assert!(e.to_string().contains(&format!("`{key}`")), "{input}: {e}");
        }
        assert_eq!(o, outer());
    }
}
