//! `ocirl soak`: a long, hostile drive across generated towns and vehicles that counts what
//! must never happen (see `ocirl_sim::harness::soak`). Exits non-zero when anything was found.

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use ocirl_sim::harness::soak::{SoakConfig, SoakReport, soak};

/// Flags of `ocirl soak`.
#[derive(Debug, Args)]
pub struct SoakArgs {
    /// Env steps in all (summed over envs).
    #[arg(long, default_value_t = 1_000_000, value_parser = clap::value_parser!(u64).range(1..=100_000_000_000))]
    pub steps: u64,
    /// Envs per VecEnv (env i is driven by random, full-lock-full-throttle, bang-bang or
    /// autopilot actions, i mod 4).
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub envs: u64,
    /// Threads stepping the envs.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: u64,
    /// Generated towns cycled through: seed:FIRST_TOWN onwards.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub towns: u64,
    /// The first generated town's seed.
    #[arg(long, default_value_t = 7000)]
    pub first_town: u64,
    /// Vehicles (repeatable): sedan, van or a .urdf file. Default: every shipped vehicle.
    #[arg(long)]
    pub vehicle: Vec<String>,
    /// VecEnv steps before moving to the next town and vehicle.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub block_steps: u64,
    /// Seed of the episodes and the random drivers.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the report as one JSON object (no progress bar).
    #[arg(long)]
    pub json: bool,
}

/// Runs `ocirl soak`.
pub fn run(args: &SoakArgs) -> anyhow::Result<()> {
    let mut config = SoakConfig {
        steps: args.steps,
        envs: args.envs as usize,
        threads: args.threads as usize,
        towns: args.towns,
        first_town: args.first_town,
        block_steps: args.block_steps,
        seed: args.seed,
        ..SoakConfig::default()
    };
    if !args.vehicle.is_empty() {
        config.vehicles = args.vehicle.clone();
    }
    let bar = if args.json {
        ProgressBar::hidden()
    } else {
        let bar = ProgressBar::with_draw_target(Some(config.steps), ProgressDrawTarget::stderr());
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {human_pos}/{human_len} steps ({per_sec}, eta {eta})",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        bar
    };
    let report = soak(&config, |done| bar.set_position(done)).context("soak")?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    if !report.passed() {
        bail!(
            "the soak found {} panics, {} simulator errors, {} steps with non-finite \
             observations, {} with non-finite rewards and {} tunnelling events",
            report.panics,
            report.sim_errors,
            report.non_finite_obs,
            report.non_finite_rewards,
            report.tunnelling
        );
    }
    Ok(())
}

fn print_report(r: &SoakReport) {
    let c = &r.config;
    println!(
        "soak: {} env steps, {} episodes, {} blocks over {} towns (seed:{}..) x {} ({} envs, {} threads)",
        r.steps,
        r.episodes,
        r.blocks,
        c.towns,
        c.first_town,
        c.vehicles.join(", "),
        c.envs,
        c.threads
    );
    println!("  wall {:.1} s, {:.0} env steps/s", r.wall_s, r.steps_per_s);
    println!("  panics                    {}", r.panics);
    println!("  simulator errors          {}", r.sim_errors);
    println!("  non-finite observations   {}", r.non_finite_obs);
    println!("  non-finite rewards        {}", r.non_finite_rewards);
    println!("  tunnelling events         {}", r.tunnelling);
    println!("  episodes touching ground  {}", r.ground_contacts);
    for m in &r.messages {
        println!("    {m}");
    }
    for t in &r.tunnels {
        println!(
            "    tunnel: {} {} seed {} step {} at {:.1} km/h",
            t.town, t.vehicle, t.seed, t.step, t.speed_kmh
        );
    }
    println!("  driver                    episodes  success  ends");
    for (name, t) in &r.drivers {
        let ends: Vec<String> = t.ends.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!(
            "  {name:<25} {:>8}  {:>6.1}%  {}",
            t.episodes,
            100.0 * t.successes as f64 / t.episodes.max(1) as f64,
            ends.join(", ")
        );
    }
    let mib = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.0} MiB"));
    println!(
        "  memory: peak {}, final {}, growth from the first to the last million steps {}",
        mib(r.peak_rss_mib),
        mib(r.final_rss_mib),
        r.rss_growth
            .map_or("n/a (under 2M steps)".to_string(), |g| format!(
                "{:+.2}%",
                100.0 * g
            ))
    );
}
