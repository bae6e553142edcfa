//! The control-cycle benchmark behind `sotbt bench` (the library's criterion bench times the
//! same cycle).
//!
//! A cycle is everything the controller does per tick: forward kinematics, Jacobians, every
//! task's rows and the whole cascade. Each cycle is timed on its own; figures are the median
//! and the 99th percentile over all timed cycles.

use std::time::Instant;

use bt_sot_bridge::fixtures::{nominal_solver, sample_tasks, states};
use bt_sot_bridge::runner::percentile;
use bt_sot_bridge::stats::Rng;
use sot_core::qp::QpBackend;
use sot_core::tasks::{FramePosition, JointVelocityLimits, LinearTask, Posture};
use sot_core::{HierarchicalSolver, RobotModel, SolverSettings, Task};
use sot_panda::Panda;
use sot_planar::Planar;

/// Timing of one benchmark run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleStats {
    /// Median µs per cycle.
    pub median_us: f64,
    /// 99th percentile µs per cycle.
    pub p99_us: f64,
    /// Cycles timed.
    pub cycles: usize,
    /// Cycles whose solve returned an error.
    pub failures: usize,
}

/// Times `passes` passes over `states`, one full cycle per state, after one warm-up pass.
pub fn time_cycles<B: QpBackend>(
    solver: &mut HierarchicalSolver<B>,
    robot: &dyn RobotModel,
    states: &[Vec<f64>],
    passes: usize,
) -> CycleStats {
    for q in states {
        let _ = solver.solve(robot, q, 0.0);
    }
    let mut times = Vec::with_capacity(states.len() * passes);
    let mut failures = 0;
    for _ in 0..passes {
        for q in states {
            let t0 = Instant::now();
            let ok = solver.solve(robot, q, 0.0).is_ok();
            times.push(t0.elapsed().as_secs_f64() * 1e6);
            failures += usize::from(!ok);
        }
    }
    stats(&mut times, failures)
}

/// How two backends compare on the same states. The per-level residual norms of the exact
/// lexicographic optimum are unique, but they are sensitive: near a degenerate optimum an error
/// δ in one level's residual lets the next level gain O(√δ), so a backend accurate to 1e-9
/// per level can differ by 1e-5 a level later. The golden cases, not this, are the arbiter.
#[derive(Debug, Clone, Default)]
pub struct Agreement {
    /// States both backends solved.
    pub both: usize,
    /// Largest difference of a level's residual norm.
    pub max_residual_diff: f64,
    /// Largest difference of a joint velocity (not unique when a level leaves freedom the
    /// later levels do not fix; reported, not asserted).
    pub max_qdot_diff: f64,
    /// States whose largest residual difference exceeds 1e-6, 1e-5 and 1e-4.
    pub over: [usize; 3],
    /// The second backend's errors, by message, with their counts.
    pub errors: Vec<(String, usize)>,
}

/// Solves every state with both solvers and compares the answers.
pub fn agreement<A: QpBackend, B: QpBackend>(
    reference: &mut HierarchicalSolver<A>,
    other: &mut HierarchicalSolver<B>,
    robot: &dyn RobotModel,
    states: &[Vec<f64>],
) -> Agreement {
    let mut out = Agreement::default();
    for q in states {
        let want = reference.solve(robot, q, 0.0).map(<[f64]>::to_vec);
        let got = other.solve(robot, q, 0.0).map(<[f64]>::to_vec);
        match (want, got) {
            (Ok(want), Ok(got)) => {
                out.both += 1;
                let worst = reference
                    .levels()
                    .zip(other.levels())
                    .map(|(a, b)| (a.residual_norm - b.residual_norm).abs())
                    .fold(0.0, f64::max);
                out.max_residual_diff = out.max_residual_diff.max(worst);
                for (k, tol) in [1e-6, 1e-5, 1e-4].into_iter().enumerate() {
                    out.over[k] += usize::from(worst > tol);
                }
                for (a, b) in want.iter().zip(&got) {
                    out.max_qdot_diff = out.max_qdot_diff.max((a - b).abs());
                }
            }
            (_, Err(e)) => {
                // Messages carry numbers; the kind is the message without them.
                let kind: String = e
                    .to_string()
                    .split(|c: char| c.is_ascii_digit() || c == '.' || c == '-')
                    .filter(|w| !w.is_empty())
                    .collect::<Vec<_>>()
                    .join("#");
                match out.errors.iter_mut().find(|(k, _)| *k == kind) {
                    Some((_, n)) => *n += 1,
                    None => out.errors.push((kind, 1)),
                }
            }
            (Err(_), Ok(_)) => {}
        }
    }
    out
}

