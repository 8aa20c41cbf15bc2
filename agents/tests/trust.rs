//! The Expert's trust region (eq. 1), its options, Expert gradient clipping (eq. 2, the
//! optimiser's value clip) and the Expert <- Explorer weight copy, on scripted rewards and real
//! tch stores.

use ocirl_agents::losses::expert_gradient_clip;
use ocirl_agents::nets::{ActorCritic, NetConfig, ObsShape, copy_weights};
use ocirl_agents::train::optim::{OptimKind, Optimizer};
use ocirl_agents::trust::{
    BetaScale, TrustCheck, TrustCheckKind, TrustConfig, TrustDecision, TrustError, TrustRegion,
    TrustWindow,
};
use tch::{Device, Kind, Tensor, nn};

fn steps_config(kind: TrustCheckKind, tau: u64, beta: f64) -> TrustConfig {
    TrustConfig {
        beta,
        kind,
        window: TrustWindow::Steps(tau),
        ..TrustConfig::default()
    }
}

/// Feeds one window of per-step rewards (same length on both sides, no episode ends) and
/// returns the decision at its last step, asserting `Continue` before it.
fn window(region: &mut TrustRegion, explorer: &[f64], expert: &[f64]) -> TrustDecision {
    assert_eq!(explorer.len(), expert.len());
    let last = explorer.len() - 1;
    for (i, (&a, &b)) in explorer.iter().zip(expert).enumerate() {
        let decision = region.record(a, b, false, false);
        if i < last {
            assert_eq!(decision, TrustDecision::Continue, "step {i} of the window");
        } else {
            return decision;
        }
    }
    unreachable!()
}

fn accepted(decision: &TrustDecision) -> bool {
    match decision {
        TrustDecision::Accept(c) => {
            assert!(c.accepted);
            true
        }
        TrustDecision::Reject { check, .. } => {
            assert!(!check.accepted);
            false
        }
        TrustDecision::Continue => panic!("the window did not end"),
    }
}

fn check(decision: &TrustDecision) -> TrustCheck {
    *decision.check().expect("the window ended")
}

#[test]
fn defaults_are_the_papers_literal_reading() {
    let c = TrustConfig::default();
    assert_eq!(c.beta, 300.0);
    assert_eq!(c.kind, TrustCheckKind::TwoSided);
    assert_eq!(c.window, TrustWindow::Steps(10_000));
    assert_eq!(c.scale, BetaScale::Absolute);
    assert!(!c.rollback_on_reject);
    assert_eq!(c.clip_value(), expert_gradient_clip(c.alpha, 300.0));
    let region = TrustRegion::new(c).unwrap();
    assert_eq!(region.config().clip_value(), 30.0 / 300.0);
}

#[test]
fn config_toml_defaults_round_trip_and_unknown_keys() {
    let empty: TrustConfig = toml::from_str("").unwrap();
    assert_eq!(empty, TrustConfig::default());
    let text = r#"
        beta = 0.05
        kind = "one_sided"
        window = { episodes = 3 }
        scale = "fraction_of_expert"
        rollback_on_reject = true
        alpha = 0.005
    "#;
    let c: TrustConfig = toml::from_str(text).unwrap();
    assert_eq!(
        c,
        TrustConfig {
            beta: 0.05,
            kind: TrustCheckKind::OneSided,
            window: TrustWindow::Episodes(3),
            scale: BetaScale::FractionOfExpert,
            rollback_on_reject: true,
            alpha: 0.005,
        }
    );
    c.validate().unwrap();
    let back: TrustConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);
    let err = toml::from_str::<TrustConfig>("betta = 3.0").unwrap_err();
    assert!(err.to_string().contains("betta"), "{err}");
    let err = toml::from_str::<TrustConfig>("kind = \"both\"").unwrap_err();
    assert!(err.to_string().contains("both"), "{err}");
}

#[test]
fn options_display_as_their_toml_names() {
    assert_eq!(TrustCheckKind::TwoSided.to_string(), "two_sided");
    assert_eq!(TrustCheckKind::OneSided.to_string(), "one_sided");
    assert_eq!(BetaScale::Absolute.to_string(), "absolute");
    assert_eq!(
        BetaScale::FractionOfExpert.to_string(),
        "fraction_of_expert"
    );
    assert_eq!(TrustWindow::Steps(10_000).to_string(), "steps:10000");
    assert_eq!(TrustWindow::Episodes(4).to_string(), "episodes:4");
}

