//! Training: replay batch assembly, BC drives, A2C improves, determinism, resume equals an
//! uninterrupted run, config and checkpoint errors. Small budgets throughout.

use std::collections::BTreeMap;
use std::path::Path;

use ocirl_agents::autopilot::{Autopilot, AutopilotConfig, SteerNoise};
use ocirl_agents::collect::{CollectConfig, collect_demos, reward_term_values};
use ocirl_agents::dataset::{Dataset, Source, TransitionRef};
use ocirl_agents::eval::{EvalConfig, evaluate};
use ocirl_agents::per::{PerConfig, PrioritizedReplay};
use ocirl_agents::train::replay::{Replay, Transition, assemble};
use ocirl_agents::train::{
    Algo, TrainConfig, TrainError, TrainOptions, env_spec, load_policy, train,
};
use ocirl_sim::{Env, EnvConfig, RewardKind};
use ocirl_towns::RouteKind;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::Tensor;

/// libtorch's generator and thread count are process-wide: trainings running at the same time
/// in one process (parallel tests) would draw from each other's generator, so every test that
/// trains holds this lock.
static TORCH: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    TORCH.lock().unwrap_or_else(|e| e.into_inner())
}

/// Autopilot demonstrations on town1, alternating straight and one-turn routes; every other
/// episode with steering noise (the recorded action stays the expert's, the applied one is
/// recorded beside it).
fn demos(episodes: u64, seed: u64) -> Dataset {
    let mut datasets = Vec::new();
    for kind in [RouteKind::Straight, RouteKind::OneTurn] {
        let mut cfg = EnvConfig::default();
        cfg.episode.route_kind = kind;
        let mut env = Env::new(cfg.clone()).unwrap();
        let spec = env_spec(&env);
        let source = Source {
            town: "town1".into(),
            env_config: serde_json::Value::Null,
            seeds: vec![seed],
        };
        let mut data = Dataset::new(spec, source).unwrap();
        for e in 0..episodes.div_ceil(2) {
            let mut pcfg = AutopilotConfig::default();
            if !e.is_multiple_of(2) {
                pcfg.noise = Some(SteerNoise::default());
            }
            let mut pilot = Autopilot::new(pcfg).unwrap();
            let mut obs = env.reset(seed + 2 * e + kind as u64);
            pilot.reset(&env);
            loop {
                let out = pilot.control(&env);
                let step = env.step(out.applied).unwrap();
                let terms = reward_term_values(RewardKind::Carla, &step.info.terms);
                data.push(TransitionRef {
                    obs: &obs.vector,
                    action: out.expert.to_array(),
                    applied_action: out.applied.to_array(),
                    reward: step.reward as f32,
                    reward_terms: &terms,
                    next_obs: &step.obs.vector,
                    terminated: step.terminated,
                    truncated: step.truncated,
                    episode: e as u32,
                    raster: None,
                    next_raster: None,
                })
                .unwrap();
                if step.terminated || step.truncated {
                    break;
                }
                obs = step.obs;
            }
        }
        datasets.push(data);
    }
    Dataset::merge(&[&datasets[0], &datasets[1]]).unwrap()
}

/// A tiny config: small network, short segments, one evaluation episode.
fn tiny(algo: Algo) -> TrainConfig {
    let mut c = TrainConfig::defaults(algo);
    for s in [
        "net.trunk.hidden=[32, 32]",
        "net.actor_hidden=[32]",
        "net.critic_hidden=[32]",
        "a2c.num_envs=4",
        "a2c.env_threads=1",
        "env_steps=400",
        "env.episode.route_kind=Straight",
        "log.every_updates=5",
        "log.checkpoint_every_updates=10",
        "log.eval_episodes=1",
        "log.eval_every_checkpoints=0",
        "fd.pretrain_updates=15",
        "fd.batch_size=16",
        "per.capacity=20000",
        "bc.updates=30",
        "bc.batch_size=32",
    ] {
        c.set(s).unwrap();
    }
    c
}

fn weights(dir: &Path) -> BTreeMap<String, Tensor> {
    weights_file(&dir.join("policy.safetensors"))
}

fn weights_file(file: &Path) -> BTreeMap<String, Tensor> {
    Tensor::read_safetensors(file)
        .unwrap()
        .into_iter()
        .collect()
}

fn same(wa: &BTreeMap<String, Tensor>, wb: &BTreeMap<String, Tensor>) -> bool {
    wa.len() == wb.len()
        && wa
            .iter()
            .all(|(k, t)| wb.get(k).is_some_and(|u| t.equal(u)))
}

fn assert_same_weights(a: &Path, b: &Path) {
    let (wa, wb) = (weights(a), weights(b));
    assert_eq!(wa.len(), wb.len());
    for (k, t) in &wa {
        assert!(t.equal(&wb[k]), "{k} differs between {a:?} and {b:?}");
    }
}

fn read(dir: &Path, file: &str) -> String {
    std::fs::read_to_string(dir.join(file)).unwrap()
}