fn stats(times: &mut [f64], failures: usize) -> CycleStats {
    times.sort_by(f64::total_cmp);
    let pick = |p: f64| {
        if times.is_empty() {
            f64::NAN
        } else {
            times[((times.len() - 1) as f64 * p).round() as usize]
        }
    };
    CycleStats {
        median_us: pick(0.5),
        p99_us: pick(0.99),
        cycles: times.len(),
        failures,
    }
}

fn linear_rows(name: &str, n: usize, rows: usize, rng: &mut Rng) -> Box<dyn Task> {
    let a: Vec<f64> = (0..rows * n).map(|_| rng.range(-1.0, 1.0)).collect();
    let b: Vec<f64> = (0..rows).map(|_| rng.range(-0.5, 0.5)).collect();
    match LinearTask::new(name, n, a, b.clone(), b) {
        Ok(t) => Box::new(t),
        Err(e) => panic!("generated linear task: {e}"),
    }
}

/// A Panda stack of `levels` levels (1..=8): the nominal levels first, then extra frame goals
/// and random linear rows.
pub fn panda_levels_solver(panda: &Panda, levels: usize) -> HierarchicalSolver {
    let mut s = nominal_solver(panda, sot_core::qp::ActiveSetBackend::default());
    let ids: Vec<_> = s.task_ids().collect();
    for (id, p) in ids {
        if p as usize > levels {
            s.remove_task(id);
        }
    }
    let mut rng = Rng::new(7);
    for level in 5..=levels as u32 {
        let task: Box<dyn Task> = match level {
            5 => Box::new(build(FramePosition::new(
                panda,
                "link4",
                [0.1, 0.0, 0.5],
                2.0,
            ))),
            6 => Box::new(build(FramePosition::new(
                panda,
                "link6",
                [0.3, 0.1, 0.6],
                2.0,
            ))),
            _ => linear_rows("linear", 7, 2, &mut rng),
        };
        s.add_task(level, task);
    }
    s
}

fn build<T>(r: Result<T, sot_core::TaskError>) -> T {
    match r {
        Ok(t) => t,
        Err(e) => panic!("benchmark task: {e}"),
    }
}

/// Planar chain of `n` joints: velocity limits, tip position goal, posture.
pub fn planar_solver(arm: &Planar) -> HierarchicalSolver {
    let n = arm.dof();
    let mut s = HierarchicalSolver::with_backend(
        sot_core::qp::ActiveSetBackend::default(),
        SolverSettings::default(),
    );
    s.add_task(1, Box::new(build(JointVelocityLimits::new(arm, 1.0))));
    let reach = 0.5 * n as f64 * 0.1;
    s.add_task(
        2,
        Box::new(build(FramePosition::new(
            arm,
            "tip",
            [reach, reach, 0.0],
            5.0,
        ))),
    );
    s.add_task(3, Box::new(build(Posture::new(vec![0.1; n], 1.0))));
    s
}

/// Panda: limits and table, then one level of `rows` random equality rows, then posture.
pub fn panda_rows_solver(panda: &Panda, rows: usize) -> HierarchicalSolver {
    let mut s = nominal_solver(panda, sot_core::qp::ActiveSetBackend::default());
    let ids: Vec<_> = s.task_ids().collect();
    for (id, p) in ids {
        if p == 2 || p == 3 {
            s.remove_task(id);
        }
    }
    let mut rng = Rng::new(11);
    s.add_task(2, linear_rows("linear", 7, rows, &mut rng));
    s
}

/// Panda: limits and table, then one level of `planes` random half-spaces `a·qdot ≤ b`
/// (about a tenth of them binding near the neutral pose) with a TCP goal, then posture. The
/// half-spaces are a [`LinearTask`], which keeps its rows from one cycle to the next
/// ([`sot_core::TaskRows::keep_a`]).
pub fn panda_planes_solver(
    panda: &Panda,
    planes: usize,
    settings: SolverSettings,
) -> HierarchicalSolver {
    planes_solver(panda, planes, settings, false)
}

/// [`panda_planes_solver`] with half-spaces whose rows are written again every cycle, as those
/// of a point cloud or a mesh that moves with the robot would be (the same rows, so the same
/// answers): what keeping them saves.
pub fn panda_rewritten_planes_solver(
    panda: &Panda,
    planes: usize,
    settings: SolverSettings,
) -> HierarchicalSolver {
    planes_solver(panda, planes, settings, true)
}

