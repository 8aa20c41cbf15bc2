//! The study's size: one documented serde struct, [`Profile`], with two built-in settings
//! (`quick`, `full`) that a TOML file (`--config`) and dotted `--set key=value` overrides
//! change field by field.
//!
//! **Seeds.** Training seeds are small integers (`seeds`), passed to the learners as their run
//! seed. Evaluation episodes use the evaluation half of the seed space
//! ([`ocirl_agents::eval`]: bit 63 set), so no evaluation episode is a training episode.
//! Generated towns are `seed:N` for `N` in `generated_first ..` (`generated_count` towns):
//! the default `5000..5020` is disjoint from every town seed used elsewhere in the project
//! (the autopilot was tuned on `town1`, `figure8` and `seed:1000..1005`; its bar was measured
//! on `seed:2000..2019`), and no learner ever trains on a generated town.
//!
//! **Success.** Table 1's main column is the paper's success (§6.3: a drive of fixed duration
//! without a blocking collision): the sim's duration mode ([`ocirl_sim::EpisodeKind::Duration`]),
//! `duration_s` seconds (default 60 s, about 300-500 m at the autopilot's speeds) along a
//! long sampled navigation route; the sim also fails the drive when the car leaves the road for
//! longer than its grace period, turns backwards or leaves the route, which is stricter than
//! the paper's wording, and a drive slower than `min_speed_kmh` on average (a car standing
//! still never collides) is a failure too. Beside it, CoRL2017-style navigation success: route mode, reaching the
//! goal of a straight, one-turn or navigation route (in turn) within the time limit.

use std::collections::BTreeMap;

use anyhow::{Context, Result, bail, ensure};
use ocirl_agents::train::Algo;
use serde::{Deserialize, Serialize};

use super::study;

/// The algorithms' names for an error message: "bc, a2c, a2cfd, a2cfdoc" ([`Algo::ALL`], in
/// Table 1's order).
fn algo_names() -> String {
    Algo::ALL.map(Algo::name).join(", ")
}

/// The paper's two experiments (§5-§6), each a study of its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Study {
    /// CARLA's half: town1 (training) and town2 (held out), eq. 10, fixed-duration drives and
    /// navigation routes, Table 1.
    #[default]
    Towns,
    /// CarRacing-v0's half: laps of procedural race tracks (training `track:N` seeds and
    /// held-out ones), eq. 9, the bird's-eye raster through the paper's CNN.
    Carracing,
}

impl Study {
    /// "towns" or "carracing".
    pub fn name(self) -> &'static str {
        match self {
            Study::Towns => "towns",
            Study::Carracing => "carracing",
        }
    }

    fn is_towns(&self) -> bool {
        *self == Study::Towns
    }
}

/// The built-in profiles (`ocirl reproduce --profile NAME`), each a [`Profile`] constructor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProfileKind {
    /// [`Profile::quick`].
    Quick,
    /// [`Profile::full`].
    Full,
    /// [`Profile::full_literal`].
    FullLiteral,
    /// [`Profile::ablate`].
    Ablate,
    /// [`Profile::carracing_quick`].
    CarracingQuick,
    /// [`Profile::carracing_full`].
    CarracingFull,
}

impl ProfileKind {
    /// Every built-in profile, in the order the help names them.
    pub const ALL: [ProfileKind; 6] = [
        ProfileKind::Quick,
        ProfileKind::Full,
        ProfileKind::FullLiteral,
        ProfileKind::Ablate,
        ProfileKind::CarracingQuick,
        ProfileKind::CarracingFull,
    ];

    /// Its name: "quick", "full", "full-literal", "ablate", "carracing-quick" or
    /// "carracing-full".
    pub fn name(self) -> &'static str {
        match self {
            ProfileKind::Quick => "quick",
            ProfileKind::Full => "full",
            ProfileKind::FullLiteral => "full-literal",
            ProfileKind::Ablate => "ablate",
            ProfileKind::CarracingQuick => "carracing-quick",
            ProfileKind::CarracingFull => "carracing-full",
        }
    }

    /// The profile it names.
    pub fn profile(self) -> Profile {
        match self {
            ProfileKind::Quick => Profile::quick(),
            ProfileKind::Full => Profile::full(),
            ProfileKind::FullLiteral => Profile::full_literal(),
            ProfileKind::Ablate => Profile::ablate(),
            ProfileKind::CarracingQuick => Profile::carracing_quick(),
            ProfileKind::CarracingFull => Profile::carracing_full(),
        }
    }
}

impl std::fmt::Display for ProfileKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ProfileKind {
    type Err = anyhow::Error;
    fn from_str(name: &str) -> Result<Self> {
        match ProfileKind::ALL.into_iter().find(|k| k.name() == name) {
            Some(k) => Ok(k),
            None => bail!(
                "unknown profile `{name}`: expected quick, full, full-literal, ablate, \
                 carracing-quick or carracing-full"
            ),
        }
    }
}

/// One `key=value` override of a config with a dotted key (`a2c.gamma=0.995`,
/// `net.trunk={ kind = "cnn", ... }`), read as `ocirl train --set` reads one
/// ([`ocirl_agents::overrides::set_dotted`]: the value as TOML, or as a string when it does not
/// parse as one). A profile's TOML holds its text. The form is checked when it is read; what
/// it sets, when the profile is built ([`Profile::check_training`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Override(String);

impl Override {
    /// `key=value`, the value as it prints (`100.0` prints `100`, as the profiles always wrote
    /// it).
    pub fn new(key: &str, value: impl std::fmt::Display) -> Self {
        Override(format!("{key}={value}"))
    }

    /// The text, `key=value`.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The same override one section down: `episode.kind=lap` under `env` is
    /// `env.episode.kind=lap`.
    pub fn under(&self, section: &str) -> Self {
        Override(format!("{section}.{}", self.0))
    }
}

impl std::fmt::Display for Override {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for Override {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        use ocirl_agents::overrides::{SetError, split_override};
        match split_override(s) {
            Ok(_) => Ok(Override(s.to_owned())),
            Err(SetError::NoEquals) => bail!("override `{s}` is not `key=value`"),
            Err(e) => bail!("override `{s}`: {e}"),
        }
    }
}