#[test]
fn replay_batches_hold_the_sampled_transitions() {
    let mut per = PrioritizedReplay::new(PerConfig {
        capacity: 8,
        ..PerConfig::default()
    })
    .unwrap();
    let item = |k: usize, demo: bool| Transition {
        obs: vec![k as f32; 3],
        action: [k as f32 / 10.0, -(k as f32) / 10.0],
        reward: 100.0 * k as f32,
        next_obs: vec![k as f32 + 0.5; 3],
        terminated: k.is_multiple_of(2),
        mc_return: if demo { 7.0 } else { 0.0 },
    };
    for k in 0..3 {
        per.push_demo(item(k, true)).unwrap();
    }
    for k in 3..8 {
        per.push(item(k, false)).unwrap();
    }
    per.update_priorities(&[0, 5], &[3.0, 0.0]).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = per.sample(16, 0.5, &mut rng).unwrap();
    let b = assemble(&per, &s, 3, 0.01, None, &[]).unwrap();
    assert_eq!(b.obs.size(), [16, 3]);
    let obs: Vec<f32> = Vec::try_from(&b.obs.flatten(0, -1)).unwrap();
    let next: Vec<f32> = Vec::try_from(&b.next_obs.flatten(0, -1)).unwrap();
    let actions: Vec<f32> = Vec::try_from(&b.actions.flatten(0, -1)).unwrap();
    let weights: Vec<f32> = Vec::try_from(&b.weights).unwrap();
    let demo: Vec<bool> = Vec::try_from(&b.is_demo).unwrap();
    let mc: Vec<f32> = Vec::try_from(&b.mc_return).unwrap();
    for (row, &i) in s.indices.iter().enumerate() {
        let k = i as f32;
        assert_eq!(&obs[3 * row..3 * row + 3], &[k, k, k]);
        assert_eq!(next[3 * row], k + 0.5);
        assert_eq!(actions[2 * row], k / 10.0);
        assert!((b.rewards[row] - k).abs() < 1e-4, "reward scaled by 0.01");
        assert_eq!(b.terminated[row], i.is_multiple_of(2));
        assert_eq!(demo[row], i < 3);
        assert_eq!(weights[row], s.weights[row]);
        assert!((mc[row] - if i < 3 { 0.07 } else { 0.0 }).abs() < 1e-6);
    }
    // Slot 0 (TD 3 + demo bonus) dominates the mass.
    let zeros = s.indices.iter().filter(|&&i| i == 0).count();
    assert!(zeros >= 4, "{:?}", s.indices);
    // A wrong input width is an error, not a panic.
    assert!(assemble(&per, &s, 4, 0.01, None, &[]).is_err());
}

/// Demonstrations collected with steering noise record the expert's label and the applied
/// action apart, and the replay of A2CfD/A2CfDoC holds the applied one: the action whose
/// reward and next state the transition stores (issue 13, cause 5).
#[test]
fn noisy_demonstrations_enter_the_replay_with_their_applied_actions_and_labels() {
    let mut config = CollectConfig::new("town1", 3, 21);
    config.env.episode.min_route_length = 60.0;
    config.noise = Some(SteerNoise {
        rate_hz: 2.0,
        ..SteerNoise::default()
    });
    let data = collect_demos(&config, |_| {}, None).unwrap();
    let rows = |v: &[f32]| -> Vec<[f32; 2]> { v.chunks(2).map(|a| [a[0], a[1]]).collect() };
    let (expert, applied) = (rows(data.actions()), rows(data.applied_actions()));
    let noisy = expert
        .iter()
        .zip(&applied)
        .filter(|(e, a)| e[0] != a[0])
        .count();
    assert!(
        noisy > 10,
        "{noisy} of {} steps carry steering noise",
        data.len()
    );
    assert!(
        expert.iter().zip(&applied).all(|(e, a)| e[1] == a[1]),
        "noise is on the steering only"
    );

    let mut replay = Replay::new(&tiny(Algo::A2cfd), data.obs_dim()).unwrap();
    replay.push_demos(&data, 0.99).unwrap();
    let per = replay.per();
    assert_eq!(per.len(), data.len());
    for (i, a) in applied.iter().enumerate() {
        let t = per.get(i).unwrap();
        assert!(per.is_demo(i), "slot {i} is a demonstration");
        assert_eq!(&t.action, a, "slot {i} holds the applied action");
        let row = data.get(i).unwrap();
        assert_eq!((t.reward, t.obs.as_slice()), (row.reward, row.obs));
    }
    // A mini-batch carries both: the applied actions (for the A2C and TD terms) and the
    // expert's labels (for the imitation terms).
    let s = per
        .sample(64, 1.0, &mut ChaCha8Rng::seed_from_u64(0))
        .unwrap();
    let b = assemble(per, &s, data.obs_dim(), 0.01, None, replay.demo_labels()).unwrap();
    let actions: Vec<f32> = Vec::try_from(&b.actions.flatten(0, -1)).unwrap();
    let labels = b
        .labels
        .as_ref()
        .expect("noisy rows have labels of their own");
    let labels: Vec<f32> = Vec::try_from(&labels.flatten(0, -1)).unwrap();
    for (k, &i) in s.indices.iter().enumerate() {
        assert_eq!(actions[2 * k..2 * k + 2], applied[i], "row {k} (slot {i})");
        assert_eq!(labels[2 * k..2 * k + 2], expert[i], "row {k} (slot {i})");
    }
    // Without noise the labels are the actions: no second tensor.
    let clean = demos(1, 5);
    let mut replay = Replay::new(&tiny(Algo::A2cfd), clean.obs_dim()).unwrap();
    replay.push_demos(&clean, 0.99).unwrap();
    let s = replay
        .per()
        .sample(8, 1.0, &mut ChaCha8Rng::seed_from_u64(0))
        .unwrap();
    let b = assemble(
        replay.per(),
        &s,
        clean.obs_dim(),
        0.01,
        None,
        replay.demo_labels(),
    );
    assert!(b.unwrap().labels.is_none());
}