/// Upper-bound rows written whole every cycle, never kept.
struct Rewritten {
    a: Vec<f64>,
    ub: Vec<f64>,
}

impl Task for Rewritten {
    fn name(&self) -> &str {
        "planes"
    }
    fn dim(&self) -> usize {
        self.ub.len()
    }
    fn row_kind(&self, _: usize) -> sot_core::RowKind {
        sot_core::RowKind::Upper
    }
    fn update(
        &mut self,
        _: &mut sot_core::TaskContext<'_>,
        rows: &mut sot_core::TaskRows<'_>,
    ) -> Result<(), sot_core::TaskError> {
        rows.a_rows_mut().copy_from_slice(&self.a);
        rows.bounds_mut().1.copy_from_slice(&self.ub);
        Ok(())
    }
    fn error_norm(&self) -> f64 {
        0.0
    }
}

fn planes_solver(
    panda: &Panda,
    planes: usize,
    settings: SolverSettings,
    rewritten: bool,
) -> HierarchicalSolver {
    let mut s = nominal_solver(panda, sot_core::qp::ActiveSetBackend::default());
    s.set_settings(settings);
    let mut rng = Rng::new(13);
    let a: Vec<f64> = (0..planes * 7).map(|_| rng.range(-1.0, 1.0)).collect();
    let ub: Vec<f64> = (0..planes)
        .map(|i| {
            if i % 10 == 0 {
                0.0
            } else {
                rng.range(0.2, 1.0)
            }
        })
        .collect();
    let task: Box<dyn Task> = if rewritten {
        Box::new(Rewritten { a, ub })
    } else {
        Box::new(build(LinearTask::new(
            "planes",
            7,
            a,
            vec![f64::NEG_INFINITY; planes],
            ub,
        )))
    };
    s.add_task(2, task);
    s
}

/// The process's peak resident memory (Linux), MB.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn without_shortcut(s: &SolverSettings) -> SolverSettings {
    SolverSettings {
        zero_shortcut: false,
        ..*s
    }
}

fn scaling_line(label: &str, st: &CycleStats) -> String {
    format!(
        "{label}median {:7.2} µs  p99 {:7.2} µs",
        st.median_us, st.p99_us
    )
}

/// Median ns of one `update` of each registered task type on the Panda, including the forward
/// kinematics of its frame (a fresh configuration every time).
pub fn task_update_costs(registry: &sot_core::registry::Registry) -> Vec<(String, f64)> {
    let panda = Panda::new();
    let qs = states(&Panda::NEUTRAL, 2000, 0.2, 3);
    let mut out = Vec::new();
    for (name, mut task) in sample_tasks(registry, &panda) {
        let d = task.dim();
        let (mut a, mut lb, mut ub) = (vec![0.0; d * 7], vec![0.0; d], vec![0.0; d]);
        let mut kin = sot_core::KinematicsCache::new(&panda);
        let mut times = Vec::with_capacity(qs.len());
        for q in &qs {
            kin.reset(q);
            let t0 = Instant::now();
            let mut ctx = sot_core::TaskContext {
                q,
                time: 0.0,
                robot: &panda,
                kinematics: &mut kin,
            };
            let r = task.update(
                &mut ctx,
                &mut sot_core::TaskRows::new(&mut a, &mut lb, &mut ub, 7),
            );
            times.push(t0.elapsed().as_secs_f64() * 1e9);
            std::hint::black_box(r.is_ok());
        }
        times.sort_by(f64::total_cmp);
        out.push((name, times[times.len() / 2]));
    }
    out
}

