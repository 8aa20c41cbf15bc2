//! `ocirl town ...`: statistics, PNG maps, generated layout files, layout validation,
//! OpenDRIVE export.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use ocirl_towns::{GenParams, JunctionKind, RouteKind, Town, TownError, TrackParams, layout};
use serde_json::json;

use crate::render_map::{self, MapStyle};

/// Flags of `ocirl town`.
#[derive(Debug, Args)]
pub struct TownArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: TownCommand,
}

/// The `ocirl town` subcommands.
#[derive(Debug, Subcommand)]
pub enum TownCommand {
    /// Drivable km, junctions by kind, roads, lanes, bounds, connectivity.
    Stats(StatsArgs),
    /// A top-down PNG map, optionally with a sampled route.
    Render(RenderArgs),
    /// Write a generated town as a layout file.
    Generate(GenerateArgs),
    /// Check a layout or OpenDRIVE file: exit 0 with a one-line summary, or non-zero with
    /// every error.
    Validate(ValidateArgs),
    /// Write any town as an OpenDRIVE 1.4 file (.xodr).
    Export(ExportArgs),
}

/// Flags of `ocirl town export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A preset (town1, town2, figure8, carla:Town01, carla:Town02), `seed:N`, `track:N` (a
    /// race track), or a layout or OpenDRIVE file.
    #[arg(long)]
    pub town: String,
    /// The .xodr file to write (written to a temporary file, then renamed).
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Flags of `ocirl town stats`.
#[derive(Debug, Args)]
pub struct StatsArgs {
    /// A preset (town1, town2, figure8, carla:Town01, carla:Town02), `seed:N` for a generated
    /// town, `track:N` for a generated race track, or a layout or OpenDRIVE (.xodr) file.
    #[arg(long)]
    pub town: String,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Route kinds on the command line.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum RouteKindArg {
    /// No turns.
    Straight,
    /// One left or right turn.
    OneTurn,
    /// Two or more turns.
    Navigation,
}

impl From<RouteKindArg> for RouteKind {
    fn from(k: RouteKindArg) -> RouteKind {
        match k {
            RouteKindArg::Straight => RouteKind::Straight,
            RouteKindArg::OneTurn => RouteKind::OneTurn,
            RouteKindArg::Navigation => RouteKind::Navigation,
        }
    }
}

/// Flags of `ocirl town render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// A preset (town1, town2, figure8, carla:Town01, carla:Town02), `seed:N` for a generated
    /// town, `track:N` for a generated race track, or a layout or OpenDRIVE (.xodr) file.
    #[arg(long)]
    pub town: String,
    /// The PNG to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Draw the route sampled with this seed.
    #[arg(long)]
    pub route: Option<u64>,
    /// Kind of the sampled route.
    #[arg(long, value_enum, default_value = "navigation")]
    pub route_kind: RouteKindArg,
    /// Minimum length of the sampled route, metres.
    #[arg(long, default_value_t = 300.0)]
    pub min_length: f64,
    /// Pixels per metre.
    #[arg(long, default_value_t = 2.0)]
    pub scale: f64,
    /// Draw only the window X0,Y0,X1,Y1 (metres) instead of the whole town.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub window: Option<Vec<f64>>,
}

/// Flags of `ocirl town generate`.
#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Generator seed.
    #[arg(long)]
    pub seed: u64,
    /// Target drivable length, km (default: the generator's, 2.0).
    #[arg(long, conflicts_with = "track")]
    pub target_km: Option<f64>,
    /// Write a generated race track (a CarRacing-like circuit, the town `track:SEED`)
    /// instead of a town.
    #[arg(long)]
    pub track: bool,
    /// The layout file to write (written to a temporary file, then renamed).
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Flags of `ocirl town validate`.
#[derive(Debug, Args)]
pub struct ValidateArgs {
    /// The layout file (`.toml`) or OpenDRIVE file (`.xodr`).
    pub file: PathBuf,
}

