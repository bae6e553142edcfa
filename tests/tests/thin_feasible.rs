//! No false "infeasible": on thin, degenerate feasible sets the native backend finds a point.
//!
//! Every case is built around a feasible point `x0` chosen first: pinned pairs (two opposing
//! inequalities `c·x ≥ c·x0` and `c·x ≤ c·x0`), degenerate cones (several inequalities
//! through `x0`), equalities through `x0`, and loose rows, with costs scaled by gains up to
//! 1e4. A feasible point exists by construction, so `Infeasible` is always wrong.
//!
//! `THIN_CASES=6000 cargo test --release -p sot-bt-tests --test thin_feasible -- --nocapture`
//! runs the large set (the default is a CI-sized one).
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use sot_core::qp::{ActiveSetBackend, ActiveSetSettings, QpBackend, QpError, QpProblem};

/// xorshift64*: a fixed sequence, so that every run (and every version of the solver) sees
/// the same cases.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    /// Uniform in [−1, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

struct Case {
    n: usize,
    h: Vec<f64>,
    g: Vec<f64>,
    c: Vec<f64>,
    l: Vec<f64>,
    u: Vec<f64>,
    x0: Vec<f64>,
}

fn case(rng: &mut Rng) -> Case {
    let n = 2 + rng.below(9);
    let x0: Vec<f64> = (0..n).map(|_| rng.unit()).collect();
    // H = MᵀM + ε·I, conditioned by the gain.
    let gain = [1.0, 100.0, 1e4][rng.below(3)];
    let mut h = vec![0.0; n * n];
    let k = 1 + rng.below(n);
    let m: Vec<f64> = (0..k * n).map(|_| rng.unit()).collect();
    for i in 0..n {
        for j in 0..n {
            h[i * n + j] = (0..k).map(|r| m[r * n + i] * m[r * n + j]).sum::<f64>();
        }
        h[i * n + i] += [1e-6, 1e-3, 1.0][rng.below(3)];
    }
    let g: Vec<f64> = (0..n).map(|_| gain * rng.unit()).collect();
    let (mut c, mut l, mut u) = (Vec::new(), Vec::new(), Vec::new());
    let row = |rng: &mut Rng| -> Vec<f64> {
        let scale = [1e-3, 1.0, 1e3][rng.below(3)];
        (0..n).map(|_| scale * rng.unit()).collect()
    };
    let at = |r: &[f64]| r.iter().zip(&x0).map(|(a, b)| a * b).sum::<f64>();
    for _ in 0..rng.below(4) {
        // A pinned pair, as two rows.
        let r = row(rng);
        let v = at(&r);
        c.extend_from_slice(&r);
        l.push(v);
        u.push(f64::INFINITY);
        c.extend_from_slice(&r);
        l.push(f64::NEG_INFINITY);
        u.push(v);
    }
    for _ in 0..rng.below(5) {
        // A degenerate cone: rows through x0.
        let r = row(rng);
        let v = at(&r);
        c.extend_from_slice(&r);
        l.push(f64::NEG_INFINITY);
        u.push(v);
    }
    if rng.below(3) == 0 {
        // An equality through x0, and the same row again, scaled.
        let r = row(rng);
        let v = at(&r);
        c.extend_from_slice(&r);
        l.push(v);
        u.push(v);
        let s = 1.0 + rng.unit().abs();
        c.extend(r.iter().map(|a| a * s));
        l.push(v * s);
        u.push(v * s);
    }
    for _ in 0..rng.below(4) {
        // Loose rows.
        let r = row(rng);
        let v = at(&r);
        let margin = rng.unit().abs() * r.iter().map(|a| a.abs()).sum::<f64>();
        c.extend_from_slice(&r);
        l.push(v - margin);
        u.push(v + margin);
    }
    Case {
        n,
        h,
        g,
        c,
        l,
        u,
        x0,
    }
}

