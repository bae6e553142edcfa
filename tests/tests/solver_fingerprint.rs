//! The solver's answers, bit for bit, on fixed families of stacks, against fingerprints
//! recorded from an earlier build (`fingerprints/solver.txt`).
//!
//! The law checked: a change that says it keeps behaviour (a refactor, a speed-up that keeps
//! the order of every sum) gives every `qdot`, every level's residual and every error exactly
//! as before. A change meant to alter answers re-records the file on purpose:
//! `SOT_BT_WRITE_FINGERPRINTS=1 cargo test -p sot-bt-tests --test solver_fingerprint`
//! (the run then fails, saying it wrote the file, so that writing is never taken for passing),
//! and its commit says why the answers moved.
//!
//! Each family is generated from a fixed seed, so it is the same stacks on every machine;
//! floating point on the same target with the same compiler gives the same bits.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;

use sot_core::tasks::{FramePlane, FramePosition, JointVelocityLimits, LinearTask, Posture};
use sot_core::{FreezeRule, HierarchicalSolver, RobotModel, SolverSettings, Task};
use sot_panda::Panda;
use sot_planar::Planar;

/// splitmix64: a fixed, tiny generator, so the families do not move with a crate's version.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let u = (self.next() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * u
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// FNV-1a over everything a solve reports.
#[derive(Default)]
struct Print {
    hash: u64,
    solves: usize,
    errors: usize,
}

impl Print {
    fn bytes(&mut self, b: &[u8]) {
        if self.hash == 0 {
            self.hash = 0xcbf2_9ce4_8422_2325;
        }
        for x in b {
            self.hash ^= u64::from(*x);
            self.hash = self.hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
    fn solve(&mut self, s: &mut HierarchicalSolver, robot: &dyn RobotModel, q: &[f64]) {
        self.solves += 1;
        match s.solve(robot, q, 0.0) {
            Ok(qdot) => {
                let qdot = qdot.to_vec();
                self.f64s(&qdot);
                for lv in s.levels() {
                    self.bytes(&lv.priority.to_le_bytes());
                    self.f64s(&[lv.residual_norm]);
                    self.f64s(lv.slacks);
                    self.bytes(&[u8::from(lv.qp_solved)]);
                }
            }
            Err(e) => {
                self.errors += 1;
                self.bytes(e.to_string().as_bytes());
            }
        }
    }
    fn line(&self, family: &str) -> String {
        format!(
            "{family} solves={} errors={} hash={:016x}",
            self.solves, self.errors, self.hash
        )
    }
}

fn random_linear(rng: &mut Rng, n: usize, rows: usize) -> LinearTask {
    let mut a = Vec::with_capacity(rows * n);
    let (mut lb, mut ub) = (Vec::new(), Vec::new());
    for _ in 0..rows {
        for _ in 0..n {
            a.push(rng.uniform(-1.0, 1.0));
        }
        let lo = rng.uniform(-1.0, 1.0);
        let (l, u) = match rng.below(4) {
            0 => (lo, lo),
            1 => (f64::NEG_INFINITY, lo),
            2 => (lo, f64::INFINITY),
            _ => (lo, lo + rng.uniform(1e-3, 0.5)),
        };
        lb.push(l);
        ub.push(u);
    }
    LinearTask::new("random", n, a, lb, ub).unwrap()
}

fn eye(n: usize) -> Vec<f64> {
    let mut a = vec![0.0; n * n];
    for i in 0..n {
        a[i * n + i] = 1.0;
    }
    a
}

/// Random stacks of linear tasks (1–5 levels, some hard) on `n` joints, under `settings`.
fn linear_family(seed: u64, n: usize, stacks: usize, settings: SolverSettings) -> Print {
    let mut rng = Rng(seed);
    let robot = Planar::new(n, 0.3);
    let mut p = Print::default();
    for _ in 0..stacks {
        let mut s = HierarchicalSolver::with_backend(Default::default(), settings);
        if rng.below(2) == 0 {
            s.add_hard_task(
                1,
                Box::new(LinearTask::new("box", n, eye(n), vec![-1.0; n], vec![1.0; n]).unwrap()),
            );
        }
        let levels = 1 + rng.below(5) as u32;
        for level in 1..=levels {
            for _ in 0..1 + rng.below(2) {
                let rows = 1 + rng.below(6) as usize;
                s.add_task(level + 1, Box::new(random_linear(&mut rng, n, rows)));
            }
        }
        for _ in 0..2 {
            let q: Vec<f64> = (0..n).map(|_| rng.uniform(-1.0, 1.0)).collect();
            p.solve(&mut s, &robot, &q);
        }
    }
    p
}

/// The Panda under a TCP goal, a table plane, hard velocity limits and a posture, along a
/// walk of states.
fn panda_family(seed: u64, steps: usize, settings: SolverSettings) -> Print {
    let mut rng = Rng(seed);
    let panda = Panda::new();
    let mut p = Print::default();
    let mut s = HierarchicalSolver::with_backend(Default::default(), settings);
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
    let mut q = Panda::NEUTRAL.to_vec();
    for _ in 0..steps {
        for v in &mut q {
            *v += rng.uniform(-0.05, 0.05);
        }
        p.solve(&mut s, &panda, &q);
    }
    p
}

/// Many soft half-spaces at level 2 (the eliminated path) over a pull and a posture; with
/// `hard`, the half-spaces are hard at level 1 and screened as frozen rows below.
fn many_rows_family(seed: u64, stacks: usize, hard: bool) -> Print {
    const N: usize = 7;
    let mut rng = Rng(seed);
    let robot = Planar::new(N, 0.3);
    let mut p = Print::default();
    for _ in 0..stacks {
        let m = 30 + rng.below(170) as usize;
        let mut a = Vec::with_capacity(m * N);
        let mut ub = Vec::with_capacity(m);
        for _ in 0..m {
            for _ in 0..N {
                a.push(rng.uniform(-1.0, 1.0));
            }
            ub.push(rng.uniform(if hard { 0.05 } else { -0.5 }, 0.5));
        }
        let planes = LinearTask::new("planes", N, a, vec![f64::NEG_INFINITY; m], ub).unwrap();
        let goal: Vec<f64> = (0..N).map(|_| rng.uniform(-1.5, 1.5)).collect();
        let mut s = HierarchicalSolver::new();
        if hard {
            s.add_hard_task(1, Box::new(planes));
        } else {
            s.add_task(
                1,
                Box::new(
                    LinearTask::new("limits", N, eye(N), vec![-2.0; N], vec![2.0; N]).unwrap(),
                ),
            );
            s.add_task(2, Box::new(planes));
        }
        s.add_task(
            2,
            Box::new(LinearTask::new("pull", N, eye(N), goal.clone(), goal).unwrap()),
        );
        s.add_task(
            3,
            Box::new(LinearTask::new("rest", N, eye(N), vec![0.0; N], vec![0.0; N]).unwrap()),
        );
        let q = vec![0.0; N];
        p.solve(&mut s, &robot, &q);
        // A second cycle: what the solver keeps between cycles must not change the answer.
        p.solve(&mut s, &robot, &q);
    }
    p
}

/// A planar chain of `n` joints under hard velocity limits, a tip goal and a posture (the
/// bench's chain stacks: levels whose `H` is diagonal, of slacks and a posture), along a walk
/// of states; with `planes`, 40 soft half-spaces at the goal's level (an eliminated level
/// between them).
fn chain_family(seed: u64, n: usize, steps: usize, planes: bool) -> Print {
    let mut rng = Rng(seed);
    let robot = Planar::new(n, 0.1);
    let mut p = Print::default();
    let mut beside: Vec<Box<dyn Task>> = Vec::new();
    if planes {
        let m = 40;
        let a: Vec<f64> = (0..m * n).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let ub: Vec<f64> = (0..m).map(|_| rng.uniform(-0.2, 0.5)).collect();
        beside.push(Box::new(
            LinearTask::new("planes", n, a, vec![f64::NEG_INFINITY; m], ub).unwrap(),
        ));
    }
    let mut s = sot_bt_tests::chain_stack(&robot, Default::default(), beside);
    let mut q = vec![0.1; n];
    for _ in 0..steps {
        for v in &mut q {
            *v += rng.uniform(-0.1, 0.1);
        }
        p.solve(&mut s, &robot, &q);
    }
    p
}

fn families() -> BTreeMap<&'static str, String> {
    let bounded = SolverSettings {
        freeze_rule: FreezeRule::Bounded,
        ..Default::default()
    };
    let no_shortcut = SolverSettings {
        zero_shortcut: false,
        eps: 1e-6,
        ..Default::default()
    };
    let mut out = BTreeMap::new();
    let mut add = |name: &'static str, p: Print| {
        out.insert(name, p.line(name));
    };
    add("linear7", linear_family(1, 7, 400, Default::default()));
    add("linear7-bounded", linear_family(2, 7, 200, bounded));
    add("linear7-no-shortcut", linear_family(3, 7, 200, no_shortcut));
    add("linear30", linear_family(4, 30, 100, Default::default()));
    add("panda4", panda_family(5, 300, Default::default()));
    add("panda4-bounded", panda_family(6, 300, bounded));
    add("many-rows-soft", many_rows_family(7, 60, false));
    add("many-rows-hard", many_rows_family(8, 60, true));
    add("chain30", chain_family(9, 30, 150, false));
    add("chain60", chain_family(10, 60, 100, false));
    add("chain30-planes", chain_family(11, 30, 100, true));
    out
}

