//! Optimisers over a `VarStore`'s trainable variables whose state can be saved: RMSprop (A2C,
//! PyTorch / SB3 semantics) and Adam (BC). tch's built-in optimisers keep their state inside
//! libtorch where it cannot be read back, so a resumed run would restart their moments; these
//! keep every moment as a named tensor and write it to `.safetensors`.
//!
//! Variables are addressed by their `VarStore` names (sorted), so a state file fits any store
//! built by the same constructor, and a mismatch is an error naming the tensor.

use std::collections::BTreeMap;
use std::path::Path;

use tch::nn::VarStore;
use tch::{Kind, Tensor};

use crate::train::TrainError;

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
    /// Trainable variables by name (shallow clones sharing storage with the store).
    params: BTreeMap<String, Tensor>,
    /// First moments (Adam) by name.
    m: BTreeMap<String, Tensor>,
    /// Second moments (RMSprop's square average, Adam's v) by name.
    v: BTreeMap<String, Tensor>,
    /// Steps taken.
    steps: u64,
}

impl Optimizer {
    /// An optimiser over every trainable variable of `vs`, with zeroed state.
    pub fn new(vs: &VarStore, kind: OptimKind, lr: f64) -> Self {
        let params: BTreeMap<String, Tensor> = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .collect();
        let zeros = |p: &BTreeMap<String, Tensor>| {
            p.iter()
                .map(|(k, t)| (k.clone(), t.zeros_like().detach()))
                .collect()
        };
        Optimizer {
            kind,
            lr,
            m: zeros(&params),
            v: zeros(&params),
            params,
            steps: 0,
        }
    }

    /// Sets the learning rate.
    pub fn set_lr(&mut self, lr: f64) {
        self.lr = lr;
    }

    /// Zeroes every gradient.
    pub fn zero_grad(&mut self) {
        for p in self.params.values() {
            let mut g = p.grad();
            if g.defined() {
                let _ = g.detach_().zero_();
            }
        }
    }

    /// The global L2 norm of the gradients (0 where a variable has none).
    pub fn grad_norm(&self) -> f64 {
        let mut sq = 0.0;
        for p in self.params.values() {
            let g = p.grad();
            if g.defined() {
                sq += g.square().sum(Kind::Double).double_value(&[]);
            }
        }
        sq.sqrt()
    }

    /// Scales the gradients so that their global norm is at most `max_norm` (PyTorch's
    /// `clip_grad_norm_`: factor `max_norm / (norm + 1e-6)` when above); returns the norm
    /// before clipping.
    pub fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        let norm = self.grad_norm();
        let coef = max_norm / (norm + 1e-6);
        if coef < 1.0 {
            tch::no_grad(|| {
                for p in self.params.values() {
                    let mut g = p.grad();
                    if g.defined() {
                        let _ = g.g_mul_scalar_(coef);
                    }
                }
            });
        }
        norm
    }

    /// One gradient-descent step on `loss` with the gradient norm clipped at `max_norm`;
    /// returns the norm before clipping.
    pub fn descend(&mut self, loss: &Tensor, max_norm: f64) -> f64 {
        self.zero_grad();
        loss.backward();
        let norm = self.clip_grad_norm(max_norm);
        self.step();
        norm
    }

    /// One update from the current gradients (variables without a gradient are skipped).
    pub fn step(&mut self) {
        self.steps += 1;
        let t = self.steps as i32;
        let lr = self.lr;
        tch::no_grad(|| {
            for (name, p) in &self.params {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let mut p = p.shallow_clone();
                let v = self.v.get_mut(name).expect("state for every param");
                match self.kind {
                    OptimKind::RmsProp { alpha, eps } => {
                        let _ = v.g_mul_scalar_(alpha);
                        let _ = v.g_add_(&(g.square() * (1.0 - alpha)));
                        let denom = v.sqrt() + eps;
                        let _ = p.g_sub_(&(&g / denom * lr));
                    }
                    OptimKind::Adam => {
                        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8);
                        let m = self.m.get_mut(name).expect("state for every param");
                        let _ = m.g_mul_scalar_(b1);
                        let _ = m.g_add_(&(&g * (1.0 - b1)));
                        let _ = v.g_mul_scalar_(b2);
                        let _ = v.g_add_(&(g.square() * (1.0 - b2)));
                        let bc1 = 1.0 - b1.powi(t);
                        let bc2 = 1.0 - b2.powi(t);
                        let denom = (&*v / bc2).sqrt() + eps;
                        let _ = p.g_sub_(&(&*m / denom * (lr / bc1)));
                    }
                }
            }
        });
    }

    /// Writes the state to `path` (`.safetensors`) as named tensors: `m.<name>`, `v.<name>`
    /// and `steps` (Int64 scalar).
    pub fn save(&self, path: &Path) -> Result<(), TrainError> {
        let mut out: Vec<(String, Tensor)> = Vec::new();
        for (k, t) in &self.m {
            out.push((format!("m.{k}"), t.shallow_clone()));
        }
        for (k, t) in &self.v {
            out.push((format!("v.{k}"), t.shallow_clone()));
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
        let file: BTreeMap<String, Tensor> = tensors.into_iter().collect();
        let expected = 2 * self.params.len() + 1;
        if file.len() != expected {
            return Err(corrupt(format!(
                "optimizer state has {} tensors, expected {expected}",
                file.len()
            )));
        }
        for (prefix, map) in [("m", &self.m), ("v", &self.v)] {
            for (k, t) in map {
                let key = format!("{prefix}.{k}");
                let f = file
                    .get(&key)
                    .ok_or_else(|| corrupt(format!("optimizer state lacks `{key}`")))?;
                if f.size() != t.size() || f.kind() != t.kind() {
                    return Err(corrupt(format!(
                        "optimizer state `{key}` is {:?} {:?}, expected {:?} {:?}",
                        f.kind(),
                        f.size(),
                        t.kind(),
                        t.size()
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
            for (prefix, map) in [("m", &mut self.m), ("v", &mut self.v)] {
                for (k, t) in map.iter_mut() {
                    t.copy_(&file[&format!("{prefix}.{k}")]);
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
}
