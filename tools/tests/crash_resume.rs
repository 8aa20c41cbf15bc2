//! Crash safety of `ocirl train`, pinned:
//!
//! - killed with SIGKILL at 10 random moments and resumed with `--resume`, A2CfDoC (two
//!   networks, an optimiser, the replay, the trust region, the generator) ends with a policy
//!   byte-identical to an uninterrupted run's, 10 of 10 times;
//! - on a full disk (here a file-size limit, `RLIMIT_FSIZE`, which needs no privileges: writes
//!   past it fail as on a full disk) a run stops with an error naming the file, the last
//!   checkpoint stays intact, and once there is room again it resumes to the same policy.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use common::mutate::Rng;
use common::{demos, ocirl, succeeded as check};

const RUN: &[&str] = &[
    "--set",
    "net.trunk.hidden=[16,16]",
    "--set",
    "net.actor_hidden=[16]",
    "--set",
    "net.critic_hidden=[16]",
    "--set",
    "a2c.num_envs=2",
    "--set",
    "env_steps=3000",
    "--set",
    "fd.pretrain_updates=40",
    "--set",
    "fd.batch_size=16",
    "--set",
    "per.capacity=20000",
    "--set",
    "log.every_updates=5",
    "--set",
    "log.checkpoint_every_updates=20",
    "--set",
    "log.eval_episodes=0",
    "--set",
    "doc.trust.window={ steps = 400 }",
    "--quiet",
];

fn train_args(demos: &Path, out: &Path) -> Vec<String> {
    let mut a: Vec<String> = ["train", "--algo", "a2cfdoc", "--town", "town1", "--demos"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    a.push(demos.display().to_string());
    a.push("--out".into());
    a.push(out.display().to_string());
    a.extend(RUN.iter().map(|s| s.to_string()));
    a
}

fn policy(run: &Path) -> Vec<u8> {
    std::fs::read(run.join("policy.safetensors")).expect("the run wrote its policy")
}

#[test]
fn train_killed_at_random_moments_resumes_bit_identically() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = demos(tmp.path(), true);
    let reference = tmp.path().join("reference");
    let started = Instant::now();
    check(
        ocirl()
            .args(train_args(&demos, &reference))
            .output()
            .unwrap(),
        "the uninterrupted run",
    );
    let wall = started.elapsed();
    let expected = policy(&reference);
    let mut rng = Rng::new(2026);
    let mut killed_mid_run = 0;
    for k in 0..10 {
        let run = tmp.path().join(format!("killed-{k}"));
        let mut child = ocirl().args(train_args(&demos, &run)).spawn().unwrap();
        // A moment anywhere in the run, start-up included.
        let at = wall.mul_f64((rng.next() % 1000) as f64 / 1000.0);
        std::thread::sleep(at);
        let finished_first = child.try_wait().unwrap().is_some();
        child.kill().unwrap();
        child.wait().unwrap();
        killed_mid_run += usize::from(!finished_first);
        let mut resume = train_args(&demos, &run);
        resume.push("--resume".into());
        check(
            ocirl().args(&resume).output().unwrap(),
            &format!("resuming after a kill at {at:?}"),
        );
        assert!(
            policy(&run) == expected,
            "run {k}, killed at {at:?} of {wall:?}: the resumed policy differs"
        );
    }
    assert!(
        killed_mid_run >= 8,
        "only {killed_mid_run} of 10 kills hit a running run"
    );
}

#[test]
fn a_full_disk_stops_the_run_clearly_and_loses_no_checkpoint() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = demos(tmp.path(), true);
    let reference = tmp.path().join("reference");
    check(
        ocirl()
            .args(train_args(&demos, &reference))
            .output()
            .unwrap(),
        "the uninterrupted run",
    );
    // The checkpoint's files grow as the run goes (the replay fills, state.json carries every
    // metrics row): a limit at 90% of the largest one's final size fails a checkpoint late
    // in the run, after earlier ones were written.
    let largest = std::fs::read_dir(reference.join("checkpoint"))
        .unwrap()
        .flatten()
        .map(|e| e.metadata().unwrap().len())
        .max()
        .unwrap();
    let limit_kib = (largest * 9 / 10 / 1024).max(1);
    let run = tmp.path().join("full-disk");
    let mut args = vec![
        "-c".to_string(),
        // Ignore SIGXFSZ so that a write past the limit fails with EFBIG instead of killing
        // the process; `ulimit -f` counts KiB in bash.
        format!("trap '' XFSZ; ulimit -f {limit_kib}; exec \"$0\" \"$@\""),
        env!("CARGO_BIN_EXE_ocirl").to_string(),
    ];
    args.extend(train_args(&demos, &run));
    let out = Command::new("bash").args(&args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the run ignored the full disk");
    assert!(
        stderr.contains("File too large") && stderr.contains(&run.display().to_string()),
        "the error names neither the cause nor the file:\n{stderr}"
    );
    // The last checkpoint is whole: the run resumes from it (now with room) to the policy of
    // the uninterrupted run.
    assert!(run.join("checkpoint/state.json").exists(), "{stderr}");
    assert!(!run.join("policy.safetensors").exists());
    let mut resume = train_args(&demos, &run);
    resume.push("--resume".into());
    check(
        ocirl().args(&resume).output().unwrap(),
        "resuming after the full disk",
    );
    assert!(
        policy(&run) == policy(&reference),
        "the resumed policy differs"
    );
}
