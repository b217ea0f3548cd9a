//! Criterion benchmarks of the standard scenarios S1 and S2 (docs/model.md, "The standard scenarios") at the default
//! tolerance and at the tolerance used for CVODE's comparison figure.

use criterion::{criterion_group, criterion_main, Criterion};
use pneuhyd::scenarios::{s1, s2};
use pneuhyd::simulate::{simulate, SimOptions, DEFAULT_RTOL};
use std::hint::black_box;

fn scenarios(c: &mut Criterion) {
    for sc in [s1(), s2()] {
        let times = sc.times();
        for rtol in [DEFAULT_RTOL, 1e-7] {
            let opts = SimOptions {
                rtol,
                ..Default::default()
            };
            c.bench_function(&format!("{} rtol {rtol:e}", sc.name), |b| {
                b.iter(|| simulate(&sc.rig, &sc.law, sc.start, black_box(&times), &opts).unwrap())
            });
        }
    }
}

criterion_group!(benches, scenarios);
criterion_main!(benches);
