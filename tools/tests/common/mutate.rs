//! A seeded mutator for the input-fuzzing tests: it turns one valid file into many broken ones
//! the way files break in practice — bit flips, truncation, a number replaced by NaN, infinity
//! or a huge or tiny value, a line dropped (a missing key) or repeated (a duplicated key), a
//! value of the wrong type, a stray line. The tests of the binary (`tools/src/...`, through
//! `#[path]`) and the integration tests share it.

#![allow(dead_code)]

use ocirl_sim::seed::{GOLDEN_GAMMA, mix64};

/// The splitmix64 sequence (`ocirl_sim::seed`): small, seeded, good enough to choose mutations.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GOLDEN_GAMMA);
        mix64(self.0)
    }

    /// Uniform in `0..n` (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// Numbers that break parsers and validators.
const BAD_NUMBERS: [&str; 18] = [
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "1e-300",
    "0",
    "-0",
    "-1",
    "0.0",
    "18446744073709551616",
    "9999999999",
    "1e9",
    "-250.5",
    "3",
    "1.5",
    "-7e-3",
];

/// Values of the wrong type.
const BAD_VALUES: [&str; 8] = [
    "\"x\"",
    "[]",
    "{}",
    "true",
    "\"\"",
    "[1, 2",
    "{ a = 1 }",
    "[[0]]",
];

/// Stray lines.
const STRAY: [&str; 6] = [
    "unknown_key = 1",
    "[unknown_section]",
    "<<<<<<< HEAD",
    "\"dangling\": ",
    "<stray/>",
    "= 3",
];

/// One mutation of `text`'s bytes.
pub fn mutate_once(rng: &mut Rng, bytes: &mut Vec<u8>) {
    if bytes.is_empty() {
        bytes.extend_from_slice(b"x");
        return;
    }
    match rng.below(8) {
        // A flipped bit.
        0 => {
            let i = rng.below(bytes.len());
            bytes[i] ^= 1 << rng.below(8);
        }
        // Truncated.
        1 => {
            let keep = rng.below(bytes.len());
            bytes.truncate(keep);
        }
        // A number replaced.
        2 | 3 => replace_number(rng, bytes),
        // A line dropped, repeated, replaced by a stray one, or a value replaced.
        _ => {
            let text = String::from_utf8_lossy(bytes).into_owned();
            let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
            if lines.is_empty() {
                return;
            }
            let i = rng.below(lines.len());
            match rng.below(4) {
                0 => {
                    lines.remove(i);
                }
                1 => {
                    let l = lines[i].clone();
                    lines.insert(i, l);
                }
                2 => lines.insert(i, rng.pick(&STRAY).to_string()),
                _ => {
                    let l = &lines[i];
                    if let Some(at) = l.find(['=', ':']) {
                        let v = rng.pick(&BAD_VALUES);
                        lines[i] = format!("{} {v}", &l[..=at]);
                    }
                }
            }
            *bytes = lines.join("\n").into_bytes();
        }
    }
}

fn replace_number(rng: &mut Rng, bytes: &mut Vec<u8>) {
    let starts: Vec<usize> = (0..bytes.len())
        .filter(|&i| bytes[i].is_ascii_digit() && (i == 0 || !bytes[i - 1].is_ascii_alphanumeric()))
        .collect();
    if starts.is_empty() {
        return;
    }
    let start = *rng.pick(&starts);
    let mut end = start;
    while end < bytes.len() && (bytes[end].is_ascii_digit() || b".eE+-".contains(&bytes[end])) {
        end += 1;
    }
    let with = rng.pick(&BAD_NUMBERS).as_bytes().to_vec();
    bytes.splice(start..end, with);
}

/// `n` broken copies of `base`, each with 1-3 mutations; deterministic in `seed` and in
/// `OCIRL_FUZZ_SEED` (default 0: what CI runs; set it to fuzz further locally, e.g.
/// `for s in $(seq 1 50); do OCIRL_FUZZ_SEED=$s cargo test -p ocirl-tools fuzz || break; done`).
pub fn corpus(base: &[u8], seed: u64, n: usize) -> Vec<Vec<u8>> {
    let extra: u64 = std::env::var("OCIRL_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let mut rng = Rng::new(seed ^ extra.wrapping_mul(GOLDEN_GAMMA));
    (0..n)
        .map(|_| {
            let mut b = base.to_vec();
            for _ in 0..1 + rng.below(3) {
                mutate_once(&mut rng, &mut b);
            }
            b
        })
        .collect()
}

/// `corpus` as text (invalid UTF-8 replaced), for parsers that take `&str`.
pub fn text_corpus(base: &str, seed: u64, n: usize) -> Vec<String> {
    corpus(base.as_bytes(), seed, n)
        .into_iter()
        .map(|b| String::from_utf8_lossy(&b).into_owned())
        .collect()
}

/// Runs `check` on every case on a worker thread and fails the test on the first panic (naming
/// the case) or when the whole corpus takes longer than `limit` (a hang).
pub fn never_panics<T: Send + 'static + std::fmt::Debug>(
    what: &str,
    cases: Vec<T>,
    limit: std::time::Duration,
    check: impl Fn(&T) + Send + 'static,
) {
    let n = cases.len();
    let (tx, rx) = std::sync::mpsc::channel();
    let what_owned = what.to_owned();
    std::thread::spawn(move || {
        for (i, case) in cases.iter().enumerate() {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| check(case)));
            if r.is_err() {
                let _ = tx.send(Err(format!("{what_owned}: case {i} panicked: {case:?}")));
                return;
            }
        }
        let _ = tx.send(Ok(()));
    });
    match rx.recv_timeout(limit) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => panic!("{e}"),
        Err(_) => panic!("{what}: {n} cases did not finish within {limit:?} (a hang?)"),
    }
}
