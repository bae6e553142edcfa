//! Near rank deficiency the answer is continuous away from the rank tolerance: two equality
//! rows `a` and `a + δ·r` of one level count as one row once δ is below 1e-9 relative (the
//! reference's rank tolerance), and as two above; on each side, a small change of δ makes a
//! small change of qdot, and the lower level keeps what it got.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use sot_core::HierarchicalSolver;
use sot_core::tasks::LinearTask;
use sot_planar::Planar;

const N: usize = 7;

const A: [f64; N] = [1.0, 0.5, -0.3, 0.2, 0.0, 0.1, -0.4];
const R: [f64; N] = [0.0, 1.0, 0.0, -1.0, 0.5, 0.0, 0.3];

/// qdot and the lower level's residual for a given δ.
fn solve(delta: f64) -> (Vec<f64>, f64) {
    solve_with(&A, &R, delta)
}

fn solve_with(a: &[f64; N], r: &[f64; N], delta: f64) -> (Vec<f64>, f64) {
    let robot = Planar::new(N, 0.3);
    let mut rows = a.to_vec();
    rows.extend(a.iter().zip(r).map(|(x, y)| x + delta * y));
    let mut s = HierarchicalSolver::new();
    // Level 1: the two nearly equal rows, asking for values that agree to within δ.
    s.add_task(
        1,
        Box::new(
            LinearTask::new(
                "pair",
                N,
                rows,
                vec![0.3, 0.3 + delta],
                vec![0.3, 0.3 + delta],
            )
            .unwrap(),
        ),
    );
    // Level 2: a velocity along r (and elsewhere).
    let mut eye = vec![0.0; N * N];
    for i in 0..N {
        eye[i * N + i] = 1.0;
    }
    let want: Vec<f64> = r.iter().map(|v| 2.0 * v + 0.1).collect();
    s.add_task(
        2,
        Box::new(LinearTask::new("move", N, eye, want.clone(), want).unwrap()),
    );
    let q = s.solve(&robot, &[0.0; N], 0.0).unwrap().to_vec();
    let res = s.levels().nth(1).unwrap().residual_norm;
    (q, res)
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn qdot_is_continuous_on_each_side_of_the_rank_tolerance() {
    let (q0, r0) = solve(0.0);
    for delta in [1e-11, 1e-12, 1e-13] {
        let (q, r) = solve(delta);
        println!(
            "δ {delta:e}: ‖qdot − qdot(0)‖ = {:e}, residual {r:.6} vs {r0:.6}",
            dist(&q, &q0)
        );
        assert!(
            dist(&q, &q0) < 1e-3,
            "δ {delta:e}: qdot jumps by {}",
            dist(&q, &q0)
        );
        assert!((r - r0).abs() < 1e-3, "δ {delta:e}: residual {r} vs {r0}");
    }
    let (q7, _) = solve(1e-7);
    for delta in [1e-6, 1e-7, 1e-8] {
        let (q, _) = solve(delta);
        println!("δ {delta:e}: ‖qdot − qdot(1e-7)‖ = {:e}", dist(&q, &q7));
        assert!(
            dist(&q, &q7) < 1e-3,
            "δ {delta:e}: qdot jumps by {}",
            dist(&q, &q7)
        );
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(100))]

    /// The same law for any pair of rows and any pull: below the band the answer is the
    /// single row's, above it the two rows', and it moves by little on each side.
    #[test]
    fn continuity_holds_for_any_rows(
        a in proptest::array::uniform7(-1.0f64..1.0),
        r in proptest::array::uniform7(-1.0f64..1.0),
    ) {
        let na = a.iter().map(|v| v * v).sum::<f64>().sqrt();
        let nr = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        proptest::prop_assume!(na > 0.3 && nr > 0.3);
        let (q0, _) = solve_with(&a, &r, 0.0);
        for delta in [1e-11, 1e-12, 1e-13] {
            let (q, _) = solve_with(&a, &r, delta);
            proptest::prop_assert!(dist(&q, &q0) < 1e-3, "δ {:e}: {}", delta, dist(&q, &q0));
        }
        let (q7, _) = solve_with(&a, &r, 1e-7);
        for delta in [1e-6, 1e-8] {
            let (q, _) = solve_with(&a, &r, delta);
            proptest::prop_assert!(dist(&q, &q7) < 1e-3, "δ {:e}: {}", delta, dist(&q, &q7));
        }
    }
}