impl TryFrom<String> for Override {
    type Error = anyhow::Error;
    fn try_from(s: String) -> Result<Self> {
        s.parse()
    }
}

impl From<Override> for String {
    fn from(o: Override) -> String {
        o.0
    }
}

/// Overrides from their texts, checked ([`Override`]'s form); for the built-in profiles,
/// whose texts are known to be well formed.
fn overrides(texts: &[&str]) -> Vec<Override> {
    texts
        .iter()
        .map(|t| t.parse().expect("a built-in override is `key=value`"))
        .collect()
}

/// How the `full` profile's A2C departs from the paper's literal reading, chosen on
/// development seeds (training seeds 0-3, evaluation seed 5; `tools/results/ablate-long`):
/// it trains on the test task (60 s drives), pays for a crash by its impulse (1 unit per
/// 100 N s) instead of an indicator, looks 10 s ahead (gamma 0.995, GAE 0.95, 16-step
/// segments), lowers its learning rate linearly to 0, and takes 4M env steps (the paper:
/// 450k). At 450k steps no variant reached 25%; at 4M with a constant learning rate the
/// seeds split 14-100%; the linear schedule gave 79% / 78% on town1 / town2
/// (docs/ablation-a2c-lr-linear.md).
pub fn a2c_departures() -> Vec<Override> {
    use ocirl_agents::train::LrSchedule;
    use ocirl_sim::EpisodeKind;
    use ocirl_sim::reward::CollisionUnit;
    vec![
        Override::new("env.episode.kind", serde_name(&EpisodeKind::Duration)),
        Override::new(
            "env.reward.carla.collision_unit",
            serde_name(&CollisionUnit::Intensity),
        ),
        Override::new("env.reward.carla.intensity_scale", 100.0),
        Override::new("a2c.gamma", 0.995),
        Override::new("a2c.gae_lambda", 0.95),
        Override::new("a2c.n_steps", 16),
        Override::new("a2c.lr_schedule", serde_name(&LrSchedule::Linear)),
        Override::new("env_steps", 4_000_000),
    ]
}

/// The name serde gives a unit enum variant (`EpisodeKind::Duration` is `duration`), as an
/// override writes it.
fn serde_name(value: &impl Serialize) -> String {
    match toml::Value::try_from(value) {
        Ok(toml::Value::String(s)) => s,
        other => panic!("not a unit variant: {other:?}"),
    }
}

/// The CarRacing study's env ([`Profile::env`]): one lap per episode under eq. 9, its terms
/// weighted by the speed up to 30 km/h, and the 32x32 bird's-eye raster (1 m a cell) as
/// the observation the CNN sees.
pub fn carracing_env() -> Vec<Override> {
    overrides(&[
        "episode.kind=lap",
        "reward.kind=car_racing",
        "reward.car_racing.speed_weight_kmh=30",
        "sensors.raster={ size = 32, resolution = 1.0 }",
    ])
}

/// The CarRacing study's network: the paper's CNN (§5: convolutions with batch norm and ReLU,
/// dropout in the head) on the raster, two layers sized for 32x32 inputs.
pub fn carracing_net() -> Vec<Override> {
    // Text, not a serialised `TrunkConfig`: TOML would write the table's keys sorted, and the
    // profile's TOML (a folder's fingerprint) keeps this order; a test reads it back as the
    // typed CNN.
    overrides(&[
        "net.actor_hidden=[128]",
        "net.critic_hidden=[128]",
        "net.trunk={ kind = \"cnn\", convs = [{ out_channels = 16, kernel = 5, stride = 2 }, \
         { out_channels = 32, kernel = 3, stride = 2 }], hidden = [128] }",
    ])
}

/// Everything that sizes a reproduction. `ocirl reproduce --profile quick` (default) or
/// `full` picks the built-in values; `--config FILE.toml` and `--set key=value` change them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// The profile's name, written into the report ("quick", "full", or your own).
    pub name: String,
    /// Which of the paper's two experiments: `towns` (CARLA's half, the default) or
    /// `carracing` (CarRacing-v0's half: laps of race tracks). Left out of a towns profile's
    /// TOML, so the folders of earlier studies keep their fingerprints.
    #[serde(default, skip_serializing_if = "Study::is_towns")]
    pub study: Study,
    /// The study's env: dotted overrides of the sim's `EnvConfig` (`episode.kind=lap`,
    /// `sensors.raster={ size = 32 }`), applied to the demonstrations' env, to every training
    /// run's (as `env.KEY`, before `train.common`) and to every evaluation's (whose mode then
    /// sets the episode's kind). Default none: the sim's defaults.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub env: Vec<Override>,
    /// The training town (also where demonstrations are collected).
    pub train_town: String,
    /// Algorithms to train, from [`Algo::ALL`]'s names or the names of `variants`, in table
    /// order.
    /// Empty: only the autopilot's reference rows.
    pub algos: Vec<String>,
    /// Named variants of an algorithm: its training config with further overrides, trained,
    /// evaluated and tabled beside the algorithms under their own name (an ablation: `ocirl
    /// reproduce --profile ablate`). TOML: `[variants.a2c-duration] algo = "a2c", set =
    /// ["env.episode.kind=duration"], note = "..."`. Default none.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub variants: BTreeMap<String, Variant>,
    /// Training seeds; every algorithm is trained once per seed. quick: 0, 1; full: 0..5.
    pub seeds: Vec<u64>,
    /// Stages run at the same time (0: one per core).
    pub jobs: usize,
    /// Demonstrations.
    pub collect: CollectProfile,
    /// Training budgets.
    pub train: TrainProfile,
    /// Evaluation.
    pub eval: EvalProfile,
    /// Fig. 7's beta sweep of A2CfDoC.
    pub sweep: SweepProfile,
    /// Confidence intervals.
    pub bootstrap: BootstrapProfile,
}

