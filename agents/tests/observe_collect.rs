//! The episode observer (what `--rerun` hooks into) and demonstration collection as a
//! library: an observer sees every step of every episode and changes nothing; collection
//! rotates the tasks, refuses evaluation seeds and is deterministic. Routes are 60 m so the
//! suite stays fast.

use ocirl_agents::autopilot::{Autopilot, AutopilotConfig};
use ocirl_agents::eval::{
    EVAL_SEED_BIT, EpisodeObserver, EpisodeRow, EvalConfig, EvalError, evaluate, evaluate_observed,
};
use ocirl_sim::{Action, Env, Step};

/// Records what it is shown.
#[derive(Default)]
struct Log {
    labels: Vec<String>,
    steps: Vec<u32>,
    ended: Vec<EpisodeRow>,
    rewards: Vec<f64>,
    last_time: f64,
}

impl EpisodeObserver for Log {
    fn begin_episode(&mut self, label: &str, env: &Env) {
        assert_eq!(
            env.info().steps,
            0,
            "begin_episode comes right after the reset"
        );
        self.labels.push(label.to_owned());
        self.steps.push(0);
        self.rewards.push(0.0);
    }

    fn step(&mut self, env: &Env, action: &Action, step: &Step) {
        assert!(action.steer.abs() <= 1.0 && action.throttle_brake.abs() <= 1.0);
        assert_eq!(
            env.info().time,
            step.info.time,
            "step is called after env.step"
        );
        *self.steps.last_mut().unwrap() += 1;
        *self.rewards.last_mut().unwrap() += step.reward;
        self.last_time = step.info.time;
    }

    fn end_episode(&mut self, row: &EpisodeRow) {
        self.ended.push(row.clone());
    }
}

fn short(episodes: usize) -> EvalConfig {
    let mut c = EvalConfig::new("town1", episodes, 3);
    c.env.episode.min_route_length = 60.0;
    c
}

fn pilot() -> Autopilot {
    Autopilot::new(AutopilotConfig::default()).unwrap()
}

#[test]
fn observer_sees_every_step_and_changes_nothing() {
    let config = short(3);
    let plain = evaluate(&config, &mut pilot()).unwrap();
    let mut log = Log::default();
    let mut rows = 0;
    let observed = evaluate_observed(&config, &mut pilot(), |_| rows += 1, &mut log).unwrap();
    assert_eq!(plain, observed, "observing changes the report");
    assert_eq!(rows, 3);
    assert_eq!(
        log.labels,
        [
            "eval_0000_straight",
            "eval_0001_one_turn",
            "eval_0002_navigation"
        ]
    );
    assert_eq!(log.ended, observed.rows);
    for (i, row) in observed.rows.iter().enumerate() {
        assert_eq!(log.steps[i], row.steps, "episode {i}: steps observed");
        assert!((log.rewards[i] - row.reward).abs() < 1e-9, "episode {i}");
        assert!(row.seed & EVAL_SEED_BIT != 0);
    }
    assert!(log.last_time > 0.0);
}

use ocirl_agents::autopilot::SteerNoise;
use ocirl_agents::collect::{
    CollectConfig, CollectError, collect_demos, collect_episode_label, parse_tasks,
};
use ocirl_towns::RouteKind;

/// A short collection: `episodes` episodes of 60 m routes on town1 from `seed`.
fn short_collect(episodes: usize, seed: u64) -> CollectConfig {
    let mut c = CollectConfig::new("town1", episodes, seed);
    c.env.episode.min_route_length = 60.0;
    c
}

/// Keeps the applied actions per step.
#[derive(Default)]
struct Applied {
    labels: Vec<String>,
    actions: Vec<[f32; 2]>,
    rows: Vec<EpisodeRow>,
}

impl EpisodeObserver for Applied {
    fn begin_episode(&mut self, label: &str, _env: &Env) {
        self.labels.push(label.to_owned());
    }
    fn step(&mut self, _env: &Env, action: &Action, _step: &Step) {
        self.actions.push(action.to_array());
    }
    fn end_episode(&mut self, row: &EpisodeRow) {
        self.rows.push(row.clone());
    }
}

#[test]
fn collection_rotates_the_tasks_and_records_every_observed_step() {
    let config = short_collect(4, 11);
    let mut seen = Applied::default();
    let mut done = Vec::new();
    let data = collect_demos(&config, |n| done.push(n), Some(&mut seen)).unwrap();
    assert_eq!(done, [1, 2, 3, 4]);
    assert_eq!(
        seen.labels,
        [
            "collect_0000_straight",
            "collect_0001_one_turn",
            "collect_0002_navigation",
            "collect_0003_straight"
        ]
    );
    let kinds: Vec<&str> = seen.rows.iter().map(|r| r.kind.as_str()).collect();
    assert_eq!(kinds, ["straight", "one_turn", "navigation", "straight"]);
    assert_eq!(data.episodes(), 4);
    assert_eq!(
        data.len(),
        seen.actions.len(),
        "one transition per observed step"
    );
    let steps: u32 = seen.rows.iter().map(|r| r.steps).sum();
    assert_eq!(steps as usize, data.len());
    assert_eq!(data.sources()[0].seeds, [11, 12, 13, 14]);
    assert_eq!(data.sources()[0].town, "town1");
    // Without noise the recorded action is the applied one.
    let recorded: Vec<[f32; 2]> = data.actions().chunks(2).map(|a| [a[0], a[1]]).collect();
    assert_eq!(recorded, seen.actions);
    assert_eq!(data.applied_actions(), data.actions());

    // One task only.
    let mut one = short_collect(2, 11);
    one.tasks = vec![RouteKind::OneTurn];
    let mut seen = Applied::default();
    collect_demos(&one, |_| {}, Some(&mut seen)).unwrap();
    assert_eq!(
        seen.labels,
        [
            collect_episode_label(0, RouteKind::OneTurn),
            collect_episode_label(1, RouteKind::OneTurn)
        ]
    );
}