/// The bar is measured over 40 episodes: at 10 it was on the edge of the policy's spread (the
/// same config scored 0.7 at evaluation seed 3 and 0.9-1.0 at seeds 4-6 on an AMD EPYC, where
/// libtorch's kernels give other BC weights than on the CPU the 0.8-at-10 bar was set on).
/// Over 40 episodes the policy scores 0.775 there (straight 0.90, one turn 0.65); a BC that did
/// not learn scores near 0.
#[test]
fn bc_on_a_few_autopilot_episodes_drives_straight_and_one_turn() {
    let _torch = lock();
    let data = demos(16, 100);
    let dir = tempfile::tempdir().unwrap();
    let mut c = TrainConfig::defaults(Algo::Bc);
    for s in [
        "bc.updates=1500",
        // The setting this test was measured in. The default linear schedule is chosen at the
        // study's scale (200 episodes, 20k updates); at 16 episodes and 1,500 or 3,000 updates
        // it scored 0.60 and 0.45 here, within the closed-loop noise of so little data.
        "bc.lr_schedule=constant",
        "log.every_updates=200",
        "log.checkpoint_every_updates=400",
        "log.eval_episodes=0",
    ] {
        c.set(s).unwrap();
    }
    let summary = train(&c, Some(&data), dir.path(), TrainOptions::default()).unwrap();
    assert!(summary.finished);
    let metrics = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
    assert!(metrics.contains("val_loss"), "{metrics}");
    let mut policy = load_policy(dir.path()).unwrap();
    let mut eval = EvalConfig::new("town1", 40, 3);
    eval.tasks = vec![RouteKind::Straight, RouteKind::OneTurn];
    let report = evaluate(&eval, &mut policy).unwrap();
    assert!(
        report.success_rate >= 0.7,
        "BC success {} on straight + one turn:\n{report}",
        report.success_rate
    );
}

/// A2C with the default hyperparameters (a 64-wide test net) learns to drive on town1
/// straight routes within 40k env steps (about 5 s in the dev profile): the mean reward per
/// step of the last quarter of the logged rows is far above that of the first quarter and
/// above what any non-driving policy earns (the speed term is at most 30, a car that stands
/// still or wobbles earns <= 0), and the last window of 20 episodes returns more than 2000.
/// Measured on seeds 0-4 (32k steps): first quarter -2..+6, last quarter 15..21 per step;
/// last-window returns 2.7k..5.0k against -2k..+1.5k for the first full window.
#[test]
fn a2c_improves_the_return_on_straight_routes() {
    let _torch = lock();
    let dir = tempfile::tempdir().unwrap();
    let mut c = tiny(Algo::A2c);
    for s in [
        "a2c.num_envs=8",
        "env_steps=40000",
        "log.every_updates=25",
        "log.checkpoint_every_updates=1000",
        "log.eval_episodes=0",
        "net.trunk.hidden=[64, 64]",
    ] {
        c.set(s).unwrap();
    }
    train(&c, None, dir.path(), TrainOptions::default()).unwrap();
    let text = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
    let rows: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let r: Vec<f64> = rows
        .iter()
        .map(|v| v["losses"]["reward_per_step"].as_f64().unwrap())
        .collect();
    assert!(r.len() >= 20, "{r:?}");
    let q = r.len() / 4;
    let first = r[..q].iter().sum::<f64>() / q as f64;
    let last = r[r.len() - q..].iter().sum::<f64>() / q as f64;
    assert!(
        last > first + 7.0 && last > 12.0,
        "reward per step did not improve (first quarter {first:.1}, last {last:.1}): {r:?}"
    );
    let final_return = rows.last().unwrap()["episode_return"].as_f64().unwrap();
    assert!(
        final_return > 2000.0,
        "mean return of the last 20 episodes {final_return:.0}: {text}"
    );
}

#[test]
fn training_is_deterministic_and_resume_equals_an_uninterrupted_run() {
    let _torch = lock();
    let data = demos(2, 300);
    for algo in [Algo::A2c, Algo::A2cfd, Algo::Bc, Algo::A2cfdoc] {
        let c = tiny(algo);
        let demos = algo.needs_demos().then_some(&data);
        let (a, b, r) = (
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
        );
        let sa = train(&c, demos, a.path(), TrainOptions::default()).unwrap();
        train(&c, demos, b.path(), TrainOptions::default()).unwrap();
        assert_same_weights(a.path(), b.path());
        // Stopped after the first checkpoint, then resumed.
        let stopped = train(
            &c,
            demos,
            r.path(),
            TrainOptions {
                stop_after_updates: Some(10),
                ..TrainOptions::default()
            },
        )
        .unwrap();
        assert!(!stopped.finished && stopped.updates == 10, "{algo}");
        assert!(!r.path().join("policy.safetensors").exists());
        let resumed = train(
            &c,
            demos,
            r.path(),
            TrainOptions {
                resume: true,
                ..TrainOptions::default()
            },
        )
        .unwrap();
        assert!(resumed.finished);
        assert_eq!(resumed.updates, sa.updates, "{algo}");
        assert_same_weights(a.path(), r.path());
        if algo == Algo::A2cfdoc {
            assert_eq!(sa.trust_checks, resumed.trust_checks);
            assert_eq!(read(a.path(), "checks.csv"), read(r.path(), "checks.csv"));
        }
        // The metrics of the resumed run are those of the uninterrupted one (throughput aside).
        let strip = |p: &Path| -> Vec<String> {
            std::fs::read_to_string(p.join("metrics.csv"))
                .unwrap()
                .lines()
                .map(|l| {
                    let f: Vec<&str> = l.split(',').collect();
                    [&f[..9], &f[11..]].concat().join(",")
                })
                .collect()
        };
        // Loss means may differ in the last bit (libtorch's reductions depend on buffer
        // alignment); the weights above are bit-identical.
        let (sa, sr) = (strip(a.path()), strip(r.path()));
        assert_eq!(sa.len(), sr.len(), "{algo}");
        for (x, y) in sa.iter().zip(&sr) {
            for (u, v) in x.split(',').zip(y.split(',')) {
                match (u.parse::<f64>(), v.parse::<f64>()) {
                    (Ok(u), Ok(v)) => assert!(
                        (u - v).abs() <= 1e-9 * u.abs().max(1.0),
                        "{algo}: {x} vs {y}"
                    ),
                    _ => assert_eq!(u, v, "{algo}"),
                }
            }
        }
    }
}