/// One variant of an algorithm ([`Profile::variants`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// The algorithm it varies.
    pub algo: Algo,
    /// Overrides applied after `train.common` and `train.per_algo.ALGO` (the same dotted keys
    /// as `ocirl train --set`).
    pub set: Vec<Override>,
    /// What it tests, for the report.
    #[serde(default)]
    pub note: String,
}

/// Autopilot demonstrations on the training town.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectProfile {
    /// Episodes (tasks straight, one turn, navigation in turn).
    pub episodes: usize,
    /// First episode seed (episode `i` uses `seed + i`), in the training half of the seed
    /// space.
    pub seed: u64,
    /// CARLA-style steering noise on the applied action (the recorded action stays the
    /// expert's), so demonstrations include recoveries.
    pub noise: bool,
}

/// Training budgets and settings, as `key=value` overrides of the learners' `TrainConfig`
/// (the same dotted keys as `ocirl train --set`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainProfile {
    /// Applied to every run first.
    pub common: Vec<Override>,
    /// Applied after `common`, per algorithm name.
    pub per_algo: BTreeMap<String, Vec<Override>>,
}

/// Evaluation episodes and towns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalProfile {
    /// Named towns, each evaluated with `episodes` episodes (the paper: Town1 and Town2).
    pub towns: Vec<String>,
    /// Episodes per named town (the paper: 100).
    pub episodes: usize,
    /// Evaluation seed `S` (episode `i` resets with `2^63 | S << 32 | i`), at most 2^31 - 1.
    pub seed: u64,
    /// First generated town, `seed:generated_first`.
    pub generated_first: u64,
    /// Number of generated towns (0: none).
    pub generated_count: u64,
    /// Episodes per generated town.
    pub generated_episodes: usize,
    /// Length of the paper-style fixed-duration drive, s.
    pub duration_s: f64,
    /// A fixed-duration drive counts as a success only at this mean speed or more, km/h
    /// (default 10, the speed CoRL2017's time limit allows): a car that stands still never
    /// collides, and the sim's duration mode alone would count it a success.
    pub min_speed_kmh: f64,
    /// Navigation (route-mode) episodes per named town; generated towns use
    /// `generated_episodes`.
    pub navigation_episodes: usize,
    /// Also evaluate CoRL2017-style navigation (route mode) beside the fixed-duration drive.
    pub navigation: bool,
}

/// Fig. 7: A2CfDoC trained with several trust margins.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepProfile {
    /// Absolute margins in the env's reward units (the paper's 100, 300, 1000).
    pub absolute: Vec<f64>,
    /// Margins as a fraction of the Expert's return over the trust window: the paper's
    /// absolute values depend on CARLA's reward scale, a fraction does not.
    pub fraction: Vec<f64>,
    /// Training seeds of the sweep runs.
    pub seeds: Vec<u64>,
    /// `doc.trust.alpha` of the fraction runs. The Explorer's gradients are value-clipped at
    /// `alpha / beta`; the default 0.003 gives the fractions 0.01, 0.03, 0.1 the clips 0.3,
    /// 0.1, 0.03 that alpha = 30 gives the absolute 100, 300, 1000 (with alpha 30 a fraction
    /// would clip at 300-3000, that is not at all).
    pub fraction_alpha: f64,
}

/// The percentile bootstrap behind every 95% interval (see `stats`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BootstrapProfile {
    /// Resamples.
    pub resamples: usize,
    /// Seed of the resampling RNG (ChaCha8), so intervals repeat exactly.
    pub seed: u64,
}

/// Most episodes one collection or evaluation of a study may ask for.
const MAX_EPISODES: u64 = 1_000_000;
/// Most generated towns a study may evaluate on.
const MAX_TOWNS: u64 = 10_000;
/// Most training seeds per list.
const MAX_SEEDS: u64 = 1000;

impl Profile {
    /// The `quick` profile: the README's first command, sized to finish within 20 minutes on
    /// a 2-core CPU machine in release (what it costs is measured in the report).
    pub fn quick() -> Self {
        Self {
            name: "quick".into(),
            study: Study::Towns,
            env: Vec::new(),
            train_town: "town1".into(),
            algos: Algo::ALL.map(|a| a.name().to_string()).to_vec(),
            variants: BTreeMap::new(),
            seeds: vec![0, 1],
            jobs: 0,
            collect: CollectProfile {
                episodes: 30,
                seed: 100_000,
                noise: true,
            },
            train: TrainProfile {
                common: overrides(&[
                    "env_steps=20000",
                    "a2c.env_threads=1",
                    "log.eval_episodes=0",
                ]),
                per_algo: BTreeMap::from([
                    ("bc".to_string(), overrides(&["bc.updates=2000"])),
                    (
                        "a2cfd".to_string(),
                        overrides(&["fd.pretrain_updates=2000"]),
                    ),
                    (
                        "a2cfdoc".to_string(),
                        // 20k steps hold two of the paper's 10,000-step windows; 2,000-step
                        // windows give Fig. 7 ten trust checks per run.
                        overrides(&[
                            "fd.pretrain_updates=2000",
                            "doc.trust.window={ steps = 2000 }",
                        ]),
                    ),
                ]),
            },
            eval: EvalProfile {
                towns: vec!["town1".into(), "town2".into()],
                episodes: 100,
                seed: 7,
                generated_first: 5000,
                generated_count: 20,
                generated_episodes: 2,
                duration_s: 60.0,
                min_speed_kmh: 10.0,
                navigation_episodes: 30,
                navigation: true,
            },
            sweep: SweepProfile {
                absolute: vec![100.0, 300.0, 1000.0],
                fraction: vec![0.01, 0.03, 0.1],
                seeds: vec![0],
                fraction_alpha: 0.003,
            },
            bootstrap: BootstrapProfile {
                resamples: 2000,
                seed: 0,
            },
        }
    }

