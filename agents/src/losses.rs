//! The losses of A2C (eq. 4-5) and A2CfD / A2CfDoC (eq. 6-8), term by term, each returned by
//! name so that training logs every term.
//!
//! # A2C, eq. (4)-(5)
//!
//! The paper writes `L_A2C = 1/2 L_value - L_policy` with `L_value = sum (R - V(s))^2` and
//! `L_policy = -log pi(a|s) A(s) - beta H(pi)`. Read literally, the two minus signs cancel and
//! gradient descent would lower `log pi(a|s) A(s)` and the entropy; the intended loss (that of
//! A3C and every A2C implementation) is minimised here:
//!
//! `L = c_v * L_value + L_policy`, with
//! `L_value = mean (R - V(s))^2`, `L_policy = -mean(log pi(a|s) A(s)) - c_e * mean H(pi(.|s))`,
//!
//! `c_v = 1/2` as in the paper and `c_e` the paper's `beta` (not the trust margin
//! `beta_Expert`). Means replace the paper's sum so that learning rates do not depend on the
//! batch size. The advantage and the return are constants (detached). With prioritized replay
//! each per-sample term is multiplied by its importance weight before the mean.
//!
//! # Imitation, eq. (6)-(8)
//!
//! DQfD's large-margin loss (eq. 6), on the discrete head's scores `Q(s, .)`:
//! `L_E = max_a [Q(s, a) + l(a_E, a)] - Q(s, a_E)`, with `l(a_E, a) = 0.8` for `a != a_E` and 0
//! for `a = a_E` (the paper prints `Q - l`; with a minus the max would not enforce a margin, so
//! this is DQfD's `+`). Eq. (8) is a restatement of (7) and adds nothing computable.
//!
//! For continuous actions the paper is silent. The adaptation here is the negative
//! log-likelihood of the expert action under the Gaussian policy, `-log pi(a_E|s)` (behaviour
//! cloning inside the RL loss), optionally kept only where the critic says the expert's
//! observed return beats the current value, `R_E > V(s)`: Nair et al. (2018)'s Q-filter, the
//! same test as self-imitation learning's `(R - V)_+` (Oh et al. 2018) used as a mask, so the
//! agent stops imitating demonstrations it already does better than.
//!
//! Either way the term applies only to demonstration transitions (`lambda_E = 0` on
//! self-generated ones, §5.1): the per-sample loss is masked by `is_demo` and averaged over the
//! whole batch, and the total of eq. (7) is `L_A2C + lambda_E * L_E`.

use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

/// Errors of the losses: inputs whose shapes would broadcast into nonsense.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LossError {
    /// An input of the wrong shape.
    #[error("`{name}` has shape {got:?}, expected {expected}")]
    Shape {
        /// Which input.
        name: &'static str,
        /// Its shape.
        got: Vec<i64>,
        /// The expected shape.
        expected: String,
    },
}

/// Coefficients of the A2C loss.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct A2cLossConfig {
    /// `c_v`, weight of the value loss. Default 0.5 (eq. 4's 1/2; also SB3's `vf_coef`).
    pub value_coef: f64,
    /// `c_e`, the paper's entropy weight `beta` in eq. (4). Default 0.0 (SB3's A2C `ent_coef`;
    /// the paper gives no value).
    pub entropy_coef: f64,
}

impl Default for A2cLossConfig {
    fn default() -> Self {
        A2cLossConfig {
            value_coef: 0.5,
            entropy_coef: 0.0,
        }
    }
}

/// Coefficients of the imitation term of eq. (7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImitationConfig {
    /// `lambda_E`, weight of the imitation loss on demonstrations. Default 1.0 (DQfD).
    pub lambda_e: f64,
    /// DQfD's margin `l(a_E, a)` for `a != a_E`. Default 0.8 (DQfD, the issue).
    pub margin: f64,
    /// For the continuous (NLL) form, keep a demonstration only where its return beats the
    /// critic, `R_E > V(s)` (Nair et al. 2018). Default false (plain behaviour cloning term).
    pub q_filter: bool,
}

