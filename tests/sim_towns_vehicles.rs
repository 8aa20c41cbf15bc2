//! Cross-crate: a hand-written layout file (towns) driven by the van (vehicles) in the
//! simulator (sim), through the facade's re-exports.

use ocirl::sim::harness::bench::bench_driver;
use ocirl::sim::{EndReason, Env, EnvConfig, RasterConfig, check_env};
use ocirl::towns::Town;

fn figure8_path() -> String {
    format!("{}/towns/layouts/figure8.toml", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn a_layout_file_town_with_curved_roads_passes_the_env_checker() {
    let mut cfg = EnvConfig {
        town: figure8_path(),
        vehicle: "van".into(),
        ..EnvConfig::default()
    };
    cfg.episode.min_route_length = 150.0;
    cfg.sensors.raster = Some(RasterConfig::default());
    check_env(&cfg, 3, 300).unwrap();
}

/// The sedan with the benchmark's pure-pursuit driver. (The 6 m van, driven the same way,
/// cuts the tight right-turn corners of the X junction and scrapes the curb: pure pursuit
/// cuts inside, and a long vehicle needs to swing wide.)
#[test]
fn the_sedan_drives_figure8_routes_to_their_goals() {
    let mut cfg = EnvConfig {
        town: figure8_path(),
        ..EnvConfig::default()
    };
    cfg.episode.min_route_length = 150.0;
    let mut env = Env::new(cfg).unwrap();
    assert_eq!(
        env.town().name(),
        Town::from_spec(&figure8_path()).unwrap().name()
    );
    let mut goals = 0;
    for seed in 0..4 {
        env.reset(seed);
        loop {
            let s = env.step(bench_driver(&env)).unwrap();
            if s.terminated || s.truncated {
                let m = s.info.measurements;
                eprintln!(
                    "seed {seed}: {:?} at {:.1} s, route {:.0} m, progress {:.2}, speed {:.1}, d {:.2}, cmd {:?}, contact {:?}",
                    s.info.end,
                    s.info.time,
                    env.route().length(),
                    m.route_progress,
                    m.speed,
                    m.lateral_offset,
                    m.command,
                    s.info.contact
                );
                goals += usize::from(s.info.end == Some(EndReason::GoalReached) && s.info.success);
                break;
            }
        }
    }
    assert!(goals >= 3, "{goals} of 4 routes driven to the goal");
}