    /// The `full` profile: 5 training seeds, 200 demonstrations, the paper's 450k env steps,
    /// 100 episodes per named town and 10 per generated town, and an evaluation seed (11) that
    /// no development run looked at (the quick profile's 7 was used while building this).
    /// Pre-training is 20k updates (the paper: 150k): measured enough for the pre-trained
    /// network to drive the training town's evaluation episodes, and what lets five seeds and
    /// Fig. 7's sweep fit about an hour on two cores; the sweep runs one seed.
    pub fn full() -> Self {
        let mut p = Self::quick();
        p.name = "full".into();
        p.seeds = (0..5).collect();
        p.collect.episodes = 200;
        p.train.common = overrides(&[
            "env_steps=450000",
            "a2c.env_threads=1",
            "log.eval_episodes=6",
        ]);
        // 200 demonstrations are ~190k transitions: the replay keeps them all and as many
        // self-generated ones beside.
        let from_demos = |k: u64| {
            vec![
                Override::new("fd.pretrain_updates", k),
                Override::new("per.capacity", 400_000),
            ]
        };
        p.train.per_algo = BTreeMap::from([
            ("bc".to_string(), overrides(&["bc.updates=20000"])),
            ("a2c".to_string(), a2c_departures()),
            ("a2cfd".to_string(), from_demos(20_000)),
            ("a2cfdoc".to_string(), from_demos(20_000)),
        ]);
        p.eval.seed = 11;
        p.eval.generated_episodes = 10;
        p.eval.navigation_episodes = 100;
        p
    }

    /// The `full-literal` profile: `full` with A2C as the paper describes it (SB3's A2C on
    /// route-mode episodes, eq. 10's collision as an indicator, 450k env steps), without
    /// [`a2c_departures`]: the reading the "paper's literal reading" numbers of
    /// docs/departures.md come from.
    pub fn full_literal() -> Self {
        let mut p = Self::full();
        p.name = "full-literal".into();
        p.train.per_algo.remove("a2c");
        p
    }