fn path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fingerprints/solver.txt")
}

#[test]
fn answers_are_those_recorded() {
    let now = families();
    if std::env::var_os("SOT_BT_WRITE_FINGERPRINTS").is_some() {
        let mut text = String::from(
            "# The solver's answers on fixed families (tests/solver_fingerprint.rs); re-record on purpose only.\n",
        );
        for line in now.values() {
            writeln!(text, "{line}").unwrap();
        }
        std::fs::write(path(), text).unwrap();
        panic!(
            "wrote {}; run again without SOT_BT_WRITE_FINGERPRINTS",
            path().display()
        );
    }
    let recorded = std::fs::read_to_string(path()).unwrap();
    let recorded: BTreeMap<&str, &str> = recorded
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| (l.split(' ').next().unwrap(), l))
        .collect();
    let mut diffs = Vec::new();
    for (name, line) in &now {
        match recorded.get(name) {
            Some(r) if r == line => {}
            Some(r) => diffs.push(format!("  recorded {r}\n  now      {line}")),
            None => diffs.push(format!("  not recorded: {line}")),
        }
    }
    for name in recorded.keys() {
        if !now.contains_key(name) {
            diffs.push(format!("  recorded but not generated: {name}"));
        }
    }
    assert!(
        diffs.is_empty(),
        "answers differ from {}:\n{}",
        path().display(),
        diffs.join("\n")
    );
    // Every family solved, and not all of them failed: a fingerprint of errors alone would
    // say nothing about the answers.
    for line in now.values() {
        let count = |key: &str| -> usize {
            let field = line.split(' ').find(|f| f.starts_with(key)).unwrap();
            field[key.len()..].parse().unwrap()
        };
        assert!(count("errors=") < count("solves="), "{line}");
    }
}