/// Runs `ocirl town`.
pub fn run(args: &TownArgs) -> Result<()> {
    match &args.command {
        TownCommand::Stats(a) => stats(a),
        TownCommand::Render(a) => render(a),
        TownCommand::Generate(a) => generate(a),
        TownCommand::Validate(a) => validate(a),
        TownCommand::Export(a) => export(a),
    }
}

fn load(spec: &str) -> Result<Town> {
    Town::from_spec(spec).with_context(|| format!("cannot load town `{spec}`"))
}

fn kinds_summary(town: &Town) -> String {
    let mut parts = Vec::new();
    for k in [
        JunctionKind::T,
        JunctionKind::X,
        JunctionKind::Two,
        JunctionKind::Multi,
    ] {
        let n = town.junction_count(k);
        if n > 0 {
            parts.push(format!("{n} {}", k.name()));
        }
    }
    parts.join(", ")
}

fn summary(town: &Town) -> String {
    if let Some(t) = ocirl_towns::track::shape(town) {
        return format!(
            "track `{}`: {:.3} km circuit, {:.1} m wide, tightest bend {:.1} m, fingerprint {}",
            town.name(),
            town.drivable_length() / 1000.0,
            t.width,
            t.tightest_bend,
            town.fingerprint()
        );
    }
    format!(
        "town `{}`: {:.3} km, {} junctions ({}), {} roads, {} lanes, fingerprint {}",
        town.name(),
        town.drivable_length() / 1000.0,
        town.junctions().len(),
        kinds_summary(town),
        town.roads().len(),
        town.lanes().len(),
        town.fingerprint()
    )
}

fn stats(a: &StatsArgs) -> Result<()> {
    let town = load(&a.town)?;
    let (lo, hi) = town.bounds();
    let connections = town.lanes().iter().filter(|l| l.is_connection()).count();
    let road_lanes = town.lanes().len() - connections;
    let connected = town.is_strongly_connected();
    let count = |k| town.junction_count(k);
    if a.json {
        let v = json!({
            "name": town.name(),
            "fingerprint": town.fingerprint(),
            "drivable_km": town.drivable_length() / 1000.0,
            "junctions": town.junctions().len(),
            "junctions_by_kind": {
                "T": count(JunctionKind::T),
                "X": count(JunctionKind::X),
                "two_way": count(JunctionKind::Two),
                "multi": count(JunctionKind::Multi),
            },
            "roads": town.roads().len(),
            "lanes": town.lanes().len(),
            "road_lanes": road_lanes,
            "connections": connections,
            "props": town.props().len(),
            "bounds": { "min": lo, "max": hi },
            "strongly_connected": connected,
            "track": ocirl_towns::track::shape(&town),
        });
        println!("{v}");
    } else {
        println!("{} (fingerprint {})", town.name(), town.fingerprint());
        println!(
            "  drivable           {:.3} km",
            town.drivable_length() / 1000.0
        );
        println!(
            "  junctions          {} ({})",
            town.junctions().len(),
            kinds_summary(&town)
        );
        println!("  roads              {}", town.roads().len());
        println!(
            "  lanes              {} ({road_lanes} road lanes, {connections} junction connections)",
            town.lanes().len()
        );
        println!("  props              {}", town.props().len());
        if let Some(t) = ocirl_towns::track::shape(&town) {
            println!(
                "  track              circuit, {:.1} m wide, tightest bend {:.1} m at ({:.1}, {:.1}), curbs {}",
                t.width,
                t.tightest_bend,
                t.tightest_at[0],
                t.tightest_at[1],
                if t.curbs { "yes" } else { "no" }
            );
        }
        println!(
            "  bounds             ({:.1}, {:.1}) to ({:.1}, {:.1}) m, {:.0} x {:.0} m",
            lo[0],
            lo[1],
            hi[0],
            hi[1],
            hi[0] - lo[0],
            hi[1] - lo[1]
        );
        println!(
            "  strongly connected {}",
            if connected { "yes" } else { "no" }
        );
    }
    Ok(())
}

