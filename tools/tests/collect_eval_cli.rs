//! `ocirl collect` and `ocirl eval` end to end, on short `figure8` runs.

use std::path::Path;
use std::process::{Command, Output};

use ocirl_agents::dataset::Dataset;

fn ocirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .args(args)
        .output()
        .expect("runs the ocirl binary")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn eval_json_has_the_keys_and_is_deterministic() {
    let args = [
        "eval",
        "--policy",
        "autopilot",
        "--town",
        "figure8",
        "--episodes",
        "2",
        "--seed",
        "3",
        "--json",
    ];
    let a = ocirl(&args);
    assert!(a.status.success(), "stderr: {}", stderr(&a));
    let text = stdout(&a);
    assert_eq!(text.trim().lines().count(), 1, "one JSON object: {text}");
    let v: serde_json::Value = serde_json::from_str(text.trim()).expect("valid JSON");
    for key in [
        "episodes",
        "success_rate",
        "success_ci95",
        "route_completion",
        "collisions_per_km",
        "opposite_lane_fraction",
        "offroad_fraction",
        "mean_reward",
        "mean_speed_kmh",
    ] {
        assert!(v.get(key).is_some(), "missing `{key}` in {text}");
    }
    assert_eq!(v["episodes"], 2);
    let rate = v["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate));
    assert_eq!(v["success_ci95"].as_array().unwrap().len(), 2);
    let b = ocirl(&args);
    assert!(b.status.success());
    assert_eq!(text, stdout(&b), "the same command prints the same object");
}

/// `--min-speed-kmh`: Table 1's success beside the sim's (the autopilot drives ~25 km/h, so
/// it keeps every success at 10 km/h and none at 200), in the table and in the JSON.
#[test]
fn eval_reports_the_success_at_a_minimum_mean_speed() {
    let run = |min: &str| {
        let o = ocirl(&[
            "eval",
            "--town",
            "figure8",
            "--episodes",
            "2",
            "--seed",
            "3",
            "--json",
            "--min-speed-kmh",
            min,
        ]);
        assert!(o.status.success(), "stderr: {}", stderr(&o));
        serde_json::from_str::<serde_json::Value>(stdout(&o).trim()).expect("valid JSON")
    };
    let (slow, fast) = (run("10"), run("200"));
    assert_eq!(slow["min_speed_kmh"], 10.0);
    assert_eq!(slow["success_rate_at_min_speed"], slow["success_rate"]);
    assert_eq!(fast["success_rate_at_min_speed"], 0.0);
    let o = ocirl(&[
        "eval",
        "--town",
        "figure8",
        "--episodes",
        "1",
        "--min-speed-kmh",
        "200",
    ]);
    assert!(
        stdout(&o).contains("success at a mean speed of at least 200 km/h: 0.0%"),
        "{}",
        stdout(&o)
    );
    for bad in ["-1", "nan", "fast"] {
        let arg = format!("--min-speed-kmh={bad}");
        let o = ocirl(&["eval", "--town", "figure8", &arg]);
        assert!(!o.status.success(), "{bad}");
        assert!(stderr(&o).contains("km/h"), "{bad}: {}", stderr(&o));
    }
}

#[test]
fn eval_writes_the_csv_and_prints_a_table() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("rows.csv");
    let o = ocirl(&[
        "eval",
        "--town",
        "figure8",
        "--episodes",
        "2",
        "--csv",
        csv.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    assert!(stdout(&o).contains("success"));
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 3, "header and 2 rows: {text}");
    assert!(text.starts_with("episode,seed,kind,success"));
    // Only the CSV is left in the directory (no temporary file).
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn eval_rejects_bad_input() {
    let o = ocirl(&["eval", "--town", "no_such_town", "--episodes", "1"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no_such_town"), "{}", stderr(&o));

    let o = ocirl(&["eval", "--policy", "model.ckpt", "--town", "figure8"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("ocirl train"), "{}", stderr(&o));

    let o = ocirl(&["eval", "--town", "figure8", "--episodes", "0"]);
    assert!(!o.status.success());
    let o = ocirl(&["eval", "--town", "figure8", "--seed", "4294967296"]);
    assert!(!o.status.success());
}

fn collect(town: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "collect",
        "--town",
        town,
        "--episodes",
        "2",
        "--seed",
        "7",
        "-o",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    ocirl(&args)
}

#[test]
fn collect_writes_a_loadable_dataset_and_refuses_an_existing_dir() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demos");
    let o = collect("figure8", &out, &["--noise"]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let summary = stdout(&o);
    assert_eq!(summary.trim().lines().count(), 1, "{summary}");
    assert!(summary.contains("2 episodes"), "{summary}");

    let data = Dataset::load(&out).expect("the dataset loads");
    assert_eq!(data.episodes(), 2);
    assert!(!data.is_empty());
    assert!(summary.contains(&format!("{} transitions", data.len())));
    assert_eq!(data.spec().vehicle, "sedan");
    let src = &data.sources()[0];
    assert_eq!(src.town, "figure8");
    assert_eq!(src.seeds, vec![7, 8]);
    assert!(src.env_config.get("town").is_some());
    // One done step per episode, the last.
    let done = data
        .terminated()
        .iter()
        .zip(data.truncated())
        .filter(|(a, b)| **a != 0 || **b != 0)
        .count();
    assert_eq!(done, 2);
    // --noise: the applied steering (recorded beside the expert's label) differs on some steps.
    let steer = |v: &[f32]| v.iter().step_by(2).copied().collect::<Vec<f32>>();
    let (expert, applied) = (steer(data.actions()), steer(data.applied_actions()));
    assert_eq!(expert.len(), applied.len());
    let noisy = expert.iter().zip(&applied).filter(|(e, a)| e != a).count();
    assert!(noisy > 0, "no step of {} carries noise", data.len());

    // Refused without --overwrite, the dataset untouched.
    let o = collect("figure8", &out, &[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--overwrite"), "{}", stderr(&o));
    assert_eq!(Dataset::load(&out).unwrap().len(), data.len());

    // Replaced with --overwrite.
    let o = collect("figure8", &out, &["--overwrite"]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let plain = Dataset::load(&out).unwrap();
    assert_eq!(plain.episodes(), 2);
    // Without noise the applied action is the expert's.
    assert_eq!(plain.applied_actions(), plain.actions());
}

#[test]
fn collect_rejects_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demos");
    let o = collect("no_such_town", &out, &[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no_such_town"), "{}", stderr(&o));
    assert!(!out.exists());

    // Seeds in the evaluation half are refused.
    let o = ocirl(&[
        "collect",
        "--town",
        "figure8",
        "--episodes",
        "1",
        "--seed",
        "9223372036854775808",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("2^63"), "{}", stderr(&o));
    assert!(!out.exists());

    // An unknown task is named.
    let o = collect("figure8", &out, &["--tasks", "straight,nope"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--tasks") && stderr(&o).contains("nope"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
}

#[test]
fn collect_takes_the_tasks_in_turn() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demos");
    let o = collect("figure8", &out, &["--tasks", "one_turn"]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let one_turn = Dataset::load(&out).unwrap();
    assert_eq!(one_turn.episodes(), 2);
    // The default rotation starts with a straight route: other episodes, other data.
    let out2 = dir.path().join("demos2");
    let o = collect("figure8", &out2, &[]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let default = Dataset::load(&out2).unwrap();
    assert_ne!(one_turn.obs(), default.obs());
}

#[test]
fn collect_records_the_raster_from_a_config_file() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("env.toml");
    std::fs::write(&cfg, "[sensors.raster]\nsize = 16\n").unwrap();
    let out = dir.path().join("demos");
    let o = ocirl(&[
        "collect",
        "--town",
        "figure8",
        "--episodes",
        "1",
        "--vehicle",
        "van",
        "--config",
        cfg.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let data = Dataset::load(&out).unwrap();
    assert_eq!(data.episodes(), 1);
    assert_eq!(data.spec().vehicle, "van");
    let shape = data.spec().raster.expect("a raster");
    assert_eq!((shape.height, shape.width), (16, 16));
    let raster = data.raster().unwrap();
    assert_eq!(raster.len(), data.len() * shape.len());
    assert!(raster.iter().all(|&b| b == 0 || b == 255));
}

#[test]
fn eval_drives_the_tasks_it_is_given() {
    let args = |tasks: &str| {
        ocirl(&[
            "eval",
            "--town",
            "town1",
            "--episodes",
            "3",
            "--seed",
            "2",
            "--json",
            "--tasks",
            tasks,
        ])
    };
    let kinds = |o: &Output| -> Vec<String> {
        assert!(o.status.success(), "stderr: {}", stderr(o));
        let v: serde_json::Value = serde_json::from_str(stdout(o).trim()).expect("valid JSON");
        let rows = v["rows"].as_array().expect("rows").iter();
        rows.map(|r| r["kind"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(kinds(&args("navigation")), ["navigation"; 3]);
    assert_eq!(
        kinds(&args("straight,one_turn")),
        ["straight", "one_turn", "straight"]
    );
    let o = args("zigzag");
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--tasks") && stderr(&o).contains("zigzag"),
        "{}",
        stderr(&o)
    );
}