    /// The `ablate` profile (issue 13's ablation): the full profile's budgets (450k env steps,
    /// 20k pre-training updates, 200 demonstrations) for A2C and A2CfDoC and one variant per
    /// candidate cause of their failures, each changing one thing, plus one that combines A2C's;
    /// two training seeds; 50 fixed-duration drives per town on a *development* evaluation seed
    /// (5), never the full profile's table seed (11). The pre-trained networks get their own
    /// row, so A2CfDoC's RL phase is measured against its start.
    pub fn ablate() -> Self {
        let mut p = Self::full_literal();
        p.name = "ablate".into();
        p.seeds = vec![0, 1];
        let duration = "env.episode.kind=duration";
        let crash = [
            "env.reward.carla.collision_unit=intensity",
            "env.reward.carla.intensity_scale=100",
        ];
        let horizon = ["a2c.gamma=0.995", "a2c.gae_lambda=0.95", "a2c.n_steps=16"];
        let variant = |algo: Algo, set: &[&str], note: &str| Variant {
            algo,
            set: overrides(set),
            note: note.into(),
        };
        let all: Vec<&str> = [duration].into_iter().chain(crash).chain(horizon).collect();
        p.variants = BTreeMap::from([
            (
                "a2c-duration".to_string(),
                variant(
                    Algo::A2c,
                    &[duration],
                    "trains on the test task: 60 s drives",
                ),
            ),
            (
                "a2c-crash".to_string(),
                variant(
                    Algo::A2c,
                    &crash,
                    "eq. 10's collision term as an impulse (1 unit per 100 N s), not an indicator",
                ),
            ),
            (
                "a2c-horizon".to_string(),
                variant(
                    Algo::A2c,
                    &horizon,
                    "a 10 s horizon and GAE: gamma 0.995, lambda 0.95, 16-step rollouts",
                ),
            ),
            (
                "a2c-entropy".to_string(),
                variant(
                    Algo::A2c,
                    &["a2c.loss.entropy_coef=0.01"],
                    "an entropy bonus of 0.01",
                ),
            ),
            (
                "a2c-all".to_string(),
                variant(Algo::A2c, &all, "duration + crash + horizon"),
            ),
            (
                "a2cfdoc-episodes".to_string(),
                variant(
                    Algo::A2cfdoc,
                    &["doc.trust.window={ episodes = 8 }"],
                    "R = the mean return of 8 episodes, not a 10,000-step sum",
                ),
            ),
            (
                "a2cfdoc-episodes-mean".to_string(),
                variant(
                    Algo::A2cfdoc,
                    &[
                        "doc.trust.window={ episodes = 8 }",
                        "doc.expert_stochastic=false",
                    ],
                    "the same, with the Expert driving its mean action",
                ),
            ),
            (
                "a2cfdoc-duration".to_string(),
                variant(
                    Algo::A2cfdoc,
                    &[duration],
                    "trains on the test task: 60 s drives",
                ),
            ),
        ]);
        p.algos = [
            "a2c",
            "a2c-duration",
            "a2c-crash",
            "a2c-horizon",
            "a2c-entropy",
            "a2c-all",
            "a2cfdoc",
            "a2cfdoc-episodes",
            "a2cfdoc-episodes-mean",
            "a2cfdoc-duration",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        p.eval.seed = 5;
        p.eval.episodes = 50;
        p.eval.generated_count = 0;
        p.eval.navigation = false;
        p.sweep.absolute = vec![];
        p.sweep.fraction = vec![];
        p.sweep.seeds = vec![];
        p
    }

    /// The `carracing-full` profile (`ocirl reproduce --study carracing --profile full`): the
    /// paper's CarRacing-v0 half on race tracks. Laps (`episode.kind = lap`) under eq. 9,
    /// the 32x32 bird's-eye raster through the paper's CNN; demonstrations are 16 autopilot
    /// laps with steering noise on the 8 training tracks `track:0..8` (the paper: a human
    /// driver); the paper's 200,000 env steps for A2C, A2CfD and A2CfDoC; 3 training seeds;
    /// Fig. 7's sweep (100, 300, 1000) on seed 0. Evaluated by one lap from a seeded start on
    /// each of 30 held-out tracks `track:2000..2030` and 30 laps of the training tracks, on
    /// an evaluation seed (11) that no development run looked at.
    ///
    /// Its departures from the paper, chosen on development tracks (`track:1000..`,
    /// evaluation seed 5; docs/results-carracing.md): eq. 9's terms are weighted by the speed up to
    /// 30 km/h (literal eq. 9 pays most for standing still on the centre line: A2C learned
    /// exactly that, 0.00 km/h on 20 development tracks), and pre-training is 3,000 updates
    /// (the paper: 60,000), which already completes 20 of 20 development laps and keeps the
    /// study within an hour on two cores.
    pub fn carracing_full() -> Self {
        let mut p = Self::quick();
        p.name = "carracing-full".into();
        p.study = Study::Carracing;
        p.env = carracing_env();
        p.train_town = "track:0..8".into();
        p.seeds = vec![0, 1, 2];
        p.collect.episodes = 16;
        let mut common = overrides(&[
            "env_steps=200000",
            "a2c.env_threads=1",
            "log.eval_episodes=0",
            // Each stored transition holds two 4x32x32 rasters (16 KiB each): 60k of them
            // (the demonstrations' 37k and the newest self-generated ones) are 2 GB, and a
            // checkpoint's copy as much again (100k: two A2CfDoC runs at once passed 24 GB).
            "per.capacity=60000",
        ]);
        common.extend(carracing_net());
        p.train.common = common;
        let pretrain = |k: u64| vec![Override::new("fd.pretrain_updates", k)];
        p.train.per_algo = BTreeMap::from([
            ("bc".to_string(), overrides(&["bc.updates=3000"])),
            ("a2cfd".to_string(), pretrain(3000)),
            ("a2cfdoc".to_string(), pretrain(3000)),
        ]);
        p.eval = EvalProfile {
            towns: vec!["track:0..8".into(), "track:2000..2030".into()],
            episodes: 30,
            seed: 11,
            generated_first: 0,
            generated_count: 0,
            generated_episodes: 1,
            duration_s: 60.0,
            min_speed_kmh: 0.0,
            navigation_episodes: 1,
            navigation: false,
        };
        p.sweep = SweepProfile {
            absolute: vec![100.0, 300.0, 1000.0],
            fraction: vec![],
            seeds: vec![0],
            fraction_alpha: 0.003,
        };
        p
    }

    /// The `carracing-quick` profile (`ocirl reproduce --study carracing`): `carracing-full`
    /// at a size that finishes in minutes (2 seeds, 20,000 env steps, 500 imitation updates,
    /// 2,000-step trust windows, 10 laps per evaluation), evaluated on development tracks
    /// (`track:1000..1010`) with the evaluation seed 7 of the towns' quick profile.
    pub fn carracing_quick() -> Self {
        let mut p = Self::carracing_full();
        p.name = "carracing-quick".into();
        p.seeds = vec![0, 1];
        p.collect.episodes = 8;
        p.train.common[0] = Override::new("env_steps", 20_000);
        p.train.per_algo = BTreeMap::from([
            ("bc".to_string(), overrides(&["bc.updates=500"])),
            ("a2cfd".to_string(), overrides(&["fd.pretrain_updates=500"])),
            (
                "a2cfdoc".to_string(),
                overrides(&[
                    "fd.pretrain_updates=500",
                    "doc.trust.window={ steps = 2000 }",
                ]),
            ),
        ]);
        // Development tracks: the quick study is a smoke run, and the table's held-out tracks
        // are looked at only by the full one.
        p.eval.towns = vec!["track:0..8".into(), "track:1000..1010".into()];
        p.eval.episodes = 10;
        p.eval.seed = 7;
        p
    }

    /// A built-in profile by name.
    pub fn named(name: &str) -> Result<Self> {
        Ok(name.parse::<ProfileKind>()?.profile())
    }

    /// The built-in profile `kind` of `study`: the CarRacing study's `quick` and `full` are
    /// `carracing-quick` and `carracing-full` (which also name themselves).
    pub fn of_study(study: Study, kind: ProfileKind) -> Result<Self> {
        let kind = match (study, kind) {
            (Study::Carracing, ProfileKind::Quick) => ProfileKind::CarracingQuick,
            (Study::Carracing, ProfileKind::Full) => ProfileKind::CarracingFull,
            (Study::Carracing, ProfileKind::CarracingQuick | ProfileKind::CarracingFull) => kind,
            (Study::Carracing, _) => format!("carracing-{kind}").parse()?,
            (Study::Towns, _) => kind,
        };
        let p = kind.profile();
        ensure!(
            p.study == study,
            "profile `{kind}` is a {} profile, not a {} one",
            p.study.name(),
            study.name()
        );
        Ok(p)
    }

    /// The profile as TOML (what `DIR/profile.toml` holds).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Profile serialises to TOML")
    }

    /// Overlays the keys of a TOML document (`file` names it in errors): tables merge key by
    /// key, every other value replaces the profile's. Unknown keys are errors.
    pub fn overlay_toml(&mut self, text: &str, file: &str) -> Result<()> {
        let patch: toml::Table =
            toml::from_str(text).with_context(|| format!("parsing the profile file {file}"))?;
        let mut root = toml::Value::try_from(&*self).context("serialising the profile")?;
        merge(&mut root, toml::Value::Table(patch));
        let next = Self::from_value(root).with_context(|| format!("applying {file}"))?;
        *self = next;
        Ok(())
    }

    /// Applies one `key=value` override with a dotted key (`eval.episodes=50`,
    /// `seeds=[0,1,2]`, `train.per_algo.bc=["bc.updates=500"]`), as `ocirl train --set` does
    /// ([`ocirl_agents::overrides::set_dotted`]): the value is read as TOML, or as a string
    /// when it does not parse as one, and replaces the key's value. `self` is unchanged on
    /// error.
    pub fn set(&mut self, key_eq_value: &str) -> Result<()> {
        let next = ocirl_agents::overrides::set_dotted(self, key_eq_value)
            .with_context(|| format!("`--set {key_eq_value}`"))?;
        next.validate()
            .with_context(|| format!("`--set {key_eq_value}`"))?;
        *self = next;
        Ok(())
    }

