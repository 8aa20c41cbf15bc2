//! Every path the documentation names exists: a stale link or file name in README.md,
//! ARCHITECTURE.md, `docs/*.md` or a crate README fails this test, listing each one with its
//! file and line.
//!
//! What is checked, outside fenced code blocks:
//!
//! - **Links**: the target of every inline markdown link or image, `[text](target)`, and of
//!   every reference definition, `[label]: target`, that has no URL scheme. The path is
//!   relative to the file that holds the link and must exist (a file or a folder). An
//!   `#anchor`, alone or after a `.md` path, must be the slug of a heading of that file, by
//!   GitHub's rules ([`slug`]).
//! - **Backticked repository paths**: an inline code span whose first word starts with a
//!   top-level folder of the repository followed by `/` (`agents/src/x.rs`, `tools/results/`,
//!   `sim/README.md`, `tools/run.sh reproduce`) names that path from the repository root. In a
//!   file below the root (a crate README) a first word that starts with a folder beside the
//!   file (`src/lib.rs`, `tests/data/` in `towns/README.md`) names that path from the file's
//!   folder instead. A trailing `::item` or `:line` is dropped; a span with a placeholder
//!   segment (`NAME`, `DIR`, `*`, `<name>`, `...`) names no one path and is skipped.

use std::collections::{BTreeSet, HashMap};
use std::fs;
use std::path::{Component, Path, PathBuf};

/// The crate READMEs (each crate's own documentation).
const CRATE_READMES: &[&str] = &[
    "towns/README.md",
    "vehicles/README.md",
    "sim/README.md",
    "agents/README.md",
    "tools/python/README.md",
];

/// Path segments that stand for a name the reader chooses.
const PLACEHOLDERS: &[&str] = &[
    "NAME", "DIR", "FILE", "OUT", "ID", "KEY", "SEED", "PATH", "RUN_DIR", "N", "T", "S",
];

/// The files to check, relative to the repository root.
fn doc_files(root: &Path) -> Vec<String> {
    let mut files = vec!["README.md".to_owned(), "ARCHITECTURE.md".to_owned()];
    let mut docs: Vec<String> = fs::read_dir(root.join("docs"))
        .expect("the docs/ folder")
        .map(|e| {
            e.expect("a docs/ entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .filter(|n| n.ends_with(".md"))
        .map(|n| format!("docs/{n}"))
        .collect();
    docs.sort();
    files.extend(docs);
    files.extend(CRATE_READMES.iter().map(|s| (*s).to_owned()));
    files
}

/// GitHub's heading anchor: lower case, every character but letters, digits, `_`, `-` and
/// spaces dropped, spaces turned into `-`.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || matches!(c, '_' | '-' | ' '))
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The lines of `text` outside fenced code blocks, numbered from 1.
fn prose_lines(text: &str) -> Vec<(usize, &str)> {
    let mut fence: Option<&str> = None;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim_start();
        let marker = ["```", "~~~"].into_iter().find(|m| t.starts_with(m));
        match (fence, marker) {
            (None, Some(m)) => fence = Some(m),
            (Some(f), Some(m)) if f == m => fence = None,
            (None, None) => out.push((i + 1, line)),
            _ => {}
        }
    }
    out
}

/// Every heading anchor of a markdown file, duplicates numbered as GitHub numbers them
/// (`name`, `name-1`, `name-2`, ...).
fn anchors(text: &str) -> BTreeSet<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut out = BTreeSet::new();
    for (_, line) in prose_lines(text) {
        let hashes = line.chars().take_while(|&c| c == '#').count();
        let Some(rest) = line.get(hashes..) else {
            continue;
        };
        if !(1..=6).contains(&hashes) || !rest.starts_with(' ') {
            continue;
        }
        let base = slug(rest.trim().trim_end_matches('#'));
        let n = seen.entry(base.clone()).or_insert(0);
        out.insert(if *n == 0 { base } else { format!("{base}-{n}") });
        *n += 1;
    }
    out
}

/// The targets of the inline links and images on one line.
fn link_targets(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = line;
    while let Some(i) = rest.find("](") {
        rest = &rest[i + 2..];
        let Some(end) = rest.find(')') else { break };
        let inner = rest[..end].trim();
        let target = inner.trim_start_matches('<');
        let target = target.split([' ', '>']).next().unwrap_or("");
        out.push(target.to_owned());
        rest = &rest[end + 1..];
    }
    // A reference definition: `[label]: target` at the start of the line.
    if let Some(def) = line.trim_start().strip_prefix('[')
        && let Some(j) = def.find("]: ")
    {
        out.extend(def[j + 3..].split_whitespace().next().map(str::to_owned));
    }
    out
}

/// The inline code spans of one line (single backticks).
fn code_spans(line: &str) -> Vec<&str> {
    line.split('`').skip(1).step_by(2).collect()
}

/// The repository path an inline code span names, if it names one: see the module docs.
fn repo_path(span: &str, top_level: &BTreeSet<String>) -> Option<String> {
    let word = span.split_whitespace().next()?;
    let word = word.split("::").next()?;
    let (first, _) = word.split_once('/')?;
    if !top_level.contains(first) {
        return None;
    }
    // `file.rs:12` names the file.
    let word = match word.rsplit_once(':') {
        Some((path, line)) if line.chars().all(|c| c.is_ascii_digit()) => path,
        _ => word,
    };
    let placeholder = word.split('/').any(|seg| {
        seg.contains(['*', '<', '>', '{', '}', '$', '|'])
            || seg.contains("...")
            || PLACEHOLDERS.contains(&seg.split('.').next().unwrap_or(seg))
    });
    (!placeholder).then(|| word.to_owned())
}

/// `base` joined with `rel`, `..` and `.` resolved without touching the filesystem.
fn join(base: &Path, rel: &str) -> PathBuf {
    let mut out = PathBuf::new();
    for c in base.join(rel).components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            c => out.push(c),
        }
    }
    out
}

