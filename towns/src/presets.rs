//! The preset towns, shipped as commented layout files in `towns/layouts/`.

use crate::TownError;
use crate::layout::{self, Layout};

/// Preset names: `town1` (training, CARLA Town01-like), `town2` (held out, Town02-like),
/// `figure8` (a hand-written figure-eight with one X-junction).
pub const NAMES: &[&str] = &["town1", "town2", "figure8"];

/// The layout file text of a preset.
pub fn text(name: &str) -> Option<&'static str> {
    match name {
        "town1" => Some(include_str!("../layouts/town1.toml")),
        "town2" => Some(include_str!("../layouts/town2.toml")),
        "figure8" => Some(include_str!("../layouts/figure8.toml")),
        _ => None,
    }
}

/// The parsed layout of a preset.
pub fn layout(name: &str) -> Result<Layout, TownError> {
    let text = text(name).ok_or_else(|| TownError::UnknownPreset(name.to_string()))?;
    Ok(layout::parse(text, &format!("towns/layouts/{name}.toml"))?)
}
