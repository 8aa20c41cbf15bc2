//! The episode observer (what `--rerun` hooks into) and demonstration collection as a
//! library: an observer sees every step of every episode and changes nothing; collection
//! rotates the tasks, refuses evaluation seeds and is deterministic. Routes are 60 m so the
//! suite stays fast.

use ocirl_agents::autopilot::{Autopilot, AutopilotConfig};
use ocirl_agents::eval::{
    EVAL_SEED_BIT, EpisodeObserver, EpisodeRow, EvalConfig, evaluate, evaluate_observed,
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