/// Everything `sotbt bench` prints, in order; the last line is the summary.
pub fn run_report(
    count: usize,
    passes: usize,
    with_clarabel: bool,
    compare_slack: bool,
    mut out: impl FnMut(&str),
) -> (CycleStats, Option<CycleStats>) {
    let panda = Panda::new();
    let qs = states(&Panda::NEUTRAL, count, 0.2, 42);
    out(&format!(
        "# full control cycle (FK, Jacobians, task rows, cascade), four-level Panda stack, {count} states within ±0.2 rad of neutral"
    ));
    let mut native = nominal_solver(&panda, sot_core::qp::ActiveSetBackend::default());
    let nat = time_cycles(&mut native, &panda, &qs, passes);
    out(&format!(
        "native    median {:8.2} µs  p99 {:8.2} µs  failures {}/{}",
        nat.median_us, nat.p99_us, nat.failures, nat.cycles
    ));
    let mut full = nominal_solver(&panda, sot_core::qp::ActiveSetBackend::default());
    full.set_settings(without_shortcut(full.settings()));
    let fu = time_cycles(&mut full, &panda, &qs, passes);
    out(&format!(
        "native without the zero-velocity shortcut: median {:.2} µs  p99 {:.2} µs  (shortcut saves {:.0} %)",
        fu.median_us,
        fu.p99_us,
        100.0 * (1.0 - nat.median_us / fu.median_us)
    ));
    let cla = with_clarabel.then(|| {
        let mut c = nominal_solver(&panda, sot_core::qp::ClarabelBackend::default());
        let st = time_cycles(&mut c, &panda, &qs, 1);
        out(&format!(
            "clarabel  median {:8.2} µs  p99 {:8.2} µs  failures {}/{}  ({:.0}× native)",
            st.median_us,
            st.p99_us,
            st.failures,
            st.cycles,
            st.median_us / nat.median_us
        ));
        let ag = agreement(&mut native, &mut c, &panda, &qs);
        out(&format!(
            "clarabel vs native on {} states both solved: residual norms within {:.1e} (states over 1e-6/1e-5/1e-4: {}/{}/{}), qdot within {:.1e}",
            ag.both, ag.max_residual_diff, ag.over[0], ag.over[1], ag.over[2], ag.max_qdot_diff
        ));
        for (kind, n) in &ag.errors {
            out(&format!("clarabel error x{n}: {kind}"));
        }
        st
    });
    let small = &qs[..qs.len().min(500)];
    out("# scaling: levels (Panda)");
    for levels in [1, 2, 4, 6, 8] {
        let mut s = panda_levels_solver(&panda, levels);
        let st = time_cycles(&mut s, &panda, small, passes);
        out(&scaling_line(&format!("levels={levels:<2}  "), &st));
    }
    out("# scaling: joints (planar chain, 3 levels)");
    for n in [7, 10, 15, 20, 30] {
        let arm = Planar::new(n, 0.1);
        let center = vec![0.1; n];
        let qs = states(&center, 500, 0.2, 5);
        let mut s = planar_solver(&arm);
        let st = time_cycles(&mut s, &arm, &qs, passes);
        s.set_settings(without_shortcut(s.settings()));
        let fu = time_cycles(&mut s, &arm, &qs, passes);
        out(&format!(
            "{}  (without the shortcut {:.2} µs)",
            scaling_line(&format!("joints={n:<3} "), &st),
            fu.median_us
        ));
    }
    out("# scaling: rows in one level (Panda, 3 levels)");
    for rows in [1, 5, 10, 20, 40] {
        let mut s = panda_rows_solver(&panda, rows);
        let st = time_cycles(&mut s, &panda, small, passes);
        out(&scaling_line(&format!("rows={rows:<3}   "), &st));
    }
    out(if compare_slack {
        "# scaling: soft half-spaces at one priority (Panda, 4 levels); slacks eliminated vs as QP variables"
    } else {
        "# scaling: soft half-spaces at one priority (Panda, 4 levels), slacks eliminated (--compare-slack: against slacks as QP variables, minutes)"
    });
    {
        // First, so that the peak memory it reports is its own.
        let before = peak_rss_mb();
        let mut s = panda_planes_solver(&panda, 20_000, SolverSettings::default());
        let st = time_cycles(&mut s, &panda, &small[..small.len().min(20)], 1);
        let grew = match (before, peak_rss_mb()) {
            (Some(a), Some(b)) => format!("{:.0} MB", b - a),
            _ => "unknown".into(),
        };
        out(&format!(
            "{}  (peak memory grew by {grew}; failures {})",
            scaling_line("planes=20000 ", &st),
            st.failures
        ));
    }
    // The nominal cycle timed on the same states right after each line: on a shared machine
    // whose speed drifts, the ratio is the figure to compare between runs.
    let mut base = nominal_solver(&panda, sot_core::qp::ActiveSetBackend::default());
    for planes in [100, 500, 2000] {
        let mut s = panda_planes_solver(&panda, planes, SolverSettings::default());
        let these = &small[..small.len().min(200)];
        let st = time_cycles(&mut s, &panda, these, passes.min(2));
        let nominal = time_cycles(&mut base, &panda, these, passes.min(2));
        // The slack formulation's QP grows as (7 + planes)²: minutes per cycle at 2,000
        // planes, so only on request, and on a few states.
        let vs_slack = if compare_slack {
            let slack = SolverSettings {
                eliminate_slacks_above: usize::MAX,
                ..SolverSettings::default()
            };
            let mut s = panda_planes_solver(&panda, planes, slack);
            let few = &small[..small.len().min(if planes > 500 { 2 } else { 20 })];
            let sl = time_cycles(&mut s, &panda, few, 1);
            format!(
                "as slack variables {:.1} µs: {:.1}x; ",
                sl.median_us,
                sl.median_us / st.median_us
            )
        } else {
            String::new()
        };
        out(&format!(
            "{}  ({vs_slack}{:.1}x the nominal cycle, {:.2} µs alongside)",
            scaling_line(&format!("planes={planes:<6}"), &st),
            st.median_us / nominal.median_us,
            nominal.median_us
        ));
        if planes == 500 {
            // The same rows written again every cycle (a task that cannot keep them).
            let mut s = panda_rewritten_planes_solver(&panda, planes, SolverSettings::default());
            let rw = time_cycles(&mut s, &panda, these, passes.min(2));
            let nominal = time_cycles(&mut base, &panda, these, passes.min(2));
            out(&format!(
                "{}  (rows written every cycle; {:.1}x the nominal cycle, {:.2} µs alongside)",
                scaling_line(&format!("planes={planes:<6}"), &rw),
                rw.median_us / nominal.median_us,
                nominal.median_us
            ));
        }
    }
    out("# task update cost (median, including the frame's forward kinematics)");
    bt_sot_bridge::link_types();
    for (name, ns) in task_update_costs(&sot_core::registry::Registry::with_linked()) {
        out(&format!("task={name:<20} update {ns:8.0} ns"));
    }
    let (cm, cf) = match &cla {
        Some(c) => (format!("{:.2}", c.median_us), c.failures.to_string()),
        None => ("skipped".into(), "skipped".into()),
    };
    out(&format!(
        "sot-cycle native_median_us={:.2} native_p99_us={:.2} clarabel_median_us={cm} clarabel_failures={cf}",
        nat.median_us, nat.p99_us
    ));
    (nat, cla)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_stack_parses_and_solves() {
        let panda = Panda::new();
        let mut s = nominal_solver(&panda, sot_core::qp::ActiveSetBackend::default());
        assert_eq!(s.levels().len(), 0);
        s.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap();
        assert_eq!(s.levels().len(), 4);
    }

    #[test]
    fn scaling_stacks_have_the_requested_shape() {
        let panda = Panda::new();
        for levels in 1..=8 {
            let mut s = panda_levels_solver(&panda, levels);
            s.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap();
            assert_eq!(s.levels().len(), levels);
        }
        let mut s = panda_rows_solver(&panda, 40);
        s.solve(&panda, &Panda::NEUTRAL, 0.0).unwrap();
        let sizes: Vec<usize> = s.levels().map(|l| l.slacks.len()).collect();
        assert_eq!(sizes, vec![8, 40, 7]);
    }

    /// The two half-space lines time the same problem: kept and rewritten rows give the same
    /// answers, bit for bit.
    #[test]
    fn kept_and_rewritten_planes_agree() {
        let panda = Panda::new();
        let mut kept = panda_planes_solver(&panda, 500, SolverSettings::default());
        let mut rewritten = panda_rewritten_planes_solver(&panda, 500, SolverSettings::default());
        for q in states(&Panda::NEUTRAL, 20, 0.2, 42) {
            let a = kept.solve(&panda, &q, 0.0).unwrap().to_vec();
            let b = rewritten.solve(&panda, &q, 0.0).unwrap().to_vec();
            assert_eq!(a, b);
            assert!(a.iter().any(|v| *v != 0.0));
        }
    }

    /// The per-type report leaves no registered type out: a sample that fails to build
    /// would otherwise vanish from the figures.
    #[test]
    fn every_registered_task_type_is_timed() {
        bt_sot_bridge::link_types();
        let reg = sot_core::registry::Registry::with_linked();
        let names: Vec<String> = sample_tasks(&reg, &Panda::new())
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        for t in reg.task_types() {
            assert!(names.iter().any(|n| n == t.name), "{} is not timed", t.name);
        }
        assert!(names.iter().any(|n| n == "Distance(capsule)"));
    }

    proptest::proptest! {
        /// Generated states stay within ±spread of the centre, and the generator is
        /// deterministic: the same seed gives the same states.
        #[test]
        fn states_stay_within_spread(seed in 0u64..1000, spread in 0.0f64..1.0, count in 1usize..50) {
            let qs = states(&Panda::NEUTRAL, count, spread, seed);
            proptest::prop_assert_eq!(qs.len(), count);
            for q in &qs {
                for (a, b) in q.iter().zip(Panda::NEUTRAL) {
                    proptest::prop_assert!((a - b).abs() <= spread);
                }
            }
            proptest::prop_assert_eq!(&qs, &states(&Panda::NEUTRAL, count, spread, seed));
        }
    }
}

