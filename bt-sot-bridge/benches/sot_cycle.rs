//! Criterion bench of the full control cycle on the four-level Panda stack.

use bt_sot_bridge::bench::{nominal_solver, states};
use criterion::{Criterion, criterion_group, criterion_main};
use sot_core::qp::{ActiveSetBackend, ClarabelBackend};
use sot_panda::Panda;

fn cycle(c: &mut Criterion) {
    let panda = Panda::new();
    let qs = states(&Panda::NEUTRAL, 2000, 0.2, 42);
    let mut g = c.benchmark_group("sot_cycle");
    let mut native = nominal_solver(&panda, ActiveSetBackend::default());
    let mut i = 0;
    g.bench_function("native", |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            let _ = std::hint::black_box(native.solve(&panda, &qs[i], 0.0));
        })
    });
    let mut clarabel = nominal_solver(&panda, ClarabelBackend::default());
    g.sample_size(20);
    g.bench_function("clarabel", |b| {
        b.iter(|| {
            i = (i + 1) % qs.len();
            let _ = std::hint::black_box(clarabel.solve(&panda, &qs[i], 0.0));
        })
    });
    g.finish();
}

criterion_group!(benches, cycle);
criterion_main!(benches);
