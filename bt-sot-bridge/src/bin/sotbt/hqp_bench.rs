//! `sotbt bench --stacks`: the cascade on stacks of several sizes (the Panda's four levels,
//! planar chains of 30 and 60 joints, two Pandas), timed per cycle, with every QP the cascade
//! solved written out on request so that another solver can be timed on exactly those
//! (`scripts/bench-vs-daqp`).

use std::cell::RefCell;
use std::io::Write as _;
use std::time::Instant;

use bt_sot_bridge::fixtures::{nominal_solver, states};
use nalgebra::{Isometry3, Matrix6xX, Translation3};
use sot_core::qp::{
    ActiveSetBackend, ActiveSetSettings, QpBackend, QpError, QpInfo, QpKnown, QpProblem,
};
use sot_core::tasks::{FramePlane, FramePosition, JointVelocityLimits, Posture};
use sot_core::{
    FrameId, HierarchicalSolver, JointLimits, KinematicsError, RobotModel, SolverSettings, Task,
};
use sot_panda::Panda;
use sot_planar::Planar;

/// The stacks `--stacks` knows.
pub(crate) const STACKS: [&str; 4] = ["panda4", "chain30", "chain60", "dualarm"];

/// Two Pandas side by side, 0.6 m apart along y: 14 joints, the left arm's first. Frames
/// `left_*` and `right_*` are the arms' own.
pub struct DualPanda {
    arm: Panda,
    limits: JointLimits,
    names: Vec<String>,
}

thread_local! {
    // One arm's Jacobian, reused: frame_kinematics runs in the timed cycle and must not
    // allocate there.
    static ARM_JACOBIAN: RefCell<Matrix6xX<f64>> = RefCell::new(Matrix6xX::zeros(7));
}

impl DualPanda {
    /// The two arms.
    pub fn new() -> Self {
        let arm = Panda::new();
        let l = arm.limits().clone();
        let twice = |v: &[f64]| [v, v].concat();
        let limits = JointLimits {
            q_min: twice(&l.q_min),
            q_max: twice(&l.q_max),
            qd_max: twice(&l.qd_max),
        };
        let mut names = Vec::new();
        for side in ["left", "right"] {
            for i in 0..arm.frame_count() {
                names.push(format!("{side}_{}", arm.frame_name(i).unwrap_or("?")));
            }
        }
        Self { arm, limits, names }
    }
}

impl RobotModel for DualPanda {
    fn name(&self) -> &str {
        "dual-panda"
    }
    fn dof(&self) -> usize {
        14
    }
    fn limits(&self) -> &JointLimits {
        &self.limits
    }
    fn frame_count(&self) -> usize {
        self.names.len()
    }
    fn frame_name(&self, id: FrameId) -> Option<&str> {
        self.names.get(id).map(String::as_str)
    }
    fn frame_kinematics(
        &self,
        q: &[f64],
        frame: FrameId,
        pose: &mut Isometry3<f64>,
        jacobian: Option<&mut Matrix6xX<f64>>,
    ) -> Result<(), KinematicsError> {
        if q.len() != 14 {
            return Err(KinematicsError::Dimension {
                expected: 14,
                got: q.len(),
            });
        }
        let per_arm = self.arm.frame_count();
        if frame >= 2 * per_arm {
            return Err(KinematicsError::UnknownFrame(frame));
        }
        let right = frame >= per_arm;
        let (qa, f) = if right {
            (&q[7..], frame - per_arm)
        } else {
            (&q[..7], frame)
        };
        let base = Translation3::new(0.0, if right { -0.3 } else { 0.3 }, 0.0);
        match jacobian {
            None => self.arm.frame_kinematics(qa, f, pose, None)?,
            Some(jac) => ARM_JACOBIAN.with(|j| {
                let mut j = j.borrow_mut();
                self.arm.frame_kinematics(qa, f, pose, Some(&mut j))?;
                jac.fill(0.0);
                let c0 = if right { 7 } else { 0 };
                jac.columns_mut(c0, 7).copy_from(&*j);
                Ok::<(), KinematicsError>(())
            })?,
        }
        // A translation of the base moves the frame, not its Jacobian (rows [v; ω] in the
        // base's orientation, which is the world's).
        *pose = Isometry3::from_parts(base * pose.translation, pose.rotation);
        Ok(())
    }
}