/// What [`sim_loop`] measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimLoopStats {
    /// Median wall time of one 1 ms cycle (controller, physics step, devices; BT ticks
    /// included in the cycles that tick), µs.
    pub median_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Median wall time of the physics world's part of the same cycles (its `command`: the
    /// rapier step, the arm's servo and torque caps, the camera), µs.
    pub physics_median_us: f64,
    /// 99th percentile of that, µs.
    pub physics_p99_us: f64,
    /// Simulated seconds per wall second over the whole loop.
    pub rtf: f64,
    /// RMS joint tracking error of the physics world, rad.
    pub tracking_rms_rad: f64,
    /// Simulated seconds.
    pub sim_time: f64,
    /// How the tree ended.
    pub status: bt_core::NodeStatus,
}

/// The physics world with a stopwatch on its step: the time of every `command` (one 1 ms
/// physics step per control cycle), so that the bench can tell the step from the rest of the
/// cycle on the very same trajectory.
struct TimedWorld {
    world: sot_sim::SimWorld,
    step_us: Vec<f64>,
    /// Whether to look for the cube between the fingers after each step: it walks the
    /// contact pairs, so the whole-loop figure of a run that does not need it leaves it out.
    track_held: bool,
    /// Whether the cube was between the fingers after each step (read after the stopwatch).
    held: Vec<bool>,
    /// The arm's joints and the cube's pose (x, y, z, yaw) at the first step that held the
    /// cube (for a peer simulator to hold it too).
    first_held_q: Option<([f64; 7], [f64; 4])>,
    /// The same colliders without the arm's dynamics, stepped after each real step and timed
    /// apart (`sim-floor`); off for the runs whose whole-loop figures are reported.
    floor: Option<sot_sim::floor::RapierFloor>,
    floor_us: Vec<f64>,
    /// Contact pairs touching after each step: (real world, floor), summed.
    touching: (usize, usize),
}

