use super::rows::{column_stride, transpose_fixed};
use super::*;
use crate::error::KinematicsError;
use crate::robot::{FrameId, JointLimits};
use crate::tasks::LinearTask;
use nalgebra::{Isometry3, Matrix6xX};
use proptest::prelude::*;

const N: usize = 7;

/// Joints without frames: enough for linear tasks.
struct Joints(JointLimits);

impl RobotModel for Joints {
    fn name(&self) -> &str {
        "joints"
    }
    fn dof(&self) -> usize {
        N
    }
    fn limits(&self) -> &JointLimits {
        &self.0
    }
    fn frame_count(&self) -> usize {
        0
    }
    fn frame_name(&self, _: FrameId) -> Option<&str> {
        None
    }
    fn frame_kinematics(
        &self,
        _: &[f64],
        frame: FrameId,
        _: &mut Isometry3<f64>,
        _: Option<&mut Matrix6xX<f64>>,
    ) -> Result<(), KinematicsError> {
        Err(KinematicsError::UnknownFrame(frame))
    }
}

fn joints() -> Joints {
    Joints(JointLimits {
        q_min: vec![-3.0; N],
        q_max: vec![3.0; N],
        qd_max: vec![2.0; N],
    })
}

fn linear(name: &str, a: Vec<f64>, lb: Vec<f64>, ub: Vec<f64>) -> Box<dyn Task> {
    Box::new(LinearTask::new(name, N, a, lb, ub).expect("valid rows"))
}

/// A goal of `pull` rows pushed through many soft half-spaces at its own priority, then
/// two goals below it: the shape of a point cloud around a reaching arm, whose lower
/// levels can barely move once the half-spaces the goal violates are frozen (with no
/// goal at level 1, the levels below move freely, up to the half-spaces).
fn pinned(
    settings: SolverSettings,
    planes: &[([f64; N], f64)],
    pull: &[([f64; N], f64)],
    below: &[f64; N],
) -> HierarchicalSolver {
    pinned_below(settings, None, planes, pull, below)
}

/// A hard box `|qdot_i| ≤ b` at the half-spaces' own priority of a `pinned_below` stack.
fn with_hard_box(mut s: HierarchicalSolver, limit: Option<f64>, b: f64) -> HierarchicalSolver {
    let mut eye = vec![0.0; N * N];
    for i in 0..N {
        eye[i * N + i] = 1.0;
    }
    let p = 1 + u32::from(limit.is_some());
    s.add_hard_task(p, linear("hard box", eye, vec![-b; N], vec![b; N]));
    s
}

/// [`pinned`], below a box `|qdot_i| ≤ limit` when one is given (velocity limits above
/// the goal, which the goal's first Newton model overshoots).
fn pinned_below(
    settings: SolverSettings,
    limit: Option<f64>,
    planes: &[([f64; N], f64)],
    pull: &[([f64; N], f64)],
    below: &[f64; N],
) -> HierarchicalSolver {
    let mut s = HierarchicalSolver::with_backend(ActiveSetBackend::default(), settings);
    let p = u32::from(limit.is_some());
    if let Some(b) = limit {
        let mut eye = vec![0.0; N * N];
        for i in 0..N {
            eye[i * N + i] = 1.0;
        }
        s.add_task(1, linear("limits", eye, vec![-b; N], vec![b; N]));
    }
    let mut a = Vec::new();
    let (mut lb, mut ub) = (Vec::new(), Vec::new());
    for (i, (row, b)) in planes.iter().enumerate() {
        a.extend_from_slice(row);
        // Some slabs among the half-spaces: rows with both bounds.
        lb.push(if i % 7 == 3 {
            -0.3 - b.abs()
        } else {
            f64::NEG_INFINITY
        });
        ub.push(*b);
    }
    let mut eye = vec![0.0; N * N];
    for i in 0..N {
        eye[i * N + i] = 1.0;
    }
    s.add_task(1 + p, linear("planes", a, lb, ub));
    let goal_rows = |goal: &[f64; N], rows: std::ops::Range<usize>| {
        let b = goal[rows.clone()].to_vec();
        linear(
            "goal",
            eye[rows.start * N..rows.end * N].to_vec(),
            b.clone(),
            b,
        )
    };
    if !pull.is_empty() {
        let a: Vec<f64> = pull.iter().flat_map(|(row, _)| *row).collect();
        let b: Vec<f64> = pull.iter().map(|(_, b)| *b).collect();
        s.add_task(1 + p, linear("pull", a, b.clone(), b));
    }
    s.add_task(2 + p, goal_rows(below, 3..6));
    s.add_task(3 + p, goal_rows(below, 0..N));
    s
}

