//! One seed fixes the network: `tch::manual_seed(seed)` before construction gives the same
//! weights and outputs, in evaluation and (dropout included) training mode, and another seed
//! does not. libtorch's generator is process-global, so these tests hold a lock and live in their
//! own test binary, away from unit tests that draw random numbers in parallel.

use std::sync::Mutex;

use ocirl_agents::nets::{ActorCritic, ConvLayer, NetConfig, ObsShape, TrunkConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor, nn};

static TORCH_RNG: Mutex<()> = Mutex::new(());

const OBS: ObsShape = ObsShape::Raster {
    channels: 3,
    height: 12,
    width: 12,
    extra: 2,
};

fn config() -> NetConfig {
    NetConfig {
        trunk: TrunkConfig::Cnn {
            convs: vec![ConvLayer {
                out_channels: 4,
                kernel: 4,
                stride: 2,
            }],
            hidden: vec![16],
        },
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        dropout: 0.5,
        ..NetConfig::default()
    }
}

/// Builds a network from `seed` and returns (value and mean in eval mode, value in train mode,
/// a sampled action) on a fixed input.
fn run(seed: i64) -> Vec<Tensor> {
    tch::manual_seed(seed);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = ActorCritic::new(&vs.root(), OBS, &config()).unwrap();
    let obs = Tensor::linspace(-1.0, 1.0, 4 * OBS.flat_dim(), (Kind::Float, Device::Cpu))
        .reshape([4, OBS.flat_dim()]);
    let eval = net.forward_t(&obs, false).unwrap();
    let train = net.forward_t(&obs, true).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed as u64);
    let act = net.act(&obs, false, &mut rng).unwrap();
    vec![eval.value, eval.dist.mean, train.value, act.action]
}

#[test]
fn same_seed_same_outputs_other_seed_different() {
    let _lock = TORCH_RNG.lock().unwrap();
    let a = run(7);
    let b = run(7);
    let c = run(8);
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(x.equal(y), "output {i} differs for the same seed");
    }
    for (i, (x, y)) in a.iter().zip(&c).enumerate() {
        assert!(!x.equal(y), "output {i} is equal for different seeds");
    }
}

#[test]
fn eval_mode_is_repeatable_train_mode_draws_dropout() {
    let _lock = TORCH_RNG.lock().unwrap();
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = ActorCritic::new(&vs.root(), OBS, &config()).unwrap();
    let obs = Tensor::randn([4, OBS.flat_dim()], (Kind::Float, Device::Cpu));
    let e1 = net.forward_t(&obs, false).unwrap().value;
    let e2 = net.forward_t(&obs, false).unwrap().value;
    assert!(e1.equal(&e2));
    let t1 = net.forward_t(&obs, true).unwrap().value;
    let t2 = net.forward_t(&obs, true).unwrap().value;
    assert!(
        !t1.equal(&t2),
        "dropout 0.5 should give different training outputs"
    );
}