/// Counts of what was checked, so that a broken extractor cannot pass by finding nothing.
#[derive(Default)]
struct Checked {
    links: usize,
    anchors: usize,
    paths: usize,
}

/// The folders directly in `dir`, hidden ones and `target` left out.
fn folders(dir: &Path) -> BTreeSet<String> {
    fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(Result::ok)
                .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| !n.starts_with('.') && n != "target")
                .collect()
        })
        .unwrap_or_default()
}

/// Checks one file; pushes a line per missing target into `problems`.
fn check_file(
    root: &Path,
    file: &str,
    top_level: &BTreeSet<String>,
    cache: &mut HashMap<PathBuf, BTreeSet<String>>,
    checked: &mut Checked,
    problems: &mut Vec<String>,
) {
    let path = root.join(file);
    let Ok(text) = fs::read_to_string(&path) else {
        problems.push(format!("{file}: the file itself is missing"));
        return;
    };
    let dir = path.parent().expect("a file has a folder").to_path_buf();
    let beside = folders(&dir);
    let mut anchors_of = |p: &Path| -> BTreeSet<String> {
        cache
            .entry(p.to_path_buf())
            .or_insert_with(|| anchors(&fs::read_to_string(p).unwrap_or_default()))
            .clone()
    };
    for (n, line) in prose_lines(&text) {
        for target in link_targets(line) {
            if target.is_empty() || target.contains("://") || target.starts_with("mailto:") {
                continue;
            }
            checked.links += 1;
            let (rel, anchor) = match target.split_once('#') {
                Some((rel, anchor)) => (rel, Some(anchor)),
                None => (target.as_str(), None),
            };
            let resolved = if rel.is_empty() {
                path.clone()
            } else {
                join(&dir, rel)
            };
            if !resolved.exists() {
                problems.push(format!(
                    "{file}:{n}: link `{target}`: no such file or folder"
                ));
                continue;
            }
            if let Some(anchor) = anchor
                && resolved.extension().is_some_and(|e| e == "md")
            {
                checked.anchors += 1;
                if !anchors_of(&resolved).contains(anchor) {
                    problems.push(format!(
                        "{file}:{n}: link `{target}`: no heading with anchor `#{anchor}` there"
                    ));
                }
            }
        }
        for span in code_spans(line) {
            // A folder beside the file first (a crate's own `src/`, `tests/`), then the root's.
            let named = repo_path(span, &beside)
                .map(|p| (dir.join(&p), p))
                .or_else(|| repo_path(span, top_level).map(|p| (root.join(&p), p)));
            if let Some((full, p)) = named {
                checked.paths += 1;
                if !full.exists() {
                    problems.push(format!("{file}:{n}: path `{p}`: no such file or folder"));
                }
            }
        }
    }
}

