//! sot-core against the golden data of an independent reference (`shared/reference/sot`).
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use nalgebra::{Isometry3, Matrix6xX};
use sot_bt_tests::{golden, vec_f64};
use sot_core::RobotModel;
use sot_core::qp::{ActiveSetBackend, ClarabelBackend, QpBackend};
use sot_core::spec::StackSpec;
use sot_panda::Panda;

fn check_pose(name: &str, pose: &Isometry3<f64>, expected: &serde_json::Value) -> f64 {
    let m = pose.to_homogeneous();
    let mut worst: f64 = 0.0;
    for (r, row) in expected.as_array().unwrap().iter().enumerate() {
        for (c, v) in vec_f64(row).iter().enumerate() {
            worst = worst.max((m[(r, c)] - v).abs());
        }
    }
    assert!(worst < 1e-9, "{name}: pose differs by {worst:e}");
    worst
}

fn check_jac(name: &str, jac: &Matrix6xX<f64>, expected: &serde_json::Value) {
    for (r, row) in expected.as_array().unwrap().iter().enumerate() {
        for (c, v) in vec_f64(row).iter().enumerate() {
            let d = (jac[(r, c)] - v).abs();
            assert!(d < 1e-9, "{name}: J[{r},{c}] differs by {d:e}");
        }
    }
}

#[test]
fn fk_and_jacobians_match_golden() {
    let g = golden();
    let panda = Panda::new();
    let cases = g["fk_cases"].as_array().unwrap();
    assert_eq!(cases.len(), 20);
    let mut pose = Isometry3::identity();
    let mut jac = Matrix6xX::zeros(7);
    for (i, case) in cases.iter().enumerate() {
        let q = vec_f64(&case["q"]);
        for (frame, tkey, jkey) in [
            ("flange", "T_flange", "J_flange"),
            ("tcp", "T_tcp", "J_tcp"),
        ] {
            let id = panda.frame_id(frame).unwrap();
            panda
                .frame_kinematics(&q, id, &mut pose, Some(&mut jac))
                .unwrap();
            check_pose(&format!("case {i} {frame}"), &pose, &case[tkey]);
            check_jac(&format!("case {i} {frame}"), &jac, &case[jkey]);
        }
    }
}

struct Miss {
    case: usize,
    why: String,
}

/// Runs every HQP case through `backend`; returns the misses. `strict` also compares qdot.
fn run_cases<B: QpBackend + Clone>(
    backend: B,
    residual_tol: f64,
    strict: bool,
) -> (usize, Vec<Miss>) {
    let g = golden();
    let panda = Panda::new();
    let cases = g["hqp_cases"].as_array().unwrap();
    let mut misses = Vec::new();
    let mut errors = 0;
    for (i, case) in cases.iter().enumerate() {
        let spec = StackSpec::from_value(&case["spec"]).unwrap();
        let mut solver = spec.solver(&panda, backend.clone()).unwrap();
        let q = vec_f64(&case["q"]);
        let qdot = match solver.solve(&panda, &q, 0.0) {
            Ok(v) => v.to_vec(),
            Err(e) => {
                assert!(solver.qdot().iter().all(|v| *v == 0.0));
                errors += 1;
                misses.push(Miss {
                    case: i,
                    why: format!("error: {e}"),
                });
                continue;
            }
        };
        let want_res = vec_f64(&case["residual_norms"]);
        let got_res: Vec<f64> = solver.levels().map(|l| l.residual_norm).collect();
        assert_eq!(got_res.len(), want_res.len());
        let worst_res = got_res
            .iter()
            .zip(&want_res)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // Slacks follow the same sign convention as the reference: w = A·qdot − b. They move
        // with qdot under the freeze tolerance, so they get the case's qdot tolerance, scaled
        // by the largest row norm of the stack (below 10 here).
        let qtol = case["suggested_qdot_tol"].as_f64().unwrap();
        for (k, (lv, want)) in solver
            .levels()
            .zip(case["slacks"].as_array().unwrap())
            .enumerate()
        {
            let want = vec_f64(want);
            assert_eq!(lv.slacks.len(), want.len(), "case {i} level {k}");
            if strict {
                for (a, b) in lv.slacks.iter().zip(&want) {
                    assert!(
                        (a - b).abs() < 1e-6 + 10.0 * qtol,
                        "case {i} level {k}: slack {a} vs {b}"
                    );
                }
            }
        }
        let want_qdot = vec_f64(&case["qdot"]);
        let worst_q = qdot
            .iter()
            .zip(&want_qdot)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        if worst_res > residual_tol || (strict && worst_q > qtol) {
            misses.push(Miss {
                case: i,
                why: format!(
                    "{}: residual diff {worst_res:.2e} (tol {residual_tol:e}), qdot diff {worst_q:.2e} (tol {qtol:.2e})",
                    case["scenario"]
                ),
            });
        }
    }
    (errors, misses)
}

#[test]
fn native_backend_matches_all_60_hqp_cases() {
    let (errors, misses) = run_cases(ActiveSetBackend::default(), 1e-6, true);
    for m in &misses {
        eprintln!("case {}: {}", m.case, m.why);
    }
    assert_eq!(errors, 0);
    assert!(misses.is_empty(), "{} of 60 cases missed", misses.len());
}

#[test]
fn clarabel_matches_or_errors_never_wrong() {
    let (errors, misses) = run_cases(ClarabelBackend::default(), 1e-5, false);
    let wrong: Vec<&Miss> = misses
        .iter()
        .filter(|m| !m.why.starts_with("error"))
        .collect();
    for m in &misses {
        eprintln!("clarabel case {}: {}", m.case, m.why);
    }
    eprintln!(
        "clarabel: {errors} of 60 cases returned an error, {} returned a wrong answer",
        wrong.len()
    );
    assert!(
        wrong.is_empty(),
        "clarabel returned {} wrong answers as successes",
        wrong.len()
    );
    // With the full KKT check, AlmostSolved answers are accepted; all 60 then pass.
    assert_eq!(errors, 0, "clarabel refused {errors} of 60 cases");
}
