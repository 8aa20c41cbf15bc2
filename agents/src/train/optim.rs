//! Optimisers over a `VarStore`'s trainable variables whose state can be saved: RMSprop (A2C,
//! PyTorch / SB3 semantics) and Adam (BC). tch's built-in optimisers keep their state inside
//! libtorch where it cannot be read back, so a resumed run would restart their moments; these
//! keep every moment as a named tensor and write it to `.safetensors`.
//!
//! Variables are addressed by their `VarStore` names (sorted), so a state file fits any store
//! built by the same constructor, and a mismatch is an error naming the tensor.
//!
//! # One flat buffer per quantity
//!
//! An update of the A2C network is a few hundred thousand numbers in 15 tensors; one chain of
//! ~10 libtorch ops per tensor (zeroing, the norm, clipping, the moments, the step) cost more
//! than the backward pass (`ocirl bench train`). So the optimiser lays the parameters, their
//! gradients and both moments out in one contiguous buffer each, in name order, and makes
//! every variable and every gradient a view into its buffer (`set_data`): `backward` then
//! accumulates straight into the flat gradient, and each part of the update is one op over all
//! of it. The arithmetic is elementwise and unchanged, so every number is what the per-tensor
//! chains computed (the global norm sums the squares in another order: it may differ in the
//! last bit of an `f64`). On the CPU the step is one pass in Rust over the buffers
//! ([`super::optim_steps`]): the same arithmetic but for `sqrt`, which is IEEE's there (libtorch's
//! MKL vector sqrt is within 1 ulp of it), so a parameter may differ from the op chain's in
//! its last bit.
//!
//! The views stay valid while the variables are only written in place (`copy_`, as
//! [`crate::nets::load_weights`] and [`crate::nets::copy_weights`] do). One optimiser owns a
//! store's variables at a time: a new one over the same store takes them over.

use std::path::Path;

use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

use crate::train::TrainError;
use crate::train::optim_steps;
use crate::train::timing::{Part, span};

/// Adam's `(beta1, beta2, eps)`.
const ADAM: (f64, f64, f64) = (0.9, 0.999, 1e-8);

/// A flat optimiser buffer as a mutable slice of its `numel` elements.
///
/// # Safety
///
/// Nothing else may read or write `t`'s storage while the slice lives: no libtorch op on `t`
/// or on a view of it (the variables and their gradients are views into the optimiser's
/// buffers), and no other slice of it.
///
/// # Panics
///
/// Unless `t` is a contiguous `Float` tensor on the CPU: the layout the slice stands for,
/// checked here so that no caller can get it wrong.
#[allow(clippy::mut_from_ref)]
unsafe fn cpu_slice(t: &Tensor) -> &mut [f32] {
    assert!(
        t.is_contiguous() && t.kind() == Kind::Float && t.device() == Device::Cpu,
        "a flat optimiser buffer is a contiguous Float CPU tensor, got {:?} {:?} on {:?}",
        t.kind(),
        t.size(),
        t.device()
    );
    let n = t.numel();
    if n == 0 {
        return &mut [];
    }
    // SAFETY: `t` is a contiguous Float CPU tensor (asserted above), so `data_ptr` (which
    // includes the storage offset) points at `n` initialised, f32-aligned values in one live
    // CPU allocation, which `t` keeps alive for the borrow the slice carries; the caller
    // guarantees that nothing else touches that storage while the slice lives, so the
    // mutable slice is the only access to it.
    unsafe { std::slice::from_raw_parts_mut(t.data_ptr().cast::<f32>(), n) }
}

/// `loss.backward()`, timed as [`Part::LossBackward`].
pub fn backward(loss: &Tensor) {
    let _s = span(Part::LossBackward);
    loss.backward();
}

/// Which update rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OptimKind {
    /// `v = a v + (1 - a) g^2; p -= lr g / (sqrt(v) + eps)` (PyTorch's RMSprop, SB3's A2C).
    RmsProp {
        /// Smoothing constant `a`.
        alpha: f64,
        /// Added to `sqrt(v)`.
        eps: f64,
    },
    /// Adam with bias correction (Kingma & Ba), betas (0.9, 0.999), eps 1e-8.
    Adam,
}

