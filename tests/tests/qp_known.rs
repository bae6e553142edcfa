//! What the cascade tells its backend of each QP (`QpBackend::solve_known`) is true, and
//! changes no answer.
//!
//! The laws checked, on the bench's stack shapes along walks of states: whenever the cascade
//! says `C` is finite, it is; whenever it says `H` is diagonal, every entry off the diagonal is
//! an exact zero; every row count it gives is the row's number of nonzeros, with their columns
//! in order. And a backend told those facts answers every QP bit for bit as one told nothing.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use sot_core::qp::{ActiveSetBackend, QpBackend, QpError, QpInfo, QpKnown, QpProblem};
use sot_core::tasks::{FramePlane, FramePosition, JointVelocityLimits, LinearTask, Posture};
use sot_core::{HierarchicalSolver, RobotModel, SolverSettings, Task};
use sot_panda::Panda;
use sot_planar::Planar;

/// A backend that checks every promise against the data, and solves each QP twice: told the
/// facts, and told nothing.
#[derive(Default)]
struct Checking {
    told: ActiveSetBackend,
    plain: ActiveSetBackend,
    /// QPs seen, and how many of them came with each fact.
    qps: usize,
    diagonal: usize,
    counted_rows: usize,
    broken: Vec<String>,
}

impl QpBackend for Checking {
    fn name(&self) -> &'static str {
        "checking"
    }
    fn solve(&mut self, qp: &QpProblem<'_>, x: &mut [f64]) -> Result<QpInfo, QpError> {
        self.solve_known(qp, &QpKnown::default(), x, &[])
    }
    fn solve_hinted(
        &mut self,
        qp: &QpProblem<'_>,
        x: &mut [f64],
        hint: &[usize],
    ) -> Result<QpInfo, QpError> {
        self.solve_known(qp, &QpKnown::default(), x, hint)
    }
    fn solve_known(
        &mut self,
        qp: &QpProblem<'_>,
        known: &QpKnown<'_>,
        x: &mut [f64],
        hint: &[usize],
    ) -> Result<QpInfo, QpError> {
        let n = qp.n;
        self.qps += 1;
        if known.c_finite && !qp.c.iter().all(|v| v.is_finite()) {
            self.broken
                .push(format!("QP {}: C said finite is not", self.qps));
        }
        if known.h_diagonal {
            self.diagonal += 1;
            for i in 0..n {
                for j in 0..n {
                    if i != j && qp.h[i * n + j] != 0.0 {
                        self.broken
                            .push(format!("QP {}: H[{i},{j}] said zero is not", self.qps));
                    }
                }
            }
        }
        if !known.row_nonzeros.is_empty() && known.row_nonzeros.len() != qp.m() {
            self.broken
                .push(format!("QP {}: counts for the wrong rows", self.qps));
        }
        let mut from = 0;
        for (i, &count) in known.row_nonzeros.iter().enumerate() {
            if count == u32::MAX {
                continue;
            }
            self.counted_rows += 1;
            let truth: Vec<u32> = (0..n as u32)
                .filter(|&j| qp.row(i)[j as usize] != 0.0)
                .collect();
            let said = known.nonzero_columns.get(from..from + count as usize);
            if said != Some(&truth[..]) {
                self.broken.push(format!(
                    "QP {}: row {i}'s nonzeros are {truth:?}, said {said:?}",
                    self.qps
                ));
            }
            from += count as usize;
        }
        let mut other = vec![0.0; n];
        let plain = self.plain.solve_hinted(qp, &mut other, hint);
        let told = self.told.solve_known(qp, known, x, hint);
        let same = x
            .iter()
            .zip(&other)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        if plain != told || !same {
            self.broken.push(format!(
                "QP {}: told {told:?} {x:?}, plain {plain:?} {other:?}",
                self.qps
            ));
        }
        told
    }
}

/// Runs `s` along a walk of `steps` states from `q0`, and checks what its backend saw.
fn walk(mut s: HierarchicalSolver<Checking>, robot: &dyn RobotModel, q0: &[f64], steps: usize) {
    let mut q = q0.to_vec();
    let mut seed = 0x9E37_79B9_7F4A_7C15u64;
    for _ in 0..steps {
        for v in &mut q {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            *v += ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.2;
        }
        s.solve(robot, &q, 0.0).unwrap();
    }
    let b = s.backend();
    assert!(
        b.broken.is_empty(),
        "{}",
        b.broken[..b.broken.len().min(5)].join("\n")
    );
    // The facts were given, not only checked when absent.
    assert!(
        b.qps > 0 && b.counted_rows > 0,
        "{} QPs, {} counted rows",
        b.qps,
        b.counted_rows
    );
    eprintln!(
        "{} QPs, {} with a diagonal H, {} rows counted",
        b.qps, b.diagonal, b.counted_rows
    );
}

fn chain(n: usize, planes: bool) -> (HierarchicalSolver<Checking>, Planar) {
    let robot = Planar::new(n, 0.1);
    let mut beside: Vec<Box<dyn Task>> = Vec::new();
    if planes {
        // 40 soft half-spaces beside the goal: an eliminated level, between diagonal ones.
        let m = 40;
        let a: Vec<f64> = (0..m * n)
            .map(|k| ((k * 37 % 101) as f64 / 50.0) - 1.0)
            .collect();
        let ub: Vec<f64> = (0..m).map(|k| (k % 7) as f64 * 0.1 - 0.2).collect();
        beside.push(Box::new(
            LinearTask::new("planes", n, a, vec![f64::NEG_INFINITY; m], ub).unwrap(),
        ));
    }
    let s = sot_bt_tests::chain_stack(&robot, Checking::default(), beside);
    (s, robot)
}

#[test]
fn a_chains_qps_are_as_the_cascade_says() {
    let (s, robot) = chain(30, false);
    walk(s, &robot, &[0.1; 30], 60);
    let (s, robot) = chain(60, false);
    walk(s, &robot, &[0.1; 60], 30);
}

#[test]
fn an_eliminated_level_between_diagonal_ones_leaves_h_as_said() {
    let (s, robot) = chain(30, true);
    walk(s, &robot, &[0.1; 30], 60);
}

#[test]
fn the_pandas_qps_are_as_the_cascade_says() {
    let panda = Panda::new();
    let mut s = HierarchicalSolver::with_backend(Checking::default(), SolverSettings::default());
    s.add_hard_task(1, Box::new(JointVelocityLimits::new(&panda, 1.0).unwrap()));
    s.add_task(
        2,
        Box::new(FramePlane::z_min(&panda, "tcp", 0.05, 5.0).unwrap()) as Box<dyn Task>,
    );
    s.add_task(
        3,
        Box::new(FramePosition::new(&panda, "tcp", [0.5, 0.1, 0.2], 5.0).unwrap()),
    );
    s.add_task(
        4,
        Box::new(Posture::new(Panda::NEUTRAL.to_vec(), 1.0).unwrap()),
    );
    walk(s, &panda, &Panda::NEUTRAL, 200);
}