#[test]
fn bad_configs_are_typed_errors() {
    let with = |f: &dyn Fn(&mut TrustConfig)| {
        let mut c = TrustConfig::default();
        f(&mut c);
        TrustRegion::new(c).unwrap_err()
    };
    for beta in [0.0, -300.0, f64::NAN, f64::INFINITY] {
        assert!(
            matches!(with(&|c| c.beta = beta), TrustError::Beta { .. }),
            "{beta}"
        );
    }
    for alpha in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(
            matches!(with(&|c| c.alpha = alpha), TrustError::Alpha { .. }),
            "{alpha}"
        );
    }
    for window in [TrustWindow::Steps(0), TrustWindow::Episodes(0)] {
        assert_eq!(
            with(&|c| c.window = window),
            TrustError::EmptyWindow { window }
        );
    }
    // The default beta = 300 left in place when switching to the fraction scale.
    let err = with(&|c| c.scale = BetaScale::FractionOfExpert);
    assert_eq!(err, TrustError::Fraction { beta: 300.0 });
    assert!(err.to_string().contains("absolute"), "{err}");
}

#[test]
fn two_sided_is_the_literal_eq_1() {
    let mut region = TrustRegion::new(steps_config(TrustCheckKind::TwoSided, 4, 10.0)).unwrap();
    // |100 - 95| = 5 < 10: accept.
    let d = window(&mut region, &[25.0; 4], &[20.0, 25.0, 25.0, 25.0]);
    assert!(accepted(&d));
    assert_eq!(
        check(&d),
        TrustCheck {
            step: 4,
            r_explorer: 100.0,
            r_expert: 95.0,
            threshold: 10.0,
            accepted: true
        }
    );
    // Much better Explorer: |120 - 100| = 20 >= 10: the literal reading rejects.
    let d = window(&mut region, &[30.0; 4], &[25.0; 4]);
    assert!(!accepted(&d));
    assert_eq!(check(&d).step, 8);
    assert_eq!((check(&d).r_explorer, check(&d).r_expert), (120.0, 100.0));
    // Worse Explorer: rejected.
    let d = window(&mut region, &[20.0; 4], &[25.0; 4]);
    assert!(!accepted(&d));
    // The margin is strict: |110 - 100| = 10 is not < 10.
    let d = window(&mut region, &[27.5; 4], &[25.0; 4]);
    assert!(!accepted(&d));
    // Sums restart each window: the same rewards as the first window accept again.
    let d = window(&mut region, &[25.0; 4], &[20.0, 25.0, 25.0, 25.0]);
    assert!(accepted(&d));
    assert_eq!(
        (region.accepted(), region.rejected(), region.steps()),
        (2, 3, 20)
    );
}

#[test]
fn one_sided_rejects_only_drops() {
    let mut region = TrustRegion::new(steps_config(TrustCheckKind::OneSided, 4, 10.0)).unwrap();
    // Much better Explorer: accepted (two-sided rejected it).
    assert!(accepted(&window(&mut region, &[30.0; 4], &[25.0; 4])));
    // Slightly worse: 95 > 100 - 10, accepted.
    assert!(accepted(&window(&mut region, &[23.75; 4], &[25.0; 4])));
    // Drop of exactly beta: 90 > 90 is false, rejected.
    assert!(!accepted(&window(&mut region, &[22.5; 4], &[25.0; 4])));
    // Large drop: rejected.
    assert!(!accepted(&window(&mut region, &[0.0; 4], &[25.0; 4])));
}