/// `bc.lr_schedule` and `fd.pretrain_lr_schedule` change the updates they govern, and a run
/// stopped and resumed follows the same course (the rate is a function of the update number).
#[test]
fn offline_learning_rate_schedules_apply_and_resume_on_course() {
    let _torch = lock();
    let data = demos(2, 300);
    for (algo, key) in [
        (Algo::Bc, "bc.lr_schedule"),
        (Algo::A2cfd, "fd.pretrain_lr_schedule"),
    ] {
        let mut constant = tiny(algo);
        if algo == Algo::A2cfd {
            // Pre-training only: the interaction's rate is another setting.
            constant.set("env_steps=0").unwrap();
        }
        let mut linear = constant.clone();
        constant.set(&format!("{key}=constant")).unwrap();
        linear.set(&format!("{key}=linear")).unwrap();
        let (a, b, r) = (
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
        );
        train(&constant, Some(&data), a.path(), TrainOptions::default()).unwrap();
        train(&linear, Some(&data), b.path(), TrainOptions::default()).unwrap();
        assert!(
            !same(&weights(a.path()), &weights(b.path())),
            "{key}=linear trained the same network as a constant rate"
        );
        let stop = TrainOptions {
            stop_after_updates: Some(10),
            ..TrainOptions::default()
        };
        train(&linear, Some(&data), r.path(), stop).unwrap();
        let resume = TrainOptions {
            resume: true,
            ..TrainOptions::default()
        };
        train(&linear, Some(&data), r.path(), resume).unwrap();
        assert_same_weights(b.path(), r.path());
    }
}

#[test]
fn run_dir_config_and_checkpoint_errors_are_clear() {
    let _torch = lock();
    let c = tiny(Algo::A2c);
    let dir = tempfile::tempdir().unwrap();
    train(
        &c,
        None,
        dir.path(),
        TrainOptions {
            stop_after_updates: Some(10),
            ..TrainOptions::default()
        },
    )
    .unwrap();
    // An existing run is not overwritten.
    let e = train(&c, None, dir.path(), TrainOptions::default()).unwrap_err();
    assert!(
        matches!(e, TrainError::RunDir { .. }) && e.to_string().contains("--resume"),
        "{e}"
    );
    // Resuming with another config is refused.
    let mut other = c.clone();
    other.set("a2c.lr=1e-3").unwrap();
    let resume = || TrainOptions {
        resume: true,
        ..TrainOptions::default()
    };
    let e = train(&other, None, dir.path(), resume()).unwrap_err();
    assert!(e.to_string().contains("lr"), "{e}");
    // Demonstrations are required where needed.
    let e = train(
        &tiny(Algo::Bc),
        None,
        tempfile::tempdir().unwrap().path(),
        TrainOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("demonstrations"), "{e}");
    // Corrupt checkpoint files are errors naming the file.
    let ckpt = dir.path().join("checkpoint");
    let optim = ckpt.join("optim.safetensors");
    let good = std::fs::read(&optim).unwrap();
    std::fs::write(&optim, &good[..good.len() / 2]).unwrap();
    let e = train(&c, None, dir.path(), resume()).unwrap_err();
    assert!(matches!(e, TrainError::Checkpoint { .. }), "{e:?}");
    assert!(e.to_string().contains("optim.safetensors"), "{e}");
    std::fs::write(&optim, &good).unwrap();
    std::fs::write(ckpt.join("state.json"), b"{ not json").unwrap();
    let e = train(&c, None, dir.path(), resume()).unwrap_err();
    assert!(e.to_string().contains("state.json"), "{e}");
    // Bad values name their key.
    let mut bad = c.clone();
    bad.a2c.gamma = 1.5;
    let e = train(
        &bad,
        None,
        tempfile::tempdir().unwrap().path(),
        TrainOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("a2c.gamma"), "{e}");
    let e = c.clone().set("a2c.n_step=3").unwrap_err();
    assert!(e.to_string().contains("a2c.n_step"), "{e}");
}