/// A backend that times the one it wraps and, when asked, keeps a copy of every QP.
pub struct Recording<B> {
    inner: B,
    /// Seconds spent in the inner backend, while `timing` is on.
    pub seconds: f64,
    /// Whether to time the inner backend: off while whole cycles are timed, so that the
    /// clock reads around each QP do not count in them.
    pub timing: bool,
    /// QPs solved, and the active-set iterations they took (as the backend reports them).
    pub solves: usize,
    /// See `solves`.
    pub iterations: usize,
    /// The QPs solved since the last take, with the inner backend's answers.
    pub kept: Option<Vec<KeptQp>>,
}

/// One QP, as the cascade gave it to its backend, and the answer.
pub struct KeptQp {
    n: usize,
    h: Vec<f64>,
    g: Vec<f64>,
    c: Vec<f64>,
    l: Vec<f64>,
    u: Vec<f64>,
    x: Vec<f64>,
}

impl<B: QpBackend> QpBackend for Recording<B> {
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn solve(&mut self, qp: &QpProblem<'_>, x: &mut [f64]) -> Result<QpInfo, QpError> {
        self.solve_hinted(qp, x, &[])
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
        let t0 = self.timing.then(Instant::now);
        let r = self.inner.solve_known(qp, known, x, hint);
        if let Some(t0) = t0 {
            self.seconds += t0.elapsed().as_secs_f64();
        }
        self.solves += 1;
        self.iterations += r.as_ref().map_or(0, |i| i.iterations);
        if let Some(kept) = &mut self.kept {
            kept.push(KeptQp {
                n: qp.n,
                h: qp.h.to_vec(),
                g: qp.g.to_vec(),
                c: qp.c.to_vec(),
                l: qp.l.to_vec(),
                u: qp.u.to_vec(),
                x: x.to_vec(),
            });
        }
        r
    }
}

fn build<T>(r: Result<T, sot_core::TaskError>) -> Result<T, String> {
    r.map_err(|e| format!("benchmark task: {e}"))
}

/// A planar chain of `n` joints of 0.1 m: hard velocity limits, the tip's position goal,
/// a posture.
fn chain_solver<B: QpBackend>(arm: &Planar, backend: B) -> Result<HierarchicalSolver<B>, String> {
    let n = arm.dof();
    let mut s = HierarchicalSolver::with_backend(backend, SolverSettings::default());
    s.add_hard_task(1, Box::new(build(JointVelocityLimits::new(arm, 1.0))?));
    let reach = 0.5 * n as f64 * 0.1;
    s.add_task(
        2,
        Box::new(build(FramePosition::new(
            arm,
            "tip",
            [reach, reach, 0.0],
            5.0,
        ))?),
    );
    s.add_task(3, Box::new(build(Posture::new(vec![0.1; n], 1.0))?));
    Ok(s)
}

/// Two Pandas: hard velocity limits, both TCPs above a table, both TCPs to a goal, a posture.
fn dual_solver<B: QpBackend>(
    robot: &DualPanda,
    backend: B,
) -> Result<HierarchicalSolver<B>, String> {
    let mut s = HierarchicalSolver::with_backend(backend, SolverSettings::default());
    s.add_hard_task(1, Box::new(build(JointVelocityLimits::new(robot, 1.0))?));
    for (side, y) in [("left", 0.45), ("right", -0.45)] {
        let tcp = format!("{side}_tcp");
        s.add_task(
            2,
            Box::new(build(FramePlane::z_min(robot, &tcp, 0.05, 5.0))?) as Box<dyn Task>,
        );
        s.add_task(
            3,
            Box::new(build(FramePosition::new(robot, &tcp, [0.5, y, 0.3], 5.0))?),
        );
    }
    let neutral = [Panda::NEUTRAL, Panda::NEUTRAL].concat();
    s.add_task(4, Box::new(build(Posture::new(neutral, 1.0))?));
    Ok(s)
}

/// A stack on a recording native backend, its robot, and its states.
type Bench = (
    HierarchicalSolver<Recording<ActiveSetBackend>>,
    Box<dyn RobotModel>,
    Vec<Vec<f64>>,
);