#[test]
fn collection_is_deterministic_and_noise_records_the_experts_action() {
    let config = short_collect(2, 5);
    let a = collect_demos(&config, |_| {}, None).unwrap();
    let b = collect_demos(&config, |_| {}, None).unwrap();
    assert_eq!(a.obs(), b.obs());
    assert_eq!(a.actions(), b.actions());
    assert_eq!(a.applied_actions(), b.applied_actions());
    assert_eq!(a.rewards(), b.rewards());

    let mut noisy = short_collect(2, 5);
    noisy.noise = Some(SteerNoise {
        rate_hz: 2.0,
        ..SteerNoise::default()
    });
    let mut seen = Applied::default();
    let data = collect_demos(&noisy, |_| {}, Some(&mut seen)).unwrap();
    let recorded: Vec<[f32; 2]> = data.actions().chunks(2).map(|a| [a[0], a[1]]).collect();
    assert_eq!(recorded.len(), seen.actions.len());
    let differ = recorded
        .iter()
        .zip(&seen.actions)
        .filter(|(r, s)| r[0] != s[0])
        .count();
    assert!(differ > 0, "the applied steering carries the noise");
    assert!(
        recorded
            .iter()
            .zip(&seen.actions)
            .all(|(r, s)| r[1] == s[1]),
        "noise is on the steering only"
    );
    // The applied action, the one the env stepped with, is recorded beside the expert's.
    let applied: Vec<[f32; 2]> = data
        .applied_actions()
        .chunks(2)
        .map(|a| [a[0], a[1]])
        .collect();
    assert_eq!(applied, seen.actions);
}

#[test]
fn a_dataset_collected_under_the_ranked_reward_names_it_and_its_terms() {
    let mut config = short_collect(1, 7);
    config.env.reward.kind = ocirl_sim::RewardKind::Ranked;
    let data = collect_demos(&config, |_| {}, None).unwrap();
    let spec = &data.spec().reward;
    let params = serde_json::to_value(config.env.reward.ranked).unwrap();
    assert_eq!(spec.kind, format!("ranked {params}"));
    assert_eq!(
        spec.terms,
        [
            "ranked_speed",
            "ranked_other_lane",
            "ranked_off_road",
            "ranked_contact",
            "ranked_failure"
        ]
    );
    // Each transition's terms sum to its reward (the autopilot's drive has no failure).
    let n = spec.terms.len();
    for (terms, r) in data.reward_terms().chunks(n).zip(data.rewards()) {
        let sum: f32 = terms.iter().sum();
        assert!((sum - r).abs() < 1e-3, "{terms:?} vs {r}");
        assert_eq!(terms[4], 0.0);
    }
}

#[test]
fn collection_refuses_evaluation_seeds_and_bad_settings_before_driving() {
    let mut seen = Applied::default();
    let err = collect_demos(
        &short_collect(3, EVAL_SEED_BIT - 2),
        |_| {},
        Some(&mut seen),
    );
    assert!(matches!(err, Err(CollectError::Seed(_))), "{err:?}");
    assert!(seen.labels.is_empty(), "nothing was driven");
    // The last seed below 2^63 is fine to check (nothing driven here: bad town).
    let mut c = short_collect(2, EVAL_SEED_BIT - 2);
    c.env.town = "no_such_town".into();
    let err = collect_demos(&c, |_| {}, None).unwrap_err();
    assert!(
        matches!(err, CollectError::Drive(EvalError::Town(_))),
        "{err:?}"
    );

    let mut c = short_collect(1, 0);
    c.tasks.clear();
    assert!(matches!(
        collect_demos(&c, |_| {}, None),
        Err(CollectError::Config(_))
    ));
    assert!(matches!(
        collect_demos(&short_collect(0, 0), |_| {}, None),
        Err(CollectError::Config(_))
    ));

    assert_eq!(
        parse_tasks("straight, one_turn,navigation").unwrap(),
        [
            RouteKind::Straight,
            RouteKind::OneTurn,
            RouteKind::Navigation
        ]
    );
    assert_eq!(parse_tasks("one-turn").unwrap(), [RouteKind::OneTurn]);
    for bad in ["", ",", "left", "straight,nope"] {
        assert!(parse_tasks(bad).is_err(), "{bad}");
    }
}
