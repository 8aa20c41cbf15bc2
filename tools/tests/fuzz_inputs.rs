//! Every reader of a user file fed >= 1,000 broken copies of a real one (bit flips, truncation,
//! NaN / infinite / huge numbers, dropped and repeated lines, values of the wrong type): each
//! answers with a value or an error, never a panic or a hang. Where a broken file still loads,
//! it is also used (a town built and queried, a vehicle driven, an env stepped, a policy asked
//! for an action), because a value that passes the door must not blow up behind it.
//! The profile reader is fuzzed beside it, in the binary's own tests (`reproduce::profile`).

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::mutate::{corpus, never_panics, text_corpus};
use ocirl_agents::train::{Algo, TrainConfig};
use ocirl_sim::world::{Pose2, StaticScene, World, WorldConfig};
use ocirl_sim::{Action, Env, EnvConfig};
use ocirl_towns::{Town, layout};
use ocirl_vehicles::VehicleSpec;

/// Cases per reader.
const CASES: usize = 1000;

/// Generous: each corpus takes seconds.
const LIMIT: Duration = Duration::from_secs(300);

#[test]
fn broken_layouts_never_panic() {
    let mut cases = text_corpus(ocirl_towns::presets::text("town2").unwrap(), 11, CASES / 2);
    let figure8 = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../towns/layouts/figure8.toml"),
    )
    .unwrap();
    cases.extend(text_corpus(&figure8, 12, CASES - CASES / 2));
    never_panics("layout", cases, LIMIT, |text| {
        if let Ok(town) = layout::parse(text, "broken.toml")
            .map_err(ocirl_towns::TownError::from)
            .and_then(|l| Town::from_layout(&l))
        {
            let _ = town.area([10.0, 10.0]);
        }
    });
}

#[test]
fn broken_vehicle_files_never_panic() {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../vehicles/assets");
    let urdf = std::fs::read_to_string(assets.join("sedan.urdf")).unwrap();
    let ext = std::fs::read_to_string(assets.join("sedan.toml")).unwrap();
    let mut cases: Vec<(String, String)> = text_corpus(&urdf, 21, CASES / 2)
        .into_iter()
        .map(|u| (u, ext.clone()))
        .collect();
    cases.extend(
        text_corpus(&ext, 22, CASES - CASES / 2)
            .into_iter()
            .map(|e| (urdf.clone(), e)),
    );
    let loaded = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let count = loaded.clone();
    never_panics("vehicle", cases, LIMIT, move |(u, e)| {
        if let Ok(spec) = VehicleSpec::parse(u, "broken.urdf", e, "broken.toml") {
            count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            drive(&spec);
        }
    });
    // The corpus is not all refused at the door: many mutations (a changed but sane number)
    // load, and those were driven.
    assert!(loaded.load(std::sync::atomic::Ordering::Relaxed) > 50);
}

/// A loaded vehicle on flat ground at full throttle and full lock for 2 s: a step may end in
/// an error (a diverged body), never in a panic.
fn drive(spec: &VehicleSpec) {
    let scene = StaticScene {
        curbs: vec![],
        props: vec![],
        bounds: ([-200.0, -200.0], [200.0, 200.0]),
    };
    let start = Pose2 {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    };
    let Ok(mut world) = World::new(spec, &scene, &WorldConfig::default(), start) else {
        return;
    };
    for _ in 0..40 {
        world.step(1.0, 1.0);
    }
}

#[test]
fn broken_env_configs_never_panic() {
    let mut base = EnvConfig::default();
    base.sensors.raster = Some(ocirl_sim::RasterConfig::default());
    let cases = text_corpus(&base.to_toml(), 31, CASES);
    never_panics("env config", cases, LIMIT, |text| {
        if let Ok(config) = EnvConfig::from_toml_str(text, "broken.toml") {
            // Building the env is the expensive part: only for configs that changed something
            // and still parse.
            if let Ok(mut env) = Env::new(config)
                && env.try_reset(1).is_ok()
            {
                for _ in 0..5 {
                    if env.step(Action::new(0.5, 1.0)).is_err() {
                        break;
                    }
                }
            }
        }
    });
}

#[test]
fn broken_train_configs_never_panic() {
    let mut cases = Vec::new();
    for (i, algo) in Algo::ALL.into_iter().enumerate() {
        let base = TrainConfig::defaults(algo).to_toml();
        cases.extend(text_corpus(&base, 40 + i as u64, CASES / 4));
    }
    never_panics("train config", cases, LIMIT, |text| {
        if let Ok(c) = TrainConfig::from_toml_str(text, "broken.toml") {
            let _ = c.to_toml();
        }
    });
}

fn ocirl_ok(args: &[&str]) {
    common::succeeded(
        common::ocirl().args(args).output().unwrap(),
        &format!("ocirl {args:?}"),
    );
}