#[test]
fn every_path_the_docs_name_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let top_level = folders(root);
    let mut cache = HashMap::new();
    let mut checked = Checked::default();
    let mut problems = Vec::new();
    for file in doc_files(root) {
        check_file(
            root,
            &file,
            &top_level,
            &mut cache,
            &mut checked,
            &mut problems,
        );
    }
    assert!(
        problems.is_empty(),
        "{} path(s) named by the docs do not exist:\n{}",
        problems.len(),
        problems.join("\n")
    );
    // The extractor finds what the docs hold (it found 0 of them once, and passed).
    assert!(
        checked.links > 100 && checked.anchors > 10 && checked.paths > 100,
        "suspiciously little checked: {} links, {} anchors, {} paths",
        checked.links,
        checked.anchors,
        checked.paths
    );
}

#[test]
fn slugs_follow_githubs_rules() {
    assert_eq!(
        slug("The ablation of issue 13: what makes A2C learn, and what A2CfDoC's RL phase does"),
        "the-ablation-of-issue-13-what-makes-a2c-learn-and-what-a2cfdocs-rl-phase-does"
    );
    assert_eq!(
        slug("Action repeat: A2C acting at 5 Hz"),
        "action-repeat-a2c-acting-at-5-hz"
    );
    assert_eq!(
        slug("`[defaults]` (every field optional; default in brackets)"),
        "defaults-every-field-optional-default-in-brackets"
    );
    assert_eq!(
        slug("Observation (layout version 1, `OBS_LAYOUT_VERSION`)"),
        "observation-layout-version-1-obs_layout_version"
    );
    let text = "# A\n```\n# not a heading\n```\n## A\n### B c\n";
    let a: Vec<String> = anchors(text).into_iter().collect();
    assert_eq!(a, ["a", "a-1", "b-c"]);
}

#[test]
fn extracts_links_and_repository_paths() {
    assert_eq!(
        link_targets("see [x](docs/a.md#b) and ![img](../t/p.png \"title\") or [w](https://e.x)"),
        ["docs/a.md#b", "../t/p.png", "https://e.x"]
    );
    assert_eq!(
        link_targets("[urdf-rs]: https://crates.io/crates/urdf-rs"),
        ["https://crates.io/crates/urdf-rs"]
    );
    let top: BTreeSet<String> = ["agents", "tools"].map(String::from).into();
    let p = |s| repo_path(s, &top);
    assert_eq!(
        p("agents/src/dirlock.rs"),
        Some("agents/src/dirlock.rs".into())
    );
    assert_eq!(
        p("tools/run.sh reproduce --resume"),
        Some("tools/run.sh".into())
    );
    assert_eq!(
        p("agents/src/eval.rs::evaluate"),
        Some("agents/src/eval.rs".into())
    );
    assert_eq!(
        p("agents/src/eval.rs:12"),
        Some("agents/src/eval.rs".into())
    );
    assert_eq!(p("tools/results/ablate-rl/NAME/config.toml"), None);
    assert_eq!(p("agents/assets/*.urdf"), None);
    assert_eq!(p("src/lib.rs"), None);
    assert_eq!(p("towns/x"), None);
    assert_eq!(code_spans("a `b` c `d e` f"), ["b", "d e"]);
}

#[test]
fn the_readme_stays_short_and_docs_has_an_index() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let readme = fs::read_to_string(root.join("README.md")).expect("README.md");
    let lines = readme.lines().count();
    assert!(
        lines <= 250,
        "README.md has {lines} lines (at most 250): move write-ups into docs/"
    );
    // Every write-up in docs/ is reachable from its index.
    let index = fs::read_to_string(root.join("docs/README.md")).expect("docs/README.md");
    let linked: BTreeSet<String> = prose_lines(&index)
        .into_iter()
        .flat_map(|(_, line)| link_targets(line))
        .collect();
    let unlisted: Vec<String> = doc_files(root)
        .into_iter()
        .filter_map(|f| f.strip_prefix("docs/").map(str::to_owned))
        .filter(|f| f != "README.md" && !linked.contains(f))
        .collect();
    assert!(
        unlisted.is_empty(),
        "docs/README.md does not link {unlisted:?}"
    );
}
