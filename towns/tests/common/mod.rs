//! Shared test layouts.
#![allow(dead_code)]

/// Two T-junctions joined by three roads: a straight one along the x axis, and two that
/// leave north and south and bend twice with 30 m arcs. Lanes 3.5 m, sidewalks 2 m.
pub const THETA: &str = r#"
format = 1
name = "theta"

[defaults]
lane_width = 3.5
sidewalk_width = 2.0
curve_radius = 30.0
corner_radius = 6.0

[[junctions]]
id = "a"
pos = [0.0, 0.0]

[[junctions]]
id = "b"
pos = [200.0, 0.0]

[[roads]]
id = "straight"
from = "a"
to = "b"

[[roads]]
id = "north"
from = "a"
to = "b"
via = [[0.0, 100.0], [200.0, 100.0]]

[[roads]]
id = "south"
from = "a"
to = "b"
via = [[0.0, -100.0], [200.0, -100.0]]
"#;

/// `THETA` with `extra` appended.
pub fn theta_with(extra: &str) -> String {
    format!("{THETA}\n{extra}")
}

/// 1-based line of the first line of `text` containing `needle`.
pub fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .map(|i| i + 1)
        .unwrap_or_else(|| panic!("`{needle}` not in the text"))
}