#[test]
fn fraction_scale_multiplies_beta_by_the_experts_return() {
    let config = TrustConfig {
        beta: 0.1,
        scale: BetaScale::FractionOfExpert,
        window: TrustWindow::Steps(2),
        ..TrustConfig::default()
    };
    let mut region = TrustRegion::new(config.clone()).unwrap();
    // R_Expert = 1000: threshold 100.
    let d = window(&mut region, &[475.0, 475.0], &[500.0, 500.0]);
    assert!(accepted(&d));
    assert_eq!(check(&d).threshold, 100.0);
    assert!(!accepted(&window(
        &mut region,
        &[425.0, 425.0],
        &[500.0, 500.0]
    )));
    // Negative R_Expert = -1000: threshold |R_Expert| * beta = 100.
    let d = window(&mut region, &[-475.0, -475.0], &[-500.0, -500.0]);
    assert!(accepted(&d));
    assert_eq!(check(&d).threshold, 100.0);
    // Scale free: the same relative gap decides the same at 1000x the reward scale.
    let d = window(&mut region, &[475e3, 475e3], &[500e3, 500e3]);
    assert!(accepted(&d));
    assert_eq!(check(&d).threshold, 1e5);
    // R_Expert = 0: threshold 0, two-sided never accepts, even an identical Explorer.
    assert!(!accepted(&window(&mut region, &[0.0, 0.0], &[0.0, 0.0])));
    let one_sided = TrustConfig {
        kind: TrustCheckKind::OneSided,
        ..config
    };
    let mut region = TrustRegion::new(one_sided).unwrap();
    assert!(accepted(&window(&mut region, &[0.5, 0.0], &[0.0, 0.0])));
    assert!(!accepted(&window(&mut region, &[0.0, 0.0], &[0.0, 0.0])));
}

#[test]
fn episode_window_pairs_whole_episodes() {
    let config = TrustConfig {
        beta: 5.0,
        window: TrustWindow::Episodes(2),
        ..TrustConfig::default()
    };
    let mut region = TrustRegion::new(config).unwrap();
    // Explorer: episodes of 2, 1 and 3 steps, returns 10, 20, 30 (the third spans the windows).
    // Expert: episodes of 3 and 2 steps, returns 12, 22, then one more.
    let script: [(f64, bool, f64, bool); 6] = [
        (4.0, false, 4.0, false),
        (6.0, true, 4.0, false), // explorer ep 1 = 10
        (20.0, true, 4.0, true), // explorer ep 2 = 20, expert ep 1 = 12
        (10.0, false, 11.0, false),
        (10.0, false, 11.0, true), // expert ep 2 = 22: both have 2 -> window ends here
        (10.0, true, 7.0, false),  // explorer ep 3 = 30
    ];
    let mut decisions = Vec::new();
    for &(a, ad, b, bd) in &script {
        decisions.push(region.record(a, b, ad, bd));
    }
    for (i, d) in decisions.iter().enumerate() {
        if i != 4 {
            assert_eq!(*d, TrustDecision::Continue, "step {i}");
        }
    }
    // Means: explorer (10 + 20) / 2 = 15, expert (12 + 22) / 2 = 17; |15 - 17| < 5.
    assert_eq!(
        check(&decisions[4]),
        TrustCheck {
            step: 5,
            r_explorer: 15.0,
            r_expert: 17.0,
            threshold: 5.0,
            accepted: true
        }
    );
    // Second window: explorer's ep 3 (30, already complete) + ep 4; expert ep 3 (7 so far)
    // + ep 4. Explorer ep 4 = 40, expert ep 3 = 7 + 13 = 20, expert ep 4 = 10:
    // means 35 vs 15: rejected.
    assert_eq!(
        region.record(40.0, 13.0, true, true),
        TrustDecision::Continue
    );
    let d = region.record(0.0, 10.0, false, true);
    assert_eq!(
        check(&d),
        TrustCheck {
            step: 8,
            r_explorer: 35.0,
            r_expert: 15.0,
            threshold: 5.0,
            accepted: false
        }
    );
}

#[test]
fn rollback_flag_is_reported_on_rejections_only() {
    let mut off = TrustRegion::new(steps_config(TrustCheckKind::TwoSided, 1, 1.0)).unwrap();
    let mut on = TrustRegion::new(TrustConfig {
        rollback_on_reject: true,
        ..steps_config(TrustCheckKind::TwoSided, 1, 1.0)
    })
    .unwrap();
    assert!(matches!(
        off.record(0.0, 10.0, false, false),
        TrustDecision::Reject {
            rollback: false,
            ..
        }
    ));
    assert!(matches!(
        on.record(0.0, 10.0, false, false),
        TrustDecision::Reject { rollback: true, .. }
    ));
    assert!(matches!(
        on.record(10.0, 10.0, false, false),
        TrustDecision::Accept(_)
    ));
}