impl sot_core::driver::RobotInterface for TimedWorld {
    fn read_q(&mut self, q: &mut [f64]) {
        self.world.read_q(q);
    }
    fn command(&mut self, qdot: &[f64], dt: f64) {
        let t0 = Instant::now();
        self.world.command(qdot, dt);
        self.step_us.push(t0.elapsed().as_secs_f64() * 1e6);
        if let Some(f) = &mut self.floor {
            f.follow(&self.world);
            let t0 = Instant::now();
            f.step();
            self.floor_us.push(t0.elapsed().as_secs_f64() * 1e6);
            self.touching.0 += self.world.touching_pairs();
            self.touching.1 += f.touching_pairs();
        }
        if !self.track_held {
            return;
        }
        let held = self.world.cube_in_fingers();
        if held && self.first_held_q.is_none() {
            let c = self.world.cube_pose();
            let x = c.rotation * nalgebra::Vector3::x();
            let t = c.translation.vector;
            self.first_held_q = Some((self.world.q(), [t.x, t.y, t.z, x.y.atan2(x.x)]));
        }
        self.held.push(held);
    }
    fn gripper(&mut self) -> Option<&mut dyn sot_core::driver::Gripper> {
        self.world.gripper()
    }
    fn tracker(&mut self) -> Option<&mut dyn sot_core::driver::ObjectTracker> {
        self.world.tracker()
    }
    fn health(&self) -> sot_core::driver::Health {
        self.world.health()
    }
    fn fault(&self) -> Option<String> {
        self.world.fault()
    }
    fn as_any(&self) -> Option<&dyn std::any::Any> {
        Some(self)
    }
    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        Some(self)
    }
}

/// Runs the framework example on the physics world in lockstep (BT 100 Hz, SoT 1 kHz,
/// physics 1 ms), timing every cycle and, within it, the physics step, single-threaded.
pub fn sim_loop(seed: u64) -> Result<SimLoopStats, String> {
    sim_loop_tree(
        bt_sot_bridge::example::FRAMEWORK_EXAMPLE,
        "framework-example/tree.xml",
        seed,
        20_000,
        false,
        false,
    )
    .map(|(stats, _)| stats)
}