/// The first `rows` joints pulled to `goal`.
fn axes(rows: usize, goal: &[f64; N]) -> Vec<([f64; N], f64)> {
    (0..rows)
        .map(|i| {
            let mut row = [0.0; N];
            row[i] = 1.0;
            (row, goal[i])
        })
        .collect()
}

fn planes_from(seed: u64, m: usize) -> Vec<([f64; N], f64)> {
    let mut x = seed;
    let mut unit = move || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..m)
        .map(|i| {
            let mut row = [0.0; N];
            row.iter_mut().for_each(|v| *v = 2.0 * unit() - 1.0);
            (row, if i % 10 == 0 { 0.0 } else { 0.2 + 0.8 * unit() })
        })
        .collect()
}

/// Both solvers, at rest, give the same qdot and the same residual at every level, to
/// `tol`.
fn same_answer(
    a: &mut HierarchicalSolver,
    b: &mut HierarchicalSolver,
    robot: &Joints,
    tol: f64,
) -> Result<(), TestCaseError> {
    let qa = a.solve(robot, &[0.0; N], 0.0).expect("solves").to_vec();
    let qb = b.solve(robot, &[0.0; N], 0.0).expect("solves").to_vec();
    for (x, y) in qa.iter().zip(&qb) {
        prop_assert!((x - y).abs() < tol, "{qa:?} vs {qb:?}");
    }
    for (la, lb) in a.levels().zip(b.levels()) {
        let (x, y) = (la.residual_norm, lb.residual_norm);
        prop_assert!(
            (x - y).abs() < tol * (1.0 + y),
            "level {}: {x} vs {y}",
            la.priority
        );
    }
    Ok(())
}

fn unscreened() -> SolverSettings {
    SolverSettings {
        screen_frozen_above: usize::MAX,
        ..Default::default()
    }
}

/// Every soft inequality as a slack variable of its level's QP: what an eliminated level
/// must agree with.
fn slack_formulation() -> SolverSettings {
    SolverSettings {
        eliminate_slacks_above: usize::MAX,
        ..Default::default()
    }
}

/// The watched Newton steps are taken, and so are steps that leave the ball (then every
/// row is looked at again), on stacks of the benchmark's shape: the answers are the slack
/// formulation's, and at every watched step the rows not watched are checked to be
/// strictly inside their bounds (`check_unwatched`).
#[test]
fn watched_steps_and_exits_are_both_exercised() {
    let robot = joints();
    let (mut watched, mut exits, mut finishes, mut freezes, mut clipped) = (0, 0, 0, 0, 0);
    for seed in 0..40u64 {
        let planes = planes_from(seed, 100 + 2 * seed as usize);
        let goal: [f64; N] = std::array::from_fn(|i| 2.5 * ((seed as f64 + 1.3 * i as f64).sin()));
        let below = [0.4; N];
        // A pull along three random directions, as a Jacobian's rows would be.
        let pull: Vec<_> = planes_from(seed ^ 0x5eed, 3)
            .into_iter()
            .zip(goal)
            .map(|((row, _), g)| (row, g))
            .collect();
        // One stack in four below velocity limits that the pull exceeds.
        let limit = (seed % 4 == 1).then_some(0.3);
        let mut a = pinned_below(SolverSettings::default(), limit, &planes, &pull, &below);
        let mut b = pinned_below(slack_formulation(), limit, &planes, &pull, &below);
        if let Err(e) = same_answer(&mut a, &mut b, &robot, 1e-6) {
            panic!("seed {seed}: {e}");
        }
        watched += a.watched_steps;
        exits += a.watch_exits;
        finishes += a.watched_finishes;
        freezes += a.watched_freezes;
        clipped += a.clipped_steps;
    }
    // The first Newton step is clipped at the limits.
    assert!(clipped > 0, "no first step clipped");
    assert!(
        watched > 0 && exits > 0,
        "watched steps {watched}, exits {exits}"
    );
    // The levels below freeze the eliminated level's rows from its watched rows alone.
    assert!(
        finishes > 0 && freezes > 0,
        "finishes {finishes}, freezes {freezes}"
    );
}

