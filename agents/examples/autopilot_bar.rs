//! Measures the autopilot against issue 5's bar: success rate, opposite-lane and off-road
//! fractions over N evaluation episodes per town.
//!
//! ```text
//! cargo run --release -p ocirl-agents --example autopilot_bar -- \
//!     [--episodes N] [--seed S] [--config autopilot.json] [--noise] [--vehicle V] [--json] \
//!     TOWN...
//! ```
//!
//! A TOWN is a town spec ("town1", "town2", "seed:N", "track:N", a layout path) or a range of
//! generated towns or tracks "seed:A..B", "track:A..B" (B excluded); `--lap` drives one lap
//! per episode (the CarRacing task, for tracks). Prints each town's report and its failed episodes, then
//! the pooled totals; `--json` prints one JSON report per line instead. `--config` reads an
//! `AutopilotConfig` as JSON; `--noise` turns on the default steering noise (the applied,
//! noisy action drives); `--vehicle` picks the vehicle ("sedan" by default).
//!
//! **Tuning and measurement.** The defaults of `AutopilotConfig` were tuned on `town1`,
//! `figure8` and `seed:1000..1005` only. The bar is measured on `town1`, the held-out `town2`
//! and 20 generated towns never used in tuning, `seed:2000..2020`, 100 evaluation episodes
//! each (evaluation seed 0; 34 straight, 33 one-turn, 33 navigation):
//!
//! ```text
//! cargo run --release -p ocirl-agents --example autopilot_bar -- \
//!     --episodes 100 town1 town2 seed:2000..2020
//! ```
//!
//! Measured (2 shared CPU cores, ~42 s wall for the 2200 episodes): sedan 100/100 on every
//! one of the 22 towns (pooled 2200/2200, 95% Wilson [99.83, 100]%), 777 km, 0 collisions,
//! opposite-lane and off-road fractions 0; the same with evaluation seed 1. `--vehicle van`:
//! 2200/2200, opposite lane 0.021%. `--noise` (default `SteerNoise`, sedan): 2199/2200 (one
//! curb collision).

use std::time::Instant;

use ocirl_agents::autopilot::{Autopilot, AutopilotConfig, SteerNoise};
use ocirl_agents::eval::{EvalConfig, EvalReport, evaluate_with, wilson_interval};
use ocirl_sim::EpisodeKind;

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut episodes = 100usize;
    let mut seed = 0u64;
    let mut json = false;
    let mut config = AutopilotConfig::default();
    let mut towns: Vec<String> = Vec::new();
    let mut vehicle: Option<String> = None;
    let mut lap = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--episodes" => episodes = args.next().ok_or("--episodes N")?.parse()?,
            "--seed" => seed = args.next().ok_or("--seed S")?.parse()?,
            "--config" => {
                let path = args.next().ok_or("--config FILE")?;
                config = serde_json::from_str(&std::fs::read_to_string(path)?)?;
            }
            "--json" => json = true,
            "--noise" => config.noise = Some(SteerNoise::default()),
            "--noise-amplitude" => {
                config.noise = Some(SteerNoise {
                    max_amplitude: args.next().ok_or("--noise-amplitude A")?.parse()?,
                    ..SteerNoise::default()
                })
            }
            "--vehicle" => vehicle = Some(args.next().ok_or("--vehicle NAME")?),
            "--lap" => lap = true,
            t => {
                let range = ["seed:", "track:"].into_iter().find_map(|prefix| {
                    let (a, b) = t.strip_prefix(prefix)?.split_once("..")?;
                    Some((prefix, a.parse::<u64>(), b.parse::<u64>()))
                });
                if let Some((prefix, a, b)) = range {
                    towns.extend((a?..b?).map(|s| format!("{prefix}{s}")));
                } else {
                    towns.push(t.to_owned());
                }
            }
        }
    }
    if towns.is_empty() {
        return Err("name at least one town".into());
    }
    let t0 = Instant::now();
    let mut reports: Vec<EvalReport> = Vec::new();
    for town in &towns {
        let mut pilot = Autopilot::new(config.clone())?;
        let t = Instant::now();
        let mut eval = EvalConfig::new(town, episodes, seed);
        if let Some(v) = &vehicle {
            eval.env.vehicle = v.clone();
        }
        if lap {
            eval.env.episode.kind = EpisodeKind::Lap;
        }
        let report = evaluate_with(&eval, &mut pilot, |_| {})?;
        if json {
            println!("{}", report.to_json());
        } else {
            print!("{report}");
            for r in report.rows.iter().filter(|r| !r.success) {
                println!(
                    "  FAIL episode {} seed {} {} {}: completion {:.2} of {:.0} m, {} collisions, \
                     opposite {:.1} m, off road {:.1} m, {:.1} s",
                    r.episode,
                    r.seed,
                    r.kind,
                    r.end_reason,
                    r.route_completion,
                    r.route_length_m,
                    r.collisions,
                    r.opposite_lane_m,
                    r.offroad_m,
                    r.time_s
                );
            }
            println!("  ({:.1} s)", t.elapsed().as_secs_f64());
        }
        reports.push(report);
    }
    if !json && reports.len() > 1 {
        let n: usize = reports.iter().map(|r| r.episodes).sum();
        let k: usize = reports.iter().map(|r| r.successes).sum();
        let km: f64 = reports.iter().map(|r| r.distance_km).sum();
        let opp: f64 = reports
            .iter()
            .map(|r| r.opposite_lane_fraction * r.distance_km)
            .sum();
        let off: f64 = reports
            .iter()
            .map(|r| r.offroad_fraction * r.distance_km)
            .sum();
        let worst = reports
            .iter()
            .map(|r| r.success_rate)
            .fold(f64::INFINITY, f64::min);
        let ci = wilson_interval(k, n);
        println!(
            "pooled: {} towns, {k}/{n} = {:.2}% [{:.2}, {:.2}], worst town {:.0}%, {km:.1} km, \
             opposite lane {:.3}%, off road {:.3}%",
            reports.len(),
            100.0 * k as f64 / n as f64,
            100.0 * ci[0],
            100.0 * ci[1],
            100.0 * worst,
            100.0 * opp / km,
            100.0 * off / km
        );
    }
    eprintln!("wall time {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}