/// What the physics world's steps of one run were: their times (µs) and whether the cube was
/// held after each.
struct Steps {
    us: Vec<f64>,
    held: Vec<bool>,
    first_held_q: Option<([f64; 7], [f64; 4])>,
    /// The floor's steps (empty without one) and the touching pairs, (real, floor), summed.
    floor_us: Vec<f64>,
    touching: (usize, usize),
}

/// [`sim_loop`] for any tree, at most `max_steps` 1 ms cycles; `track_held` records which
/// steps held the cube; `floor` also steps a [`sot_sim::floor::RapierFloor`] after every
/// physics step (outside the physics step's stopwatch, inside the cycle's).
fn sim_loop_tree(
    xml: &str,
    file: &str,
    seed: u64,
    max_steps: u64,
    track_held: bool,
    floor: bool,
) -> Result<(SimLoopStats, Steps), String> {
    use bt_core::NodeStatus;
    use bt_sot_bridge::example::Session;
    bt_sot_bridge::link_types();
    let scene = sot_sim::Scene::embedded();
    let world = sot_sim::SimWorld::new(scene, seed).map_err(|e| e.to_string())?;
    let floor = floor.then(|| sot_sim::floor::RapierFloor::new(&world));
    let robot: std::sync::Arc<dyn RobotModel> = std::sync::Arc::new(Panda::new());
    let cap = usize::try_from(max_steps)
        .unwrap_or(usize::MAX)
        .min(1 << 20);
    let mut s = Session::with_driver(
        xml,
        file.as_ref(),
        robot,
        Box::new(TimedWorld {
            world,
            step_us: Vec::with_capacity(cap),
            track_held,
            held: Vec::with_capacity(if track_held { cap } else { 0 }),
            first_held_q: None,
            floor_us: Vec::with_capacity(if floor.is_some() { cap } else { 0 }),
            floor,
            touching: (0, 0),
        }),
        sot_core::registry::Registry::with_linked(),
    )?;
    // The scene's numbers on the blackboard, as `sotbt run` puts them (the paper's tree reads
    // them; the framework example does not mind).
    bt_sot_bridge::experiment::write_scene(&s.tree, &sot_sim::Scene::embedded());
    let mut times = Vec::with_capacity(cap);
    let mut status = NodeStatus::Running;
    let dt = 1e-3;
    let start = Instant::now();
    let mut k = 0u64;
    while k < max_steps {
        let t = k as f64 * dt;
        let t0 = Instant::now();
        if k.is_multiple_of(10) {
            status = s.tick_at(t)?;
        }
        s.control_cycle(t, dt);
        k += 1;
        times.push(t0.elapsed().as_secs_f64() * 1e6);
        if status != NodeStatus::Running {
            break;
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let sim_time = k as f64 * dt;
    times.sort_by(f64::total_cmp);
    // The physics world's own figures (the session owns it as a driver).
    let timed = s
        .robot
        .as_any()
        .and_then(|a| a.downcast_ref::<TimedWorld>())
        .ok_or("the bench's physics world is not the one it made")?;
    let tracking = timed.world.tracking().rms_rad;
    let steps = Steps {
        us: timed.step_us.clone(),
        held: timed.held.clone(),
        first_held_q: timed.first_held_q,
        floor_us: timed.floor_us.clone(),
        touching: timed.touching,
    };
    let mut step = timed.step_us.clone();
    step.sort_by(f64::total_cmp);
    let stats = SimLoopStats {
        median_us: percentile(&times, 0.5),
        p99_us: percentile(&times, 0.99),
        physics_median_us: percentile(&step, 0.5),
        physics_p99_us: percentile(&step, 0.99),
        rtf: sim_time / wall,
        tracking_rms_rad: tracking,
        sim_time,
        status,
    };
    Ok((stats, steps))
}

/// `sotbt bench --sim`: `runs` runs of [`sim_loop`], each line printed, then the line
/// `sim-step median_us=… p99_us=… rtf=… tracking_rms_rad=…` (medians over the runs).
pub fn run_sim_report(runs: usize, mut out: impl FnMut(&str)) -> Result<(), String> {
    let mut all = Vec::new();
    for i in 0..runs.max(1) {
        let st = sim_loop(i as u64 + 1)?;
        out(&format!(
            "run {}: framework example on the physics world, {} after {:.3} s simulated: cycle median {:.1} µs, p99 {:.1} µs (physics step alone {:.1} / {:.1} µs), {:.1}x real time, tracking RMS {:.2e} rad",
            i + 1,
            st.status,
            st.sim_time,
            st.median_us,
            st.p99_us,
            st.physics_median_us,
            st.physics_p99_us,
            st.rtf,
            st.tracking_rms_rad
        ));
        all.push(st);
    }
    let med = |f: fn(&SimLoopStats) -> f64| {
        let mut v: Vec<f64> = all.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        percentile(&v, 0.5)
    };
    out(&format!(
        "sim-step median_us={:.2} p99_us={:.2} rtf={:.1} tracking_rms_rad={:.2e}",
        med(|s| s.median_us),
        med(|s| s.p99_us),
        med(|s| s.rtf),
        med(|s| s.tracking_rms_rad)
    ));
    out(&format!(
        "sim-physics median_us={:.2} p99_us={:.2} share_of_cycle={:.2}",
        med(|s| s.physics_median_us),
        med(|s| s.physics_p99_us),
        med(|s| s.physics_median_us / s.median_us)
    ));
    // The paper's task once: the steps with the cube between the fingers, timed apart, and
    // the arm's joints when it first held it (what a peer simulator needs to hold it too).
    let (st, steps) = sim_loop_tree(
        bt_sot_bridge::experiment::PICK_PLACE_PUSH,
        "pick-place-push/tree.xml",
        1,
        60_000,
        true,
        false,
    )?;
    let pick = |held: bool| {
        let mut v: Vec<f64> = steps
            .us
            .iter()
            .zip(&steps.held)
            .filter(|(_, h)| **h == held)
            .map(|(t, _)| *t)
            .collect();
        v.sort_by(f64::total_cmp);
        v
    };
    let (held, free) = (pick(true), pick(false));
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.5}"))
            .collect::<Vec<_>>()
            .join(",")
    };
    let (q, cube) = steps.first_held_q.map_or_else(
        || ("none".to_owned(), "none".to_owned()),
        |(q, c)| (list(&q), list(&c)),
    );
    out(&format!(
        "sim-physics-task tree={} held_median_us={:.2} held_p99_us={:.2} held_steps={} free_median_us={:.2} steps={} first_held_q={q} first_held_cube={cube}",
        st.status,
        percentile(&held, 0.5),
        percentile(&held, 0.99),
        held.len(),
        percentile(&free, 0.5),
        steps.us.len()
    ));
    floor_report(&mut out)
}