/// The stack `name`, over `count` states, on a native backend with `settings`.
fn stack(name: &str, count: usize, settings: ActiveSetSettings) -> Result<Bench, String> {
    let backend = Recording {
        inner: ActiveSetBackend::new(settings),
        seconds: 0.0,
        timing: false,
        solves: 0,
        iterations: 0,
        kept: None,
    };
    Ok(match name {
        "panda4" => {
            let panda = Panda::new();
            let s = nominal_solver(&panda, backend);
            (s, Box::new(panda), states(&Panda::NEUTRAL, count, 0.2, 1))
        }
        "chain30" | "chain60" => {
            let n = if name == "chain30" { 30 } else { 60 };
            let arm = Planar::new(n, 0.1);
            let s = chain_solver(&arm, backend)?;
            (s, Box::new(arm), states(&vec![0.1; n], count, 0.2, 5))
        }
        "dualarm" => {
            let robot = DualPanda::new();
            let s = dual_solver(&robot, backend)?;
            let neutral = [Panda::NEUTRAL, Panda::NEUTRAL].concat();
            (s, Box::new(robot), states(&neutral, count, 0.2, 3))
        }
        other => {
            return Err(format!(
                "unknown stack `{other}`; expected one of {}",
                STACKS.join(", ")
            ));
        }
    })
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[(v.len() - 1) / 2]
    }
}

fn json_numbers(v: &[f64]) -> String {
    let mut s = String::with_capacity(v.len() * 12);
    s.push('[');
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        if x.is_finite() {
            // Shortest round-trip form: the reader gets the same bits.
            s.push_str(&format!("{x:?}"));
        } else {
            s.push_str("null");
        }
    }
    s.push(']');
    s
}

/// Times each stack in `names` over `count` states and `passes` passes (median per cycle of
/// the whole cycle and of its QP solves alone), printing one `hqp-stack` line per stack;
/// with `dump`, writes every QP of one more pass (JSON lines) to that file.
pub(crate) fn run(
    names: &[String],
    count: usize,
    passes: usize,
    dump: Option<&std::path::Path>,
    dump_levels: Option<&std::path::Path>,
    mut out: impl FnMut(&str),
) -> Result<(), String> {
    let create = |p: Option<&std::path::Path>| match p {
        Some(p) => std::fs::File::create(p)
            .map(|f| Some(std::io::BufWriter::new(f)))
            .map_err(|e| format!("{}: {e}", p.display())),
        None => Ok(None),
    };
    let mut file = create(dump)?;
    let mut levels_file = create(dump_levels)?;
    for name in names {
        let (mut s, robot, qs) = stack(name, count, ActiveSetSettings::default())?;
        let robot = &*robot;
        for q in &qs {
            let _ = s.solve(robot, q, 0.0);
        }
        // The same tasks once more, out of a solver: their updates alone are what every
        // cycle costs before any cascade (see `TaskUpdates`).
        let mut updates =
            TaskUpdates::new(stack(name, count, ActiveSetSettings::default())?.0, robot);
        let (mut cycle, mut qp, mut rows) = (Vec::new(), Vec::new(), Vec::new());
        let mut failures = 0;
        let (solves0, iterations0) = (s.backend().solves, s.backend().iterations);
        for _ in 0..passes {
            // The whole cycle untouched, then its QP solves alone, on the same states.
            s.backend_mut().timing = false;
            for q in &qs {
                let t0 = Instant::now();
                failures += usize::from(s.solve(robot, q, 0.0).is_err());
                cycle.push(t0.elapsed().as_secs_f64() * 1e6);
            }
            s.backend_mut().timing = true;
            for q in &qs {
                let before = s.backend().seconds;
                let _ = s.solve(robot, q, 0.0);
                qp.push((s.backend().seconds - before) * 1e6);
            }
            for q in &qs {
                let t0 = Instant::now();
                let done = updates.run(robot, q);
                rows.push(t0.elapsed().as_secs_f64() * 1e6);
                done.map_err(|e| format!("{name}: a task's update: {e}"))?;
            }
        }
        let levels = s.levels().len();
        // Both passes solved every state.
        let cycles = (cycle.len() + qp.len()).max(1) as f64;
        out(&format!(
            "hqp-stack stack={name} joints={} levels={levels} states={count} native_us={:.2} \
             native_qp_us={:.2} rows_us={:.2} failures={failures}/{} qps_per_cycle={:.2} \
             iterations_per_qp={:.2}",
            robot.dof(),
            median(&mut cycle),
            median(&mut qp),
            median(&mut rows),
            cycle.len(),
            (s.backend().solves - solves0) as f64 / cycles,
            (s.backend().iterations - iterations0) as f64
                / (s.backend().solves - solves0).max(1) as f64,
        ));
        if let Some(f) = &mut file {
            s.backend_mut().kept = Some(Vec::new());
            for (i, q) in qs.iter().enumerate() {
                let _ = s.solve(robot, q, 0.0);
                let kept = s.backend_mut().kept.replace(Vec::new()).unwrap_or_default();
                for (k, p) in kept.iter().enumerate() {
                    writeln!(
                        f,
                        "{{\"stack\":\"{name}\",\"state\":{i},\"qp\":{k},\"n\":{},\"h\":{},\"g\":{},\"c\":{},\"l\":{},\"u\":{},\"x\":{}}}",
                        p.n,
                        json_numbers(&p.h),
                        json_numbers(&p.g),
                        json_numbers(&p.c),
                        json_numbers(&p.l),
                        json_numbers(&p.u),
                        json_numbers(&p.x)
                    )
                    .map_err(|e| format!("writing the QPs: {e}"))?;
                }
            }
            s.backend_mut().kept = None;
        }
        if let Some(f) = &mut levels_file {
            for (i, q) in qs.iter().enumerate() {
                let line = levels_line(name, i, &mut s, robot, q)?;
                writeln!(f, "{line}").map_err(|e| format!("writing the levels: {e}"))?;
            }
        }
    }
    for (f, what) in [(file, "QPs"), (levels_file, "levels")] {
        if let Some(mut f) = f {
            f.flush().map_err(|e| format!("writing the {what}: {e}"))?;
        }
    }
    Ok(())
}

