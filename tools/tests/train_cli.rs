//! `ocirl train` for bc, a2c, a2cfd and a2cfdoc with tiny budgets: train, refuse to overwrite, resume,
//! reject bad `--set` keys, write curve.png (and checks.csv for a2cfdoc), and
//! `ocirl eval --policy RUN_DIR`.

use std::path::Path;
use std::process::{Command, Output};

fn ocirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .args(args)
        .output()
        .expect("ocirl runs")
}

fn ok(args: &[&str]) -> String {
    let out = ocirl(args);
    assert!(
        out.status.success(),
        "ocirl {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn err(args: &[&str]) -> String {
    let out = ocirl(args);
    assert!(!out.status.success(), "ocirl {args:?} should fail");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

const TINY: &[&str] = &[
    "--set",
    "net.trunk.hidden=[16,16]",
    "--set",
    "net.actor_hidden=[16]",
    "--set",
    "net.critic_hidden=[16]",
    "--set",
    "a2c.num_envs=2",
    "--set",
    "env_steps=100",
    "--set",
    "fd.pretrain_updates=10",
    "--set",
    "bc.updates=20",
    "--set",
    "per.capacity=20000",
    "--set",
    "log.every_updates=5",
    "--set",
    "log.checkpoint_every_updates=10",
    "--set",
    "log.eval_episodes=1",
    "--quiet",
];

#[test]
fn each_algorithm_trains_resumes_and_is_evaluated() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = tmp.path().join("demos");
    let d = demos.to_str().unwrap();
    ok(&["collect", "--town", "town1", "--episodes", "2", "-o", d]);
    for algo in ["bc", "a2c", "a2cfd", "a2cfdoc"] {
        let run = tmp.path().join(algo);
        let r = run.to_str().unwrap();
        let mut args = vec![
            "train", "--algo", algo, "--town", "town1", "--demos", d, "--out", r,
        ];
        args.extend_from_slice(TINY);
        if algo == "a2cfdoc" {
            // 100 env steps of 2 envs x 5 steps: checks at 40 and 80.
            args.extend_from_slice(&["--set", "doc.trust.window={ steps = 40 }"]);
        }
        let stdout = ok(&args);
        assert!(stdout.contains(&format!("trained {algo}")), "{stdout}");
        for f in [
            "config.toml",
            "metrics.jsonl",
            "metrics.csv",
            "policy.json",
            "policy.safetensors",
            "curve.png",
        ] {
            assert!(Path::new(r).join(f).exists(), "{algo}: {f} missing");
        }
        let png = std::fs::read(run.join("curve.png")).unwrap();
        assert_eq!(&png[..4], b"\x89PNG", "{algo}: curve.png is a PNG");
        if algo == "a2cfdoc" {
            let checks = std::fs::read_to_string(run.join("checks.csv")).unwrap();
            assert_eq!(checks.lines().count(), 3, "{checks}");
            let metrics = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
            assert!(metrics.contains("\"series\":\"explorer\""), "{metrics}");
        }
        assert!(Path::new(r).join("checkpoint/state.json").exists());
        // The run is not overwritten without --resume; with it, it continues (here: finishes at once).
        let e = err(&args);
        assert!(e.contains("--resume"), "{e}");
        let mut resume = vec![
            "train", "--algo", algo, "--town", "town1", "--demos", d, "--out", r, "--resume",
            "--quiet",
        ];
        let stdout = ok(&resume);
        assert!(stdout.contains(&format!("trained {algo}")), "{stdout}");
        resume.extend_from_slice(&["--set", "a2c.lr=0.1"]);
        let e = err(&resume);
        assert!(e.contains("different config"), "{e}");
        let json = ok(&[
            "eval",
            "--policy",
            r,
            "--town",
            "town1",
            "--episodes",
            "1",
            "--json",
        ]);
        let v: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
        assert_eq!(v["episodes"], 1);
        let file = run.join("policy.safetensors");
        ok(&[
            "eval",
            "--policy",
            file.to_str().unwrap(),
            "--town",
            "town2",
            "--episodes",
            "1",
        ]);
    }
    let e = err(&[
        "train",
        "--algo",
        "a2c",
        "--town",
        "town1",
        "--out",
        tmp.path().join("x").to_str().unwrap(),
        "--set",
        "a2c.lrr=1",
    ]);
    assert!(e.contains("a2c.lrr"), "{e}");
    let e = err(&[
        "train",
        "--algo",
        "bc",
        "--town",
        "town1",
        "--out",
        tmp.path().join("y").to_str().unwrap(),
    ]);
    assert!(e.contains("demonstrations"), "{e}");
    let e = err(&["train", "--algo", "ppo", "--town", "town1", "--out", "z"]);
    assert!(e.contains("ppo"), "{e}");
    let e = err(&[
        "eval",
        "--policy",
        tmp.path().join("nothing").to_str().unwrap(),
        "--town",
        "town1",
    ]);
    assert!(e.contains("unknown policy"), "{e}");
}

/// `ocirl bench train --json` on tiny budgets: every learner gets a row whose measured parts
/// fit inside its wall time, the interaction learners step the simulator, and a bad
/// `--set` key is refused with its name.
#[test]
fn bench_train_reports_every_learner() {
    let tiny = [
        "--set",
        "net.trunk.hidden=[16,16]",
        "--set",
        "net.actor_hidden=[16]",
        "--set",
        "net.critic_hidden=[16]",
        "--set",
        "a2c.num_envs=2",
        "--set",
        "fd.batch_size=8",
        "--set",
        "bc.batch_size=8",
    ];
    let mut args = vec![
        "bench",
        "train",
        "--json",
        "--steps",
        "200",
        "--updates",
        "20",
    ];
    args.extend(tiny);
    let out = ok(&args);
    let r: serde_json::Value = serde_json::from_str(&out).expect("one JSON object");
    assert_eq!(r["config"]["num_envs"], 2);
    assert_eq!(r["config"]["width"], 16);
    assert!(r["matmul"]["square_gflops"].as_f64().unwrap() > 0.0);
    let rows = r["learners"].as_array().unwrap();
    let names: Vec<String> = rows
        .iter()
        .map(|l| {
            format!(
                "{} {}",
                l["algo"].as_str().unwrap(),
                l["phase"].as_str().unwrap()
            )
        })
        .collect();
    assert_eq!(
        names,
        [
            "a2c interaction",
            "a2cfd offline",
            "a2cfd interaction",
            "a2cfdoc interaction",
            "bc offline"
        ]
    );
    for l in rows {
        let s = &l["split"];
        // The measured parts fit inside the wall time: "other" is the rest, never negative.
        assert!(s["other_s"].as_f64().unwrap() >= 0.0, "{l}");
        assert!(s["loss_backward_s"].as_f64().unwrap() > 0.0, "{l}");
        assert!(l["update_gflops"].as_f64().unwrap() > 0.0, "{l}");
        let interaction = l["phase"] == "interaction";
        assert_eq!(l["env_steps"].as_u64().unwrap() >= 200, interaction, "{l}");
        assert_eq!(s["env_s"].as_f64().unwrap() > 0.0, interaction, "{l}");
    }
    let e = err(&["bench", "train", "--set", "a2c.no_such_key=1"]);
    assert!(e.contains("no_such_key"), "{e}");
}

/// One writer per run directory: while `ocirl train` runs, a second `--resume` on its
/// directory refuses and names the first process; once the first is killed (SIGKILL, so
/// nothing of it cleans up), the directory resumes at once.
#[test]
fn a_second_writer_is_refused_and_a_killed_run_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let out_s = out.to_str().unwrap();
    let mut args: Vec<&str> = vec!["train", "--algo", "a2c", "--town", "town1", "--out", out_s];
    args.extend(TINY);
    args.extend(["--set", "env_steps=400000", "--set", "log.eval_episodes=0"]);
    let mut first = Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .args(&args)
        .spawn()
        .expect("ocirl runs");
    let started = std::time::Instant::now();
    while !out.join("metrics.csv").exists() {
        assert!(
            started.elapsed().as_secs() < 60,
            "the first run did not start"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let mut again = args.clone();
    again.push("--resume");
    let e = err(&again);
    assert!(
        e.contains("being written by another process")
            && e.contains(&format!("pid {}", first.id())),
        "{e}"
    );
    first.kill().unwrap();
    first.wait().unwrap();
    let mut resumed = args.clone();
    resumed.extend(["--resume", "--set", "env_steps=400"]);
    // The budget differs, so the config check (not the lock) is what answers now.
    let e = err(&resumed);
    assert!(e.contains("different config"), "{e}");
    let mut same = args.clone();
    same.push("--resume");
    let mut second = Command::new(env!("CARGO_BIN_EXE_ocirl"))
        .args(&same)
        .spawn()
        .expect("ocirl runs");
    // It got the lock (it is running, not refused): stop it.
    std::thread::sleep(std::time::Duration::from_millis(1500));
    assert!(
        second.try_wait().unwrap().is_none(),
        "the resumed run exited early"
    );
    second.kill().unwrap();
    second.wait().unwrap();
}