/// An optimiser with saveable state (see the [module documentation](self)).
#[derive(Debug)]
pub struct Optimizer {
    kind: OptimKind,
    lr: f64,
    /// Trainable variable names, sorted; `offsets[i]..offsets[i + 1]` is variable `i` in every
    /// flat buffer.
    names: Vec<String>,
    offsets: Vec<i64>,
    shapes: Vec<Vec<i64>>,
    /// Every trainable variable, flat (the variables are views into it).
    params: Tensor,
    /// Every gradient, flat (the variables' gradients are views into it).
    grads: Tensor,
    /// First moments (Adam), flat.
    m: Tensor,
    /// Second moments (RMSprop's square average, Adam's v), flat.
    v: Tensor,
    /// Steps taken.
    steps: u64,
    /// Each variable's learning-rate factor, in `names` order (`set_lr_factors`); empty: 1
    /// for every variable.
    factors: Vec<f64>,
}

impl Optimizer {
    /// An optimiser over every trainable variable of `vs`, with zeroed state; the variables
    /// and their gradients become views into its flat buffers (values unchanged, gradients
    /// zero).
    pub fn new(vs: &VarStore, kind: OptimKind, lr: f64) -> Self {
        let mut vars: Vec<(String, Tensor)> = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let mut offsets = vec![0i64];
        for (_, t) in &vars {
            offsets.push(offsets.last().expect("starts at 0") + t.numel() as i64);
        }
        let total = *offsets.last().expect("starts at 0");
        let device = vars.first().map_or(vs.device(), |(_, t)| t.device());
        let zeros = || Tensor::zeros([total], (Kind::Float, device));
        let (params, grads) = (zeros(), zeros());
        // Every gradient must exist before it can become a view: a zero-valued backward
        // defines them (`sum * 0` has gradient 0 everywhere).
        let undefined = vars.iter().any(|(_, t)| !t.grad().defined());
        if undefined {
            let sum = vars
                .iter()
                .map(|(_, t)| t.sum(Kind::Float))
                .fold(Tensor::zeros([], (Kind::Float, device)), |a, b| a + b);
            (sum * 0.0).backward();
        }
        let shapes: Vec<Vec<i64>> = vars.iter().map(|(_, t)| t.size()).collect();
        tch::no_grad(|| {
            for (i, (_, t)) in vars.iter().enumerate() {
                let (at, n) = (offsets[i], offsets[i + 1] - offsets[i]);
                let p_view = params.narrow(0, at, n).view(shapes[i].as_slice());
                p_view.shallow_clone().copy_(t);
                t.shallow_clone().set_data(&p_view);
                let g_view = grads.narrow(0, at, n).view(shapes[i].as_slice());
                t.grad().set_data(&g_view);
            }
        });
        Optimizer {
            kind,
            lr,
            names: vars.into_iter().map(|(k, _)| k).collect(),
            offsets,
            shapes,
            m: zeros(),
            v: zeros(),
            params,
            grads,
            steps: 0,
            factors: Vec::new(),
        }
    }

    /// Variable `i`'s view into a flat buffer.
    fn view(&self, flat: &Tensor, i: usize) -> Tensor {
        let (at, n) = (self.offsets[i], self.offsets[i + 1] - self.offsets[i]);
        flat.narrow(0, at, n).view(self.shapes[i].as_slice())
    }

    /// Sets the learning rate.
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// Sets each variable's learning-rate factor: its step uses `lr * factor(name)` (0
    /// freezes it; its moments still follow its gradients). The RL phase's warm-ups use it
    /// ([`crate::train::finetune`]).
    pub fn set_lr_factors(&mut self, factor: impl Fn(&str) -> f64) {
        self.factors = self.names.iter().map(|n| factor(n)).collect();
        if self.factors.iter().all(|&f| f == 1.0) {
            self.factors.clear();
        }
    }

