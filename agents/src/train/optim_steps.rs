//! The optimisers' updates as single passes over flat CPU buffers, computing what the libtorch
//! op chains of [`super::optim`] compute, operation by operation.
//!
//! An update of a few hundred thousand parameters is memory-bound: each libtorch op reads and
//! writes the whole buffer (and its `sqrt` goes through MKL's slower vector-math path), so the
//! nine ops of an RMSprop step cost ~370 us where one pass costs a fraction. Each expression
//! below is one libtorch op of the chain with its rounding: `f32` operations (libtorch computes
//! `float` tensors with `float` scalars, each op rounded once) and no fused multiply-add (Rust
//! never contracts). The one difference is `sqrt`: here IEEE's, correctly rounded on every
//! CPU; libtorch's goes through MKL's "high accuracy" vector sqrt, which is within 1 ulp and
//! CPU-dependent. So the moments are bit for bit the op chain's, and a parameter update
//! differs from it by at most 1 ulp in ~0.1% of the elements (`tests` pins both).

/// RMSprop (PyTorch's): `v = v a + (g g)(1 - a); p = p - (g / (sqrt(v) + eps)) lr`.
pub fn rmsprop(p: &mut [f32], g: &[f32], v: &mut [f32], alpha: f64, eps: f64, lr: f64) {
    let (a, one_minus_a, eps, lr) = (alpha as f32, (1.0 - alpha) as f32, eps as f32, lr as f32);
    for ((p, &g), v) in p.iter_mut().zip(g).zip(v.iter_mut()) {
        let avg = *v * a + (g * g) * one_minus_a;
        *v = avg;
        *p -= (g / (avg.sqrt() + eps)) * lr;
    }
}

/// Adam step `t` (from 1) with bias correction, betas `(b1, b2)`:
/// `m = m b1 + g (1 - b1); v = v b2 + (g g)(1 - b2);
/// p = p - (m / (sqrt(v / bc2) + eps)) (lr / bc1)`.
#[allow(clippy::too_many_arguments)]
pub fn adam(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    (b1, b2, eps): (f64, f64, f64),
    lr: f64,
    t: i32,
) {
    let bc1 = 1.0 - b1.powi(t);
    let bc2 = 1.0 - b2.powi(t);
    let step = (lr / bc1) as f32;
    let (b1f, omb1, b2f, omb2) = (b1 as f32, (1.0 - b1) as f32, b2 as f32, (1.0 - b2) as f32);
    let (bc2, eps) = (bc2 as f32, eps as f32);
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let mean = *m * b1f + g * omb1;
        let sq = *v * b2f + (g * g) * omb2;
        *m = mean;
        *v = sq;
        *p -= (mean / ((sq / bc2).sqrt() + eps)) * step;
    }
}

/// Clamps every element to `[-eps, eps]` (libtorch's `clamp_`; exact); returns how many it
/// changed.
pub fn clamp(g: &mut [f32], eps: f32) -> usize {
    let mut changed = 0;
    for x in g.iter_mut() {
        let c = x.clamp(-eps, eps);
        changed += usize::from(c != *x);
        *x = c;
    }
    changed
}