/// The `sim-floor` lines: the framework example and the paper's task again, each physics step
/// followed by the same colliders' step in a rapier world without the arm's multibody
/// ([`sot_sim::floor::RapierFloor`]), both timed, so the two medians come from the same steps.
/// What is left when the arm costs nothing is what any arm inside rapier pays.
fn floor_report(out: &mut impl FnMut(&str)) -> Result<(), String> {
    let sorted = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v
    };
    // One line per case: the real and the floor's steps (sorted), and the run they came from.
    let line = |case: &str, real: &[f64], floor: &[f64], run: &Steps| {
        let n = run.floor_us.len().max(1) as f64;
        format!(
            "sim-floor case={case} physics_us={:.2} floor_us={:.2} floor_p99_us={:.2} floor_share={:.2} touching_real={:.2} touching_floor={:.2} steps={}",
            percentile(real, 0.5),
            percentile(floor, 0.5),
            percentile(floor, 0.99),
            percentile(floor, 0.5) / percentile(real, 0.5),
            run.touching.0 as f64 / n,
            run.touching.1 as f64 / n,
            real.len()
        )
    };
    let (_, ex) = sim_loop_tree(
        bt_sot_bridge::example::FRAMEWORK_EXAMPLE,
        "framework-example/tree.xml",
        1,
        20_000,
        false,
        true,
    )?;
    let (real, floor) = (sorted(ex.us.clone()), sorted(ex.floor_us.clone()));
    out(&line("resting", &real, &floor, &ex));
    let (_, task) = sim_loop_tree(
        bt_sot_bridge::experiment::PICK_PLACE_PUSH,
        "pick-place-push/tree.xml",
        1,
        60_000,
        true,
        true,
    )?;
    let held = |v: &[f64]| {
        sorted(
            v.iter()
                .zip(&task.held)
                .filter(|(_, h)| **h)
                .map(|(t, _)| *t)
                .collect(),
        )
    };
    let (real, floor) = (held(&task.us), held(&task.floor_us));
    out(&line("held", &real, &floor, &task));
    Ok(())
}
