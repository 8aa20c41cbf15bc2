//! `--rerun FILE.rrd` end to end: the recording of one short episode is read back with
//! rerun's own decoder (the same 0.36.3 as the writer), its footer checked, and the expected
//! entities and timelines found.

use std::collections::{BTreeMap, BTreeSet};
use std::io::BufReader;
use std::path::Path;
use std::process::{Command, Output};

mod common;

use re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

fn ocirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .args(args)
        .output()
        .expect("runs the ocirl binary")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// What a recording holds.
#[derive(Debug, Default)]
struct Contents {
    /// Entity path -> rows logged to it.
    rows: BTreeMap<String, usize>,
    /// Static entities.
    statics: BTreeSet<String>,
    timelines: BTreeSet<String>,
    /// The timelines each entity's temporal data is stamped with.
    entity_timelines: BTreeMap<String, BTreeSet<String>>,
    /// RRD manifests read from footers.
    footers: usize,
    /// Entity paths of the blueprint store (the layout sent with the recording).
    blueprint: BTreeSet<String>,
    /// Blueprint activations (`make_active` and `make_default` both set).
    activations: usize,
}

/// Decodes `path` completely; an error for anything that is not a whole recording.
fn read(path: &Path) -> Result<Contents, String> {
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut it = DecoderApp::decode_eager(BufReader::new(file)).map_err(|e| e.to_string())?;
    let mut c = Contents::default();
    for msg in it.by_ref() {
        let msg = msg.map_err(|e| e.to_string())?;
        if let LogMsg::BlueprintActivationCommand(cmd) = &msg
            && cmd.make_active
            && cmd.make_default
        {
            c.activations += 1;
        }
        if let LogMsg::ArrowMsg(store, arrow) = msg {
            let chunk = Chunk::from_arrow_msg(&arrow).map_err(|e| e.to_string())?;
            let entity = chunk.entity_path().to_string();
            if store.kind() == rerun::StoreKind::Blueprint {
                c.blueprint.insert(entity);
                continue;
            }
            *c.rows.entry(entity.clone()).or_default() += chunk.num_rows();
            if chunk.is_static() {
                c.statics.insert(entity.clone());
            }
            let names = chunk.timelines().keys().map(|t| t.as_str().to_owned());
            c.timelines.extend(names.clone());
            c.entity_timelines.entry(entity).or_default().extend(names);
        }
    }
    c.footers = it.rrd_manifests().map_err(|e| e.to_string())?.len();
    Ok(c)
}