/// The stack's tasks with their priorities, highest priority first (a stable sort: tasks of
/// one level keep the order `task_ids` gives).
fn by_priority<B: QpBackend>(s: &HierarchicalSolver<B>) -> Vec<(sot_core::TaskId, u32)> {
    let mut ids: Vec<(sot_core::TaskId, u32)> = s.task_ids().collect();
    ids.sort_by_key(|&(_, p)| p);
    ids
}

/// A stack's tasks taken out of their solver, updated at a state as the solver's cycle
/// updates them (kinematics from a fresh cache, then each task's rows in stack order) but
/// with no cascade after: the part of a cycle that no solver of the levels can leave out,
/// the floor of `native_us`. Each task writes its rows into a block of its own every time
/// (a solver lets tasks with constant rows keep them, so this is a little above the solver's
/// own share for those: the joint limits, a posture).
struct TaskUpdates {
    tasks: Vec<TaskBlock>,
    kin: sot_core::KinematicsCache,
}

/// A task and the block it writes: `A` (`dim × dof`), `lb`, `ub`.
type TaskBlock = (Box<dyn Task>, Vec<f64>, Vec<f64>, Vec<f64>);

impl TaskUpdates {
    fn new<B: QpBackend>(mut s: HierarchicalSolver<B>, robot: &dyn RobotModel) -> Self {
        let n = robot.dof();
        let tasks = by_priority(&s)
            .into_iter()
            .filter_map(|(id, _)| s.remove_task(id))
            .map(|t| {
                let d = t.dim();
                (t, vec![0.0; d * n], vec![0.0; d], vec![0.0; d])
            })
            .collect();
        Self {
            tasks,
            kin: sot_core::KinematicsCache::new(robot),
        }
    }

    fn run(&mut self, robot: &dyn RobotModel, q: &[f64]) -> Result<(), sot_core::TaskError> {
        self.kin.reset(q);
        for (task, a, lb, ub) in &mut self.tasks {
            let mut ctx = sot_core::TaskContext {
                q,
                time: 0.0,
                robot,
                kinematics: &mut self.kin,
            };
            task.update(&mut ctx, &mut sot_core::TaskRows::new(a, lb, ub, q.len()))?;
        }
        Ok(())
    }
}