impl Default for ImitationConfig {
    fn default() -> Self {
        ImitationConfig {
            lambda_e: 1.0,
            margin: 0.8,
            q_filter: false,
        }
    }
}

/// The terms of the A2C loss. Scalars with gradient except `td_error`.
#[derive(Debug)]
pub struct A2cTerms {
    /// `c_v * value_loss + policy_loss - c_e * entropy`: what to minimise.
    pub total: Tensor,
    /// `mean w (R - V(s))^2`.
    pub value_loss: Tensor,
    /// `-mean w log pi(a|s) A`.
    pub policy_loss: Tensor,
    /// `mean w H(pi(.|s))`.
    pub entropy: Tensor,
    /// `R - V(s)` per sample, detached, `[N]`: the new PER priorities.
    pub td_error: Tensor,
}

/// A scalar snapshot of named loss terms for logging.
pub type TermValues = Vec<(&'static str, f64)>;

impl A2cTerms {
    /// The terms as `(name, value)` for logging.
    pub fn values(&self) -> TermValues {
        vec![
            ("total", self.total.double_value(&[])),
            ("value_loss", self.value_loss.double_value(&[])),
            ("policy_loss", self.policy_loss.double_value(&[])),
            ("entropy", self.entropy.double_value(&[])),
        ]
    }
}

/// The imitation term `L_E` of eq. (6)-(7).
#[derive(Debug)]
pub struct ImitationTerms {
    /// `L_E`: the masked per-sample loss summed and divided by the batch size.
    pub loss: Tensor,
    /// `lambda_E * L_E`.
    pub weighted: Tensor,
    /// Fraction of the batch the term applied to (demonstrations that passed the filter).
    pub applied_fraction: f64,
}

impl ImitationTerms {
    /// The terms as `(name, value)` for logging.
    pub fn values(&self) -> TermValues {
        vec![
            ("imitation_loss", self.loss.double_value(&[])),
            ("imitation_weighted", self.weighted.double_value(&[])),
            ("imitation_applied", self.applied_fraction),
        ]
    }
}

/// The loss of eq. (7): A2C plus the weighted imitation term.
#[derive(Debug)]
pub struct A2cfdTerms {
    /// `a2c.total + imitation.weighted`: what to minimise.
    pub total: Tensor,
    /// The A2C terms.
    pub a2c: A2cTerms,
    /// The imitation term.
    pub imitation: ImitationTerms,
}

impl A2cfdTerms {
    /// Sums the A2C and imitation terms (eq. 7).
    pub fn new(a2c: A2cTerms, imitation: ImitationTerms) -> Self {
        let total = &a2c.total + &imitation.weighted;
        A2cfdTerms {
            total,
            a2c,
            imitation,
        }
    }

    /// All terms as `(name, value)` for logging; `total` is eq. (7)'s.
    pub fn values(&self) -> TermValues {
        let mut v = vec![("total", self.total.double_value(&[]))];
        v.extend(
            self.a2c
                .values()
                .into_iter()
                .map(|(k, x)| (if k == "total" { "a2c_total" } else { k }, x)),
        );
        v.extend(self.imitation.values());
        v
    }
}

fn check_vector(name: &'static str, t: &Tensor, n: i64) -> Result<(), LossError> {
    if t.size() == [n] {
        Ok(())
    } else {
        Err(LossError::Shape {
            name,
            got: t.size(),
            expected: format!("[{n}]"),
        })
    }
}

fn batch_size(name: &'static str, t: &Tensor) -> Result<i64, LossError> {
    match t.size().as_slice() {
        [n] if *n > 0 => Ok(*n),
        _ => Err(LossError::Shape {
            name,
            got: t.size(),
            expected: "[N] with N >= 1".into(),
        }),
    }
}

/// `mean(w * x)`, or `mean(x)` without weights.
fn weighted_mean(x: &Tensor, weights: Option<&Tensor>) -> Tensor {
    match weights {
        Some(w) => (x * w).mean(Kind::Float),
        None => x.mean(Kind::Float),
    }
}

/// The A2C loss of eq. (4)-(5) (see the [module documentation](self)). All inputs are `[N]`:
/// `log_prob`, `entropy` and `values` from one forward pass (with gradient), `returns` the
/// critic targets and `advantages` the policy-gradient weights (both treated as constants),
/// `weights` optional importance-sampling weights.
pub fn a2c_loss(
    log_prob: &Tensor,
    entropy: &Tensor,
    values: &Tensor,
    returns: &Tensor,
    advantages: &Tensor,
    weights: Option<&Tensor>,
    config: &A2cLossConfig,
) -> Result<A2cTerms, LossError> {
    let n = batch_size("log_prob", log_prob)?;
    check_vector("entropy", entropy, n)?;
    check_vector("values", values, n)?;
    check_vector("returns", returns, n)?;
    check_vector("advantages", advantages, n)?;
    if let Some(w) = weights {
        check_vector("weights", w, n)?;
    }
    let weights = weights.map(Tensor::detach);
    let w = weights.as_ref();
    let returns = returns.detach();
    let diff = &returns - values;
    let value_loss = weighted_mean(&diff.square(), w);
    let policy_loss = -weighted_mean(&(log_prob * advantages.detach()), w);
    let entropy = weighted_mean(entropy, w);
    let total = &policy_loss + &value_loss * config.value_coef - &entropy * config.entropy_coef;
    Ok(A2cTerms {
        total,
        value_loss,
        policy_loss,
        entropy,
        td_error: diff.detach(),
    })
}

/// DQfD's large-margin loss per sample (eq. 6): `max_a [Q(s,a) + l(a_E,a)] - Q(s,a_E)`, with
/// `l = margin` off the expert action. `q` is `[N, K]`, `expert_actions` `[N]` grid indices
/// (`Int64`); the result is `[N]`, non-negative, zero where the expert action beats every other
/// by at least the margin.
pub fn large_margin(q: &Tensor, expert_actions: &Tensor, margin: f64) -> Result<Tensor, LossError> {
    let size = q.size();
    let (n, k) = match size.as_slice() {
        [n, k] if *n > 0 && *k > 0 => (*n, *k),
        _ => {
            return Err(LossError::Shape {
                name: "q",
                got: size,
                expected: "[N, K] with N, K >= 1".into(),
            });
        }
    };
    check_vector("expert_actions", expert_actions, n)?;
    if expert_actions.kind() != Kind::Int64 {
        return Err(LossError::Shape {
            name: "expert_actions",
            got: expert_actions.size(),
            expected: format!("Int64 indices, not {:?}", expert_actions.kind()),
        });
    }
    let (lo, hi) = (
        expert_actions.min().int64_value(&[]),
        expert_actions.max().int64_value(&[]),
    );
    if lo < 0 || hi >= k {
        return Err(LossError::Shape {
            name: "expert_actions",
            got: expert_actions.size(),
            expected: format!("indices in 0..{k}, found {lo}..={hi}"),
        });
    }
    let idx = expert_actions.unsqueeze(1);
    let margins = q.ones_like().detach() * margin;
    let margins = margins.scatter_value(1, &idx, 0.0);
    let q_expert = q.gather(1, &idx, false).squeeze_dim(1);
    Ok((q + margins).amax([1i64].as_slice(), false) - q_expert)
}

/// The mask of samples the imitation term applies to, as floats `[N]`.
fn imitation_mask(is_demo: &Tensor, keep: Option<&Tensor>, n: i64) -> Result<Tensor, LossError> {
    check_vector("is_demo", is_demo, n)?;
    let mut mask = is_demo.to_kind(Kind::Float).detach();
    if let Some(keep) = keep {
        check_vector("keep", keep, n)?;
        mask *= keep.to_kind(Kind::Float).detach();
    }
    Ok(mask)
}

fn imitation_terms(
    per_sample: &Tensor,
    mask: &Tensor,
    weights: Option<&Tensor>,
    lambda_e: f64,
) -> ImitationTerms {
    let masked = per_sample * mask;
    let loss = weighted_mean(&masked, weights.map(Tensor::detach).as_ref());
    ImitationTerms {
        weighted: &loss * lambda_e,
        loss,
        applied_fraction: mask.mean(Kind::Float).double_value(&[]),
    }
}

/// `L_E` in DQfD's discrete form (eq. 6) over a batch: the large margin on the discrete head's
/// scores `q` `[N, K]` for demonstration rows (`is_demo`, `[N]` bool or float), averaged over
/// all `N` rows, optionally importance-weighted.
pub fn margin_imitation(
    q: &Tensor,
    expert_actions: &Tensor,
    is_demo: &Tensor,
    weights: Option<&Tensor>,
    config: &ImitationConfig,
) -> Result<ImitationTerms, LossError> {
    let per_sample = large_margin(q, expert_actions, config.margin)?;
    let n = per_sample.size()[0];
    if let Some(w) = weights {
        check_vector("weights", w, n)?;
    }
    let mask = imitation_mask(is_demo, None, n)?;
    Ok(imitation_terms(
        &per_sample,
        &mask,
        weights,
        config.lambda_e,
    ))
}

/// `L_E` in the continuous adaptation: `-log pi(a_E|s)` for demonstration rows, optionally (with
/// [`ImitationConfig::q_filter`]) only where `expert_returns > values` (Nair et al. 2018),
/// averaged over all `N` rows. `expert_log_prob` is `log pi(a_E|s)` with gradient; `values` is
/// the critic's `V(s)` (detached here); all inputs `[N]`. `expert_returns` and `values` are
/// needed only with the filter.
pub fn nll_imitation(
    expert_log_prob: &Tensor,
    is_demo: &Tensor,
    filter: Option<(&Tensor, &Tensor)>,
    weights: Option<&Tensor>,
    config: &ImitationConfig,
) -> Result<ImitationTerms, LossError> {
    let n = batch_size("expert_log_prob", expert_log_prob)?;
    if let Some(w) = weights {
        check_vector("weights", w, n)?;
    }
    let keep = match (config.q_filter, filter) {
        (true, Some((expert_returns, values))) => {
            check_vector("expert_returns", expert_returns, n)?;
            check_vector("values", values, n)?;
            Some(expert_returns.gt_tensor(&values.detach()))
        }
        (true, None) => {
            return Err(LossError::Shape {
                name: "filter",
                got: vec![],
                expected: "(expert_returns, values) when q_filter is on".into(),
            });
        }
        (false, _) => None,
    };
    let mask = imitation_mask(is_demo, keep.as_ref(), n)?;
    Ok(imitation_terms(
        &(-expert_log_prob),
        &mask,
        weights,
        config.lambda_e,
    ))
}

/// The Expert gradient clipping threshold of eq. (2): `eps_clip = alpha / beta_Expert`, the
/// bound of each gradient component (value clipping, `Optimizer::clip_grad_value`), tighter
/// for a wider trust margin.
pub fn expert_gradient_clip(alpha: f64, beta_expert: f64) -> f64 {
    alpha / beta_expert
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v)
    }

    fn leaf(v: &[f32]) -> Tensor {
        t(v).set_requires_grad(true)
    }

    fn close(x: &Tensor, y: f64) {
        let v = x.double_value(&[]);
        assert!((v - y).abs() < 1e-6, "{v} vs {y}");
    }

    fn grad(x: &Tensor) -> Vec<f32> {
        Vec::try_from(&x.grad().flatten(0, -1)).unwrap()
    }

    #[test]
    fn a2c_terms_by_hand() {
        let log_prob = leaf(&[-1.0, -2.0]);
        let entropy = leaf(&[1.5, 0.5]);
        let values = leaf(&[1.0, 2.0]);
        let returns = t(&[2.0, 0.0]);
        let adv = leaf(&[1.0, -1.0]);
        let cfg = A2cLossConfig {
            value_coef: 0.5,
            entropy_coef: 0.01,
        };
        let terms = a2c_loss(&log_prob, &entropy, &values, &returns, &adv, None, &cfg).unwrap();
        close(&terms.value_loss, 2.5); // ((2-1)^2 + (0-2)^2) / 2
        close(&terms.policy_loss, -0.5); // -((-1)(1) + (-2)(-1)) / 2
        close(&terms.entropy, 1.0);
        close(&terms.total, -0.5 + 0.5 * 2.5 - 0.01 * 1.0);
        assert_eq!(
            Vec::<f32>::try_from(&terms.td_error).unwrap(),
            vec![1.0, -2.0]
        );
        let names: Vec<_> = terms.values().into_iter().map(|(k, _)| k).collect();
        assert_eq!(names, ["total", "value_loss", "policy_loss", "entropy"]);
        terms.total.backward();
        // d/dV = c_v * 2 (V - R) / N; d/dlogp = -A / N; d/dH = -c_e / N; A is a constant.
        assert_eq!(grad(&values), vec![-0.5, 1.0]);
        assert_eq!(grad(&log_prob), vec![-0.5, 0.5]);
        assert_eq!(grad(&entropy), vec![-0.005, -0.005]);
        assert!(!adv.grad().defined());
    }

    #[test]
    fn a2c_importance_weights_scale_each_sample() {
        let terms = a2c_loss(
            &t(&[-1.0, -2.0]),
            &t(&[1.5, 0.5]),
            &t(&[1.0, 2.0]),
            &t(&[2.0, 0.0]),
            &t(&[1.0, -1.0]),
            Some(&t(&[1.0, 0.5])),
            &A2cLossConfig::default(),
        )
        .unwrap();
        close(&terms.value_loss, (1.0 + 0.5 * 4.0) / 2.0);
        close(&terms.policy_loss, -(-1.0 + 0.5 * 2.0) / 2.0);
        close(&terms.entropy, (1.5 + 0.25) / 2.0);
        close(&terms.total, 0.0 + 0.5 * 1.5);
    }

    #[test]
    fn a2c_rejects_shapes_that_would_broadcast() {
        let v = t(&[1.0, 2.0]);
        let column = t(&[1.0, 2.0]).reshape([2, 1]);
        let cfg = A2cLossConfig::default();
        let err = a2c_loss(&v, &v, &column, &v, &v, None, &cfg).unwrap_err();
        assert!(err.to_string().contains("`values`"), "{err}");
        assert!(a2c_loss(&v, &v, &v, &t(&[1.0]), &v, None, &cfg).is_err());
        let empty = t(&[]);
        assert!(a2c_loss(&empty, &empty, &empty, &empty, &empty, None, &cfg).is_err());
    }

    #[test]
    fn large_margin_by_hand() {
        let q = t(&[1.0, 2.0, 0.5, 0.0, 0.0, 0.0, 3.0, 1.0, 1.0])
            .reshape([3, 3])
            .set_requires_grad(true);
        let expert = Tensor::from_slice(&[0i64, 2, 0]);
        let l = large_margin(&q, &expert, 0.8).unwrap();
        // Row 0: max(1, 2.8, 1.3) - 1 = 1.8. Row 1: max(0.8, 0.8, 0) - 0 = 0.8.
        // Row 2: the expert action leads by 2 > 0.8: max(3, 1.8, 1.8) - 3 = 0.
        let got: Vec<f32> = Vec::try_from(&l).unwrap();
        for (g, e) in got.iter().zip([1.8, 0.8, 0.0]) {
            assert!((g - e).abs() < 1e-6, "{got:?}");
        }
        let terms = margin_imitation(
            &q,
            &expert,
            &Tensor::from_slice(&[true, false, true]),
            None,
            &ImitationConfig {
                lambda_e: 2.0,
                ..ImitationConfig::default()
            },
        )
        .unwrap();
        // Only rows 0 and 2 are demonstrations: (1.8 + 0) / 3.
        close(&terms.loss, 0.6);
        close(&terms.weighted, 1.2);
        assert!((terms.applied_fraction - 2.0 / 3.0).abs() < 1e-6);
        terms.loss.backward();
        // Row 0: +1/3 on the arg max (action 1), -1/3 on the expert action; row 1 masked.
        let g = grad(&q);
        let third = 1.0 / 3.0;
        let expect = [-third, third, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        for (a, b) in g.iter().zip(expect) {
            assert!((a - b).abs() < 1e-6, "{g:?}");
        }
    }

    #[test]
    fn large_margin_rejects_bad_indices_kind_and_shape() {
        let q = t(&[1.0, 2.0]).reshape([1, 2]);
        assert!(large_margin(&q, &t(&[0.0]), 0.8).is_err());
        assert!(large_margin(&t(&[1.0, 2.0]), &Tensor::from_slice(&[0i64]), 0.8).is_err());
        assert!(large_margin(&q, &Tensor::from_slice(&[0i64, 1]), 0.8).is_err());
        let err = large_margin(&q, &Tensor::from_slice(&[2i64]), 0.8).unwrap_err();
        assert!(err.to_string().contains("0..2"), "{err}");
        assert!(large_margin(&q, &Tensor::from_slice(&[-1i64]), 0.8).is_err());
    }

    #[test]
    fn nll_imitation_with_and_without_q_filter() {
        let lp = leaf(&[-1.0, -3.0, -2.0]);
        let is_demo = Tensor::from_slice(&[true, true, false]);
        let plain = nll_imitation(&lp, &is_demo, None, None, &ImitationConfig::default()).unwrap();
        close(&plain.loss, (1.0 + 3.0) / 3.0);
        let cfg = ImitationConfig {
            q_filter: true,
            lambda_e: 0.5,
            ..ImitationConfig::default()
        };
        let expert_returns = t(&[5.0, 1.0, 9.0]);
        let values = leaf(&[2.0, 4.0, 0.0]);
        let filtered = nll_imitation(
            &lp,
            &is_demo,
            Some((&expert_returns, &values)),
            Some(&t(&[0.5, 1.0, 1.0])),
            &cfg,
        )
        .unwrap();
        // Row 1: R_E = 1 < V = 4, dropped; row 2 is not a demonstration. Row 0 weighted 0.5.
        close(&filtered.loss, 0.5 * 1.0 / 3.0);
        close(&filtered.weighted, 0.25 * 1.0 / 3.0);
        assert!((filtered.applied_fraction - 1.0 / 3.0).abs() < 1e-6);
        filtered.weighted.backward();
        let g = grad(&lp);
        assert!(
            (g[0] + 0.25 / 3.0).abs() < 1e-6 && g[1] == 0.0 && g[2] == 0.0,
            "{g:?}"
        );
        // The filter does not train the critic.
        assert!(!values.grad().defined());
        assert!(nll_imitation(&lp, &is_demo, None, None, &cfg).is_err());
    }

    #[test]
    fn a2cfd_total_is_eq_7() {
        let a2c = a2c_loss(
            &t(&[-1.0, -2.0]),
            &t(&[1.5, 0.5]),
            &t(&[1.0, 2.0]),
            &t(&[2.0, 0.0]),
            &t(&[1.0, -1.0]),
            None,
            &A2cLossConfig::default(),
        )
        .unwrap();
        let imitation = nll_imitation(
            &t(&[-1.0, -3.0]),
            &Tensor::from_slice(&[true, true]),
            None,
            None,
            &ImitationConfig {
                lambda_e: 0.1,
                ..ImitationConfig::default()
            },
        )
        .unwrap();
        let terms = A2cfdTerms::new(a2c, imitation);
        // A2C: -0.5 + 0.5 * 2.5 = 0.75; imitation 0.1 * 2 = 0.2.
        close(&terms.total, 0.95);
        let names: Vec<_> = terms.values().into_iter().map(|(k, _)| k).collect();
        assert_eq!(
            names,
            [
                "total",
                "a2c_total",
                "value_loss",
                "policy_loss",
                "entropy",
                "imitation_loss",
                "imitation_weighted",
                "imitation_applied"
            ]
        );
    }

    #[test]
    fn expert_gradient_clip_is_alpha_over_beta() {
        assert_eq!(expert_gradient_clip(30.0, 300.0), 0.1);
    }
}