#[test]
fn eval_records_the_town_the_car_its_rays_rewards_events_and_raster() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("env.toml");
    std::fs::write(
        &cfg,
        "[episode]\nmin_route_length = 60.0\n[sensors.raster]\nsize = 16\n",
    )
    .unwrap();
    let rrd = dir.path().join("one.rrd");
    let o = ocirl(&[
        "eval",
        "--town",
        "figure8",
        "--episodes",
        "1",
        "--config",
        cfg.to_str().unwrap(),
        "--rerun",
        rrd.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let steps = report["rows"][0]["steps"].as_u64().unwrap() as usize;
    // Only the recording and the config are left: no temporary file.
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["env.toml", "one.rrd"]);

    let c = read(&rrd).expect("a whole recording");
    assert!(c.footers >= 1, "the footer is written");
    for t in ["sim_time", "episode_time"] {
        assert!(c.timelines.contains(t), "timeline {t} in {:?}", c.timelines);
    }
    for e in [
        "lane_lines",
        "road_edges",
        "junctions",
        "props",
        "surface/lanes",
        "surface/junctions",
        "surface/sidewalks",
    ] {
        let path = format!("/town/figure8/{e}");
        assert!(
            c.statics.contains(&path),
            "static {path} in {:?}",
            c.statics
        );
    }
    let ep = "/episodes/eval_0000_straight";
    for e in [
        "car",
        "route",
        "rays/lane",
        "rays/lane_hits",
        "rays/obstacle",
        "rays/obstacle_hits",
        "action/steer",
        "action/throttle_brake",
        "reward/total",
        "reward/capped_speed",
        "reward/other_lane",
        "reward/off_road",
        "reward/collision",
        "reward/steer",
        "reward/heading_cos",
        "speed_kmh",
        "route_progress_pct",
        "events",
        "raster",
    ] {
        let path = format!("{ep}/{e}");
        assert!(c.rows.contains_key(&path), "{path} in {:?}", c.rows.keys());
    }
    // One pose per step plus the start (and the box and the end-of-episode clear); one
    // scalar per step, and the series' name and colour.
    assert!(c.rows[&format!("{ep}/car")] > steps, "{:?}", c.rows);
    assert!(
        c.rows.contains_key(&format!("{ep}/car/camera_frame")),
        "the frame the camera follows: {:?}",
        c.rows.keys()
    );
    assert_eq!(c.rows[&format!("{ep}/action/steer")], steps + 1);
    assert!(c.statics.contains(&format!("{ep}/action/steer")));
    assert!(c.statics.contains("/legend"));

    // The default layout: one activation; a viewport, the time panel, containers and views
    // (the episode's tab and the legend's).
    assert_eq!(
        c.activations, 1,
        "one blueprint, sent when the file is closed"
    );
    for e in [
        "/viewport",
        "/time_panel",
        "/blueprint_panel",
        "/selection_panel",
    ] {
        assert!(c.blueprint.contains(e), "{e} in {:?}", c.blueprint);
    }
    let count = |prefix: &str| c.blueprint.iter().filter(|e| e.starts_with(prefix)).count();
    assert!(count("/container/") >= 3, "{:?}", c.blueprint);
    assert!(
        c.blueprint.iter().any(|e| e.ends_with("/EyeControls3D")),
        "the 3D view's camera follows the car: {:?}",
        c.blueprint
    );
    assert_eq!(
        c.rows[&format!("{ep}/raster")],
        steps + 1,
        "a raster per step and the clear"
    );

    // A recording cut short (no footer) is told apart: the reader above is a real check.
    let cut = dir.path().join("cut.rrd");
    let bytes = std::fs::read(&rrd).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() * 9 / 10]).unwrap();
    assert!(read(&cut).map(|c| c.footers).unwrap_or(0) == 0);
}