/// Copies every file of `from` (one level, plus `checkpoint/`) into `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// `n` broken copies of each of `files` (relative to `dir`): text mutations for `.json`, byte
/// mutations otherwise. Each case is (file, its broken bytes).
fn file_cases(dir: &Path, files: &[&str], seed: u64, n: usize) -> Vec<Broken> {
    let mut cases = Vec::new();
    for (i, f) in files.iter().enumerate() {
        let bytes = std::fs::read(dir.join(f)).unwrap();
        for b in corpus(&bytes, seed + i as u64, n) {
            cases.push(Broken {
                file: f.to_string(),
                bytes: b,
            });
        }
    }
    cases
}

/// A broken copy of one file of a directory.
struct Broken {
    file: String,
    bytes: Vec<u8>,
}

impl std::fmt::Debug for Broken {
    /// The file and its text (lossy; the first 4,000 characters), not a list of bytes.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let text = String::from_utf8_lossy(&self.bytes);
        let head: String = text.chars().take(4000).collect();
        write!(f, "{} ({} bytes):\n{head}", self.file, self.bytes.len())
    }
}

/// Runs `check(scratch)` with one file of a scratch copy of `dir` broken, restoring it after.
fn with_broken_file(
    dir: PathBuf,
    scratch: PathBuf,
    check: impl Fn(&Path) + Send + 'static,
) -> impl Fn(&Broken) + Send + 'static {
    copy_dir(&dir, &scratch);
    move |b| {
        let target = scratch.join(&b.file);
        std::fs::write(&target, &b.bytes).unwrap();
        check(&scratch);
        std::fs::copy(dir.join(&b.file), &target).unwrap();
    }
}

#[test]
fn broken_datasets_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let data = common::demos(tmp.path(), true);
    let mut files: Vec<String> = std::fs::read_dir(&data)
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    files.sort();
    assert!(files.iter().any(|f| f == "manifest.json"), "{files:?}");
    // 1,000 broken manifests, and 1,000 broken data files spread over the columns.
    let mut cases = file_cases(&data, &["manifest.json"], 61, CASES);
    let columns: Vec<&str> = files
        .iter()
        .map(String::as_str)
        .filter(|f| *f != "manifest.json")
        .collect();
    cases.extend(file_cases(
        &data,
        &columns,
        62,
        CASES.div_ceil(columns.len()),
    ));
    let check = with_broken_file(data, tmp.path().join("scratch"), |dir| {
        let _ = ocirl_agents::dataset::read_manifest(dir);
        let _ = ocirl_agents::dataset::Dataset::load(dir);
    });
    never_panics("dataset", cases, LIMIT, check);
}

#[test]
fn broken_checkpoints_and_policies_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let data = common::demos(tmp.path(), false);
    let run = tmp.path().join("run");
    let mut args = vec![
        "train",
        "--algo",
        "a2cfdoc",
        "--town",
        "town1",
        "--demos",
        data.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ];
    for s in [
        "net.trunk.hidden=[16,16]",
        "net.actor_hidden=[16]",
        "net.critic_hidden=[16]",
        "a2c.num_envs=2",
        "env_steps=200",
        "fd.pretrain_updates=10",
        "per.capacity=2000",
        "log.eval_episodes=0",
        "doc.trust.window={ steps = 40 }",
    ] {
        args.extend(["--set", s]);
    }
    ocirl_ok(&args);
    // The readers a user's files meet: a policy (`ocirl eval --policy`) and a checkpoint's
    // state (`--resume`), 1,000 broken copies each of policy.json, policy.safetensors and
    // state.json; then the checkpoint's tensor files through the resume path itself.
    let mut cases = file_cases(&run, &["policy.json", "policy.safetensors"], 71, CASES);
    cases.extend(file_cases(&run, &["checkpoint/state.json"], 73, CASES));
    let check = with_broken_file(run.clone(), tmp.path().join("scratch"), |dir| {
        if let Ok(mut p) = ocirl_agents::train::load_policy(dir) {
            use ocirl_agents::Policy;
            let mut env = Env::new(EnvConfig::default()).unwrap();
            let obs = env.reset(3);
            let _ = p.act(&obs, &env);
        }
        let _ = ocirl_agents::train::checkpoint::read_state(&dir.join("checkpoint"), Algo::A2cfdoc);
    });
    never_panics("policy and checkpoint state", cases, LIMIT, check);

    let config = TrainConfig::from_toml_str(
        &std::fs::read_to_string(run.join("config.toml")).unwrap(),
        "config.toml",
    )
    .unwrap();
    let demos = ocirl_agents::dataset::Dataset::load(&data).unwrap();
    let tensors = [
        "checkpoint/net.safetensors",
        "checkpoint/expert.safetensors",
        "checkpoint/optim.safetensors",
        "checkpoint/per.safetensors",
    ];
    let cases = file_cases(&run, &tensors, 81, 40);
    let check = with_broken_file(run, tmp.path().join("scratch-resume"), move |dir| {
        let options = ocirl_agents::train::TrainOptions {
            resume: true,
            ..Default::default()
        };
        let _ = ocirl_agents::train::train(&config, Some(&demos), dir, options);
    });
    never_panics("checkpoint tensors on resume", cases, LIMIT, check);
}
