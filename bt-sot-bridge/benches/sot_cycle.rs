//! Criterion bench of the full control cycle on the four-level Panda stack.

use bt_sot_bridge::fixtures::{nominal_solver, states};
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

/// One `update` of each registered task type (built-ins and sot-geometry), including the
/// forward kinematics of its frame.
fn task_updates(c: &mut Criterion) {
    sot_geometry::link();
    let panda = Panda::new();
    let reg = sot_core::registry::Registry::with_linked();
    let qs = states(&Panda::NEUTRAL, 256, 0.2, 9);
    let mut g = c.benchmark_group("task_update");
    for (name, mut task) in bt_sot_bridge::fixtures::sample_tasks(&reg, &panda) {
        let d = task.dim();
        let (mut a, mut lb, mut ub) = (vec![0.0; d * 7], vec![0.0; d], vec![0.0; d]);
        let mut kin = sot_core::KinematicsCache::new(&panda);
        let mut i = 0;
        g.bench_function(&name, |b| {
            b.iter(|| {
                i = (i + 1) % qs.len();
                kin.reset(&qs[i]);
                let mut ctx = sot_core::TaskContext {
                    q: &qs[i],
                    time: 0.0,
                    robot: &panda,
                    kinematics: &mut kin,
                };
                let r = task.update(
                    &mut ctx,
                    &mut sot_core::TaskRows::new(&mut a, &mut lb, &mut ub, 7),
                );
                std::hint::black_box(r.is_ok())
            })
        });
    }
    g.finish();
}

criterion_group!(benches, cycle, task_updates);
criterion_main!(benches);
