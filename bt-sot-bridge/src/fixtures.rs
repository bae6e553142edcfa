//! Inputs shared by `sotbt bench`, the criterion bench and the allocation tests: the nominal
//! Panda stack, seeded configurations, one task of every registered type. Not part of the
//! API (hidden from the docs); the benchmark itself lives in the `sotbt` binary.

use sot_core::HierarchicalSolver;
use sot_core::qp::QpBackend;
use sot_core::spec::StackSpec;
use sot_panda::Panda;

use crate::stats::Rng;

/// The four-level Panda stack of the golden `nominal` cases: joint velocity limits and the
/// table at level 1, a TCP position goal, a TCP orientation goal, a posture.
pub const NOMINAL_STACK: &str = r#"{"ee": "tcp", "eps": 1e-6, "levels": [
  {"name": "L1_joint_vel_limits+table", "tasks": [
    {"type": "joint_velocity_limits", "scale": 1.0},
    {"type": "plane_z_min", "z_min": 0.0, "gain": 5.0}]},
  {"name": "L2_ee_position", "tasks": [
    {"type": "ee_position", "target": [0.55, 0.1, 0.25], "gain": 5.0}]},
  {"name": "L3_ee_orientation", "tasks": [
    {"type": "ee_orientation",
     "target_quat_wxyz": [4.33192498431265e-17, 0.9999999801832387, 0.0001990816974089799, 2.727261341643496e-17],
     "gain": 5.0}]},
  {"name": "L4_posture", "tasks": [
    {"type": "posture", "q_ref": [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], "gain": 1.0}]}]}"#;

/// `count` configurations within ±`spread` rad of `center`.
pub fn states(center: &[f64], count: usize, spread: f64, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = Rng::new(seed);
    (0..count)
        .map(|_| {
            center
                .iter()
                .map(|c| c + rng.range(-spread, spread))
                .collect()
        })
        .collect()
}

/// The nominal four-level Panda stack on `backend`.
///
/// # Panics
/// Never for the embedded stack; the embedded JSON is checked by a test.
pub fn nominal_solver<B: QpBackend>(panda: &Panda, backend: B) -> HierarchicalSolver<B> {
    match StackSpec::parse(NOMINAL_STACK).and_then(|s| s.solver(panda, backend)) {
        Ok(s) => s,
        Err(e) => panic!("embedded nominal stack: {e}"),
    }
}

/// Sample values for a task type's required parameters, for timing.
fn sample_params(t: &sot_core::registry::TaskTypeDecl) -> sot_core::registry::Params {
    use sot_core::registry::{ParamType, ParamValue};
    let mut p = sot_core::registry::Params::default();
    for d in &t.params {
        // half_extents has a default only so that round obstacles need none.
        if d.default.is_some() && d.name != "half_extents" {
            continue;
        }
        let v = match (d.name, d.ty) {
            ("orientation" | "target", ParamType::Vector(Some(4))) => {
                ParamValue::Vector(vec![0.0, 1.0, 0.0, 0.0])
            }
            ("half_extents", _) => ParamValue::Vector(vec![0.05, 0.1, 0.1]),
            ("joints", _) => ParamValue::Vector(vec![1.0, 3.0]),
            ("targets", _) => ParamValue::Vector(vec![-0.5, -1.8]),
            ("center", _) => ParamValue::Vector(vec![0.55, 0.1, 0.3]),
            ("normal" | "direction", _) => ParamValue::Vector(vec![0.0, 0.3, 1.0]),
            (_, ParamType::Vector(Some(n))) => ParamValue::Vector(vec![0.4; n]),
            (_, ParamType::Vector(None)) => ParamValue::Vector(Panda::NEUTRAL.to_vec()),
            (_, ParamType::Number) => ParamValue::Number(0.1),
            (_, ParamType::Text) => ParamValue::Text("tcp".into()),
        };
        p.set(d.name, v);
    }
    p
}

/// A task of type `t` with sample parameters, for timing (`None` if it cannot be built).
pub fn sample_task(
    t: &sot_core::registry::TaskTypeDecl,
    robot: &Panda,
) -> Option<Box<dyn sot_core::Task>> {
    let params = sample_params(t).with_defaults(t).ok()?;
    (t.build)(&params, robot, t.default_gain).ok()
}

/// Every registered task type with sample parameters, plus the variants whose cost differs
/// (each `Distance` obstacle shape), named for a report.
pub fn sample_tasks(
    registry: &sot_core::registry::Registry,
    robot: &Panda,
) -> Vec<(String, Box<dyn sot_core::Task>)> {
    use sot_core::registry::ParamValue;
    let mut out = Vec::new();
    for t in registry.task_types() {
        if let Some(task) = sample_task(t, robot) {
            out.push((t.name.to_owned(), task));
        }
        if t.name == "Distance" {
            for shape in ["sphere", "capsule"] {
                let mut p = sample_params(t);
                p.set("obstacle", ParamValue::Text(shape.into()));
                p.set("obstacle_half_height", ParamValue::Number(0.1));
                let task = p
                    .with_defaults(t)
                    .and_then(|p| (t.build)(&p, robot, t.default_gain));
                if let Ok(task) = task {
                    out.push((format!("Distance({shape})"), task));
                }
            }
        }
    }
    out
}
