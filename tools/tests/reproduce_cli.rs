//! `ocirl reproduce` end to end on a tiny profile (the autopilot's reference rows on town2
//! and two generated towns, a few short drives): the outputs exist and decode, a finished
//! folder is not overwritten, and `--resume` redoes only the stages that did not finish.

use std::path::Path;
use std::process::{Command, Output};

/// A tiny study: seconds, not minutes.
const TINY: &str = r#"
algos = []
seeds = []
jobs = 2
[eval]
towns = ["town2"]
episodes = 2
navigation_episodes = 2
generated_count = 2
generated_episodes = 1
duration_s = 4.0
navigation = true
[sweep]
seeds = []
[bootstrap]
resamples = 200
"#;

fn ocirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .args(args)
        .output()
        .expect("runs the ocirl binary")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn reproduce(config: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "reproduce",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ocirl(&args)
}

fn state(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("state.json")).unwrap()).unwrap()
}

fn png_size(path: &Path) -> (u32, u32) {
    let file = std::fs::File::open(path).unwrap();
    let decoder = png::Decoder::new(std::io::BufReader::new(file));
    let mut reader = decoder.read_info().expect("a PNG header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a PNG frame");
    (info.width, info.height)
}

#[test]
fn tiny_study_writes_every_output_and_resumes_only_unfinished_stages() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    let out = tmp.path().join("study");

    let first = reproduce(&config, &out, &["--quiet"]);
    assert!(first.status.success(), "stderr: {}", stderr(&first));
    let table = String::from_utf8_lossy(&first.stdout).into_owned();
    assert!(table.contains("| autopilot |"), "{table}");
    for f in [
        "table1.md",
        "table1.csv",
        "table1.json",
        "report.md",
        "profile.toml",
    ] {
        assert!(out.join(f).is_file(), "{f} is missing");
    }
    assert_eq!(png_size(&out.join("generalization.png")), (1000, 600));
    // table1.json: a list of rows with the documented keys, one per town column.
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table1.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2, "town2 and the generated towns");
    for r in rows {
        for k in ["algo", "town", "success_rate", "ci95", "seeds", "episodes"] {
            assert!(r.get(k).is_some(), "row lacks `{k}`: {r}");
        }
        assert_eq!(r["algo"], "autopilot");
        assert_eq!(r["seeds"], 1);
    }
    assert_eq!(rows[0]["episodes"], 2);
    assert_eq!(rows[1]["town"], "generated");
    assert_eq!(
        rows[1]["episodes"], 2,
        "1 episode on each of 2 generated towns"
    );
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("reproduce --config"),
        "the exact command is in the report"
    );
    assert!(report.contains("[eval]"), "the profile is in the report");

    // 3 towns x 2 modes.
    let s1 = state(&out);
    let stages = s1["stages"].as_object().unwrap();
    assert_eq!(stages.len(), 6, "{stages:?}");
    for k in stages.keys() {
        assert!(k.starts_with("eval/autopilot/"), "{k}");
    }

    // A finished folder is not overwritten without --resume.
    let again = reproduce(&config, &out, &["--quiet"]);
    assert!(!again.status.success());
    assert!(stderr(&again).contains("--resume"), "{}", stderr(&again));
    // Nor resumed with another profile.
    let other = reproduce(
        &config,
        &out,
        &["--quiet", "--resume", "--set", "eval.episodes=3"],
    );
    assert!(!other.status.success());
    assert!(
        stderr(&other).contains("different profile"),
        "{}",
        stderr(&other)
    );

    // Simulate a kill during one stage: its record and output are gone.
    let killed = "eval/autopilot/seed:5001/duration";
    let mut s = s1.clone();
    s["stages"].as_object_mut().unwrap().remove(killed);
    std::fs::write(out.join("state.json"), serde_json::to_string(&s).unwrap()).unwrap();
    std::fs::remove_file(out.join("eval/autopilot/seed-5001.duration.json")).unwrap();
    let resumed = reproduce(&config, &out, &["--quiet", "--resume"]);
    assert!(resumed.status.success(), "stderr: {}", stderr(&resumed));
    let s2 = state(&out);
    let sessions = s2["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 2);
    assert_eq!(
        sessions[1]["stages_run"], 1,
        "only the unfinished stage ran"
    );
    for (k, v) in s1["stages"].as_object().unwrap() {
        if k != killed {
            assert_eq!(&s2["stages"][k], v, "{k} was not redone");
        }
    }
    assert!(s2["stages"].get(killed).is_some());
    assert!(out.join("eval/autopilot/seed-5001.duration.json").is_file());
    // The rebuilt table is the same as the first one: evaluation is deterministic.
    let table2 = String::from_utf8_lossy(&resumed.stdout).into_owned();
    assert_eq!(table, table2);
}

