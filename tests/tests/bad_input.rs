//! Bad input gets a typed error naming the task and level, never a panic or a non-finite qdot.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use sot_core::qp::QpError;
use sot_core::spec::StackSpec;
use sot_core::tasks::{FramePosition, JointVelocityLimits, LinearTask, Posture};
use sot_core::{HierarchicalSolver, RowKind, SolveError, Task, TaskContext, TaskError, TaskRows};
use sot_panda::Panda;

fn assert_zero_qdot(s: &HierarchicalSolver) {
    assert!(
        s.qdot().iter().all(|v| *v == 0.0),
        "qdot after an error: {:?}",
        s.qdot()
    );
}

fn goal_stack(panda: &Panda) -> HierarchicalSolver {
    let mut s = HierarchicalSolver::new();
    s.add_task(1, Box::new(JointVelocityLimits::new(panda, 1.0).unwrap()));
    s.add_task(
        2,
        Box::new(FramePosition::new(panda, "tcp", [0.5, 0.0, 0.3], 5.0).unwrap()),
    );
    s
}

#[test]
fn nan_or_infinity_in_q() {
    let panda = Panda::new();
    let mut s = goal_stack(&panda);
    s.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap();
    assert!(s.qdot().iter().any(|v| *v != 0.0));
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut q = Panda::NEUTRAL;
        q[3] = bad;
        assert_eq!(
            s.solve(&panda, &q, 0.0),
            Err(SolveError::NonFiniteInput { index: 3 })
        );
        assert_zero_qdot(&s);
    }
}

#[test]
fn nan_or_infinity_in_task_parameters() {
    let panda = Panda::new();
    assert_eq!(
        FramePosition::new(&panda, "tcp", [f64::NAN, 0.0, 0.0], 1.0).unwrap_err(),
        TaskError::NonFinite { param: "target" }
    );
    assert!(FramePosition::new(&panda, "tcp", [0.0; 3], f64::INFINITY).is_err());
    assert!(Posture::new(vec![f64::NAN; 7], 1.0).is_err());
    let mut s = goal_stack(&panda);
    let (id, _) = s.task_ids().last().unwrap();
    let goal = s.task_as_mut::<FramePosition>(id).unwrap();
    assert!(goal.set_target([0.0, f64::INFINITY, 0.0]).is_err());
    assert_eq!(
        goal.target(),
        [0.5, 0.0, 0.3],
        "a refused update leaves the goal as it was"
    );
    assert!(
        LinearTask::new("l", 7, vec![f64::NAN; 7], vec![0.0], vec![0.0]).is_err(),
        "NaN in A"
    );
    assert!(LinearTask::new("l", 7, vec![0.0; 7], vec![f64::NAN], vec![0.0]).is_err());
}

/// A user task with a bug: it writes NaN.
struct Broken;
impl Task for Broken {
    fn name(&self) -> &str {
        "broken"
    }
    fn dim(&self) -> usize {
        1
    }
    fn row_kind(&self, _: usize) -> RowKind {
        RowKind::Equality
    }
    fn update(
        &mut self,
        _: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        rows.row_mut(0).fill(1.0);
        rows.set_target(0, f64::NAN);
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        0.0
    }
}