    fn from_value(v: toml::Value) -> Result<Self> {
        check_variant_algos(&v)?;
        let text = toml::to_string(&v).context("serialising the profile")?;
        let p: Self = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}", e.message()))?;
        p.validate()?;
        Ok(p)
    }

    /// Checks ranges and names; the error names the key.
    pub fn validate(&self) -> Result<()> {
        self.check_names()?;
        self.check_ranges()?;
        self.study_env()?;
        self.check_counts()
    }

    /// The algorithms, variants and seeds: known names, no repeats.
    fn check_names(&self) -> Result<()> {
        for a in &self.algos {
            ensure!(
                a.parse::<Algo>().is_ok() || self.variants.contains_key(a),
                "`algos`: unknown algorithm `{a}` (expected {}, or a name of `variants`)",
                algo_names()
            );
        }
        for name in self.variants.keys() {
            // The name becomes a run folder and a table row: plain characters, and not a name
            // the study gives its own runs.
            ensure!(
                !name.is_empty()
                    && name.len() <= 64
                    && name
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || "-_+.".contains(c))
                    && name.parse::<Algo>().is_err()
                    && !name.starts_with("sweep")
                    && !name.starts_with("pretrain")
                    && name != study::AUTOPILOT,
                "`variants.{name}`: a variant's name is 1-64 of a-z, 0-9, `-`, `_`, `+`, `.`, \
                 and not an algorithm's, `autopilot`, nor `sweep...` / `pretrain...`"
            );
        }
        for a in self.train.per_algo.keys() {
            ensure!(
                a.parse::<Algo>().is_ok(),
                "`train.per_algo.{a}`: unknown algorithm (expected {})",
                algo_names()
            );
        }
        ensure!(
            self.algos.is_empty() || !self.seeds.is_empty(),
            "`seeds` is empty but `algos` is not: every algorithm needs a training seed"
        );
        ensure!(
            has_unique(&self.seeds) && has_unique(&self.algos),
            "`seeds` and `algos` must not repeat an entry"
        );
        Ok(())
    }

    /// Seeds, evaluation, sweep and bootstrap settings within their ranges.
    fn check_ranges(&self) -> Result<()> {
        ensure!(
            self.seeds
                .iter()
                .chain(&self.sweep.seeds)
                .all(|&s| s < 1 << 31),
            "training seeds must be below 2^31"
        );
        ensure!(
            self.eval.seed <= ocirl_agents::eval::MAX_EVAL_SEED,
            "`eval.seed` must be at most {}",
            ocirl_agents::eval::MAX_EVAL_SEED
        );
        ensure!(
            self.eval.duration_s.is_finite() && self.eval.duration_s > 0.0,
            "`eval.duration_s` must be finite and > 0"
        );
        ensure!(
            self.eval.min_speed_kmh.is_finite() && self.eval.min_speed_kmh >= 0.0,
            "`eval.min_speed_kmh` must be finite and >= 0"
        );
        ensure!(
            (self.eval.episodes > 0 && self.eval.navigation_episodes > 0)
                || self.eval.towns.is_empty(),
            "`eval.episodes` and `eval.navigation_episodes` must be at least 1"
        );
        ensure!(
            self.eval.episodes > 0 || self.eval.towns.is_empty(),
            "`eval.episodes` must be at least 1"
        );
        ensure!(
            self.eval.generated_episodes > 0 || self.eval.generated_count == 0,
            "`eval.generated_episodes` must be at least 1"
        );
        ensure!(
            self.eval
                .generated_first
                .checked_add(self.eval.generated_count)
                .is_some(),
            "`eval.generated_first + eval.generated_count` overflows"
        );
        ensure!(
            self.sweep
                .absolute
                .iter()
                .chain(&self.sweep.fraction)
                .all(|b| b.is_finite() && *b > 0.0),
            "`sweep` margins must be finite and > 0"
        );
        ensure!(
            self.sweep.fraction_alpha.is_finite() && self.sweep.fraction_alpha > 0.0,
            "`sweep.fraction_alpha` must be finite and > 0"
        );
        ensure!(
            self.bootstrap.resamples >= 100,
            "`bootstrap.resamples` must be at least 100"
        );
        ensure!(!self.train_town.trim().is_empty(), "`train_town` is empty");
        Ok(())
    }

    /// Every count below its upper bound.
    fn check_counts(&self) -> Result<()> {
        // Counts have upper bounds too: a study plans every stage up front, so a count of
        // 10^19 (found by the fuzz test) asked for more memory than exists before any work.
        let counts = [
            (
                "collect.episodes",
                self.collect.episodes as u64,
                MAX_EPISODES,
            ),
            ("eval.episodes", self.eval.episodes as u64, MAX_EPISODES),
            (
                "eval.navigation_episodes",
                self.eval.navigation_episodes as u64,
                MAX_EPISODES,
            ),
            (
                "eval.generated_episodes",
                self.eval.generated_episodes as u64,
                MAX_EPISODES,
            ),
            ("eval.generated_count", self.eval.generated_count, MAX_TOWNS),
            (
                "bootstrap.resamples",
                self.bootstrap.resamples as u64,
                1_000_000,
            ),
            ("seeds (their number)", self.seeds.len() as u64, MAX_SEEDS),
            (
                "sweep.seeds (their number)",
                self.sweep.seeds.len() as u64,
                MAX_SEEDS,
            ),
            ("jobs", self.jobs as u64, 1024),
        ];
        for (key, value, max) in counts {
            ensure!(value <= max, "`{key}` = {value} is more than {max}");
        }
        Ok(())
    }

    /// Builds every training config the profile makes ([`study::training_runs`]): an
    /// override that names no key, or a value its key does not take, is an error naming the
    /// profile, the list and the override. [`Profile::validate`] checks the profile's own
    /// keys; this, after the last override of the profile is in (an override may need a
    /// later one, as a CNN trunk needs the raster the env gets).
    pub fn check_training(&self) -> Result<()> {
        study::training_runs(std::path::Path::new(""), self).map(drop)
    }

    /// The sim's default env with the study's `env` overrides applied, validated; the error
    /// names the override.
    pub fn study_env(&self) -> Result<ocirl_sim::EnvConfig> {
        let mut env = ocirl_sim::EnvConfig::default();
        for o in &self.env {
            env = ocirl_agents::overrides::set_dotted(&env, o.as_str())
                .with_context(|| format!("`env` override `{o}`"))?;
        }
        env.validate().context("`env`")?;
        Ok(env)
    }

    /// The algorithm a table row trains: the variant's algorithm, or the one `label` names.
    pub fn base_algo(&self, label: &str) -> Result<Algo> {
        match self.variants.get(label) {
            Some(v) => Ok(v.algo),
            None => Ok(label.parse()?),
        }
    }

    /// The generated towns' specs, `seed:N`.
    pub fn generated_towns(&self) -> Vec<String> {
        (0..self.eval.generated_count)
            .map(|i| format!("seed:{}", self.eval.generated_first + i))
            .collect()
    }

    /// The worker count: `jobs`, or the number of cores.
    pub fn workers(&self) -> usize {
        if self.jobs > 0 {
            self.jobs
        } else {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        }
    }
}

