//! CSV text through the `csv` crate and serde: a file's header is its row struct's field
//! names, so the two cannot drift apart; fields are quoted only where they need it.
//!
//! Numbers are written as the `csv` crate writes them: integers in full, floats as their
//! shortest round-trip digits (`0.25`, `300.0`, `1e-7`, `NaN`, `inf`); `None` is an empty
//! field, `true`/`false` as such, unit enum variants by their serde name.

use serde::Serialize;

/// A float cell written as Rust's `{}` prints it (`2`, `0.5`, `0.0000001`), not the `csv`
/// crate's way (`2.0`, `1e-7`), for files whose format predates the crate; `None` is an
/// empty cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plain(pub Option<f64>);

impl Serialize for Plain {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.0 {
            Some(v) => s.collect_str(&v),
            None => s.serialize_none(),
        }
    }
}

fn writer() -> csv::Writer<Vec<u8>> {
    csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new())
}

fn finish(w: csv::Writer<Vec<u8>>) -> String {
    let bytes = w.into_inner().expect("writing CSV to memory cannot fail");
    String::from_utf8(bytes).expect("CSV of UTF-8 fields is UTF-8")
}

/// One line per record (a struct, tuple or sequence of scalars, or several of them in a
/// tuple), each ending in `\n`; no header.
///
/// # Panics
///
/// When a record holds something CSV cannot (a map, a nested sequence in a struct): a bug in
/// the row type.
pub fn lines<R: Serialize>(records: impl IntoIterator<Item = R>) -> String {
    let mut w = writer();
    for r in records {
        w.serialize(r).expect("a CSV row holds only scalars");
    }
    finish(w)
}

/// The field names of `example`'s struct (of each struct of a tuple), in order.
///
/// # Panics
///
/// As [`lines`], and when `example` is not a struct.
pub fn field_names<T: Serialize>(example: &T) -> Vec<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.serialize(example).expect("a CSV row holds only scalars");
    let text = finish(w);
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(text.as_bytes());
    let header = r
        .records()
        .next()
        .expect("a struct has a header line")
        .expect("the header just written reads back");
    header.iter().map(str::to_owned).collect()
}

/// A header line (the field names of `example`'s struct), then one line per row.
pub fn table<'a, T: Serialize + 'a>(example: &T, rows: impl IntoIterator<Item = &'a T>) -> String {
    let mut s = lines([field_names(example)]);
    s.push_str(&lines(rows));
    s
}

#[cfg(test)]
mod tests {
    use serde::Serialize;

    use super::*;

    #[derive(Serialize)]
    #[serde(rename_all = "snake_case")]
    enum Kind {
        OneTurn,
    }

    #[derive(Serialize)]
    struct Row {
        step: u64,
        name: String,
        value: Option<f64>,
        ok: bool,
        kind: Kind,
    }

    #[test]
    fn header_from_the_fields_and_quoting_where_needed() {
        let rows = [
            Row {
                step: 1,
                name: "a,b".into(),
                value: Some(300.0),
                ok: true,
                kind: Kind::OneTurn,
            },
            Row {
                step: 2,
                name: "say \"hi\"".into(),
                value: None,
                ok: false,
                kind: Kind::OneTurn,
            },
        ];
        assert_eq!(
            table(&rows[0], &rows),
            "step,name,value,ok,kind\n\
             1,\"a,b\",300.0,true,one_turn\n\
             2,\"say \"\"hi\"\"\",,false,one_turn\n"
        );
        // No rows: the header alone.
        assert_eq!(table(&rows[0], &[]), "step,name,value,ok,kind\n");
        assert_eq!(
            field_names(&rows[1]),
            ["step", "name", "value", "ok", "kind"]
        );
    }

    #[test]
    fn plain_floats_print_as_rust_does() {
        let v = [Some(2.0), Some(0.5), Some(1e-7), None].map(Plain);
        assert_eq!(lines([v]), "2,0.5,0.0000001,\n");
    }

    #[test]
    fn floats_are_shortest_round_trip() {
        let v = [
            0.25,
            300.0,
            -1.5e-7,
            1e16,
            123456.789,
            f64::NAN,
            f64::INFINITY,
        ];
        assert_eq!(lines([v]), "0.25,300.0,-1.5e-7,1e16,123456.789,NaN,inf\n");
    }
}
