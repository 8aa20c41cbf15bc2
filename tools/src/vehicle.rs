//! `ocirl vehicle check`: a vehicle file checked on its own, before any episode: every problem
//! that stops it loading (the URDF's and its extension's, at once), each naming the file and
//! the URDF element or TOML key, or the figures it states and the ones a straight-line run in
//! the simulator measures.

use anyhow::Context;
use clap::{Args, Subcommand};
use ocirl_sim::WorldConfig;
use ocirl_sim::harness::probe::{DriveFigures, drive_figures};
use ocirl_vehicles::VehicleSpec;
use serde::Serialize;

/// Flags of `ocirl vehicle`.
#[derive(Debug, Args)]
pub struct VehicleArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: VehicleCommand,
}

/// The `ocirl vehicle` subcommands.
#[derive(Debug, Subcommand)]
pub enum VehicleCommand {
    /// Load a vehicle (checking every number in the URDF and its TOML extension) and print its
    /// figures: mass, wheelbase, track, steering limit, turning radius, and measured 0-50 km/h
    /// time, top speed and braking distance. Exit non-zero with every problem otherwise.
    Check(CheckArgs),
}

/// Flags of `ocirl vehicle check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// "sedan", "van", or a `.urdf` file (its extension is the `.toml` beside it).
    pub vehicle: String,
    /// Print the figures as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Length of the full-throttle run, s.
    #[arg(long, default_value_t = 30.0, value_parser = positive_seconds)]
    pub seconds: f64,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 600.0 => Ok(v),
        _ => Err(format!("`{s}` is not a number of seconds in (0, 600]")),
    }
}

/// What `ocirl vehicle check` prints.
#[derive(Debug, Serialize)]
struct Figures {
    vehicle: String,
    name: String,
    mass_kg: f64,
    wheels: usize,
    driven_wheels: usize,
    wheel_radius_m: f64,
    wheelbase_m: f64,
    track_m: f64,
    length_m: f64,
    width_m: f64,
    max_steer_deg: f64,
    min_turning_radius_m: f64,
    max_power_kw: f64,
    stated_top_speed_kmh: f64,
    max_drive_force_n: f64,
    measured: DriveFigures,
}

/// Runs `ocirl vehicle`.
pub fn run(args: &VehicleArgs) -> anyhow::Result<()> {
    match &args.command {
        VehicleCommand::Check(a) => check(a),
    }
}

fn check(args: &CheckArgs) -> anyhow::Result<()> {
    let spec = VehicleSpec::from_spec(&args.vehicle)
        .with_context(|| format!("checking the vehicle `{}`", args.vehicle))?;
    let measured = drive_figures(&spec, &WorldConfig::default(), args.seconds)
        .with_context(|| format!("driving `{}` on flat ground", args.vehicle))?;
    let ys: Vec<f64> = spec.wheels.iter().map(|w| w.position[1]).collect();
    let track =
        ys.iter().cloned().fold(f64::MIN, f64::max) - ys.iter().cloned().fold(f64::MAX, f64::min);
    let f = Figures {
        vehicle: args.vehicle.clone(),
        name: spec.name.clone(),
        mass_kg: spec.chassis.mass,
        wheels: spec.wheels.len(),
        driven_wheels: spec.wheels.iter().filter(|w| w.drive_torque > 0.0).count(),
        wheel_radius_m: spec.wheels.iter().map(|w| w.radius).fold(0.0, f64::max),
        wheelbase_m: spec.wheelbase(),
        track_m: track,
        length_m: 2.0 * spec.chassis.half_extents[0],
        width_m: 2.0 * spec.chassis.half_extents[1],
        max_steer_deg: spec.max_steer.to_degrees(),
        min_turning_radius_m: spec.min_turning_radius(),
        max_power_kw: spec.drive.max_power / 1000.0,
        stated_top_speed_kmh: 3.6 * spec.drive.top_speed,
        max_drive_force_n: spec.max_drive_force(),
        measured,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&f)?);
        return Ok(());
    }
    let opt = |v: Option<f64>, unit: &str| {
        v.map_or("not reached".to_string(), |v| format!("{v:.2} {unit}"))
    };
    println!("{} ({}): loads, every number in range", f.vehicle, f.name);
    println!("  mass                 {:.0} kg", f.mass_kg);
    println!(
        "  body                 {:.2} m x {:.2} m",
        f.length_m, f.width_m
    );
    println!(
        "  wheels               {} ({} driven), radius {:.3} m",
        f.wheels, f.driven_wheels, f.wheel_radius_m
    );
    println!(
        "  wheelbase, track     {:.2} m, {:.2} m",
        f.wheelbase_m, f.track_m
    );
    println!(
        "  steering limit       {:.1} deg, turning radius {:.1} m",
        f.max_steer_deg, f.min_turning_radius_m
    );
    println!(
        "  drive                {:.0} kW, {:.0} N peak, stated top speed {:.0} km/h",
        f.max_power_kw, f.max_drive_force_n, f.stated_top_speed_kmh
    );
    println!(
        "measured on flat ground ({:.0} s full throttle):",
        f.measured.duration_s
    );
    println!(
        "  0-50 km/h            {}",
        opt(f.measured.zero_to_50_kmh_s, "s")
    );
    println!(
        "  top speed reached    {:.1} km/h",
        f.measured.top_speed_reached_kmh
    );
    println!(
        "  50-0 km/h braking    {}",
        opt(f.measured.braking_50_to_0_m, "m")
    );
    Ok(())
}