/// One JSON line for `--dump-levels`: the stack's levels at state `q` as the solver reads
/// them (each task's rows from [`sot_core::rows_at`], grouped by priority, highest first,
/// with whether each row is hard) and the native answer, for a reference cascade to solve
/// the same levels.
fn levels_line<B: QpBackend>(
    name: &str,
    state: usize,
    s: &mut HierarchicalSolver<B>,
    robot: &dyn RobotModel,
    q: &[f64],
) -> Result<String, String> {
    s.solve(robot, q, 0.0)
        .map_err(|e| format!("{name} state {state}: {e}"))?;
    let qdot = json_numbers(s.qdot());
    let ids = by_priority(s);
    let mut levels: Vec<(u32, Vec<String>)> = Vec::new();
    for (id, p) in ids {
        let hard = s.is_hard(id).unwrap_or(false);
        let task = s.task_mut(id).ok_or("a listed task is gone")?;
        let rows = sot_core::rows_at(task, robot, q, 0.0).map_err(|e| e.to_string())?;
        if levels.last().is_none_or(|(lp, _)| *lp != p) {
            levels.push((p, Vec::new()));
        }
        let level = &mut levels.last_mut().ok_or("no level")?.1;
        for r in 0..rows.lb.len() {
            level.push(format!(
                "{{\"a\":{},\"lb\":{},\"ub\":{},\"hard\":{hard}}}",
                json_numbers(rows.row(r)),
                json_numbers(&rows.lb[r..=r]),
                json_numbers(&rows.ub[r..=r]),
            ));
        }
    }
    let levels: Vec<String> = levels
        .into_iter()
        .map(|(p, rows)| format!("{{\"priority\":{p},\"rows\":[{}]}}", rows.join(",")))
        .collect();
    Ok(format!(
        "{{\"stack\":\"{name}\",\"state\":{state},\"n\":{},\"qdot\":{qdot},\"levels\":[{}]}}",
        robot.dof(),
        levels.join(",")
    ))
}