fn render(a: &RenderArgs) -> Result<()> {
    anyhow::ensure!(
        a.scale.is_finite() && a.scale > 0.0 && a.scale <= 20.0,
        "--scale must be in (0, 20] pixels per metre, got {}",
        a.scale
    );
    let town = load(&a.town)?;
    let route = match a.route {
        Some(seed) => Some(
            town.sample_route(a.route_kind.into(), a.min_length, seed)
                .with_context(|| format!("cannot sample a route with seed {seed}"))?,
        ),
        None => None,
    };
    let window = match &a.window {
        Some(w) => {
            anyhow::ensure!(
                w.len() == 4 && w.iter().all(|v| v.is_finite()) && w[2] > w[0] && w[3] > w[1],
                "--window takes X0,Y0,X1,Y1 with X1 > X0 and Y1 > Y0, got {w:?}"
            );
            Some(([w[0], w[1]], [w[2], w[3]]))
        }
        None => None,
    };
    let style = MapStyle {
        scale: a.scale,
        window,
        margin: if window.is_some() { 0.0 } else { 5.0 },
    };
    let pixmap = render_map::render(&town, route.as_ref(), &style)?;
    let png = pixmap.encode_png().context("cannot encode the PNG")?;
    ocirl_agents::fsio::write_atomic(&a.output, &png)?;
    print!(
        "wrote {} ({} x {} px): {}",
        a.output.display(),
        pixmap.width(),
        pixmap.height(),
        summary(&town)
    );
    if let Some(r) = &route {
        print!(
            "; route {} {:.0} m, {} turns",
            r.kind.name(),
            r.length(),
            r.turns()
        );
    }
    println!();
    Ok(())
}

fn generate(a: &GenerateArgs) -> Result<()> {
    let mut params = GenParams::default();
    if let Some(km) = a.target_km {
        params.target_km = km;
    }
    let town = if a.track {
        Town::track(&TrackParams::default(), a.seed)
            .with_context(|| format!("cannot generate a track with seed {}", a.seed))?
    } else {
        Town::generate(&params, a.seed)
            .with_context(|| format!("cannot generate a town with seed {}", a.seed))?
    };
    let text = town
        .layout()
        .context("a generated town always has a layout")?
        .to_toml();
    ocirl_agents::fsio::write_atomic(&a.output, text.as_bytes())?;
    println!("wrote {}: {}", a.output.display(), summary(&town));
    Ok(())
}

fn export(a: &ExportArgs) -> Result<()> {
    let town = load(&a.town)?;
    let text = ocirl_towns::odr::to_xodr(&town);
    ocirl_agents::fsio::write_atomic(&a.output, text.as_bytes())?;
    println!(
        "wrote {} (OpenDRIVE 1.4): {}",
        a.output.display(),
        summary(&town)
    );
    Ok(())
}

fn validate(a: &ValidateArgs) -> Result<()> {
    let xodr = a
        .file
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("xodr"));
    let what = if xodr { "OpenDRIVE" } else { "layout" };
    let text = std::fs::read_to_string(&a.file)
        .with_context(|| format!("cannot read {what} file {}", a.file.display()))?;
    let name = a.file.display().to_string();
    let result = if xodr {
        let stem = a.file.file_stem().map_or_else(
            || "opendrive".to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        ocirl_towns::odr::parse(&text, &name, &stem)
    } else {
        layout::parse(&text, &name)
            .map_err(TownError::from)
            .and_then(|l| Town::from_layout(&l))
    };
    match result {
        Ok(town) => {
            println!("{name}: ok, {}", summary(&town));
            Ok(())
        }
        Err(TownError::OpenDrive(e)) => {
            anyhow::bail!(
                "{name} is not a valid OpenDRIVE file for ocirl ({} problem{}):\n{e}",
                e.diagnostics.len(),
                if e.diagnostics.len() == 1 { "" } else { "s" }
            )
        }
        Err(TownError::Layout(e)) => {
            anyhow::bail!(
                "{name} is not a valid layout ({} problem{}):\n{e}",
                e.diagnostics.len(),
                if e.diagnostics.len() == 1 { "" } else { "s" }
            )
        }
        Err(e) => Err(e).with_context(|| format!("{name} is not a valid layout")),
    }
}