    /// The flat buffers' element ranges that share a learning-rate factor, in order, with it:
    /// one range of everything at factor 1 unless `set_lr_factors` said otherwise.
    fn lr_runs(&self) -> Vec<(i64, i64, f64)> {
        let total = *self.offsets.last().expect("starts at 0");
        if self.factors.is_empty() {
            return vec![(0, total, 1.0)];
        }
        let mut runs: Vec<(i64, i64, f64)> = Vec::new();
        for (i, &f) in self.factors.iter().enumerate() {
            let (at, end) = (self.offsets[i], self.offsets[i + 1]);
            match runs.last_mut() {
                Some(last) if last.2 == f && last.1 == at => last.1 = end,
                _ => runs.push((at, end, f)),
            }
        }
        runs
    }

    /// Zeroes every gradient.
    pub fn zero_grad(&mut self) {
        let _s = span(Part::Optim);
        let _ = tch::no_grad(|| self.grads.zero_());
    }

    /// The global L2 norm of the gradients.
    pub fn grad_norm(&self) -> f64 {
        let _s = span(Part::Optim);
        if self.grads.device() == Device::Cpu {
            // SAFETY: `grads` is this optimiser's own flat buffer; its only other handles are
            // the variables' gradients (views into it), which only `backward` writes, and no
            // libtorch op runs on them during this call (the optimiser and its variables are
            // used from one thread, and the slice ends with the sum).
            return optim_steps::sum_squares(unsafe { cpu_slice(&self.grads) }).sqrt();
        }
        tch::no_grad(|| {
            self.grads
                .square()
                .sum(Kind::Double)
                .double_value(&[])
                .sqrt()
        })
    }