#[test]
fn collect_records_each_episode_under_its_own_path() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("env.toml");
    std::fs::write(&cfg, "[episode]\nmin_route_length = 40.0\n").unwrap();
    let rrd = dir.path().join("demos.rrd");
    let out = dir.path().join("demos");
    let o = ocirl(&[
        "collect",
        "--town",
        "figure8",
        "--episodes",
        "2",
        "--config",
        cfg.to_str().unwrap(),
        "--rerun",
        rrd.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let c = read(&rrd).expect("a whole recording");
    assert!(c.footers >= 1);
    for ep in ["collect_0000_straight", "collect_0001_one_turn"] {
        let path = format!("/episodes/{ep}/car");
        assert!(c.rows.contains_key(&path), "{path} in {:?}", c.rows.keys());
    }
    assert!(
        !c.rows.keys().any(|k| k.contains("raster")),
        "no raster configured"
    );
}

#[test]
fn a2cfdoc_training_records_its_curves_trust_checks_and_evaluations() {
    let dir = tempfile::tempdir().unwrap();
    let demos = common::demos(dir.path(), false);
    let rrd = dir.path().join("train.rrd");
    let run = dir.path().join("run");
    let mut args = vec![
        "train",
        "--algo",
        "a2cfdoc",
        "--town",
        "town1",
        "--demos",
        demos.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--rerun",
        rrd.to_str().unwrap(),
        "--quiet",
    ];
    // A tiny run: 100 env steps of 2 envs x 5 steps, trust checks at 40 and 80 steps.
    for set in [
        "net.trunk.hidden=[16,16]",
        "net.actor_hidden=[16]",
        "net.critic_hidden=[16]",
        "a2c.num_envs=2",
        "env_steps=100",
        "fd.pretrain_updates=10",
        "per.capacity=20000",
        "log.every_updates=5",
        "log.checkpoint_every_updates=10",
        "log.eval_episodes=1",
        "doc.trust.window={ steps = 40 }",
    ] {
        args.extend_from_slice(&["--set", set]);
    }
    let o = ocirl(&args);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    // Recording changes no result: the same run without --rerun ends bit-identical.
    let plain = dir.path().join("plain");
    let mut plain_args: Vec<&str> = args.clone();
    let at = plain_args.iter().position(|a| *a == "--rerun").unwrap();
    plain_args.drain(at..at + 2);
    let out_at = plain_args.iter().position(|a| *a == "--out").unwrap();
    plain_args[out_at + 1] = plain.to_str().unwrap();
    let o = ocirl(&plain_args);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    for f in ["checks.csv", "policy.safetensors"] {
        let (a, b) = (
            std::fs::read(run.join(f)).unwrap(),
            std::fs::read(plain.join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs with --rerun");
    }
    let c = read(&rrd).expect("a whole recording, footer included");
    assert!(c.footers >= 1);
    for t in ["env_steps", "updates", "sim_time", "episode_time"] {
        assert!(c.timelines.contains(t), "timeline {t} in {:?}", c.timelines);
    }
    for e in [
        // Pre-training's row, then the Explorer's and the Expert's (100 env steps end no
        // training episode, so the rows have no training return here).
        "/training/policy/losses/imitation_loss",
        "/training/expert/eval_success_rate_pct",
        "/training/explorer/losses/clip_value",
        "/training/expert/losses/trust_accepted_total",
        "/training/trust_checks",
        "/training/trust/r_explorer",
        "/training/trust/r_expert",
        "/training/trust/threshold",
        // Both agents drove the same episode at each check (two checks: 40 and 80 steps).
        "/episodes/trust_0000_explorer_eval_0000_navigation/car",
        "/episodes/trust_0000_expert_eval_0000_navigation/car",
        "/episodes/trust_0001_expert_eval_0000_navigation/reward/total",
    ] {
        assert!(c.rows.contains_key(e), "{e} in {:?}", c.rows.keys());
    }
    // Learning curves on the training counters only, episodes on their clocks only (a stream
    // keeps every timeline's last time unless told otherwise).
    for (entity, timelines) in &c.entity_timelines {
        let training = entity.starts_with("/training/");
        let episode = entity.starts_with("/episodes/");
        let has = |t: &str| timelines.contains(t);
        if training {
            assert!(
                !has("episode_time") && !has("sim_time"),
                "{entity}: {timelines:?}"
            );
            assert!(has("env_steps"), "{entity}: {timelines:?}");
        }
        if episode {
            assert!(
                !has("env_steps") && !has("updates"),
                "{entity}: {timelines:?}"
            );
        }
    }
    // The periodic evaluations' episodes, labelled by the update count.
    assert!(
        c.rows
            .keys()
            .any(|k| k.starts_with("/episodes/u") && k.ends_with("/car")),
        "{:?}",
        c.rows.keys()
    );
    assert_eq!(c.activations, 1);
}

#[test]
fn bad_rerun_targets_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    // A directory that does not exist: an error naming the path, before any driving.
    let missing = dir.path().join("no/such/dir/x.rrd");
    let o = ocirl(&[
        "eval",
        "--town",
        "figure8",
        "--episodes",
        "1",
        "--rerun",
        missing.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("x.rrd"), "{}", stderr(&o));
    // Both flags at once.
    let o = ocirl(&[
        "eval",
        "--town",
        "figure8",
        "--rerun",
        "a.rrd",
        "--rerun-spawn",
    ]);
    assert!(!o.status.success());
    // --rerun-spawn without a viewer on PATH says what to install.
    let o = Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .args([
            "eval",
            "--town",
            "figure8",
            "--episodes",
            "1",
            "--rerun-spawn",
        ])
        .env("PATH", dir.path())
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr(&o).contains("rerun-sdk==0.36.3"), "{}", stderr(&o));
    // A failing run (an unknown town) leaves nothing under the requested name.
    let rrd = dir.path().join("fail.rrd");
    let o = ocirl(&[
        "eval",
        "--town",
        "no_such_town",
        "--rerun",
        rrd.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}