#[test]
fn a_policy_refuses_an_env_it_cannot_drive_and_notes_another_reward() {
    let _torch = lock();
    let dir = tempfile::tempdir().unwrap();
    let mut c = tiny(Algo::A2c);
    c.set("env_steps=40").unwrap();
    train(&c, None, dir.path(), TrainOptions::default()).unwrap();
    let mut policy = load_policy(&dir.path().join("policy.safetensors")).unwrap();
    let mut eval = EvalConfig::new("town1", 1, 0);
    eval.env.sensors.lane.count = 8;
    let e = evaluate(&eval, &mut policy).unwrap_err().to_string();
    assert!(e.contains("observation layout"), "{e}");
    let mut eval = EvalConfig::new("town1", 1, 0);
    eval.env.vehicle = "van".into();
    let e = evaluate(&eval, &mut policy).unwrap_err().to_string();
    assert!(e.contains("vehicle"), "{e}");
    // How long an action is held is part of how the policy acts.
    let mut eval = EvalConfig::new("town1", 1, 0);
    eval.env.world.control_dt = 0.2;
    eval.env.world.substeps = 8;
    let e = evaluate(&eval, &mut policy).unwrap_err().to_string();
    assert!(
        e.contains("control period: trained acting every 0.05 s, this env steps 0.2 s"),
        "{e}"
    );
    // Another reward does not change how the policy acts: it drives, and the report says so.
    let mut eval = EvalConfig::new("town1", 1, 0);
    let same = evaluate(&eval, &mut policy).unwrap();
    assert!(same.notes.is_empty(), "{:?}", same.notes);
    eval.env.reward.carla.alpha_collision *= 2.0;
    let other = evaluate(&eval, &mut policy).unwrap();
    assert_eq!(other.rows[0].distance_m, same.rows[0].distance_m);
    assert_eq!(other.notes.len(), 1, "{:?}", other.notes);
    assert!(
        other.notes[0].contains("trained with reward"),
        "{:?}",
        other.notes
    );
    assert!(
        other.to_string().contains("note: trained with reward"),
        "{other}"
    );
    let e = load_policy(&dir.path().join("absent"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("absent"), "{e}");
}

/// A2CfDoC with tau = 60 steps (3 updates of 4 envs x 5 steps): 6 checks in 400 steps, every
/// one in checks.csv and the summary, both series in the metrics; stopped at an interaction
/// checkpoint in the middle of a window (200 steps) and resumed, it equals the uninterrupted run.
#[test]
fn a2cfdoc_logs_every_check_and_resumes_mid_window() {
    let _torch = lock();
    let data = demos(2, 300);
    let mut c = tiny(Algo::A2cfdoc);
    c.set("doc.trust.window={ steps = 60 }").unwrap();
    c.set("log.eval_episodes=0").unwrap();
    let (a, r) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let sa = train(&c, Some(&data), a.path(), TrainOptions::default()).unwrap();
    assert!(sa.finished);
    let steps: Vec<u64> = sa.trust_checks.iter().map(|c| c.step).collect();
    assert_eq!(steps, [60, 120, 180, 240, 300, 360]);
    let csv = read(a.path(), "checks.csv");
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "step,r_explorer,r_expert,threshold,accepted");
    assert_eq!(lines.len(), 7, "{csv}");
    for (line, check) in lines[1..].iter().zip(&sa.trust_checks) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f[0].parse::<u64>().unwrap(), check.step);
        assert_eq!(f[1].parse::<f64>().unwrap(), check.r_explorer);
        assert_eq!(f[2].parse::<f64>().unwrap(), check.r_expert);
        assert_eq!(f[3].parse::<f64>().unwrap(), 300.0);
        assert_eq!(f[4].parse::<bool>().unwrap(), check.accepted);
        assert_eq!(
            check.accepted,
            (check.r_explorer - check.r_expert).abs() < 300.0,
            "{line}"
        );
    }
    let metrics = read(a.path(), "metrics.jsonl");
    assert!(metrics.contains("\"series\":\"explorer\""), "{metrics}");
    assert!(metrics.contains("\"series\":\"expert\""), "{metrics}");
    // The final policy is the Expert.
    assert!(same(
        &weights(a.path()),
        &weights_file(&a.path().join("checkpoint/expert.safetensors"))
    ));
    // Stopped after the first interaction segment (15 pre-training + 10 updates = 200 steps).
    let stopped = train(
        &c,
        Some(&data),
        r.path(),
        TrainOptions {
            stop_after_updates: Some(25),
            ..TrainOptions::default()
        },
    )
    .unwrap();
    assert_eq!((stopped.updates, stopped.env_steps), (25, 200));
    assert_eq!(stopped.trust_checks.len(), 3);
    let resumed = train(
        &c,
        Some(&data),
        r.path(),
        TrainOptions {
            resume: true,
            ..TrainOptions::default()
        },
    )
    .unwrap();
    assert_same_weights(a.path(), r.path());
    assert_eq!(resumed.trust_checks, sa.trust_checks);
    assert_eq!(read(r.path(), "checks.csv"), csv);
    for f in ["net.safetensors", "expert.safetensors"] {
        let p = |d: &Path| d.join("checkpoint").join(f);
        assert!(
            same(&weights_file(&p(a.path())), &weights_file(&p(r.path()))),
            "{f}"
        );
    }
}

/// Forced decisions: a huge beta (with alpha scaled so the clip stays 1) accepts every check,
/// so the Expert equals the trained Explorer bitwise after the last check (at the last step);
/// a tiny two-sided beta rejects every check, so the Expert stays the pre-trained network,
/// and with rollback the Explorer is reset to it too.
#[test]
fn a2cfdoc_forced_accept_and_reject() {
    let _torch = lock();
    let data = demos(2, 300);
    let mut base = tiny(Algo::A2cfdoc);
    for s in [
        "fd.pretrain_updates=10",
        "log.eval_episodes=0",
        "doc.trust.window={ steps = 100 }",
    ] {
        base.set(s).unwrap();
    }
    // The pre-trained network: pre-training does not depend on the doc section.
    let pre = tempfile::tempdir().unwrap();
    let stopped = train(
        &base,
        Some(&data),
        pre.path(),
        TrainOptions {
            stop_after_updates: Some(10),
            ..TrainOptions::default()
        },
    )
    .unwrap();
    assert!(!stopped.finished && stopped.env_steps == 0);
    let pretrained = weights_file(&pre.path().join("checkpoint/net.safetensors"));
    let run = |sets: &[&str]| {
        let mut c = base.clone();
        for s in sets {
            c.set(s).unwrap();
        }
        let dir = tempfile::tempdir().unwrap();
        let summary = train(&c, Some(&data), dir.path(), TrainOptions::default()).unwrap();
        assert_eq!(summary.trust_checks.len(), 4, "{sets:?}");
        let explorer = weights_file(&dir.path().join("checkpoint/net.safetensors"));
        let expert = weights_file(&dir.path().join("checkpoint/expert.safetensors"));
        assert!(
            same(&expert, &weights(dir.path())),
            "the policy is the Expert"
        );
        (summary, explorer, expert)
    };
    let (s, explorer, expert) = run(&["doc.trust.beta=1e12", "doc.trust.alpha=1e12"]);
    assert!(
        s.trust_checks.iter().all(|c| c.accepted),
        "{:?}",
        s.trust_checks
    );
    assert!(same(&explorer, &expert), "accepted: Expert == Explorer");
    assert!(!same(&expert, &pretrained), "the Explorer learned");

    let (s, explorer, expert) = run(&["doc.trust.beta=1e-9"]);
    assert!(
        s.trust_checks.iter().all(|c| !c.accepted),
        "{:?}",
        s.trust_checks
    );
    assert!(
        same(&expert, &pretrained),
        "rejected: the Expert is the pre-trained network"
    );
    assert!(!same(&explorer, &pretrained), "the Explorer learned");

    let (s, explorer, expert) = run(&["doc.trust.beta=1e-9", "doc.trust.rollback_on_reject=true"]);
    assert!(s.trust_checks.iter().all(|c| !c.accepted));
    assert!(same(&expert, &pretrained));
    assert!(
        same(&explorer, &pretrained),
        "rolled back at the last check"
    );
}

