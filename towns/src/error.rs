//! Error types: [`TownError`] for everything the crate does, [`LayoutError`] for layouts that
//! are malformed or invalid, with one [`Diagnostic`] per problem.

use std::fmt;
use std::path::PathBuf;

/// A position in a layout file: 1-based line and column (column counted in characters).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Loc {
    /// 1-based line.
    pub line: usize,
    /// 1-based column, in characters.
    pub column: usize,
}

impl Loc {
    /// The position of byte `offset` in `text`.
    pub fn of_offset(text: &str, offset: usize) -> Loc {
        let offset = offset.min(text.len());
        let mut line = 1;
        let mut line_start = 0;
        for (i, b) in text.as_bytes()[..offset].iter().enumerate() {
            if *b == b'\n' {
                line += 1;
                line_start = i + 1;
            }
        }
        let column = text
            .get(line_start..offset)
            .map_or(offset - line_start, |s| s.chars().count())
            + 1;
        Loc { line, column }
    }
}

/// What is wrong with a layout.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The text is not valid TOML, or does not match the layout schema (unknown or missing
    /// field, wrong type).
    #[error("{0}")]
    Syntax(String),
    /// Unsupported `format` number.
    #[error("unsupported layout format {found} (this version reads format {supported})")]
    Format {
        /// The number in the file.
        found: u32,
        /// The number this version reads.
        supported: u32,
    },
    /// A road names a junction that is not defined.
    #[error("road `{road}`: unknown junction id `{junction}`")]
    UnknownJunction {
        /// The road.
        road: String,
        /// The missing junction id.
        junction: String,
    },
    /// Two junctions or two roads share an id.
    #[error("duplicate {what} id `{id}`")]
    DuplicateId {
        /// "junction" or "road".
        what: &'static str,
        /// The id.
        id: String,
    },
    /// A road whose centerline has no length (or has repeated shape points).
    #[error("road `{road}` has zero length{detail}")]
    ZeroLengthRoad {
        /// The road.
        road: String,
        /// Extra detail, such as which points coincide.
        detail: String,
    },
    /// Two roads cross or overlap outside a junction.
    #[error(
        "roads `{a}` and `{b}` {how} at ({x:.1}, {y:.1}) outside a junction (add a junction there or move them apart)"
    )]
    RoadsCross {
        /// First road.
        a: String,
        /// Second road.
        b: String,
        /// "cross" or "overlap".
        how: &'static str,
        /// Where, metres.
        x: f64,
        /// Where, metres.
        y: f64,
    },
    /// A road runs through a junction it does not connect to.
    #[error("road `{road}` passes through junction `{junction}` without joining it")]
    RoadThroughJunction {
        /// The road.
        road: String,
        /// The junction.
        junction: String,
    },
    /// A junction joined by fewer than two road ends.
    #[error("junction `{junction}` has {roads} road end(s); a junction needs at least 2")]
    TooFewRoads {
        /// The junction.
        junction: String,
        /// Road ends that meet there.
        roads: usize,
    },
    /// A junction joined by more road ends than supported.
    #[error("junction `{junction}` has {roads} road ends; at most {max} are supported")]
    TooManyRoads {
        /// The junction.
        junction: String,
        /// Road ends that meet there.
        roads: usize,
        /// The limit.
        max: usize,
    },
    /// Two roads leave a junction at too small an angle.
    #[error(
        "junction `{junction}`: roads `{a}` and `{b}` leave it {angle_deg:.1} degrees apart (at least {min_deg} needed)"
    )]
    SharpAngle {
        /// The junction.
        junction: String,
        /// First road.
        a: String,
        /// Second road.
        b: String,
        /// Their angle, degrees.
        angle_deg: f64,
        /// The minimum, degrees.
        min_deg: f64,
    },
    /// A road's shape does not fit: its curves or its junctions need more room than its legs
    /// have.
    #[error("road `{road}`: {detail}")]
    DoesNotFit {
        /// The road.
        road: String,
        /// What does not fit.
        detail: String,
    },
    /// The directed lane graph is not strongly connected.
    #[error(
        "disconnected network: {unreachable} of {lanes} lanes cannot be reached from every lane (e.g. lane {example} on road `{road}`)"
    )]
    Disconnected {
        /// Lanes outside the largest strongly connected component.
        unreachable: usize,
        /// All lanes.
        lanes: usize,
        /// One of them.
        example: u32,
        /// Its road (or junction for a connection).
        road: String,
    },
    /// A lane width outside the allowed range.
    #[error("{what}: lane width {} m is out of range ({min} to {max} m)", Short(*.width))]
    LaneWidth {
        /// Which road (or "defaults").
        what: String,
        /// The width, metres.
        width: f64,
        /// Minimum, metres.
        min: f64,
        /// Maximum, metres.
        max: f64,
    },
    /// Some other number out of its range or not finite.
    #[error("{what}: {field} = {} is out of range ({expected})", Short(*.value))]
    OutOfRange {
        /// Which item.
        what: String,
        /// Which field.
        field: &'static str,
        /// The value.
        value: f64,
        /// The allowed range, in words.
        expected: String,
    },
    /// A prop stands on the road.
    #[error("prop #{index} ({kind}) at ({x:.1}, {y:.1}) stands on the road")]
    PropOnRoad {
        /// 0-based index in `props`.
        index: usize,
        /// Its kind.
        kind: String,
        /// Its centre, metres.
        x: f64,
        /// Its centre, metres.
        y: f64,
    },
    /// A race track that cannot be built: too few points, a bend tighter than its
    /// `min_curve_radius`, parts of the circuit too close to each other, junctions or roads
    /// beside it.
    #[error("track: {0}")]
    Track(String),
    /// The layout has no roads.
    #[error("the layout has no roads")]
    Empty,
    /// A malformed or unsupported OpenDRIVE file (XML syntax, a missing or bad attribute, a
    /// link to an unknown road, a network ocirl cannot represent).
    #[error("{0}")]
    OpenDrive(String),
}

