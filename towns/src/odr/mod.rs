//! OpenDRIVE (`.xodr`) import and export ([`to_xodr`]).
//!
//! Import reads OpenDRIVE 1.4-1.6 files (CARLA's towns among them) into a [`Town`]: the
//! plan view geometry (line, arc, spiral, poly3, paramPoly3) sampled into polylines, lane
//! sections, lane offsets and width polynomials giving every lane's edges, driving lanes of
//! ordinary roads joined across lane sections and road-to-road links into ocirl road lanes
//! (junction to junction), the driving lanes of junction connecting roads becoming junction
//! connections, sidewalks becoming sidewalk area and every other lane type (shoulder,
//! border, parking, ...) off-road. Elevation, superelevation and lane heights are ignored:
//! ocirl towns are flat (so are CARLA's Town01 and Town02). Every problem is reported as
//! `file:line:column: message` ([`crate::LayoutError`]), never a panic.

mod build;
mod export;
mod geometry;
mod model;
mod xml;

use crate::error::{Diagnostic, ErrorKind, LayoutError, Loc};
use crate::{Town, TownError};

pub use export::to_xodr;

/// Where errors are collected while reading a file.
pub(crate) struct Ctx<'a> {
    text: &'a str,
    source: &'a str,
    diags: Vec<Diagnostic>,
}

impl<'a> Ctx<'a> {
    fn new(text: &'a str, source: &'a str) -> Self {
        Ctx {
            text,
            source,
            diags: Vec::new(),
        }
    }

    /// Records a problem at byte offset `pos` of the file.
    pub(crate) fn err(&mut self, pos: usize, msg: String) {
        self.diags.push(Diagnostic {
            source_name: self.source.to_string(),
            loc: Some(Loc::of_offset(self.text, pos)),
            kind: ErrorKind::OpenDrive(msg),
        });
    }

    /// Whether no problem was recorded yet.
    pub(crate) fn ok(&self) -> bool {
        self.diags.is_empty()
    }

    fn finish(self) -> Result<(), LayoutError> {
        if self.diags.is_empty() {
            Ok(())
        } else {
            Err(LayoutError {
                diagnostics: self.diags,
            })
        }
    }
}

/// Builds a town from OpenDRIVE text; `source` names it in errors (a file path), `name` is
/// the town's name when the file's header gives none.
pub fn parse(text: &str, source: &str, name: &str) -> Result<Town, TownError> {
    let mut ctx = Ctx::new(text, source);
    let root = match xml::parse(text) {
        Ok(r) => r,
        Err((pos, msg)) => {
            ctx.err(pos, format!("not well-formed XML: {msg}"));
            return Err(TownError::OpenDrive(ctx.finish().unwrap_err()));
        }
    };
    let model = ctx.model(&root, name);
    if !ctx.ok() {
        return Err(TownError::OpenDrive(ctx.finish().unwrap_err()));
    }
    let Some(model) = model else {
        return Err(TownError::OpenDrive(ctx.finish().unwrap_err()));
    };
    let town = build::build(&mut ctx, &model);
    ctx.finish().map_err(TownError::OpenDrive)?;
    town.ok_or_else(|| {
        TownError::OpenDrive(LayoutError {
            diagnostics: vec![Diagnostic {
                source_name: source.to_string(),
                loc: None,
                kind: ErrorKind::OpenDrive("the road network could not be built".into()),
            }],
        })
    })
}

/// Reads and builds an OpenDRIVE file.
pub fn load(path: &std::path::Path) -> Result<Town, TownError> {
    let text = std::fs::read_to_string(path).map_err(|source| TownError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "opendrive".to_string());
    parse(&text, &path.display().to_string(), &stem)
}

/// CARLA's towns shipped with the crate (`towns/data/carla/`, MIT, see its README.txt).
pub const CARLA_PRESETS: &[&str] = &["carla:Town01", "carla:Town02"];

/// The OpenDRIVE text of a CARLA preset (`carla:Town01`, `carla:Town02`).
pub fn carla_text(name: &str) -> Option<&'static str> {
    match name {
        "carla:Town01" => Some(include_str!("../../data/carla/Town01.xodr")),
        "carla:Town02" => Some(include_str!("../../data/carla/Town02.xodr")),
        _ => None,
    }
}

/// A CARLA preset town.
pub fn carla(name: &str) -> Result<Town, TownError> {
    let text = carla_text(name).ok_or_else(|| TownError::UnknownPreset(name.to_string()))?;
    let file = name.trim_start_matches("carla:");
    parse(text, &format!("towns/data/carla/{file}.xodr"), file)
}