#[test]
fn bad_profiles_are_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("never");
    for (set, want) in [
        ("eval.episodez=3", "eval.episodez"),
        ("algos=[\"ppo\"]", "ppo"),
        ("eval.towns=[\"nowhere\"]", "nowhere"),
    ] {
        let o = ocirl(&["reproduce", "--out", out.to_str().unwrap(), "--set", set]);
        assert!(!o.status.success(), "`{set}` was accepted");
        assert!(stderr(&o).contains(want), "`{set}`: {}", stderr(&o));
        assert!(!out.join("state.json").exists(), "`{set}` started work");
    }
    // A bad training override: refused when the plan is made, naming the key and the profile.
    let set = "train.per_algo.a2cfd=[\"fd.pretrain_updatez=5\"]";
    let o = ocirl(&["reproduce", "--out", out.to_str().unwrap(), "--set", set]);
    assert!(!o.status.success(), "`{set}` was accepted");
    let e = stderr(&o);
    assert!(
        e.contains("fd.pretrain_updatez") && e.contains("profile `quick`"),
        "`{set}`: {e}"
    );
    assert!(!out.exists(), "`{set}` started work");
    let o = ocirl(&[
        "reproduce",
        "--profile",
        "huge",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(stderr(&o).contains("unknown profile"), "{}", stderr(&o));
}

/// A study with one BC run: demonstrations, a training that waits for them, evaluations that
/// wait for the training.
const TINY_BC: &str = r#"
algos = ["bc"]
seeds = [0]
jobs = 2
[collect]
episodes = 2
[train]
common = ["env_steps=0", "a2c.env_threads=1", "log.eval_episodes=0"]
[train.per_algo]
bc = ["bc.updates=50"]
[eval]
towns = ["town2"]
episodes = 2
navigation_episodes = 1
generated_count = 1
generated_episodes = 1
duration_s = 4.0
navigation = false
[sweep]
seeds = []
[bootstrap]
resamples = 200
"#;

#[test]
fn the_study_stage_by_stage_gives_the_whole_runs_table() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("tiny.toml");
    std::fs::write(&config, TINY_BC).unwrap();
    let whole = tmp.path().join("whole");
    let o = reproduce(&config, &whole, &["--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));

    // The plan as data: kinds, dependencies, inputs, outputs; nothing written.
    let split = tmp.path().join("split");
    let o = reproduce(&config, &split, &["--plan-only", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!split.exists(), "--plan-only writes nothing");
    let plan: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let plan = plan.as_array().unwrap();
    let ids: Vec<&str> = plan.iter().map(|s| s["id"].as_str().unwrap()).collect();
    assert_eq!(ids[..2], ["collect", "train/bc-s0"]);
    let train = &plan[1];
    assert_eq!(train["kind"], "train");
    assert_eq!(train["after"], serde_json::json!(["collect"]));
    assert_eq!(train["inputs"], serde_json::json!(["demos"]));
    assert_eq!(train["outputs"], serde_json::json!(["runs/bc-s0"]));
    assert!(plan.iter().all(|s| s["done"] == false && s["cpus"] == 1));

    // A stage whose dependencies are not finished is refused, naming them.
    let o = reproduce(&config, &split, &["--stage", "train/bc-s0", "--quiet"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("waits for `collect`"), "{}", stderr(&o));
    let o = reproduce(&config, &split, &["--stage", "eval/nobody/town2/duration"]);
    assert!(
        stderr(&o).contains("no stage `eval/nobody/town2/duration`"),
        "{}",
        stderr(&o)
    );

    // Every stage alone, in plan order (the evaluations in reverse: any order of ready stages
    // gives the same files).
    let (head, evals) = ids.split_at(2);
    for id in head.iter().chain(evals.iter().rev()) {
        let o = reproduce(&config, &split, &["--stage", id, "--quiet"]);
        assert!(o.status.success(), "{id}: {}", stderr(&o));
    }
    let o = reproduce(&config, &split, &["--stage", "collect", "--quiet"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("already done"));
    let o = reproduce(&config, &split, &["--plan-only"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("({} done)", ids.len())));
    // The records join the state only with --resume, which then runs nothing and writes the
    // results: the whole run's table, byte for byte.
    let o = reproduce(&config, &split, &["--quiet"]);
    assert!(stderr(&o).contains("pass --resume"), "{}", stderr(&o));
    let o = reproduce(&config, &split, &["--quiet", "--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        state(&split)["stages"].as_object().unwrap().len(),
        ids.len()
    );
    assert_eq!(
        std::fs::read(whole.join("table1.json")).unwrap(),
        std::fs::read(split.join("table1.json")).unwrap()
    );
    // A record of another profile is refused.
    let o = reproduce(
        &config,
        &split,
        &["--stage", "collect", "--set", "eval.episodes=3"],
    );
    assert!(stderr(&o).contains("different profile"), "{}", stderr(&o));
}

#[test]
fn a_recorded_study_writes_a_recording_per_stage_and_the_same_table() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("tiny.toml");
    std::fs::write(&config, TINY_BC).unwrap();
    let (plain, recorded, rrd) = (
        tmp.path().join("plain"),
        tmp.path().join("recorded"),
        tmp.path().join("rrd"),
    );
    let o = reproduce(&config, &plain, &["--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = reproduce(
        &config,
        &recorded,
        &["--quiet", "--rerun", rrd.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(plain.join("table1.json")).unwrap(),
        std::fs::read(recorded.join("table1.json")).unwrap(),
        "recording changes no result"
    );
    let mut names: Vec<String> = std::fs::read_dir(&rrd)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    // One per training and evaluation stage (a generated town's `seed:N` becomes `seed_N`).
    for want in [
        "eval_bc-s0_seed_5000_duration.rrd",
        "train_bc-s0.rrd",
        "eval_bc-s0_town2_duration.rrd",
        "eval_autopilot_town2_duration.rrd",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} in {names:?}");
    }
    assert!(
        names.iter().all(|n| n.ends_with(".rrd")),
        "no temporary file left: {names:?}"
    );
    for n in &names {
        let bytes = std::fs::read(rrd.join(n)).unwrap();
        assert_eq!(&bytes[..4], b"RRF2", "{n} is a Rerun file");
    }
}

/// A tiny study with trainings (BC and A2CfDoC, one seed) for the kill test.
const TINY_TRAINED: &str = r#"
algos = ["bc", "a2cfdoc"]
seeds = [0]
jobs = 2
[collect]
episodes = 2
[train]
common = [
    "env_steps=1000",
    "a2c.num_envs=2",
    "net.trunk.hidden=[16,16]",
    "net.actor_hidden=[16]",
    "net.critic_hidden=[16]",
    "log.eval_episodes=0",
    "log.checkpoint_every_updates=20",
]
[train.per_algo]
bc = ["bc.updates=200"]
a2cfdoc = ["fd.pretrain_updates=100", "per.capacity=20000", "doc.trust.window={ steps = 200 }"]
[eval]
towns = ["town2"]
episodes = 2
navigation_episodes = 1
generated_count = 1
generated_episodes = 1
duration_s = 4.0
navigation = true
[sweep]
absolute = []
fraction = []
seeds = []
[bootstrap]
resamples = 200
"#;

/// `ocirl reproduce` killed (SIGKILL) at three random moments, resumed after each, gives the
/// table an uninterrupted run gives, byte for byte.
#[test]
fn a_study_killed_at_random_moments_resumes_to_the_same_table() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("tiny.toml");
    std::fs::write(&config, TINY_TRAINED).unwrap();
    let whole = tmp.path().join("whole");
    let started = std::time::Instant::now();
    let first = reproduce(&config, &whole, &["--quiet"]);
    assert!(first.status.success(), "stderr: {}", stderr(&first));
    let wall = started.elapsed();
    let expected = std::fs::read(whole.join("table1.json")).unwrap();

    let out = tmp.path().join("killed");
    // Fixed, spread moments (fractions of the uninterrupted wall time): early (collection),
    // middle (training), late (evaluation).
    for (i, at) in [0.15, 0.5, 0.8].into_iter().enumerate() {
        let mut args = vec![
            "reproduce".to_string(),
            "--config".into(),
            config.display().to_string(),
            "--out".into(),
            out.display().to_string(),
            "--quiet".into(),
        ];
        if i > 0 {
            args.push("--resume".into());
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_ocirl"))
            .args(&args)
            .spawn()
            .unwrap();
        std::thread::sleep(wall.mul_f64(at));
        child.kill().unwrap();
        child.wait().unwrap();
    }
    let resumed = reproduce(&config, &out, &["--quiet", "--resume"]);
    assert!(resumed.status.success(), "stderr: {}", stderr(&resumed));
    assert_eq!(
        String::from_utf8_lossy(&std::fs::read(out.join("table1.json")).unwrap()),
        String::from_utf8_lossy(&expected)
    );
}

/// The CarRacing study at a tiny size: BC and A2CfDoC (with its pre-training and one sweep
/// margin) through a small CNN on the raster, laps of two training tracks and two development
/// tracks.
const TINY_CARRACING: &str = r#"
algos = ["bc", "a2cfdoc"]
seeds = [0]
jobs = 2
[collect]
episodes = 2
[train]
common = [
    "env_steps=400", "a2c.env_threads=1", "log.eval_episodes=0", "per.capacity=8000",
    "net.actor_hidden=[16]", "net.critic_hidden=[16]",
    "net.trunk={ kind = \"cnn\", convs = [{ out_channels = 4, kernel = 5, stride = 4 }], hidden = [16] }",
]
[train.per_algo]
bc = ["bc.updates=20"]
a2cfdoc = ["fd.pretrain_updates=20", "doc.trust.window={ steps = 200 }"]
[eval]
towns = ["track:0..2", "track:1000..1002"]
episodes = 2
[sweep]
absolute = [1000.0]
seeds = [0]
[bootstrap]
resamples = 200
"#;

#[test]
fn the_carracing_study_drives_laps_of_held_out_tracks_and_writes_its_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let config = tmp.path().join("tiny.toml");
    std::fs::write(&config, TINY_CARRACING).unwrap();
    let out = tmp.path().join("carracing");
    let o = reproduce(&config, &out, &["--study", "carracing", "--quiet"]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(table.contains("Lap success"), "{table}");
    assert!(
        table.contains("2 held-out tracks `track:1000..1002`"),
        "{table}"
    );
    for f in [
        "fig7_carracing_beta_sweep.png",
        "fig8_carracing_training_curves.png",
        "carracing_lap_success.png",
    ] {
        assert_eq!(png_size(&out.join(f)), (1000, 600), "{f}");
    }
    let profile = std::fs::read_to_string(out.join("profile.toml")).unwrap();
    assert!(profile.contains("study = \"carracing\""), "{profile}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("CarRacing study") && report.contains("Lap success"));
    assert!(
        report.contains("a human driver"),
        "the report says who drove the demonstrations"
    );
    // Every evaluation drove laps, one per track in turn, in the study's env.
    let lap = |policy: &str, town: &str| -> serde_json::Value {
        let path = out
            .join("eval")
            .join(policy)
            .join(format!("{town}.lap.json"));
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
    };
    let auto = lap("autopilot", "track-1000--1002");
    let rows = auto["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for r in rows {
        assert_eq!(r["kind"], "lap");
        assert_eq!(r["success"], true, "the autopilot completes its laps: {r}");
    }
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table1.json")).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    let algos: Vec<&str> = rows.iter().map(|r| r["algo"].as_str().unwrap()).collect();
    assert_eq!(
        algos,
        [
            "autopilot",
            "autopilot",
            "bc",
            "bc",
            "pretrain",
            "pretrain",
            "a2cfdoc",
            "a2cfdoc"
        ]
    );
    for r in rows {
        assert!(
            r["route_completion"].as_f64().is_some(),
            "lap completion: {r}"
        );
        if r["algo"] == "autopilot" {
            assert_eq!(r["success_rate"], 1.0);
            assert_eq!(r["route_completion"], 1.0);
        }
    }
    // A2CfDoC's run checked its trust region and the sweep margin is its own run.
    let checks = std::fs::read_to_string(out.join("runs/a2cfdoc-s0/checks.csv")).unwrap();
    assert!(checks.lines().count() >= 2, "{checks}");
    assert!(
        out.join("runs/sweep-abs1000-s0/policy.safetensors")
            .is_file()
    );
    // A finished run's checkpoint (its replay of rasters) is gone; the shared pre-training,
    // which the other runs start from, keeps its own.
    for run in ["bc-s0", "a2cfdoc-s0", "sweep-abs1000-s0"] {
        assert!(
            !out.join("runs").join(run).join("checkpoint").exists(),
            "{run}"
        );
    }
    assert!(out.join("runs/pretrain-s0/checkpoint/state.json").is_file());
}

#[test]
fn study_all_plans_both_studies_into_their_own_folders() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("both");
    let o = ocirl(&[
        "reproduce",
        "--study",
        "all",
        "--plan-only",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("eval/autopilot/town2/duration"), "{text}");
    assert!(
        text.contains("eval/autopilot/track:1000..1010/lap"),
        "{text}"
    );
    assert!(!out.exists(), "a plan writes nothing");
    let o = ocirl(&[
        "reproduce",
        "--study",
        "all",
        "--stage",
        "collect",
        "--out",
        "x",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("one study"), "{}", stderr(&o));
    let o = ocirl(&[
        "reproduce",
        "--study",
        "carracing",
        "--profile",
        "ablate",
        "--plan-only",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown profile"), "{}", stderr(&o));
    let o = ocirl(&["reproduce", "--study", "moon", "--plan-only"]);
    assert!(!o.status.success());
}