/// `doc.common_noise`: an Explorer whose learning rate is too small to move its weights is the
/// Expert's twin, and with the Expert drawing the Explorer's noise every trust check ties
/// exactly; with noise of its own the same twins' windows differ (what the check would
/// otherwise measure).
#[test]
fn a2cfdoc_common_noise_makes_twin_networks_tie_at_every_check() {
    let _torch = lock();
    let data = demos(2, 300);
    let mut base = tiny(Algo::A2cfdoc);
    for s in [
        "log.eval_episodes=0",
        "doc.trust.window={ steps = 100 }",
        "a2c.lr=1e-30",
    ] {
        base.set(s).unwrap();
    }
    let checks = |common: bool| {
        let mut c = base.clone();
        c.set(&format!("doc.common_noise={common}")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let s = train(&c, Some(&data), dir.path(), TrainOptions::default()).unwrap();
        assert_eq!(s.trust_checks.len(), 4);
        s.trust_checks
    };
    let common = checks(true);
    for c in &common {
        assert_eq!(c.r_explorer, c.r_expert, "{common:?}");
        assert!(c.accepted);
    }
    let own = checks(false);
    assert!(
        own.iter().any(|c| (c.r_explorer - c.r_expert).abs() > 1.0),
        "{own:?}"
    );
}

/// The periodic evaluations (here: at the end of pre-training and of the run) are shown to
/// `TrainOptions::observer`, with labels made unique by the update count.
#[test]
fn periodic_evaluations_are_observed() {
    use ocirl_agents::eval::{EpisodeObserver, EpisodeRow};
    #[derive(Default)]
    struct Seen {
        labels: Vec<String>,
        steps: usize,
        ended: usize,
    }
    impl EpisodeObserver for Seen {
        fn begin_episode(&mut self, label: &str, _env: &Env) {
            self.labels.push(label.to_owned());
        }
        fn step(&mut self, _env: &Env, _a: &ocirl_sim::Action, _s: &ocirl_sim::Step) {
            self.steps += 1;
        }
        fn end_episode(&mut self, _row: &EpisodeRow) {
            self.ended += 1;
        }
    }
    let _torch = lock();
    let data = demos(2, 300);
    let mut c = tiny(Algo::A2cfdoc);
    c.set("env_steps=40").unwrap();
    let mut seen = Seen::default();
    let dir = tempfile::tempdir().unwrap();
    let summary = train(
        &c,
        Some(&data),
        dir.path(),
        TrainOptions {
            observer: Some(&mut seen),
            ..TrainOptions::default()
        },
    )
    .unwrap();
    assert_eq!(summary.updates, 17);
    assert_eq!(
        seen.labels,
        [
            "u00000015_eval_0000_straight",
            "u00000017_eval_0000_straight"
        ]
    );
    assert_eq!(seen.ended, 2);
    assert!(seen.steps > 0);
    let rows = read(dir.path(), "metrics.jsonl");
    assert_eq!(
        rows.matches("\"eval_return\":").count() - rows.matches("\"eval_return\":null").count(),
        2,
        "{rows}"
    );
}

#[test]
fn trainings_on_concurrent_threads_equal_sequential_ones() {
    let _torch = lock();
    let data = demos(2, 310);
    // Two BC runs (dropout draws from libtorch's generator every update) beside runs that
    // initialise their networks while the BC runs draw, and beside a thread that loads
    // policies (as `ocirl reproduce` evaluates finished runs while others train: building a
    // loaded network draws throw-away initial weights).
    let algos = [Algo::Bc, Algo::Bc, Algo::A2c, Algo::A2cfdoc];
    let config = |i: usize| {
        let mut c = tiny(algos[i]);
        c.set("bc.updates=300").unwrap();
        c.seed = i as u64;
        c
    };
    let run = |i: usize, dir: &Path| {
        let demos = algos[i].needs_demos().then_some(&data);
        train(&config(i), demos, dir, TrainOptions::default()).unwrap();
    };
    let sequential: Vec<_> = algos.iter().map(|_| tempfile::tempdir().unwrap()).collect();
    for (i, dir) in sequential.iter().enumerate() {
        run(i, dir.path());
    }
    let concurrent: Vec<_> = algos.iter().map(|_| tempfile::tempdir().unwrap()).collect();
    let training = std::sync::atomic::AtomicUsize::new(algos.len());
    std::thread::scope(|s| {
        for (i, dir) in concurrent.iter().enumerate() {
            let training = &training;
            s.spawn(move || {
                run(i, dir.path());
                training.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
            });
        }
        s.spawn(|| {
            while training.load(std::sync::atomic::Ordering::SeqCst) > 0 {
                ocirl_agents::train::load_policy(sequential[0].path()).unwrap();
            }
        });
    });
    for ((algo, a), b) in algos.iter().zip(&sequential).zip(&concurrent) {
        assert!(same(&weights(a.path()), &weights(b.path())), "{algo}");
    }
}

#[test]
fn a_shared_pretraining_equals_pretraining_inline() {
    let _torch = lock();
    let data = demos(2, 320);
    let pre = tempfile::tempdir().unwrap();
    let mut p = tiny(Algo::A2cfd);
    p.set("env_steps=0").unwrap();
    let s = train(&p, Some(&data), pre.path(), TrainOptions::default()).unwrap();
    assert_eq!((s.updates, s.env_steps), (15, 0));
    for algo in [Algo::A2cfd, Algo::A2cfdoc] {
        let inline = tempfile::tempdir().unwrap();
        let warm = tempfile::tempdir().unwrap();
        let mut c = tiny(algo);
        // Interaction-only keys may differ from the pre-training run's.
        c.set("a2c.lr=1e-3").unwrap();
        c.set("log.eval_episodes=0").unwrap();
        let a = train(&c, Some(&data), inline.path(), TrainOptions::default()).unwrap();
        c.fd.pretrained = Some(pre.path().to_path_buf());
        let b = train(&c, Some(&data), warm.path(), TrainOptions::default()).unwrap();
        assert_same_weights(inline.path(), warm.path());
        assert_eq!((a.updates, a.env_steps), (b.updates, b.env_steps), "{algo}");
        assert_eq!(a.trust_checks, b.trust_checks, "{algo}");
        // The pre-training rows are taken over: same number of metrics rows.
        let lines = |d: &Path| read(d, "metrics.csv").lines().count();
        assert_eq!(lines(inline.path()), lines(warm.path()), "{algo}");
        // A killed warm-started run resumes from its own checkpoint.
        let r = tempfile::tempdir().unwrap();
        let opts = |resume, stop| TrainOptions {
            resume,
            stop_after_updates: stop,
            ..TrainOptions::default()
        };
        train(&c, Some(&data), r.path(), opts(false, Some(20))).unwrap();
        train(&c, Some(&data), r.path(), opts(true, None)).unwrap();
        assert_same_weights(inline.path(), r.path());
    }
    // What cannot be started from: other pre-training settings, other demonstrations, a run
    // that is not a pre-training, a folder that is not a run.
    let err = |c: &TrainConfig, demos: &Dataset| {
        let out = tempfile::tempdir().unwrap();
        let e = train(c, Some(demos), out.path(), TrainOptions::default()).unwrap_err();
        assert!(matches!(e, TrainError::Pretrained { .. }), "{e}");
        e.to_string()
    };
    let mut c = tiny(Algo::A2cfdoc);
    c.fd.pretrained = Some(pre.path().to_path_buf());
    let mut other = c.clone();
    other.set("fd.pretrain_lr=1e-4").unwrap();
    assert!(err(&other, &data).contains("pretrain_lr"));
    let mut other = c.clone();
    other.set("seed=3").unwrap();
    assert!(err(&other, &data).contains("seed"));
    assert!(err(&c, &demos(4, 330)).contains("demonstration transitions"));
    let full = tempfile::tempdir().unwrap();
    train(
        &tiny(Algo::A2cfd),
        Some(&data),
        full.path(),
        TrainOptions::default(),
    )
    .unwrap();
    c.fd.pretrained = Some(full.path().to_path_buf());
    assert!(err(&c, &data).contains("not a pre-training"));
    c.fd.pretrained = Some(full.path().join("nothing"));
    assert!(err(&c, &data).contains("config.toml"));
}

/// `fd.finetune`: in the critic's warm-up only `critic.*` moves (the actor, its log-std and
/// the trunk keep the pre-trained values; the log-std set at the start); with the whole recipe
/// on (re-initialised critic, both warm-ups, DAPG's decay) a run stopped mid-interaction
/// resumes to the uninterrupted run's weights, for A2CfD and A2CfDoC.
#[test]
fn the_rl_recipe_freezes_the_actor_in_the_critic_warmup_and_resumes() {
    let _torch = lock();
    let data = demos(2, 340);
    let pre = tempfile::tempdir().unwrap();
    let mut p = tiny(Algo::A2cfd);
    p.set("env_steps=0").unwrap();
    train(&p, Some(&data), pre.path(), TrainOptions::default()).unwrap();
    let pretrained = weights(pre.path());

    let frozen = tempfile::tempdir().unwrap();
    let mut c = tiny(Algo::A2cfd);
    c.fd.pretrained = Some(pre.path().to_path_buf());
    c.set("fd.finetune.critic_warmup_steps=400").unwrap();
    c.set("fd.finetune.log_std={ set = -1.0 }").unwrap();
    train(&c, Some(&data), frozen.path(), TrainOptions::default()).unwrap();
    let after = weights(frozen.path());
    for (k, t) in &after {
        if k == "actor.log_std" {
            assert!(t.equal(&t.full_like(-1.0)), "{t}");
        } else if k.starts_with("critic.") {
            assert!(!t.equal(&pretrained[k]), "{k} did not learn");
        } else {
            assert!(t.equal(&pretrained[k]), "{k} moved in the critic's warm-up");
        }
    }

    for algo in [Algo::A2cfd, Algo::A2cfdoc] {
        let mut c = tiny(algo);
        c.set("log.eval_episodes=0").unwrap();
        for s in [
            "fd.finetune.critic_warmup_steps=100",
            "fd.finetune.actor_warmup_steps=100",
            "fd.finetune.reinit_critic=true",
            "fd.finetune.log_std={ floor = -1.5 }",
            "fd.finetune.imitation_decay=0.9",
        ] {
            c.set(s).unwrap();
        }
        let (a, r) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        train(&c, Some(&data), a.path(), TrainOptions::default()).unwrap();
        let opts = |resume, stop| TrainOptions {
            resume,
            stop_after_updates: stop,
            ..TrainOptions::default()
        };
        train(&c, Some(&data), r.path(), opts(false, Some(20))).unwrap();
        train(&c, Some(&data), r.path(), opts(true, None)).unwrap();
        assert_same_weights(a.path(), r.path());
        // The recipe changed the run: the literal interaction ends elsewhere.
        let literal = tempfile::tempdir().unwrap();
        let mut l = tiny(algo);
        l.set("log.eval_episodes=0").unwrap();
        train(&l, Some(&data), literal.path(), TrainOptions::default()).unwrap();
        assert!(
            !same(&weights(a.path()), &weights(literal.path())),
            "{algo}"
        );
    }
    // A warm-up longer than the run is refused before anything runs.
    let mut bad = tiny(Algo::A2cfdoc);
    bad.set("fd.finetune.critic_warmup_steps=1000").unwrap();
    let out = tempfile::tempdir().unwrap();
    let e = train(&bad, Some(&data), out.path(), TrainOptions::default()).unwrap_err();
    assert!(e.to_string().contains("longer than the run"), "{e}");
}

/// PER's importance-sampling exponent anneals over the interaction's env steps (not updates):
/// `beta0` throughout pre-training, then `beta0 + (1 - beta0) * steps / beta_anneal_steps`.
#[test]
fn per_beta_anneals_over_interaction_env_steps() {
    let _g = lock();
    let dir = tempfile::tempdir().unwrap();
    let mut c = tiny(Algo::A2cfd);
    c.set("per.beta0=0.5").unwrap();
    c.set("per.beta_anneal_steps=400").unwrap();
    train(&c, Some(&demos(2, 0)), dir.path(), TrainOptions::default()).unwrap();
    let rows: Vec<serde_json::Value> = read(dir.path(), "metrics.jsonl")
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let per_update = (c.a2c.num_envs * c.a2c.n_steps) as f64;
    let mut interaction = 0;
    for r in &rows {
        let beta = r["losses"]["per_beta"].as_f64().unwrap();
        if r["phase"] == "pretrain" {
            assert_eq!(beta, 0.5, "{r}");
            continue;
        }
        interaction += 1;
        // The logged value is the mean over the rows' updates, each at the steps before it.
        let steps = r["env_steps"].as_f64().unwrap();
        let every = c.log.every_updates as f64;
        let mean_steps = steps - per_update * (every + 1.0) / 2.0;
        let want = 0.5 + 0.5 * (mean_steps / 400.0).min(1.0);
        assert!(
            (beta - want).abs() < 0.05,
            "beta {beta}, want ~{want} at {steps}: {r}"
        );
    }
    assert!(interaction >= 2, "{rows:?}");
}

/// The paper's CarRacing network (conv + batch norm + ReLU, dropout in the head) on the
/// bird's-eye raster, on a race track: demonstrations record the raster, BC on a few laps'
/// worth learns to keep the car on the track (its checkpoint reloads as a CNN and drives),
/// and A2C and A2CfD train through the same trunk on a set of tracks.
#[test]
fn a_cnn_on_the_raster_learns_a_track_from_demonstrations_and_trains_with_rl() {
    let _torch = lock();
    let raster_cnn = [
        "env.sensors.raster={size=24, resolution=1.0}",
        "env.episode.kind=\"lap\"",
        "env.reward.kind=\"car_racing\"",
        "net.trunk={kind=\"cnn\", convs=[{out_channels=8, kernel=4, stride=2}, \
         {out_channels=16, kernel=3, stride=2}], hidden=[64]}",
        "net.actor_hidden=[64]",
        "net.critic_hidden=[64]",
    ];
    let mut base = TrainConfig::defaults(Algo::Bc);
    base.town = "track:20".into();
    for s in raster_cnn {
        base.set(s).unwrap();
    }
    let mut collect = CollectConfig::new("track:20", 3, 0);
    collect.env = base.env_config();
    collect.noise = Some(SteerNoise::default());
    let data = collect_demos(&collect, |_| {}, None).unwrap();
    let shape = data.spec().raster.expect("the raster is recorded");
    assert_eq!((shape.height, shape.width), (24, 24));

    let dir = tempfile::tempdir().unwrap();
    let mut bc = base.clone();
    for s in [
        "bc.updates=600",
        "log.every_updates=100",
        "log.checkpoint_every_updates=300",
        "log.eval_episodes=0",
    ] {
        bc.set(s).unwrap();
    }
    train(&bc, Some(&data), dir.path(), TrainOptions::default()).unwrap();
    let names = weights(dir.path());
    assert!(
        names.keys().any(|k| k.contains("conv0_bn")),
        "{:?}",
        names.keys()
    );
    let mut policy = load_policy(dir.path()).unwrap();
    let mut eval = EvalConfig::new("track:20", 2, 1);
    eval.env = base.env_config();
    let report = evaluate(&eval, &mut policy).unwrap();
    // The expert completes every lap; a BC that learned nothing leaves the track within a few
    // seconds (a few per cent of the lap). Measured: both laps completed, at 27 km/h.
    assert!(
        report.rows.iter().all(|r| r.route_completion > 0.5),
        "BC on the raster:\n{report}"
    );

    // On a set of tracks: a new track every episode, as in CarRacing.
    for algo in [Algo::A2c, Algo::A2cfd] {
        let mut c = tiny(algo);
        c.town = "track:20..23".into();
        for s in raster_cnn {
            c.set(s).unwrap();
        }
        let run = tempfile::tempdir().unwrap();
        let demos = algo.needs_demos().then_some(&data);
        let summary = train(&c, demos, run.path(), TrainOptions::default()).unwrap();
        assert!(summary.finished && summary.env_steps >= 400, "{algo}");
        load_policy(run.path()).unwrap();
    }
}