/// `sum g^2`: each square rounded to `f32` (as libtorch's `square()`), summed in `f64` in a
/// fixed order (eight interleaved partial sums, then their sum), so that the result is a
/// function of `g` alone.
pub fn sum_squares(g: &[f32]) -> f64 {
    let mut acc = [0f64; 8];
    let chunks = g.chunks_exact(8);
    let tail = chunks.remainder();
    for c in chunks {
        for (a, &x) in acc.iter_mut().zip(c) {
            *a += f64::from(x * x);
        }
    }
    for (a, &x) in acc.iter_mut().zip(tail) {
        *a += f64::from(x * x);
    }
    acc.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Kind, Tensor};

    fn data(n: usize, seed: u64) -> Vec<f32> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random_range(-2.0f32..2.0)).collect()
    }

    /// Panics at the first element where `ours` and the tensor differ in any bit.
    fn assert_same(what: &str, ours: &[f32], theirs: &Tensor) {
        let theirs = Vec::<f32>::try_from(theirs).unwrap();
        assert_eq!(ours.len(), theirs.len(), "{what}: lengths");
        let differ = ours
            .iter()
            .zip(&theirs)
            .filter(|(a, b)| a.to_bits() != b.to_bits());
        let n = differ.clone().count();
        if let Some((i, (a, b))) = ours
            .iter()
            .zip(&theirs)
            .enumerate()
            .find(|(_, (a, b))| a.to_bits() != b.to_bits())
        {
            panic!(
                "{what}: {n} of {} differ, first at {i}: {a:e} vs {b:e}",
                ours.len()
            );
        }
    }

    /// Panics unless every element is within 1 ulp and fewer than 1% differ at all (the
    /// square roots: see the module docs).
    fn assert_within_an_ulp(what: &str, ours: &[f32], theirs: &Tensor) {
        let theirs = Vec::<f32>::try_from(theirs).unwrap();
        let ulps: Vec<u32> = ours
            .iter()
            .zip(&theirs)
            .map(|(a, b)| (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32)
            .collect();
        let differ = ulps.iter().filter(|&&u| u > 0).count();
        assert!(
            ulps.iter().all(|&u| u <= 1),
            "{what}: more than 1 ulp apart"
        );
        assert!(
            differ * 100 < ours.len(),
            "{what}: {differ} of {} differ",
            ours.len()
        );
    }

    #[test]
    fn rmsprop_is_the_op_chain() {
        let n = 4099;
        let (mut p, g) = (data(n, 1), data(n, 2));
        let mut v: Vec<f32> = data(n, 3).iter().map(|x| x.abs()).collect();
        let (tp, tg) = (Tensor::from_slice(&p), Tensor::from_slice(&g));
        let mut tv = Tensor::from_slice(&v);
        let mut tp2 = tp.copy();
        for _ in 0..3 {
            let (alpha, eps, lr) = (0.99, 1e-5, 7e-4);
            let _ = tv.g_mul_scalar_(alpha);
            let _ = tv.g_add_(&(tg.square() * (1.0 - alpha)));
            let denom = tv.sqrt() + eps;
            let _ = tp2.g_sub_(&(&tg / denom * lr));
            rmsprop(&mut p, &g, &mut v, alpha, eps, lr);
        }
        assert_same("v", &v, &tv);
        assert_within_an_ulp("p", &p, &tp2);
    }

    #[test]
    fn adam_is_the_op_chain() {
        let n = 4099;
        let (mut p, g) = (data(n, 4), data(n, 5));
        let (mut m, mut v) = (vec![0f32; n], vec![0f32; n]);
        let mut tp = Tensor::from_slice(&p);
        let tg = Tensor::from_slice(&g);
        let (mut tm, mut tv) = (tg.zeros_like(), tg.zeros_like());
        let lr = 3e-4;
        for t in 1..=4 {
            let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8);
            let _ = tm.g_mul_scalar_(b1);
            let _ = tm.g_add_(&(&tg * (1.0 - b1)));
            let _ = tv.g_mul_scalar_(b2);
            let _ = tv.g_add_(&(tg.square() * (1.0 - b2)));
            let bc1 = 1.0 - b1.powi(t);
            let bc2 = 1.0 - b2.powi(t);
            let denom = (&tv / bc2).sqrt() + eps;
            let _ = tp.g_sub_(&(&tm / denom * (lr / bc1)));
            adam(&mut p, &g, &mut m, &mut v, (b1, b2, eps), lr, t);
        }
        assert_same("m", &m, &tm);
        assert_same("v", &v, &tv);
        assert_within_an_ulp("p", &p, &tp);
    }

    #[test]
    fn clamp_is_libtorchs_and_counts_what_it_changed() {
        let g = data(1001, 7);
        let mut ours = g.clone();
        let changed = clamp(&mut ours, 0.5);
        let theirs = Tensor::from_slice(&g).clamp(-0.5, 0.5);
        assert_same("clamp", &ours, &theirs);
        assert_eq!(changed, g.iter().filter(|x| x.abs() > 0.5).count());
    }

    #[test]
    fn sum_of_squares_matches_a_double_sum() {
        let g = data(1003, 6);
        let ours = sum_squares(&g);
        let theirs = Tensor::from_slice(&g)
            .square()
            .sum(Kind::Double)
            .double_value(&[]);
        assert!(
            (ours - theirs).abs() <= 1e-12 * theirs,
            "{ours} vs {theirs}"
        );
    }
}
