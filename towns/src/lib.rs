//! Road networks, the procedural town generator, the Town1/Town2 presets, layout files,
//! OpenDRIVE import and export ([`odr`], with CARLA's Town01 and Town02), race tracks
//! ([`track`], CarRacing-like circuits) and routes.
//!
//! A [`Town`] is built from a [`layout::Layout`] (a preset, a generated plan or a layout
//! file) or imported from an OpenDRIVE file, and is immutable afterwards. It holds the road network (junctions, two-way roads,
//! directed lanes with centerlines and successors, junction lane connections), the curbs,
//! sidewalks and painted lines as segments, static props, and spatial indexes for the queries
//! a simulator makes every step ([`Town::nearest_lane`], [`Town::area`]). Routes are planned
//! with A* over the directed lane graph ([`Town::route`]) or sampled for CoRL2017-like tasks
//! ([`Town::sample_route`]).
//!
//! Units: metres and radians. World frame: REP 103, ground plane x/y (x east, y north), z up;
//! headings are counter-clockwise from +x. Traffic drives on the right.
//!
//! ```
//! use ocirl_towns::{RouteKind, Town};
//! let town = Town::preset("town2").unwrap();
//! let p = town.nearest_lane([10.0, 3.0]);
//! assert!(p.distance < 200.0);
//! let route = town.sample_route(RouteKind::OneTurn, 100.0, 7).unwrap();
//! assert!(route.length() >= 100.0);
//! ```
#![warn(missing_docs)]

pub(crate) mod build;
pub mod error;
pub mod generate;
pub mod geom;
mod grid;
pub mod layout;
pub mod odr;
pub mod presets;
pub mod route;
pub(crate) mod scenery;
mod town;
pub mod track;

use serde::{Deserialize, Serialize};

pub use error::{Diagnostic, ErrorKind, LayoutError, Loc, TownError};
pub use generate::GenParams;
pub use geom::{Polyline, Segment};
pub use layout::{Layout, PropKind};
pub use route::{Command, LanePos, Route, RouteKind, RouteProjection};
pub use town::{
    Area, Junction, JunctionKind, Lane, LaneKind, LaneProjection, Prop, Road, SurfacePatch, Town,
    Turn,
};
pub use track::TrackParams;

/// A point or vector in the ground plane, metres: `[x, y]`.
pub type Vec2 = [f64; 2];

/// Index of a lane in [`Town::lanes`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct LaneId(pub u32);

/// Index of a road in [`Town::roads`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct RoadId(pub u32);

/// Index of a junction in [`Town::junctions`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct JunctionId(pub u32);

impl std::fmt::Display for LaneId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "lane {}", self.0)
    }
}
