//! The building blocks fit together: an A2CfD-style pre-training loop on synthetic
//! demonstrations (PER holding only demonstrations, one-step TD targets, the A2C loss plus the
//! imitation term, Expert gradient value clipping, priority updates) lowers the imitation loss
//! and the TD error. No simulator: the "expert" is a fixed linear map of the observation.

use ocirl_agents::losses::{
    A2cLossConfig, A2cfdTerms, ImitationConfig, a2c_loss, expert_gradient_clip, margin_imitation,
    nll_imitation,
};
use ocirl_agents::nets::{ActionGrid, ActorCritic, NetConfig, ObsShape};
use ocirl_agents::per::{PerConfig, PrioritizedReplay};
use ocirl_agents::returns::td_targets;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Tensor};

const DIM: usize = 6;

/// libtorch's generator is process-global: one seeded run at a time.
static TORCH_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[derive(Clone)]
struct Transition {
    obs: [f32; DIM],
    action: [f32; 2],
    reward: f32,
    next_obs: [f32; DIM],
    terminated: bool,
    expert_return: f32,
}

fn expert(obs: &[f32; DIM]) -> [f32; 2] {
    [
        (0.8 * obs[0] - 0.5 * obs[1]).clamp(-1.0, 1.0),
        (0.6 * obs[2] + 0.3).clamp(-1.0, 1.0),
    ]
}

fn demos(n: usize, rng: &mut ChaCha8Rng) -> Vec<Transition> {
    (0..n)
        .map(|k| {
            let obs: [f32; DIM] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            let next_obs: [f32; DIM] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            Transition {
                obs,
                action: expert(&obs),
                reward: 1.0 - obs[0].abs(),
                next_obs,
                terminated: k % 50 == 49,
                expert_return: 10.0,
            }
        })
        .collect()
}

fn rows<const N: usize>(batch: &[&Transition], f: impl Fn(&Transition) -> [f32; N]) -> Tensor {
    let flat: Vec<f32> = batch.iter().flat_map(|t| f(t)).collect();
    Tensor::from_slice(&flat).reshape([batch.len() as i64, N as i64])
}

/// Runs `updates` pre-training steps and returns (imitation loss, mean |TD|) of the first and
/// last update. With `gamma = 0` the TD target is the reward, a fixed regression target, so the
/// TD error must fall; with `gamma > 0` it chases a moving bootstrap and need not.
fn pretrain(discrete: bool, updates: usize, gamma: f32) -> [(f64, f64); 2] {
    let _lock = TORCH_RNG.lock().unwrap_or_else(|e| e.into_inner());
    tch::manual_seed(0);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let grid = ActionGrid::default();
    let config = NetConfig {
        dropout: 0.0,
        action_grid: discrete.then(|| grid.clone()),
        ..NetConfig::mlp(32)
    };
    let vs = nn::VarStore::new(Device::Cpu);
    let net = ActorCritic::new(&vs.root(), ObsShape::Vector { dim: DIM as i64 }, &config).unwrap();
    let mut opt = nn::Adam::default().build(&vs, 3e-3).unwrap();
    let per_config = PerConfig {
        capacity: 512,
        ..PerConfig::default()
    };
    let mut per = PrioritizedReplay::new(per_config.clone()).unwrap();
    for t in demos(400, &mut rng) {
        per.push_demo(t).unwrap();
    }
    let clip = expert_gradient_clip(300.0, 300.0);
    let mut first_last = [(0.0, 0.0); 2];
    for step in 0..updates {
        let sample = per
            .sample(64, per_config.beta_at(step as u64), &mut rng)
            .unwrap();
        let batch: Vec<&Transition> = sample
            .indices
            .iter()
            .map(|&i| per.get(i).unwrap())
            .collect();
        let obs = rows(&batch, |t| t.obs);
        let next_obs = rows(&batch, |t| t.next_obs);
        let actions = rows(&batch, |t| t.action);
        let next_values: Vec<f32> =
            tch::no_grad(|| Vec::try_from(&net.value(&next_obs, false).unwrap()).unwrap());
        let rewards: Vec<f32> = batch.iter().map(|t| t.reward).collect();
        let terminated: Vec<bool> = batch.iter().map(|t| t.terminated).collect();
        let targets =
            Tensor::from_slice(&td_targets(&rewards, &next_values, &terminated, gamma).unwrap());
        let eval = net.evaluate_actions(&obs, &actions, true).unwrap();
        let advantages = &targets - eval.value.detach();
        let weights = Tensor::from_slice(&sample.weights);
        let a2c = a2c_loss(
            &eval.log_prob,
            &eval.entropy,
            &eval.value,
            &targets,
            &advantages,
            Some(&weights),
            &A2cLossConfig::default(),
        )
        .unwrap();
        let is_demo = Tensor::from_slice(&sample.is_demo);
        let imitation = if discrete {
            let idx: Vec<i64> = batch
                .iter()
                .map(|t| grid.nearest(t.action) as i64)
                .collect();
            let logits = eval.logits.as_ref().unwrap();
            margin_imitation(
                logits,
                &Tensor::from_slice(&idx),
                &is_demo,
                Some(&weights),
                &ImitationConfig::default(),
            )
            .unwrap()
        } else {
            let r_e =
                Tensor::from_slice(&batch.iter().map(|t| t.expert_return).collect::<Vec<_>>());
            nll_imitation(
                &eval.log_prob,
                &is_demo,
                Some((&r_e, &eval.value)),
                Some(&weights),
                &ImitationConfig {
                    q_filter: true,
                    ..ImitationConfig::default()
                },
            )
            .unwrap()
        };
        let terms = A2cfdTerms::new(a2c, imitation);
        opt.backward_step_clip(&terms.total, clip);
        let td: Vec<f32> = Vec::try_from(&terms.a2c.td_error).unwrap();
        per.update_priorities(&sample.indices, &td).unwrap();
        let mean_td = td.iter().map(|x| x.abs() as f64).sum::<f64>() / td.len() as f64;
        let record = (terms.imitation.loss.double_value(&[]), mean_td);
        if step == 0 {
            first_last[0] = record;
        }
        first_last[1] = record;
    }
    assert!(per.check_invariants());
    first_last
}

#[test]
fn continuous_pretraining_lowers_imitation_and_td_error() {
    let [first, last] = pretrain(false, 200, 0.0);
    assert!(last.0 < first.0 - 0.5, "imitation {first:?} -> {last:?}");
    assert!(last.1 < 0.5 * first.1, "td {first:?} -> {last:?}");
    // Bootstrapped targets: everything stays finite.
    let [_, last] = pretrain(false, 50, 0.99);
    assert!(last.0.is_finite() && last.1.is_finite(), "{last:?}");
}

#[test]
fn discrete_margin_pretraining_lowers_the_margin_loss() {
    let [first, last] = pretrain(true, 300, 0.0);
    assert!(last.0 < 0.5 * first.0, "margin {first:?} -> {last:?}");
}

#[test]
fn pretraining_is_deterministic_for_a_seed() {
    for discrete in [false, true] {
        assert_eq!(pretrain(discrete, 20, 0.99), pretrain(discrete, 20, 0.99));
    }
}