#[test]
fn non_finite_rows_name_the_task_and_level() {
    let panda = Panda::new();
    let mut s = goal_stack(&panda);
    s.add_task(3, Box::new(Broken));
    let e = s.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap_err();
    assert!(
        matches!(
            &e,
            SolveError::NonFiniteRows {
                level: 3,
                what: "lb",
                row: 0,
                ..
            }
        ),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(msg.contains("`broken`") && msg.contains("level 3"), "{msg}");
    assert_zero_qdot(&s);
}

#[test]
fn wrong_dimensions() {
    let panda = Panda::new();
    let mut s = goal_stack(&panda);
    assert_eq!(
        s.solve(&panda, &[0.0; 6], 0.0),
        Err(SolveError::Dimension {
            expected: 7,
            got: 6
        })
    );
    let mut s = HierarchicalSolver::new();
    s.add_task(2, Box::new(Posture::new(vec![0.0; 3], 1.0).unwrap()));
    let e = s.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap_err();
    assert!(matches!(&e, SolveError::Task { level: 2, .. }), "{e:?}");
    assert!(e.to_string().contains("posture"), "{e}");
    assert_zero_qdot(&s);
    assert!(LinearTask::new("l", 7, vec![0.0; 6], vec![0.0], vec![0.0]).is_err());
}

#[test]
fn empty_stack() {
    let panda = Panda::new();
    let mut s = HierarchicalSolver::new();
    assert_eq!(
        s.solve(&panda, &Panda::NEUTRAL, 0.0),
        Err(SolveError::EmptyStack)
    );
}

/// `qdot_0 ≥ 1` and `qdot_0 ≤ 0`: no point meets both.
fn conflicting_pair() -> [Box<dyn Task>; 2] {
    let mut a = vec![0.0; 7];
    a[0] = 1.0;
    [
        Box::new(LinearTask::new("q0 ≥ 1", 7, a.clone(), vec![1.0], vec![f64::INFINITY]).unwrap()),
        Box::new(LinearTask::new("q0 ≤ 0", 7, a, vec![f64::NEG_INFINITY], vec![0.0]).unwrap()),
    ]
}

#[test]
fn infeasible_hard_level_is_a_typed_error() {
    let panda = Panda::new();
    let mut s = HierarchicalSolver::new();
    for t in conflicting_pair() {
        s.add_hard_task(1, t);
    }
    let e = s.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap_err();
    assert!(
        matches!(
            &e,
            SolveError::Qp {
                level: 1,
                source: QpError::Infeasible,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("level 1"), "{e}");
    assert_zero_qdot(&s);
    // The same rows as soft tasks are relaxed, not refused.
    let mut soft = HierarchicalSolver::new();
    for t in conflicting_pair() {
        soft.add_task(1, t);
    }
    let qdot = soft.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap();
    assert!((qdot[0] - 0.5).abs() < 1e-6, "{qdot:?}");
}

#[test]
fn unknown_frame_is_an_error() {
    let panda = Panda::new();
    let e = FramePosition::new(&panda, "gripper", [0.0; 3], 1.0).unwrap_err();
    assert!(
        matches!(&e, TaskError::UnknownFrame { name, .. } if name == "gripper"),
        "{e:?}"
    );
    // The message lists the frames that exist.
    let msg = e.to_string();
    assert!(
        msg.contains("gripper") && msg.contains("tcp") && msg.contains("link7"),
        "{msg}"
    );
    // A huge name is not echoed whole.
    let huge = "x".repeat(100_000);
    let msg = FramePosition::new(&panda, &huge, [0.0; 3], 1.0)
        .unwrap_err()
        .to_string();
    assert!(msg.len() < 1000, "{} bytes", msg.len());
}

#[test]
fn malformed_stack_json_names_the_field() {
    let panda = Panda::new();
    let cases = [
        (
            r#"{"levels": [{"tasks": [{"type": "ee_position", "target": [1, 2], "gain": 1}]}]}"#,
            "levels[0].tasks[0].target",
        ),
        (
            r#"{"levels": [{"tasks": [{"type": "ee_position", "target": [1, 2, 3]}]}]}"#,
            "levels[0].tasks[0].gain",
        ),
        (
            r#"{"levels": [{"tasks": [{"type": "teleport"}]}]}"#,
            "levels[0].tasks[0].type",
        ),
        (r#"{"levels": []}"#, "levels"),
        (
            r#"{"levels": [{"tasks": [{"type": "posture", "q_ref": [0, 0, "x"], "gain": 1}]}]}"#,
            "levels[0].tasks[0].q_ref[2]",
        ),
        (
            r#"{"levels": [{"tasks": [{"type": "linear", "A": [[1,0,0,0,0,0,0]], "lb": [null], "ub": [null, 1]}]}]}"#,
            "levels[0].tasks[0].ub",
        ),
        (
            r#"{"levels": [{"tasks": [{"type": "joint_velocity_limits", "scal": 1}]}]}"#,
            "levels[0].tasks[0].scal",
        ),
        (r#"{"levels": [{"tasks": "#, "line 1 column"),
    ];
    for (json, path) in cases {
        let e = StackSpec::parse(json).unwrap_err();
        assert!(e.path.starts_with(path), "{json}: {e}");
    }
    // Errors found when building for a robot name the field too.
    let spec = StackSpec::parse(
        r#"{"levels": [{"tasks": [{"type": "posture", "q_ref": [0, 0], "gain": 1}]}]}"#,
    )
    .unwrap();
    let e = spec.build(&panda).unwrap_err();
    assert_eq!(e.path, "levels[0].tasks[0].q_ref", "{e}");
    let spec = StackSpec::parse(
        r#"{"levels": [{"tasks": [{"type": "ee_position", "target": [0, 0, 0], "gain": -1}]}]}"#,
    )
    .unwrap();
    assert_eq!(
        spec.build(&panda).unwrap_err().path,
        "levels[0].tasks[0].gain"
    );
    let spec = StackSpec::parse(r#"{"ee": "gripper", "levels": [{"tasks": [{"type": "ee_position", "target": [0, 0, 0], "gain": 1}]}]}"#).unwrap();
    assert_eq!(spec.build(&panda).unwrap_err().path, "ee");
}

/// Crossed bounds on a hard row are an error naming the task and the level (a soft row is
/// still met in the middle); ε outside [1e-12, 1] is refused at the solve; a target of
/// 1e300 is refused when the task is made.
#[test]
fn crossed_hard_bounds_absurd_eps_and_absurd_targets_are_errors() {
    /// A damper whose bounds cross at update time (LinearTask refuses them at creation).
    struct Crossed;
    impl Task for Crossed {
        fn name(&self) -> &str {
            "crossed"
        }
        fn dim(&self) -> usize {
            1
        }
        fn row_kind(&self, _: usize) -> RowKind {
            RowKind::Double
        }
        fn update(
            &mut self,
            _: &mut TaskContext<'_>,
            rows: &mut TaskRows<'_>,
        ) -> Result<(), TaskError> {
            let r = rows.row_mut(0);
            r.fill(0.0);
            r[0] = 1.0;
            rows.set_bounds(0, 0.2, 0.1);
            Ok(())
        }
        fn error_norm(&self) -> f64 {
            0.0
        }
    }
    let panda = Panda::new();
    let crossed = || Crossed;
    let mut hard = HierarchicalSolver::new();
    hard.add_hard_task(2, Box::new(crossed()));
    match hard.solve(&panda, &Panda::NEUTRAL, 0.0) {
        Err(SolveError::CrossedBounds { task, level, .. }) => {
            assert_eq!(&*task, "crossed");
            assert_eq!(level, 2);
        }
        other => panic!("{other:?}"),
    }
    let mut soft = HierarchicalSolver::new();
    soft.add_task(1, Box::new(crossed()));
    let qdot = soft.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap();
    assert!((qdot[0] - 0.15).abs() < 1e-6, "{qdot:?}");
    for eps in [0.0, 1e-20, 2.0, f64::NAN] {
        let mut s = HierarchicalSolver::with_backend(
            sot_core::qp::ActiveSetBackend::default(),
            sot_core::SolverSettings {
                eps,
                ..Default::default()
            },
        );
        s.add_task(1, Box::new(crossed()));
        assert!(
            matches!(
                s.solve(&panda, &Panda::NEUTRAL, 0.0),
                Err(SolveError::Settings(_))
            ),
            "eps {eps}"
        );
    }
    let e = FramePosition::new(&panda, "tcp", [1e300, 0.0, 0.0], 1.0).unwrap_err();
    assert!(e.to_string().contains("target"), "{e}");
}

/// A user's half-space task (every row `a·x ≤ ub`, checked as a block) with one bad row.
struct Cloud {
    fault: Option<(&'static str, f64)>,
}
impl Task for Cloud {
    fn name(&self) -> &str {
        "cloud"
    }
    fn dim(&self) -> usize {
        100
    }
    fn row_kind(&self, _: usize) -> RowKind {
        RowKind::Upper
    }
    fn update(
        &mut self,
        _: &mut TaskContext<'_>,
        rows: &mut TaskRows<'_>,
    ) -> Result<(), TaskError> {
        for r in 0..100 {
            rows.row_mut(r).fill(0.1);
            // Whatever a task leaves in an upper row's lb is ignored.
            rows.set_bounds(r, f64::NAN, 0.5);
        }
        match self.fault {
            Some(("A", v)) => rows.row_mut(37)[2] = v,
            Some(("ub", v)) => rows.set_bounds(37, 0.0, v),
            _ => {}
        }
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        0.0
    }
}

#[test]
fn a_bad_row_in_a_block_of_half_spaces_is_named() {
    let panda = Panda::new();
    for (what, v) in [
        ("A", f64::NAN),
        ("A", f64::INFINITY),
        ("ub", f64::NAN),
        ("ub", f64::NEG_INFINITY),
    ] {
        let mut s = goal_stack(&panda);
        s.add_task(
            2,
            Box::new(Cloud {
                fault: Some((what, v)),
            }),
        );
        let e = s.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap_err();
        assert!(
            matches!(
                &e,
                SolveError::NonFiniteRows { level: 2, what: w, row: 37, .. } if *w == what
            ),
            "{what} = {v}: {e:?}"
        );
        assert!(e.to_string().contains("`cloud`"), "{e}");
        assert_zero_qdot(&s);
    }
    // +∞ leaves a row free: not an error.
    let mut s = goal_stack(&panda);
    s.add_task(
        2,
        Box::new(Cloud {
            fault: Some(("ub", f64::INFINITY)),
        }),
    );
    s.add_task(2, Box::new(Cloud { fault: None }));
    assert!(s.solve(&panda, &Panda::NEUTRAL, 0.0).is_ok());
}