    /// Scales the gradients so that their global norm is at most `max_norm` (PyTorch's
    /// `clip_grad_norm_`: factor `max_norm / (norm + 1e-6)` when above); returns the norm
    /// before clipping.
    pub fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        let norm = self.grad_norm();
        let _s = span(Part::Optim);
        let coef = max_norm / (norm + 1e-6);
        if coef < 1.0 {
            let _ = tch::no_grad(|| self.grads.g_mul_scalar_(coef));
        }
        norm
    }

    /// Clamps every gradient elementwise to `[-eps, eps]` (value clipping, A2CfDoC's eq. 2);
    /// `eps` must be finite and positive (checked by the caller). Returns the fraction of the
    /// gradient's components the clip changed (how often it binds).
    pub fn clip_grad_value(&mut self, eps: f64) -> f64 {
        let _s = span(Part::Optim);
        if self.grads.device() == Device::Cpu {
            // SAFETY: `grads` is this optimiser's own flat buffer (`&mut self`); its only
            // other handles are the variables' gradients (views into it), on which no libtorch
            // op runs while the slice lives (it ends with the clamp).
            let g = unsafe { cpu_slice(&self.grads) };
            return optim_steps::clamp(g, eps as f32) as f64 / g.len().max(1) as f64;
        }
        tch::no_grad(|| {
            let bound = self.grads.abs().gt(eps).sum(Kind::Float).double_value(&[]);
            let _ = self.grads.clamp_(-eps, eps);
            bound / self.grads.numel().max(1) as f64
        })
    }

    /// One gradient-descent step on `loss` with the gradient norm clipped at `max_norm`;
    /// returns the norm before clipping.
    pub fn descend(&mut self, loss: &Tensor, max_norm: f64) -> f64 {
        self.zero_grad();
        backward(loss);
        let norm = self.clip_grad_norm(max_norm);
        self.step();
        norm
    }

    /// One update from the current gradients: on the CPU one fused pass ([`super::optim_steps`])
    /// per range of equal learning-rate factor (one range by default), elsewhere libtorch's op
    /// chain (the same arithmetic).
    pub fn step(&mut self) {
        let _s = span(Part::Optim);
        self.steps += 1;
        for (at, end, factor) in self.lr_runs() {
            self.step_range(at, end, self.lr * factor);
        }
    }

    /// The update of elements `at..end` of the flat buffers at learning rate `lr`.
    fn step_range(&mut self, at: i64, end: i64, lr: f64) {
        let t = self.steps as i32;
        if self.params.device() == Device::Cpu {
            let r = at as usize..end as usize;
            // SAFETY: four distinct flat buffers, each its own allocation (`Tensor::zeros` in
            // `new`), owned by this optimiser (`&mut self`), so the four slices do not overlap;
            // their only other handles are the variables and their gradients (views into the
            // first two), on which no libtorch op runs while the slices live (they end with
            // the update below).
            let (p, g, m, v) = unsafe {
                (
                    &mut cpu_slice(&self.params)[r.clone()],
                    &mut cpu_slice(&self.grads)[r.clone()],
                    &mut cpu_slice(&self.m)[r.clone()],
                    &mut cpu_slice(&self.v)[r],
                )
            };
            match self.kind {
                OptimKind::RmsProp { alpha, eps } => optim_steps::rmsprop(p, g, v, alpha, eps, lr),
                OptimKind::Adam => optim_steps::adam(p, g, m, v, ADAM, lr, t),
            }
            return;
        }
        let part = |flat: &Tensor| flat.narrow(0, at, end - at);
        let (g, mut v, mut m, mut p) = (
            part(&self.grads),
            part(&self.v),
            part(&self.m),
            part(&self.params),
        );
        tch::no_grad(|| match self.kind {
            OptimKind::RmsProp { alpha, eps } => {
                let _ = v.g_mul_scalar_(alpha);
                let _ = v.g_add_(&(g.square() * (1.0 - alpha)));
                let denom = v.sqrt() + eps;
                let _ = p.g_sub_(&(&g / denom * lr));
            }
            OptimKind::Adam => {
                let (b1, b2, eps) = ADAM;
                let _ = m.g_mul_scalar_(b1);
                let _ = m.g_add_(&(&g * (1.0 - b1)));
                let _ = v.g_mul_scalar_(b2);
                let _ = v.g_add_(&(g.square() * (1.0 - b2)));
                let bc1 = 1.0 - b1.powi(t);
                let bc2 = 1.0 - b2.powi(t);
                let denom = (&v / bc2).sqrt() + eps;
                let _ = p.g_sub_(&(&m / denom * (lr / bc1)));
            }
        });
    }

    /// Writes the state to `path` (`.safetensors`) as named tensors: `m.<name>`, `v.<name>`
    /// and `steps` (Int64 scalar).
    pub fn save(&self, path: &Path) -> Result<(), TrainError> {
        let mut out: Vec<(String, Tensor)> = Vec::new();
        for (prefix, flat) in [("m", &self.m), ("v", &self.v)] {
            for (i, k) in self.names.iter().enumerate() {
                out.push((format!("{prefix}.{k}"), self.view(flat, i)));
            }
        }
        let steps = Tensor::from_slice(&[self.steps as i64]).reshape([1]);
        out.push(("steps".into(), steps));
        let refs: Vec<(&str, &Tensor)> = out.iter().map(|(k, t)| (k.as_str(), t)).collect();
        Tensor::write_safetensors(&refs, path).map_err(|e| TrainError::io(path, e))
    }

    /// Reads the state from `path`; the tensors must match this optimiser's exactly.
    pub fn load(&mut self, path: &Path) -> Result<(), TrainError> {
        let corrupt = |message: String| TrainError::checkpoint(path, message);
        let tensors = Tensor::read_safetensors(path).map_err(|e| corrupt(e.to_string()))?;
        let file: std::collections::BTreeMap<String, Tensor> = tensors.into_iter().collect();
        let expected = 2 * self.names.len() + 1;
        if file.len() != expected {
            return Err(corrupt(format!(
                "optimizer state has {} tensors, expected {expected}",
                file.len()
            )));
        }
        for prefix in ["m", "v"] {
            for (i, k) in self.names.iter().enumerate() {
                let key = format!("{prefix}.{k}");
                let f = file
                    .get(&key)
                    .ok_or_else(|| corrupt(format!("optimizer state lacks `{key}`")))?;
                if f.size() != self.shapes[i] || f.kind() != Kind::Float {
                    return Err(corrupt(format!(
                        "optimizer state `{key}` is {:?} {:?}, expected Float {:?}",
                        f.kind(),
                        f.size(),
                        self.shapes[i]
                    )));
                }
            }
        }
        let steps = file
            .get("steps")
            .filter(|t| t.size() == [1] && t.kind() == Kind::Int64)
            .ok_or_else(|| corrupt("optimizer state lacks a valid `steps`".into()))?
            .int64_value(&[0]);
        tch::no_grad(|| {
            for (prefix, flat) in [("m", &self.m), ("v", &self.v)] {
                for (i, k) in self.names.iter().enumerate() {
                    self.view(flat, i).copy_(&file[&format!("{prefix}.{k}")]);
                }
            }
        });
        self.steps = u64::try_from(steps).map_err(|_| corrupt(format!("steps {steps}")))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, nn};

    fn quad(vs: &VarStore) -> Tensor {
        let x = &vs.variables()["x"];
        (x - 3.0).square().sum(Kind::Float)
    }

    fn store() -> VarStore {
        let vs = VarStore::new(Device::Cpu);
        let _ = vs.root().var("x", &[3], nn::Init::Const(0.0));
        vs
    }

    #[test]
    fn both_rules_minimise_a_quadratic() {
        for kind in [
            OptimKind::RmsProp {
                alpha: 0.99,
                eps: 1e-5,
            },
            OptimKind::Adam,
        ] {
            let vs = store();
            let mut opt = Optimizer::new(&vs, kind, 0.05);
            for _ in 0..500 {
                opt.zero_grad();
                quad(&vs).backward();
                opt.step();
            }
            assert!(quad(&vs).double_value(&[]) < 1e-2, "{kind:?}");
        }
    }

    #[test]
    fn rmsprop_matches_the_formula() {
        let vs = store();
        let mut opt = Optimizer::new(
            &vs,
            OptimKind::RmsProp {
                alpha: 0.9,
                eps: 1e-5,
            },
            0.1,
        );
        opt.zero_grad();
        quad(&vs).backward(); // g = 2 (x - 3) = -6
        opt.step();
        // v = 0.1 * 36 = 3.6, x = 0 + 0.1 * 6 / (sqrt(3.6) + 1e-5)
        let x = vs.variables()["x"].double_value(&[0]);
        let want = 0.6 / (3.6f64.sqrt() + 1e-5);
        assert!((x - want).abs() < 1e-6, "{x} vs {want}");
    }

    #[test]
    fn clipping() {
        let vs = store();
        let mut opt = Optimizer::new(&vs, OptimKind::Adam, 0.1);
        opt.zero_grad();
        quad(&vs).backward();
        let norm = opt.clip_grad_norm(0.5);
        assert!((norm - (3.0f64 * 36.0).sqrt()).abs() < 1e-4);
        assert!((opt.grad_norm() - 0.5).abs() < 1e-4);
    }

    #[test]
    fn a_flat_buffer_is_a_slice_of_every_variable_in_name_order() {
        let vs = VarStore::new(Device::Cpu);
        let _ = vs.root().var("b", &[2, 2], nn::Init::Const(2.0));
        let _ = vs.root().var("a", &[3], nn::Init::Const(1.0));
        let opt = Optimizer::new(&vs, OptimKind::Adam, 0.1);
        // SAFETY: no libtorch op runs on the buffers while the slices live.
        let (p, g) = unsafe { (cpu_slice(&opt.params), cpu_slice(&opt.grads)) };
        assert_eq!((p.len(), g.len()), (7, 7));
        assert_eq!(p, [1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0]);
        // Written through the slice, read through the variable's gradient (a view).
        g[4] = 5.0;
        let grad = Vec::<f32>::try_from(vs.variables()["b"].grad().flatten(0, -1)).unwrap();
        assert_eq!(grad, [0.0, 5.0, 0.0, 0.0]);
        let empty = Tensor::zeros([0], (Kind::Float, Device::Cpu));
        // SAFETY: a fresh tensor, used by nothing else.
        assert!(unsafe { cpu_slice(&empty) }.is_empty());
    }

    #[test]
    #[should_panic(expected = "contiguous Float CPU tensor")]
    fn a_non_contiguous_buffer_is_refused() {
        let t = Tensor::zeros([3, 4], (Kind::Float, Device::Cpu)).transpose(0, 1);
        assert!(!t.is_contiguous());
        // SAFETY: a fresh tensor, used by nothing else (and refused before any access).
        let _ = unsafe { cpu_slice(&t) };
    }

    #[test]
    #[should_panic(expected = "contiguous Float CPU tensor")]
    fn a_buffer_of_another_kind_is_refused() {
        let t = Tensor::zeros([4], (Kind::Double, Device::Cpu));
        // SAFETY: a fresh tensor, used by nothing else (and refused before any access).
        let _ = unsafe { cpu_slice(&t) };
    }

    #[test]
    fn state_round_trip_continues_identically() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("opt.safetensors");
        let run = |resume_at: Option<usize>| {
            let mut vs = store();
            let mut opt = Optimizer::new(&vs, OptimKind::Adam, 0.05);
            for i in 0..20 {
                if Some(i) == resume_at {
                    opt.save(&path).unwrap();
                    crate::nets::save_weights(&vs, &dir.path().join("w.safetensors")).unwrap();
                    vs = store();
                    crate::nets::load_weights(&mut vs, &dir.path().join("w.safetensors")).unwrap();
                    opt = Optimizer::new(&vs, OptimKind::Adam, 0.05);
                    opt.load(&path).unwrap();
                }
                opt.zero_grad();
                quad(&vs).backward();
                opt.step();
            }
            vs.variables()["x"].copy()
        };
        assert!(run(None).equal(&run(Some(7))));
        std::fs::write(&path, b"garbage").unwrap();
        let vs = store();
        let mut opt = Optimizer::new(&vs, OptimKind::Adam, 0.05);
        assert!(matches!(
            opt.load(&path),
            Err(TrainError::Checkpoint { .. })
        ));
    }

    /// Three variables `a`, `b`, `c` pulled towards 3 by one quadratic loss.
    fn three() -> VarStore {
        let vs = VarStore::new(Device::Cpu);
        for k in ["a", "b", "c"] {
            let _ = vs.root().var(k, &[2], nn::Init::Const(0.0));
        }
        vs
    }

    fn three_loss(vs: &VarStore) -> Tensor {
        let v = vs.variables();
        ["a", "b", "c"]
            .iter()
            .map(|k| (&v[*k] - 3.0).square().sum(Kind::Float))
            .fold(Tensor::zeros([], (Kind::Float, Device::Cpu)), |x, y| x + y)
    }

    #[test]
    fn lr_factors_freeze_and_scale_variables() {
        for kind in [
            OptimKind::RmsProp {
                alpha: 0.99,
                eps: 1e-5,
            },
            OptimKind::Adam,
        ] {
            let run = |factor: fn(&str) -> f64| {
                let vs = three();
                let mut opt = Optimizer::new(&vs, kind, 0.1);
                opt.set_lr_factors(factor);
                for _ in 0..5 {
                    opt.descend(&three_loss(&vs), 1e9);
                }
                let v = vs.variables();
                ["a", "b", "c"].map(|k| Vec::<f32>::try_from(&v[k]).unwrap())
            };
            let plain = run(|_| 1.0);
            // `b` frozen: it stays at 0, the others move exactly as without factors (the
            // update is elementwise, so splitting the fused pass changes nothing).
            let frozen = run(|k| if k == "b" { 0.0 } else { 1.0 });
            assert_eq!(frozen[1], [0.0, 0.0]);
            assert_eq!((&frozen[0], &frozen[2]), (&plain[0], &plain[2]));
            // Half the rate moves `c` less, but it moves.
            let half = run(|k| if k == "c" { 0.5 } else { 1.0 });
            assert!(
                half[2][0] > 0.0 && half[2][0] < plain[2][0],
                "{half:?} {plain:?}"
            );
        }
    }
}