/// `sotbt bench --stacks … --compare-thin`: each stack twice in one process, on the native
/// backend with the thin form for diagonal `H` (the default) and with the full factorisation
/// everywhere, the two timed in alternate passes over the same states. Prints
/// `hqp-thin stack=… full_us=… thin_us=… ratio=… max_dqdot=…` (medians per cycle; the
/// largest difference between the two answers over the states).
pub(crate) fn compare_thin(
    names: &[String],
    count: usize,
    passes: usize,
    mut out: impl FnMut(&str),
) -> Result<(), String> {
    for name in names {
        let full = ActiveSetSettings {
            thin_diagonal: false,
            ..ActiveSetSettings::default()
        };
        let (mut a, robot, qs) = stack(name, count, full)?;
        let (mut b, _, _) = stack(name, count, ActiveSetSettings::default())?;
        let robot = &*robot;
        let mut max_d = 0.0f64;
        // The level residuals of both at the state where they differ most: the one that is
        // lexicographically lower is the better answer.
        let mut worst = (Vec::new(), Vec::new());
        for q in &qs {
            let x = a.solve(robot, q, 0.0).map(<[f64]>::to_vec);
            let y = b.solve(robot, q, 0.0).map(<[f64]>::to_vec);
            if let (Ok(x), Ok(y)) = (x, y) {
                let d = x
                    .iter()
                    .zip(&y)
                    .fold(0.0f64, |m, (u, v)| m.max((u - v).abs()));
                if d > max_d {
                    max_d = d;
                    let res = |s: &HierarchicalSolver<Recording<ActiveSetBackend>>| {
                        s.levels().map(|l| l.residual_norm).collect::<Vec<_>>()
                    };
                    worst = (res(&a), res(&b));
                }
            }
        }
        let (mut ta, mut tb) = (Vec::new(), Vec::new());
        for pass in 0..passes.max(1) {
            for first in [pass % 2 == 0, pass % 2 != 0] {
                let (s, t) = if first {
                    (&mut a, &mut ta)
                } else {
                    (&mut b, &mut tb)
                };
                for q in &qs {
                    let t0 = Instant::now();
                    let _ = s.solve(robot, q, 0.0);
                    t.push(t0.elapsed().as_secs_f64() * 1e6);
                }
            }
        }
        let (fa, fb) = (median(&mut ta), median(&mut tb));
        out(&format!(
            "hqp-thin stack={name} full_us={fa:.2} thin_us={fb:.2} ratio={:.2} max_dqdot={max_d:.1e} \
             residuals_there_full={:?} residuals_there_thin={:?}",
            fb / fa,
            worst.0,
            worst.1
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbers(v: &serde_json::Value) -> Vec<f64> {
        let all = v.as_array().unwrap();
        all.iter().map(|x| x.as_f64().unwrap()).collect()
    }

    /// The floor's pass (`rows_us`) updates the stack's own tasks: as many, in priority
    /// order, writing the rows the solver's tasks give at the same state, bit for bit.
    #[test]
    fn task_updates_write_the_stack_rows() {
        for name in STACKS {
            let (mut s, robot, qs) = stack(name, 3, ActiveSetSettings::default()).unwrap();
            let robot = &*robot;
            let mut updates = TaskUpdates::new(
                stack(name, 3, ActiveSetSettings::default()).unwrap().0,
                robot,
            );
            let ids = by_priority(&s);
            assert_eq!(updates.tasks.len(), ids.len(), "{name}");
            for q in &qs {
                updates.run(robot, q).unwrap();
                for ((id, _), (task, a, lb, ub)) in ids.iter().zip(&updates.tasks) {
                    let own = s.task_mut(*id).unwrap();
                    assert_eq!(own.name(), task.name(), "{name}");
                    let rows = sot_core::rows_at(own, robot, q, 0.0).unwrap();
                    assert_eq!(rows.a, *a, "{name}: {}", task.name());
                    assert_eq!(rows.lb, *lb, "{name}: {}", task.name());
                    assert_eq!(rows.ub, *ub, "{name}: {}", task.name());
                }
            }
        }
    }

    /// What `--dump-levels` writes is the stack the native solver solved: the same levels in
    /// priority order, as many rows in each as the solver reports slacks for, every row as
    /// wide as the robot, and the native answer meeting every hard row (to 1e-9 of the
    /// row's size, as the hard-row tests hold it). A reference cascade
    /// fed these lines therefore solves the same hierarchy.
    #[test]
    fn dumped_levels_are_the_solved_stack() {
        for name in STACKS {
            let (mut s, robot, qs) = stack(name, 3, ActiveSetSettings::default()).unwrap();
            for (i, q) in qs.iter().enumerate() {
                let line = levels_line(name, i, &mut s, &*robot, q).unwrap();
                let v: serde_json::Value = serde_json::from_str(&line).unwrap();
                let n = robot.dof();
                assert_eq!(v["n"].as_u64(), Some(n as u64));
                let qdot = numbers(&v["qdot"]);
                assert_eq!(qdot, s.qdot());
                let levels = v["levels"].as_array().unwrap();
                let reports: Vec<(u32, usize)> =
                    s.levels().map(|l| (l.priority, l.slacks.len())).collect();
                let dumped: Vec<(u32, usize)> = levels
                    .iter()
                    .map(|l| {
                        let p = l["priority"].as_u64().unwrap() as u32;
                        (p, l["rows"].as_array().unwrap().len())
                    })
                    .collect();
                assert_eq!(dumped, reports, "{name}");
                let mut hard = 0;
                for row in levels.iter().flat_map(|l| l["rows"].as_array().unwrap()) {
                    let a = numbers(&row["a"]);
                    assert_eq!(a.len(), n);
                    if row["hard"].as_bool().unwrap() {
                        hard += 1;
                        let bound = |k: &str, inf: f64| row[k][0].as_f64().unwrap_or(inf);
                        let (lb, ub) = (bound("lb", f64::NEG_INFINITY), bound("ub", f64::INFINITY));
                        let v: f64 = a.iter().zip(&qdot).map(|(a, x)| a * x).sum();
                        // Hard rows hold to 1e-9 of the row's size (the freezing's widening).
                        let tol = 1.01e-9 * a.iter().map(|x| x * x).sum::<f64>().sqrt();
                        assert!(lb - tol <= v && v <= ub + tol, "{name}: {lb} ≤ {v} ≤ {ub}");
                    }
                }
                // The Panda's stack has no hard task; the others' velocity limits are hard.
                assert_eq!(hard > 0, name != "panda4", "{name}");
            }
        }
    }
}