#[test]
fn non_finite_rewards_are_rejected() {
    for kind in [TrustCheckKind::TwoSided, TrustCheckKind::OneSided] {
        // A huge margin that would accept anything finite.
        let mut region = TrustRegion::new(steps_config(kind, 3, 1e12)).unwrap();
        for (explorer, expert) in [
            ([1.0, f64::NAN, 1.0], [1.0; 3]),
            ([1.0; 3], [1.0, 1.0, f64::NAN]),
            ([1.0, f64::INFINITY, 1.0], [1.0; 3]),
            ([1.0; 3], [f64::NEG_INFINITY, 1.0, 1.0]),
            ([f64::MAX, f64::MAX, 0.0], [1.0; 3]), // the sum overflows
        ] {
            let d = window(&mut region, &explorer, &expert);
            assert!(!accepted(&d), "{kind}: {explorer:?} vs {expert:?}");
            let c = check(&d);
            assert!(c.r_explorer.is_nan() || c.r_expert.is_nan(), "{c:?}");
        }
        // The next window is clean again.
        assert!(
            accepted(&window(&mut region, &[1.0; 3], &[1.0; 3])),
            "{kind}"
        );
    }
    // In an episode window the broken episode spoils its window only.
    let mut region = TrustRegion::new(TrustConfig {
        window: TrustWindow::Episodes(1),
        ..TrustConfig::default()
    })
    .unwrap();
    assert!(!accepted(&region.record(f64::NAN, 1.0, true, true)));
    assert!(accepted(&region.record(1.0, 1.0, true, true)));
}

#[test]
fn state_round_trips_mid_window_with_the_same_decisions() {
    let configs = [
        steps_config(TrustCheckKind::TwoSided, 5, 3.0),
        TrustConfig {
            window: TrustWindow::Episodes(2),
            beta: 3.0,
            ..TrustConfig::default()
        },
    ];
    for config in configs {
        let script: Vec<(f64, f64, bool, bool)> = (0..40)
            .map(|i| {
                let a = if i == 7 { f64::NAN } else { (i % 7) as f64 };
                (a, (i % 5) as f64, i % 3 == 2, i % 4 == 3)
            })
            .collect();
        let mut straight = TrustRegion::new(config.clone()).unwrap();
        let expected: Vec<TrustDecision> = script
            .iter()
            .map(|&(a, b, ad, bd)| straight.record(a, b, ad, bd))
            .collect();
        assert!(expected.iter().any(|d| d.check().is_some()));
        for cut in [1, 8, 13, 26] {
            let mut region = TrustRegion::new(config.clone()).unwrap();
            let mut got: Vec<TrustDecision> = script[..cut]
                .iter()
                .map(|&(a, b, ad, bd)| region.record(a, b, ad, bd))
                .collect();
            let json = serde_json::to_string(&region).unwrap();
            let mut resumed: TrustRegion = serde_json::from_str(&json).unwrap();
            assert_eq!(resumed, region);
            got.extend(
                script[cut..]
                    .iter()
                    .map(|&(a, b, ad, bd)| resumed.record(a, b, ad, bd)),
            );
            // NaN != NaN: compare the debug text.
            assert_eq!(format!("{got:?}"), format!("{expected:?}"), "cut at {cut}");
        }
    }
}

#[test]
fn deserialising_checks_the_config_and_the_window() {
    let region = TrustRegion::new(steps_config(TrustCheckKind::TwoSided, 5, 3.0)).unwrap();
    let json = serde_json::to_string(&region).unwrap();
    let bad_beta = json.replace("\"beta\":3.0", "\"beta\":-3.0");
    assert_ne!(bad_beta, json);
    let err = serde_json::from_str::<TrustRegion>(&bad_beta).unwrap_err();
    assert!(err.to_string().contains("beta"), "{err}");
    let bad_tau = json.replace("\"tau\":5", "\"tau\":6");
    assert_ne!(bad_tau, json);
    assert!(serde_json::from_str::<TrustRegion>(&bad_tau).is_err());
}

fn net(dim: i64) -> (nn::VarStore, ActorCritic) {
    let vs = nn::VarStore::new(Device::Cpu);
    let net = ActorCritic::new(&vs.root(), ObsShape::Vector { dim }, &NetConfig::mlp(16)).unwrap();
    (vs, net)
}

fn values(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.to_kind(Kind::Float).flatten(0, -1)).unwrap()
}

/// The Explorer's optimiser (A2C's RMSprop) over `vs`.
fn rmsprop(vs: &nn::VarStore) -> Optimizer {
    let kind = OptimKind::RmsProp {
        alpha: 0.99,
        eps: 1e-5,
    };
    Optimizer::new(vs, kind, 7e-4)
}

