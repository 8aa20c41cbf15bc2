//! The statistics behind Table 1: a mean over training seeds and its 95% interval by a
//! two-level (hierarchical) percentile bootstrap.
//!
//! **Statistic.** For a cell (algorithm x town) the data are, per training seed, the values of
//! its evaluation episodes (1/0 for success, or route completion). The estimate is the mean
//! over seeds of each seed's episode mean, so every seed weighs the same whatever its episode
//! count.
//!
//! **Interval.** Each of `resamples` bootstrap replicates draws the seeds with replacement,
//! then, for each drawn seed, its episodes with replacement, and computes the statistic; the
//! interval is the 2.5% and 97.5% quantiles of the replicates (linear interpolation between
//! order statistics, "type 7"). Resampling both levels makes the interval carry the spread
//! between training runs as well as the finite number of episodes. The RNG is ChaCha8 seeded
//! from the profile, so an interval repeats exactly.
//!
//! **Limits, stated.** With 2 seeds (quick profile) the seed level is crude: the replicates
//! can only mix the two runs. When every episode of every seed succeeded (or failed), the
//! bootstrap interval collapses to a point; the table therefore also reports the Wilson
//! interval of the pooled episodes ([`ocirl_agents::eval::wilson_interval`]), which does not.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The mean of each seed's episode mean; `None` when no seed has an episode.
pub fn mean_of_seed_means(seeds: &[Vec<f64>]) -> Option<f64> {
    let means: Vec<f64> = seeds.iter().filter_map(|s| mean(s)).collect();
    mean(&means)
}

/// The plain mean; `None` for no values.
pub fn mean(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        None
    } else {
        Some(v.iter().sum::<f64>() / v.len() as f64)
    }
}

/// The 95% two-level percentile bootstrap interval of [`mean_of_seed_means`] (module docs);
/// seeds without episodes are left out; `None` when none is left or `resamples` is 0.
pub fn bootstrap_ci95(seeds: &[Vec<f64>], resamples: usize, rng_seed: u64) -> Option<[f64; 2]> {
    let seeds: Vec<&Vec<f64>> = seeds.iter().filter(|s| !s.is_empty()).collect();
    if seeds.is_empty() || resamples == 0 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
    let mut stats = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        let mut total = 0.0;
        for _ in 0..seeds.len() {
            let s = seeds[rng.random_range(0..seeds.len())];
            let mut sum = 0.0;
            for _ in 0..s.len() {
                sum += s[rng.random_range(0..s.len())];
            }
            total += sum / s.len() as f64;
        }
        stats.push(total / seeds.len() as f64);
    }
    stats.sort_by(f64::total_cmp);
    Some([quantile(&stats, 0.025), quantile(&stats, 0.975)])
}

/// The `p` quantile of sorted, non-empty `v` by linear interpolation between order statistics
/// (Hyndman & Fan type 7, numpy's default): position `(n - 1) p`.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    debug_assert!(!sorted.is_empty());
    let h = (sorted.len() - 1) as f64 * p.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bools(pattern: &[u8]) -> Vec<f64> {
        pattern.iter().map(|&b| f64::from(b)).collect()
    }

    #[test]
    fn mean_of_seed_means_weighs_seeds_equally() {
        // 2/4 and 1/1: the pooled rate would be 3/5 = 0.6, the seed mean is 0.75.
        let seeds = vec![bools(&[1, 1, 0, 0]), bools(&[1])];
        assert_eq!(mean_of_seed_means(&seeds), Some(0.75));
        assert_eq!(mean_of_seed_means(&[vec![], bools(&[1, 0])]), Some(0.5));
        assert_eq!(mean_of_seed_means(&[]), None);
        assert_eq!(mean_of_seed_means(&[vec![]]), None);
    }

    #[test]
    fn quantile_interpolates_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        // (n - 1) p = 0.075 -> 1 + 0.075 (1); 2.925 -> 3 + 0.925 (1).
        assert!((quantile(&v, 0.025) - 1.075).abs() < 1e-12);
        assert!((quantile(&v, 0.975) - 3.925).abs() < 1e-12);
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert_eq!(quantile(&[5.0], 0.3), 5.0);
    }

    #[test]
    fn constant_data_gives_a_point_interval() {
        let seeds = vec![bools(&[1, 1, 1]), bools(&[1, 1])];
        assert_eq!(bootstrap_ci95(&seeds, 500, 1), Some([1.0, 1.0]));
        assert_eq!(bootstrap_ci95(&[], 500, 1), None);
        assert_eq!(bootstrap_ci95(&seeds, 0, 1), None);
    }

    #[test]
    fn seed_spread_is_carried_into_the_interval() {
        // One seed always fails, the other always succeeds: episodes resample to themselves,
        // seeds resample to {0,0}, {0,1}, {1,0}, {1,1}, so the replicates are 0, 0.5 and 1
        // with probabilities 1/4, 1/2, 1/4 and the 95% interval is [0, 1].
        let seeds = vec![bools(&[0; 50]), bools(&[1; 50])];
        let ci = bootstrap_ci95(&seeds, 2000, 3).unwrap();
        assert_eq!(ci, [0.0, 1.0]);
        assert_eq!(mean_of_seed_means(&seeds), Some(0.5));
    }

    #[test]
    fn one_seed_matches_the_binomial_spread() {
        // 50 of 100: the episode bootstrap's 95% interval is about 0.5 -+ 1.96 * 0.05.
        let mut v = bools(&[1; 50]);
        v.extend(bools(&[0; 50]));
        let [lo, hi] = bootstrap_ci95(&[v], 4000, 11).unwrap();
        assert!(
            (lo - 0.402).abs() < 0.03 && (hi - 0.598).abs() < 0.03,
            "{lo} {hi}"
        );
    }

    #[test]
    fn the_interval_repeats_for_a_seed_and_changes_with_it() {
        let seeds = vec![bools(&[1, 0, 1, 1, 0, 1]), bools(&[0, 0, 1, 1])];
        let a = bootstrap_ci95(&seeds, 1000, 5);
        assert_eq!(a, bootstrap_ci95(&seeds, 1000, 5));
        assert_ne!(a, bootstrap_ci95(&seeds, 1000, 6));
        let [lo, hi] = a.unwrap();
        let m = mean_of_seed_means(&seeds).unwrap();
        assert!(lo <= m && m <= hi);
    }
}