/// One problem in a layout, with where it is.
#[derive(Clone, Debug, PartialEq)]
pub struct Diagnostic {
    /// The layout's source name (file path, or a name such as `preset:town1`).
    pub source_name: String,
    /// Where in the file, when known.
    pub loc: Option<Loc>,
    /// What is wrong.
    pub kind: ErrorKind,
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.loc {
            Some(l) => write!(
                f,
                "{}:{}:{}: {}",
                self.source_name, l.line, l.column, self.kind
            ),
            None => write!(f, "{}: {}", self.source_name, self.kind),
        }
    }
}

/// A layout that could not be read or is invalid: every problem found, in file order where
/// possible. Displays one line per problem, `file:line:column: message`.
#[derive(Clone, Debug, PartialEq)]
pub struct LayoutError {
    /// The problems (at least one).
    pub diagnostics: Vec<Diagnostic>,
}

impl LayoutError {
    /// Whether some diagnostic is of a kind matching `pred`.
    pub fn has(&self, pred: impl Fn(&ErrorKind) -> bool) -> bool {
        self.diagnostics.iter().any(|d| pred(&d.kind))
    }
}

impl fmt::Display for LayoutError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, d) in self.diagnostics.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{d}")?;
        }
        Ok(())
    }
}

impl std::error::Error for LayoutError {}

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TownError {
    /// A preset name that does not exist.
    #[error(
        "unknown preset `{0}` (presets: {presets}, {carla})",
        presets = crate::presets::NAMES.join(", "),
        carla = crate::odr::CARLA_PRESETS.join(", ")
    )]
    UnknownPreset(String),
    /// A `--town` spec that is neither a preset, `seed:N`, nor a readable file.
    #[error("bad town spec `{spec}`: {reason}")]
    BadSpec {
        /// The spec.
        spec: String,
        /// Why.
        reason: String,
    },
    /// A layout file could not be read.
    #[error("cannot read town file {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A malformed or invalid layout.
    #[error("invalid layout:\n{0}")]
    Layout(#[from] LayoutError),
    /// A malformed OpenDRIVE file, or one ocirl cannot represent.
    #[error("invalid OpenDRIVE file:\n{0}")]
    OpenDrive(LayoutError),
    /// Generator parameters out of range.
    #[error("invalid generator parameters: {0}")]
    BadParams(String),
    /// No route satisfies the request.
    #[error("no route: {0}")]
    NoRoute(String),
    /// A lane position that does not exist in this town.
    #[error("lane {lane} does not exist (the town has {lanes} lanes)")]
    UnknownLane {
        /// The id.
        lane: u32,
        /// How many there are.
        lanes: usize,
    },
}

/// A number as a reader wants it in a message: as written when ordinary, in scientific
/// notation with four significant digits when huge or tiny (`1e300` would otherwise print as
/// 301 digits).
#[derive(Clone, Copy, Debug)]
pub struct Short(pub f64);

impl std::fmt::Display for Short {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let x = self.0;
        if x == 0.0 || !x.is_finite() || (1e-4..1e9).contains(&x.abs()) {
            write!(f, "{x}")
        } else {
            write!(f, "{x:.3e}")
        }
    }
}

#[cfg(test)]
mod short_tests {
    use super::Short;

    #[test]
    fn huge_and_tiny_numbers_print_short() {
        assert_eq!(Short(1e300).to_string(), "1.000e300");
        assert_eq!(Short(-2.5e-9).to_string(), "-2.500e-9");
        assert_eq!(Short(3.5).to_string(), "3.5");
        assert_eq!(Short(-1000000.0).to_string(), "-1000000");
        assert_eq!(Short(f64::NAN).to_string(), "NaN");
        assert_eq!(Short(0.0).to_string(), "0");
    }
}