#[test]
fn thin_feasible_sets_are_never_called_infeasible() {
    let cases: usize = std::env::var("THIN_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(400);
    let mut rng = Rng(0x005e_ed0f_7417);
    let mut backend = ActiveSetBackend::default();
    // The same cases without the Clarabel check of the error path, for the record.
    let mut alone = ActiveSetBackend::new(ActiveSetSettings {
        cross_check: false,
        ..ActiveSetSettings::default()
    });
    let mut alone_failed = 0;
    let mut false_infeasible = Vec::new();
    let mut other = Vec::new();
    let mut violating = Vec::new();
    for i in 0..cases {
        let k = case(&mut rng);
        let qp = QpProblem {
            n: k.n,
            h: &k.h,
            g: &k.g,
            c: &k.c,
            l: &k.l,
            u: &k.u,
        };
        // The constructed point really is feasible (to rounding).
        for r in 0..qp.m() {
            let v: f64 = qp.row(r).iter().zip(&k.x0).map(|(a, b)| a * b).sum();
            let s = 1e-12 * (1.0 + v.abs());
            assert!(v >= qp.l[r] - s && v <= qp.u[r] + s);
        }
        let mut x = vec![0.0; k.n];
        if alone.solve(&qp, &mut x).is_err() {
            alone_failed += 1;
        }
        match backend.solve(&qp, &mut x) {
            Ok(_) => {
                // The answer is feasible, to a tolerance relative to the rows' scale.
                for r in 0..qp.m() {
                    let row = qp.row(r);
                    let v: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum();
                    let scale = 1.0
                        + row.iter().map(|a| a.abs()).sum::<f64>()
                            * x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    if v < qp.l[r] - 1e-7 * scale || v > qp.u[r] + 1e-7 * scale {
                        violating.push((i, r, v, qp.l[r], qp.u[r]));
                        break;
                    }
                }
            }
            Err(QpError::Infeasible) => false_infeasible.push(i),
            Err(e) => other.push((i, e)),
        }
    }
    println!(
        "{cases} thin feasible cases: {} called infeasible, {} answers outside the rows, {} other errors ({alone_failed} failed without the Clarabel check)",
        false_infeasible.len(),
        violating.len(),
        other.len()
    );
    for (i, r, v, l, u) in violating.iter().take(15) {
        println!("  case {i} row {r}: {v:e} outside [{l:e}, {u:e}]");
    }
    assert!(
        false_infeasible.is_empty(),
        "{} of {cases} feasible cases called infeasible: {:?}",
        false_infeasible.len(),
        &false_infeasible[..false_infeasible.len().min(20)]
    );
    assert!(
        violating.is_empty(),
        "answers outside their rows (case, row, value, l, u): {:?}",
        &violating[..violating.len().min(10)]
    );
    assert!(other.is_empty(), "{other:?}");
}

/// And the other way: a pinned pair pulled apart by a gap (1e-3 to 1e-1 of the row's size)
/// has no feasible point: it is never solved, and nearly always reported `Infeasible`. (Smaller gaps approach
/// the tolerance, which is relative to `‖row‖·‖x‖`: with the large `x` of a gain of 1e4, a
/// gap of 1e-6 of the row is within it, and the answer meets both rows to that tolerance.)
#[test]
fn real_contradictions_are_still_infeasible() {
    let mut rng = Rng(0xbad_5eed);
    let mut backend = ActiveSetBackend::default();
    let (mut infeasible, mut numerical) = (0, 0);
    for i in 0..200 {
        let mut k = case(&mut rng);
        let n = k.n;
        let r: Vec<f64> = (0..n).map(|_| rng.unit()).collect();
        let v: f64 = r.iter().zip(&k.x0).map(|(a, b)| a * b).sum();
        let gap = [1e-3, 1e-2, 1e-1][i % 3] * (1.0 + r.iter().map(|a| a.abs()).sum::<f64>());
        k.c.extend_from_slice(&r);
        k.l.push(v + gap);
        k.u.push(f64::INFINITY);
        k.c.extend_from_slice(&r);
        k.l.push(f64::NEG_INFINITY);
        k.u.push(v);
        let qp = QpProblem {
            n,
            h: &k.h,
            g: &k.g,
            c: &k.c,
            l: &k.l,
            u: &k.u,
        };
        let mut x = vec![0.0; n];
        let r = backend.solve(&qp, &mut x);
        match r {
            Err(QpError::Infeasible) => infeasible += 1,
            // Near the tolerance (a huge x), the answer may be a numerical failure instead:
            // still no solution, and never a false one.
            Err(QpError::Numerical(_)) => numerical += 1,
            other => panic!("case {i} (gap {gap:e}): {other:?}"),
        }
    }
    println!("200 contradictions: {infeasible} infeasible, {numerical} numerical failures");
    assert!(infeasible >= 190, "{infeasible} of 200 called infeasible");
}

/// The cascade's own case: a hard level whose two opposing inequalities pin `a·qdot = b`,
/// with a soft task in the same level at gains up to 1e4, then a posture below. A feasible
/// qdot exists (any with `a·qdot = b`), so the solve must succeed and keep the pin.
#[test]
fn pinned_hard_levels_with_soft_tasks_solve() {
    use sot_core::HierarchicalSolver;
    use sot_core::tasks::LinearTask;
    let robot = sot_planar::Planar::new(7, 0.3);
    let mut rng = Rng(0x00dd_ba11);
    let mut failures = Vec::new();
    for i in 0..300 {
        let gain = [1.0, 100.0, 1e4][i % 3];
        let a: Vec<f64> = (0..7).map(|_| rng.unit()).collect();
        let b = 0.5 * rng.unit();
        let mut rows = a.clone();
        rows.extend_from_slice(&a);
        let pin = LinearTask::new(
            "pin",
            7,
            rows,
            vec![b, f64::NEG_INFINITY],
            vec![f64::INFINITY, b],
        )
        .unwrap();
        let j: Vec<f64> = (0..21).map(|_| rng.unit()).collect();
        let e: Vec<f64> = (0..3).map(|_| gain * rng.unit()).collect();
        let soft = LinearTask::new("goal", 7, j, e.clone(), e).unwrap();
        let mut eye = vec![0.0; 49];
        for k in 0..7 {
            eye[k * 7 + k] = 1.0;
        }
        let rest = LinearTask::new("rest", 7, eye, vec![0.0; 7], vec![0.0; 7]).unwrap();
        let mut s = HierarchicalSolver::new();
        s.add_hard_task(1, Box::new(pin));
        s.add_task(1, Box::new(soft));
        s.add_task(2, Box::new(rest));
        match s.solve(&robot, &[0.0; 7], 0.0) {
            Ok(q) => {
                let v: f64 = a.iter().zip(q).map(|(x, y)| x * y).sum();
                let norm = a.iter().map(|x| x * x).sum::<f64>().sqrt();
                assert!(
                    (v - b).abs() <= 1e-8 * (1.0 + norm),
                    "case {i}: pin missed by {}",
                    v - b
                );
            }
            Err(e) => failures.push((i, gain, e.to_string())),
        }
    }
    assert!(
        failures.is_empty(),
        "{} of 300 failed: {:?}",
        failures.len(),
        &failures[..failures.len().min(5)]
    );
}