#[test]
fn gradient_values_are_clipped_at_alpha_over_beta() {
    let region = TrustRegion::new(TrustConfig::default()).unwrap();
    let eps = region.config().clip_value();
    assert_eq!(eps, 0.1);
    let (vs, net) = net(6);
    let mut opt = rmsprop(&vs);
    let obs = Tensor::randn([8, 6], (Kind::Float, Device::Cpu)) * 3.0;
    let out = net.forward_t(&obs, true).unwrap();
    // A loss large enough that many gradient components exceed eps, small enough that some
    // do not.
    let loss = (out.value.square().sum(Kind::Float) + out.dist.mean.sum(Kind::Float)) * 5.0;
    opt.zero_grad();
    loss.backward();
    let vars = vs.variables();
    let before: Vec<(String, Vec<f32>)> = vars
        .iter()
        .filter(|(_, v)| v.requires_grad() && v.grad().defined())
        .map(|(n, v)| (n.clone(), values(&v.grad())))
        .collect();
    assert!(!before.is_empty());
    let fraction = opt.clip_grad_value(eps);
    let (mut clipped, mut kept) = (0, 0);
    for (name, old) in &before {
        let new = values(&vars[name].grad());
        for (o, n) in old.iter().zip(&new) {
            // The clip bounds a float gradient at eps rounded to f32, as libtorch's clamp.
            let bound = eps as f32;
            assert!(n.abs() <= bound, "{name}: {n} > {eps}");
            if o.abs() <= bound {
                assert_eq!(o.to_bits(), n.to_bits(), "{name}: {o} changed to {n}");
                kept += 1;
            } else {
                assert_eq!(*n, bound.copysign(*o), "{name}: {o} clipped to {n}");
                clipped += 1;
            }
        }
    }
    assert!(clipped > 0 && kept > 0, "clipped {clipped}, kept {kept}");
    assert_eq!(fraction, clipped as f64 / (clipped + kept) as f64);
    // A clip that is not a finite positive number is refused with the config.
    for (alpha, beta) in [(1e300, 1e-300), (1e-300, 1e300)] {
        let c = TrustConfig {
            alpha,
            beta,
            ..TrustConfig::default()
        };
        assert!(matches!(
            TrustRegion::new(c),
            Err(TrustError::ClipValue { .. })
        ));
    }
}

#[test]
fn clipping_leaves_zero_gradients_alone() {
    let (vs, _net) = net(4);
    let mut opt = rmsprop(&vs);
    opt.zero_grad();
    assert_eq!(opt.clip_grad_value(0.5), 0.0);
    for v in vs.trainable_variables() {
        assert!(values(&v.grad()).iter().all(|&g| g.to_bits() == 0));
    }
}

#[test]
fn copy_weights_makes_the_expert_bitwise_equal_to_the_explorer() {
    let (mut expert, expert_net) = net(6);
    let (explorer, explorer_net) = net(6);
    // Move the Explorer's batch-norm statistics off their initial values too.
    let obs = Tensor::randn([16, 6], (Kind::Float, Device::Cpu));
    let _ = explorer_net.forward_t(&obs, true).unwrap();
    let differs = |a: &nn::VarStore, b: &nn::VarStore| {
        let (a, b) = (a.variables(), b.variables());
        a.iter()
            .filter(|(n, t)| values(t) != values(&b[*n]))
            .count()
    };
    assert!(differs(&expert, &explorer) > 0);
    copy_weights(&mut expert, &explorer).unwrap();
    let (e, x) = (expert.variables(), explorer.variables());
    assert_eq!(e.len(), x.len());
    for (name, t) in &e {
        let bits = |t: &Tensor| values(t).iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
        assert_eq!(bits(t), bits(&x[name]), "{name}");
    }
    let a = expert_net.forward_t(&obs, false).unwrap();
    let b = explorer_net.forward_t(&obs, false).unwrap();
    assert_eq!(values(&a.dist.mean), values(&b.dist.mean));
    assert_eq!(values(&a.value), values(&b.value));
    // A copy, not an alias: training the Explorer further leaves the Expert alone.
    let _ = explorer_net.forward_t(&(obs * 2.0), true).unwrap();
    assert!(differs(&expert, &explorer) > 0);
}
