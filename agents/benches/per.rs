//! Prioritized replay at the paper's scale and twice it: one `sample` of 64 plus one
//! `update_priorities` of those 64, on a full buffer of 100k slots (10k demonstrations), and a
//! `push` into the full buffer under each replacement policy.

use criterion::{Criterion, criterion_group, criterion_main};
use ocirl_agents::per::{PerConfig, PrioritizedReplay, Replacement};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

const CAPACITY: usize = 100_000;
const N_DEMO: usize = 10_000;
const BATCH: usize = 64;

fn full_buffer(replacement: Replacement) -> PrioritizedReplay<u32> {
    let mut per = PrioritizedReplay::new(PerConfig {
        capacity: CAPACITY,
        replacement,
        ..PerConfig::default()
    })
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for i in 0..N_DEMO {
        per.push_demo(i as u32).unwrap();
    }
    for i in N_DEMO..CAPACITY {
        per.push_with_td(i as u32, rng.random::<f64>() * 2.0)
            .unwrap();
    }
    per
}

fn bench(c: &mut Criterion) {
    let mut per = full_buffer(Replacement::Oldest);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let tds: Vec<f32> = (0..BATCH).map(|i| (i as f32 * 0.37).sin()).collect();
    c.bench_function("per_sample_update_b64_cap100k", |b| {
        b.iter(|| {
            let s = per.sample(BATCH, 0.6, &mut rng).unwrap();
            per.update_priorities(black_box(&s.indices), &tds).unwrap();
            black_box(s.weights[0])
        })
    });
    for replacement in [Replacement::Oldest, Replacement::LowestPriority] {
        let mut per = full_buffer(replacement);
        let mut k = 0u32;
        c.bench_function(&format!("per_push_full_cap100k_{replacement:?}"), |b| {
            b.iter(|| {
                k = k.wrapping_add(1);
                black_box(per.push_with_td(k, (k % 13) as f64 * 0.1).unwrap())
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
