//! The template's own tests: copy them with the crate. The row must be −∂d/∂q (checked by
//! central differences), the bound Kp·d, and bad parameters must name themselves.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use custom_task_plugin::KeepInSphere;
use proptest::prelude::*;
use sot_core::RobotModel;
use sot_panda::Panda;

/// (row, upper bound) of the task at `q`: `sot_core::rows_at` evaluates a task on its own.
fn update(task: &mut KeepInSphere, robot: &dyn RobotModel, q: &[f64]) -> (Vec<f64>, f64) {
    let r = sot_core::rows_at(task, robot, q, 0.0).unwrap();
    (r.a, r.ub[0])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// With d = radius − ‖p − center‖, the row is −∂d/∂q and the bound is gain·d.
    #[test]
    fn row_is_minus_the_margin_gradient(
        dq in prop::collection::vec(-0.5f64..0.5, 7),
        center in prop::array::uniform3(-0.5f64..0.5),
        radius in 0.05f64..1.0,
        gain in 0.1f64..10.0,
    ) {
        let panda = Panda::new();
        let q: Vec<f64> = Panda::NEUTRAL.iter().zip(&dq).map(|(a, b)| a + b).collect();
        let mk = || KeepInSphere::new(&panda, "tcp", center, radius, gain).unwrap();
        let mut t = mk();
        let (a, ub) = update(&mut t, &panda, &q);
        prop_assert!((ub - gain * t.margin()).abs() < 1e-12);
        let h = 1e-6;
        for j in 0..7 {
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let (mut tp, mut tm) = (mk(), mk());
            update(&mut tp, &panda, &qp);
            update(&mut tm, &panda, &qm);
            let grad = (tp.margin() - tm.margin()) / (2.0 * h);
            prop_assert!((a[j] + grad).abs() < 1e-6, "joint {}: row {} vs −∂d/∂q {}", j, a[j], -grad);
        }
    }
}

#[test]
fn bad_parameters_name_themselves() {
    let panda = Panda::new();
    for (center, radius, gain, name) in [
        ([0.0; 3], -1.0, 1.0, "radius"),
        ([0.0; 3], f64::NAN, 1.0, "radius"),
        ([f64::NAN, 0.0, 0.0], 0.1, 1.0, "center"),
        ([0.0; 3], 0.1, -1.0, "gain"),
    ] {
        let e = KeepInSphere::new(&panda, "tcp", center, radius, gain)
            .err()
            .unwrap();
        assert!(e.to_string().contains(name), "{name}: {e}");
    }
    let e = KeepInSphere::new(&panda, "nose", [0.0; 3], 0.1, 1.0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("nose"), "{e}");
}