/// `variants.NAME.algo` names an algorithm: checked on the TOML, so that the error names the
/// key.
fn check_variant_algos(v: &toml::Value) -> Result<()> {
    let variants = v.get("variants").and_then(toml::Value::as_table);
    for (name, variant) in variants.into_iter().flatten() {
        if let Some(a) = variant.get("algo").and_then(toml::Value::as_str) {
            ensure!(
                a.parse::<Algo>().is_ok(),
                "`variants.{name}.algo`: unknown algorithm `{a}` (expected {})",
                algo_names()
            );
        }
    }
    Ok(())
}

fn has_unique<T: PartialEq>(v: &[T]) -> bool {
    v.iter().enumerate().all(|(i, a)| !v[..i].contains(a))
}

/// Recursive merge: tables key by key, anything else replaced.
fn merge(base: &mut toml::Value, patch: toml::Value) {
    match (base, patch) {
        (toml::Value::Table(b), toml::Value::Table(p)) => {
            for (k, v) in p {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_table() && v.is_table() => merge(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, p) => *b = p,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_are_valid_and_round_trip_through_toml() {
        for p in [
            Profile::quick(),
            Profile::full(),
            Profile::full_literal(),
            Profile::ablate(),
            Profile::carracing_quick(),
            Profile::carracing_full(),
        ] {
            p.validate().unwrap();
            let mut q = Profile::quick();
            q.overlay_toml(&p.to_toml(), "test").unwrap();
            assert_eq!(q, p);
        }
        assert_eq!(Profile::full().seeds.len(), 5);
        assert!(Profile::named("huge").is_err());
        // A towns profile's TOML has no `study` or `env` key: earlier folders' fingerprints
        // stay.
        let toml = Profile::full().to_toml();
        assert!(!toml.contains("study") && !toml.contains("\nenv"), "{toml}");
        assert!(
            Profile::carracing_full()
                .to_toml()
                .contains("study = \"carracing\"")
        );
    }

    #[test]
    fn the_carracing_study_names_its_profiles_and_its_env_drives_laps_on_the_raster() {
        let quick = Profile::of_study(Study::Carracing, ProfileKind::Quick).unwrap();
        assert_eq!(quick, Profile::carracing_quick());
        assert_eq!(
            Profile::of_study(Study::Carracing, ProfileKind::CarracingFull).unwrap(),
            Profile::carracing_full()
        );
        assert_eq!(
            Profile::of_study(Study::Towns, ProfileKind::Full).unwrap(),
            Profile::full()
        );
        let e = format!(
            "{:#}",
            Profile::of_study(Study::Towns, ProfileKind::CarracingFull).unwrap_err()
        );
        assert!(e.contains("carracing profile"), "{e}");
        assert!(Profile::of_study(Study::Carracing, ProfileKind::Ablate).is_err());
        let env = quick.study_env().unwrap();
        assert_eq!(env.episode.kind, ocirl_sim::EpisodeKind::Lap);
        assert_eq!(env.sensors.raster.as_ref().unwrap().size, 32);
        // The evaluation tracks are disjoint from the training tracks and from the development
        // tracks `track:1000..1100`.
        let full = Profile::carracing_full();
        let train = ocirl_towns::Town::expand_spec(&full.train_town).unwrap();
        for t in &full.eval.towns[1..] {
            for m in ocirl_towns::Town::expand_spec(t).unwrap() {
                assert!(!train.contains(&m), "{m}");
                let n: u64 = m.trim_start_matches("track:").parse().unwrap();
                assert!(!(1000..1100).contains(&n), "{m}");
            }
        }
        // A bad env override is refused, naming it.
        let mut p = Profile::carracing_quick();
        let e = format!("{:#}", p.set("env=[\"episode.kind=laps\"]").unwrap_err());
        assert!(e.contains("episode.kind=laps"), "{e}");
    }

    #[test]
    fn full_literal_is_full_without_the_a2c_departures() {
        let (full, literal) = (Profile::full(), Profile::full_literal());
        assert_eq!(full.train.per_algo["a2c"], a2c_departures());
        // As the profiles always wrote them (a profile's TOML, and so a folder's fingerprint,
        // keeps its text).
        let texts: Vec<String> = a2c_departures().iter().map(|o| o.to_string()).collect();
        assert_eq!(
            texts,
            [
                "env.episode.kind=duration",
                "env.reward.carla.collision_unit=intensity",
                "env.reward.carla.intensity_scale=100",
                "a2c.gamma=0.995",
                "a2c.gae_lambda=0.95",
                "a2c.n_steps=16",
                "a2c.lr_schedule=linear",
                "env_steps=4000000",
            ]
        );
        assert!(!literal.train.per_algo.contains_key("a2c"));
        let mut same = literal.clone();
        same.name = full.name.clone();
        same.train.per_algo = full.train.per_algo.clone();
        assert_eq!(same, full, "nothing else differs");
        // The ablation's `a2c` row stays the literal one.
        assert!(!Profile::ablate().train.per_algo.contains_key("a2c"));
        let mut c = ocirl_agents::train::TrainConfig::defaults(Algo::A2c);
        for kv in a2c_departures() {
            c.set(kv.as_str()).unwrap();
        }
        c.validate().unwrap();
    }

    /// The CarRacing study's settings read as the profiles always wrote them (a profile's
    /// TOML, and so a folder's fingerprint, keeps its text), and its net is the paper's CNN.
    #[test]
    fn the_carracing_settings_keep_their_text() {
        use ocirl_agents::nets::{ConvLayer, TrunkConfig};
        let mut c = ocirl_agents::train::TrainConfig::defaults(Algo::A2c);
        for o in carracing_net() {
            c.set(o.as_str()).unwrap();
        }
        let conv = |out_channels, kernel, stride| ConvLayer {
            out_channels,
            kernel,
            stride,
        };
        let cnn = TrunkConfig::Cnn {
            convs: vec![conv(16, 5, 2), conv(32, 3, 2)],
            hidden: vec![128],
        };
        assert_eq!(
            (c.net.trunk, c.net.actor_hidden, c.net.critic_hidden),
            (cnn, vec![128], vec![128])
        );
        let texts = |v: Vec<Override>| -> Vec<String> { v.iter().map(|o| o.to_string()).collect() };
        assert_eq!(
            texts(carracing_net()),
            [
                "net.actor_hidden=[128]",
                "net.critic_hidden=[128]",
                "net.trunk={ kind = \"cnn\", convs = [{ out_channels = 16, kernel = 5, stride = \
                 2 }, { out_channels = 32, kernel = 3, stride = 2 }], hidden = [128] }",
            ]
        );
        assert_eq!(
            texts(carracing_env()),
            [
                "episode.kind=lap",
                "reward.kind=car_racing",
                "reward.car_racing.speed_weight_kmh=30",
                "sensors.raster={ size = 32, resolution = 1.0 }",
            ]
        );
    }

    #[test]
    fn set_changes_one_key_and_rejects_unknown_ones() {
        let mut p = Profile::quick();
        p.set("eval.episodes=7").unwrap();
        p.set("seeds=[3, 4, 5]").unwrap();
        p.set("train_town=town2").unwrap();
        p.set("train.per_algo.bc=[\"bc.updates=5\"]").unwrap();
        assert_eq!(p.eval.episodes, 7);
        assert_eq!(p.seeds, vec![3, 4, 5]);
        assert_eq!(p.train_town, "town2");
        assert_eq!(p.train.per_algo["bc"], overrides(&["bc.updates=5"]));
        // Other keys kept.
        assert_eq!(p.eval.towns, Profile::quick().eval.towns);
        let before = p.clone();
        for bad in [
            "eval.episodez=3",
            "eval.episodes=many",
            "algos=[\"ppo\"]",
            "eval.duration_s=-1",
            "noequals",
            "a..b=1",
        ] {
            let err = p.set(bad).unwrap_err();
            assert!(format!("{err:#}").contains("--set") || format!("{err:#}").contains('`'));
            assert_eq!(p, before, "`{bad}` left the profile unchanged");
        }
    }

    /// An override's form is checked when it is read, what it sets when the profile is built.
    #[test]
    fn an_override_is_key_eq_value_and_keeps_its_text() {
        let o: Override = " a2c.gamma = 0.99".parse().unwrap();
        assert_eq!(o.to_string(), " a2c.gamma = 0.99");
        let lap: Override = "episode.kind=lap".parse().unwrap();
        assert_eq!(lap.under("env").as_str(), "env.episode.kind=lap");
        assert_eq!(
            Override::new("env.reward.scale", 100.0).as_str(),
            "env.reward.scale=100"
        );
        for bad in ["noequals", "=1", "a..b=1", ".a=1"] {
            assert!(bad.parse::<Override>().is_err(), "{bad}");
        }
        let mut p = Profile::quick();
        let e = format!("{:#}", p.set("train.common=[\"noequals\"]").unwrap_err());
        assert!(e.contains("noequals"), "{e}");
        p.set("train.common=[\"a2c.lrr=1\"]").unwrap();
        let e = format!("{:#}", p.check_training().unwrap_err());
        assert!(e.contains("a2c.lrr") && e.contains("`train.common`"), "{e}");
        for builtin in ProfileKind::ALL {
            builtin.profile().check_training().unwrap();
        }
    }

    #[test]
    fn overlay_merges_tables() {
        let mut p = Profile::quick();
        p.overlay_toml("[eval]\nepisodes = 3\n[bootstrap]\nseed = 9\n", "x.toml")
            .unwrap();
        assert_eq!(p.eval.episodes, 3);
        assert_eq!(p.eval.duration_s, 60.0);
        assert_eq!(p.bootstrap.seed, 9);
        let err = p.overlay_toml("[eval]\nbogus = 1\n", "x.toml").unwrap_err();
        assert!(format!("{err:#}").contains("x.toml"), "{err:#}");
    }

    use crate::mutate;

    /// 1,000 broken profile files (`--config`): an error or a profile whose plan can be made,
    /// never a panic or a hang.
    #[test]
    fn broken_profile_files_never_panic() {
        let mut cases = mutate::text_corpus(&Profile::quick().to_toml(), 51, 500);
        cases.extend(mutate::text_corpus(&Profile::full().to_toml(), 52, 500));
        mutate::never_panics(
            "profile",
            cases,
            std::time::Duration::from_secs(300),
            |text| {
                let mut p = Profile::quick();
                if p.overlay_toml(text, "broken.toml").is_ok() {
                    let dir = std::path::Path::new("/nonexistent/ocirl-fuzz");
                    let _ = crate::reproduce::study::stages(dir, &p);
                }
            },
        );
    }

    #[test]
    fn generated_towns_are_disjoint_from_the_autopilot_tuning_and_bar_seeds() {
        let p = Profile::quick();
        let towns = p.generated_towns();
        assert_eq!(towns.len(), 20);
        assert_eq!(towns[0], "seed:5000");
        for t in &towns {
            let n: u64 = t.trim_start_matches("seed:").parse().unwrap();
            assert!(!(1000..1006).contains(&n) && !(2000..2020).contains(&n));
        }
    }
}
