//! Query speed on town1: `cargo bench -p ocirl-towns --bench queries`.
//!
//! Each iteration answers one query at the next of 4096 fixed points spread over the town
//! (uniform over its bounds, and near the lanes, where a car is).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ocirl_towns::{RouteKind, Town, Vec2};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn points(town: &Town, near_lanes: bool) -> Vec<Vec2> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (lo, hi) = town.bounds();
    (0..4096)
        .map(|_| {
            if near_lanes {
                let lane = &town.lanes()[rng.random_range(0..town.lanes().len())];
                let s = rng.random_range(0.0..lane.length());
                let p = lane.centerline.point_at(s);
                [
                    p[0] + rng.random_range(-2.0..2.0),
                    p[1] + rng.random_range(-2.0..2.0),
                ]
            } else {
                [
                    rng.random_range(lo[0]..hi[0]),
                    rng.random_range(lo[1]..hi[1]),
                ]
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let town = Town::preset("town1").expect("town1");
    let uniform = points(&town, false);
    let near = points(&town, true);
    let mut k = 0usize;
    let mut next = |pts: &[Vec2]| {
        k = (k + 1) & 4095;
        pts[k]
    };
    c.bench_function("town1/nearest_lane (near lanes)", |b| {
        b.iter(|| black_box(town.nearest_lane(black_box(next(&near)))))
    });
    c.bench_function("town1/nearest_lane (uniform)", |b| {
        b.iter(|| black_box(town.nearest_lane(black_box(next(&uniform)))))
    });
    c.bench_function("town1/nearest_lane_with_heading", |b| {
        b.iter(|| black_box(town.nearest_lane_with_heading(black_box(next(&near)), 1.0)))
    });
    c.bench_function("town1/area", |b| {
        b.iter(|| black_box(town.area(black_box(next(&near)))))
    });
    let route = town
        .sample_route(RouteKind::Navigation, 600.0, 1)
        .expect("route");
    let path: Vec<(Vec2, f64)> = (0..4096)
        .map(|i| {
            let s = route.length() * i as f64 / 4096.0;
            (route.path().point_at(s), s)
        })
        .collect();
    let mut i = 0usize;
    c.bench_function("town1/route.project (with hint)", |b| {
        b.iter(|| {
            i = (i + 1) & 4095;
            let (p, s) = path[i];
            black_box(route.project(black_box(p), Some(s - 1.0)))
        })
    });
    c.bench_function("town1/build from layout", |b| {
        let layout = town.layout().unwrap().clone();
        b.iter(|| black_box(Town::from_layout(&layout).expect("valid")))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