/// A clipped first step ends where the frozen rows stop it, which is not the model's
/// minimiser: even when no row changes side on it, it is not the answer.
#[test]
fn a_clipped_first_step_is_not_taken_for_the_answer() {
    let robot = joints();
    // Half-spaces far away: no row is ever violated, only the limits matter.
    let planes: Vec<_> = planes_from(11, 80)
        .into_iter()
        .map(|(row, _)| (row, 50.0))
        .collect();
    let pull = vec![
        ([1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2.0),
        ([0.0, 1.0, -1.0, 0.0, 0.0, 0.0, 0.0], 1.0),
    ];
    let below = [0.0; N];
    let mut a = pinned_below(SolverSettings::default(), Some(0.3), &planes, &pull, &below);
    let mut b = pinned_below(slack_formulation(), Some(0.3), &planes, &pull, &below);
    if let Err(e) = same_answer(&mut a, &mut b, &robot, 1e-6) {
        panic!("{e}");
    }
    assert!(a.clipped_steps > 0, "the first step was not clipped");
}

/// Rows `range` transposed, and every other entry of the column form left as it was.
fn check_transpose<const W: usize>(rows: usize, range: std::ops::Range<usize>) {
    let a: Vec<f64> = (0..rows * W).map(|i| i as f64).collect();
    let stride = column_stride(rows);
    let mut at = vec![f64::NAN; stride * W];
    transpose_fixed::<W>(&a, &mut at, rows, range.clone());
    for r in 0..stride {
        for j in 0..W {
            let v = at[j * stride + r];
            if range.contains(&r) {
                assert_eq!(v, a[r * W + j], "{W} columns, row {r}, column {j}");
            } else {
                assert!(v.is_nan(), "{W} columns, row {r} outside {range:?} written");
            }
        }
    }
}

#[test]
fn fixed_width_transposes_are_transposes() {
    for rows in [1, 5, 64, 67, 511, 512] {
        for range in [0..rows, 0..rows / 2, rows / 3..rows, rows / 2..rows / 2] {
            check_transpose::<6>(rows, range.clone());
            check_transpose::<7>(rows, range.clone());
            check_transpose::<8>(rows, range);
        }
    }
}

/// The lazy freeze is taken where it should be: below a pinned goal, every cycle.
#[test]
fn pinned_levels_freeze_lazily() {
    let planes = planes_from(3, 300);
    let goal = [1.5, -1.0, 0.8, 0.6, -0.4, 0.9, 0.3];
    let below = [-0.3; N];
    let mut s = pinned(SolverSettings::default(), &planes, &axes(3, &goal), &below);
    let robot = joints();
    for _ in 0..10 {
        s.solve(&robot, &[0.0; N], 0.0).expect("solves");
    }
    // Levels 2 and 3 freeze below level 1's rows; level 3's freeze is the lazy one.
    assert_eq!(s.lazy_freezes, 10);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(100))]

    /// Newton steps that look only at the rows watched near their point (while they stay
    /// in the ball those rows were chosen for) reach the slack formulation's optimum.
    #[test]
    fn watched_newton_steps_keep_the_answer(
        seed in any::<u64>(),
        m in 30usize..160,
        pull in 1usize..=7,
        goal in prop::array::uniform7(-3.0f64..3.0),
        below in prop::array::uniform7(-2.0f64..2.0),
        ub_scale in prop::sample::select(vec![0.01, 0.1, 1.0]),
        limit in prop::option::of(0.05f64..1.0),
        hard in prop::option::of(0.05f64..1.0),
    ) {
        let planes: Vec<_> = planes_from(seed, m)
            .into_iter()
            .map(|(row, b)| (row, b * ub_scale))
            .collect();
        let robot = joints();
        let pull = axes(pull, &goal);
        let mut a = pinned_below(SolverSettings::default(), limit, &planes, &pull, &below);
        let mut b = pinned_below(slack_formulation(), limit, &planes, &pull, &below);
        // Hard rows among the half-spaces: constraints of every Newton step's QP.
        if let Some(h) = hard {
            a = with_hard_box(a, limit, h);
            b = with_hard_box(b, limit, h);
        }
        same_answer(&mut a, &mut b, &robot, 1e-6)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Keeping frozen bounds across levels while qdot stays in the ball changes the work,
    /// not the answer: qdot and every level's residual are the unscreened solver's.
    #[test]
    fn lazy_freeze_keeps_the_answer(
        seed in any::<u64>(),
        m in 65usize..300,
        pull in 0usize..=3,
        goal in prop::array::uniform7(-2.0f64..2.0),
        below in prop::array::uniform7(-2.0f64..2.0),
        scale in prop::sample::select(vec![1e-3, 1.0, 1e3]),
    ) {
        let planes: Vec<_> = planes_from(seed, m)
            .into_iter()
            .map(|(row, b)| (row.map(|v| v * scale), b * scale))
            .collect();
        let robot = joints();
        let mut a = pinned(SolverSettings::default(), &planes, &axes(pull, &goal), &below);
        let mut b = pinned(unscreened(), &planes, &axes(pull, &goal), &below);
        same_answer(&mut a, &mut b, &robot, 1e-8)?;
    }
}
