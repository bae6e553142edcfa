//! The task-type registry: what it holds, static registration through `inventory`, and that
//! every type builds a task whose rows are consistent.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use sot_core::registry::{
    ParamType, ParamValue, Params, Registry, TaskTypeDecl, TaskTypeRegistration, builder,
};
use sot_core::tasks::Posture;
use sot_core::{RobotModel, Task, TaskKind};
use sot_panda::Panda;

fn half_posture() -> TaskTypeDecl {
    TaskTypeDecl {
        name: "HalfPosture",
        kind: TaskKind::Motion,
        default_priority: 6,
        default_gain: 0.5,
        params: vec![],
        build: builder(|_, robot, gain| Ok(Box::new(Posture::new(vec![0.5; robot.dof()], gain)?))),
    }
}

inventory::submit! { TaskTypeRegistration(half_posture) }

#[test]
fn registry_holds_the_builtins_and_linked_types() {
    let names: Vec<&str> = Registry::with_builtins()
        .task_types()
        .iter()
        .map(|t| t.name)
        .collect();
    assert_eq!(
        names,
        [
            "Position",
            "Orientation",
            "Pose",
            "Plane",
            "Line",
            "Posture",
            "JointVelocityLimits",
            "JointPositionLimits"
        ]
    );
    let linked = Registry::with_linked();
    let t = linked
        .task_type("HalfPosture")
        .expect("registered through inventory");
    assert_eq!(t.default_priority, 6);
    let task = (t.build)(&Params::default(), &Panda::new(), t.default_gain).unwrap();
    assert_eq!(task.dim(), 7);
    let mut r = Registry::with_builtins();
    assert!(r.register_task_type(half_posture()).is_ok());
    assert!(
        r.register_task_type(half_posture()).is_err(),
        "duplicate names are refused"
    );
}

/// A value for every parameter, so that each built-in type can be built.
fn sample(ty: ParamType, name: &str) -> ParamValue {
    match (ty, name) {
        (ParamType::Text, _) => ParamValue::Text("tcp".into()),
        (ParamType::Number, _) => ParamValue::Number(0.1),
        (ParamType::Vector(Some(4)), _) => ParamValue::Vector(vec![0.0, 1.0, 0.0, 0.0]),
        (ParamType::Vector(Some(n)), _) => {
            ParamValue::Vector((0..n).map(|i| 0.2 + 0.1 * i as f64).collect())
        }
        (ParamType::Vector(None), _) => ParamValue::Vector(Panda::NEUTRAL.to_vec()),
    }
}

#[test]
fn every_builtin_builds_and_updates_finite_rows() {
    let panda = Panda::new();
    for t in Registry::with_builtins().task_types() {
        let mut p = Params::default();
        for d in &t.params {
            p.set(d.name, sample(d.ty, d.name));
        }
        let mut task: Box<dyn Task> = (t.build)(&p, &panda, t.default_gain).unwrap();
        let (a, lb, ub) = sot_bt_tests::rows_of(&mut *task, &panda, &Panda::NEUTRAL);
        assert!(a.iter().all(|v| v.is_finite()), "{}", t.name);
        assert!(lb.iter().zip(&ub).all(|(l, u)| l <= u), "{}", t.name);
        assert_eq!(task.kind(), t.kind, "{} declares its kind", t.name);
        assert!(panda.dof() == 7);
    }
}

#[test]
fn bad_parameters_name_the_parameter() {
    let reg = Registry::with_builtins();
    let plane = reg.task_type("Plane").unwrap();
    let mut p = Params::default();
    p.set("normal", ParamValue::Vector(vec![0.0, 0.0, 0.0]));
    let e = (plane.build)(&p.with_defaults(plane).unwrap(), &Panda::new(), 5.0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("normal"), "{e}");
    let e = Params::default().with_defaults(plane).unwrap_err();
    assert!(e.to_string().contains("`normal` is missing"), "{e}");
    assert!(ParamValue::parse(ParamType::Vector(Some(3)), "1;2").is_err());
}
