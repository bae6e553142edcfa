//! Runners: the robot interface, the simulated kinematic robot, a deterministic lockstep runner
//! on simulated time, and a threaded runner (BT and SoT at their own rates).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use bt_core::{NodeStatus, TickError, TickMode, Tree};
use sot_core::{JointLimits, RobotModel};

use crate::controller::{Controller, CycleOutcome};
use crate::nodes::BtClock;
use crate::stack::SharedStack;
use crate::stats::{Deadlines, Histogram};

pub use sot_core::driver::{Gripper, Health, ObjectEstimate, ObjectTracker, RobotInterface};

/// The embedded default: a kinematic robot that integrates `qdot`, clamped to the velocity and
/// position limits.
#[derive(Debug, Clone)]
pub struct SimulatedRobot {
    q: Vec<f64>,
    limits: JointLimits,
}

impl SimulatedRobot {
    /// Starts at `q0`.
    pub fn new(model: &dyn RobotModel, q0: &[f64]) -> Self {
        Self {
            q: q0.to_vec(),
            limits: model.limits().clone(),
        }
    }
    /// Joint positions.
    pub fn q(&self) -> &[f64] {
        &self.q
    }
}

impl RobotInterface for SimulatedRobot {
    fn read_q(&mut self, q: &mut [f64]) {
        q.copy_from_slice(&self.q);
    }
    fn command(&mut self, qdot: &[f64], dt: f64) {
        let l = &self.limits;
        for (i, (q, v)) in self.q.iter_mut().zip(qdot).enumerate() {
            let v = if v.is_finite() {
                v.clamp(-l.qd_max[i], l.qd_max[i])
            } else {
                0.0
            };
            *q = (*q + v * dt).clamp(l.q_min[i], l.q_max[i]);
        }
    }
}

/// Lockstep settings: simulated time, the BT every `bt_every` control cycles.
#[derive(Debug, Clone)]
pub struct Lockstep {
    /// Control period, seconds (default 1 ms).
    pub dt: f64,
    /// Control cycles per BT tick (default 10: BT at 100 Hz).
    pub bt_every: usize,
    /// Stop after this much simulated time.
    pub max_time: f64,
    /// Keep running (control only) this long after the root completes.
    pub settle_time: f64,
    /// Set it (from a signal handler, another thread) to stop the run: the runner commands
    /// zero velocity, halts the tree and returns with [`RunEnd::Interrupted`].
    pub stop: Option<Arc<AtomicBool>>,
    /// Pace the run to the wall clock (a cycle of `dt` takes `dt` of wall time at least), so
    /// that a person or Groot2 can watch it; off, it runs as fast as it computes.
    pub realtime: bool,
}

impl Default for Lockstep {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            bt_every: 10,
            max_time: 30.0,
            settle_time: 0.0,
            stop: None,
            realtime: false,
        }
    }
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// The root returned SUCCESS, FAILURE or SKIPPED ([`RunResult::status`]).
    Completed,
    /// The time limit came while the root was RUNNING; the tree was halted.
    TimeLimit,
    /// The stop flag was set; the tree was halted.
    Interrupted,
}

fn stop_requested(stop: Option<&Arc<AtomicBool>>) -> bool {
    stop.is_some_and(|s| s.load(Ordering::Relaxed))
}

/// What a run ended with.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    /// The last root status.
    pub status: NodeStatus,
    /// Why the run ended. In every case the last command sent to the robot was zero velocity.
    pub end: RunEnd,
    /// BT ticks done.
    pub ticks: u64,
    /// Control cycles done.
    pub cycles: u64,
    /// Simulated (lockstep) or wall (threaded) time, seconds.
    pub time: f64,
    /// Control cycles that commanded zero velocity after a failed solve.
    pub solve_failures: u64,
    /// Median control-cycle computation time, µs.
    pub cycle_median_us: f64,
    /// 99th percentile, µs.
    pub cycle_p99_us: f64,
    /// Control periods in which no cycle started on time (threaded runner; see
    /// [`Deadlines`]). Always 0 in lockstep, whose time is simulated.
    pub deadline_misses: u64,
    /// The longest time between two control-cycle starts, µs (wall time when threaded, the
    /// simulated period in lockstep).
    pub max_gap_us: f64,
    /// Median BT tick time (tick + commit), µs.
    pub tick_median_us: f64,
    /// 99th percentile BT tick time, µs.
    pub tick_p99_us: f64,
}

/// Called after every control cycle of the lockstep runner.
pub struct CycleView<'a> {
    /// Simulated time after the cycle.
    pub t: f64,
    /// Joint positions after the cycle.
    pub q: &'a [f64],
    /// The controller (active tasks and their ‖e‖).
    pub controller: &'a Controller,
    /// Whether a BT tick ran just before this cycle, and what it returned.
    pub ticked: Option<NodeStatus>,
    /// How the solve went.
    pub outcome: &'a CycleOutcome,
    /// The robot (a recorder reads a simulated world's ground truth from it).
    pub robot: &'a dyn RobotInterface,
}

/// Samples a real-time thread leaves for another: a preallocated buffer behind a lock that
/// the real-time side only ever `try_lock`s (it drops the sample, counted, rather than wait,
/// and never grows the buffer), and that the reader holds only to swap buffers.
pub(crate) struct SampleQueue<T> {
    buf: Mutex<Vec<T>>,
    dropped: AtomicU64,
}

impl<T> SampleQueue<T> {
    /// A queue of `capacity` samples between two drains.
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            buf: Mutex::new(Vec::with_capacity(capacity)),
            dropped: AtomicU64::new(0),
        }
    }
    /// Real-time side: keeps `s` if the buffer is free and not full; never blocks or
    /// allocates.
    pub(crate) fn push(&self, s: T) {
        let pushed = match self.buf.try_lock() {
            Ok(mut b) if b.len() < b.capacity() => {
                b.push(s);
                true
            }
            _ => false,
        };
        if !pushed {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }
    /// Reader side: swaps the queued samples into `spare` (cleared first, and of the same
    /// capacity, so that the real-time side gets an empty buffer of that size back).
    pub(crate) fn drain_into(&self, spare: &mut Vec<T>) {
        spare.clear();
        let mut b = self.buf.lock().unwrap_or_else(PoisonError::into_inner);
        std::mem::swap(&mut *b, spare);
    }
    /// Samples dropped so far.
    pub(crate) fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// The `p`-quantile (0 to 1) of `sorted` (ascending) at rank round((n − 1)·p); NaN when it
/// is empty.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// The error that ends a run when the robot reports [`Health::Fault`].
fn fault_error(robot: &dyn RobotInterface) -> TickError {
    TickError(format!(
        "the robot reports a fault: {}; zero velocity commanded, the run ends",
        robot
            .fault()
            .unwrap_or_else(|| "it gave no reason".to_owned())
    ))
}

/// The longest a runner's thread sleeps at once: a stop request, the time limit or a fault
/// is seen within this, whatever the rates.
const SLICE: Duration = Duration::from_millis(50);

/// Runs the tree and the controller in lockstep on simulated time. Deterministic: the same
/// inputs give the same run.
pub fn run_lockstep(
    tree: &mut Tree,
    stack: &SharedStack,
    clock: &BtClock,
    controller: &mut Controller,
    robot: &mut dyn RobotInterface,
    cfg: Lockstep,
    mut on_cycle: impl FnMut(&CycleView<'_>),
) -> Result<RunResult, TickError> {
    let n = controller.dof();
    let mut q = vec![0.0; n];
    let zeros = vec![0.0; n];
    let mut status = NodeStatus::Idle;
    let mut ticks = 0;
    let mut cycles = 0u64;
    let mut times = Histogram::new();
    let mut tick_times = Histogram::new();
    let mut done_at: Option<f64> = None;
    let mut end = RunEnd::TimeLimit;
    let max_cycles = (cfg.max_time / cfg.dt).ceil() as u64;
    let hw = controller.hardware().cloned();
    let mut failure = None;
    let wall = Instant::now();
    while cycles < max_cycles {
        if cfg.realtime {
            // Sleep in slices, so that a stop request is still seen at once.
            let due = Duration::from_secs_f64(cycles as f64 * cfg.dt);
            while wall.elapsed() < due && !stop_requested(cfg.stop.as_ref()) {
                std::thread::sleep((due - wall.elapsed().min(due)).min(SLICE));
            }
        }
        if stop_requested(cfg.stop.as_ref()) {
            end = RunEnd::Interrupted;
            break;
        }
        let t = cycles as f64 * cfg.dt;
        let mut ticked = None;
        if done_at.is_none() && cycles.is_multiple_of(cfg.bt_every.max(1) as u64) {
            clock.set(t);
            if let Some(hw) = &hw {
                hw.publish(tree, t);
            }
            let t0 = Instant::now();
            match tree.tick(TickMode::ExactlyOnce) {
                Ok(s) => status = s,
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            }
            stack.commit();
            tick_times.record(t0.elapsed().as_secs_f64() * 1e6);
            ticks += 1;
            ticked = Some(status);
            if status != NodeStatus::Running {
                done_at = Some(t);
            }
        }
        robot.read_q(&mut q);
        let t0 = Instant::now();
        let (qdot, outcome) = controller.cycle(&q, t, robot.health());
        times.record(t0.elapsed().as_secs_f64() * 1e6);
        robot.command(qdot, cfg.dt);
        cycles += 1;
        if robot.health() == Health::Fault {
            failure = Some(fault_error(robot));
            break;
        }
        robot.read_q(&mut q);
        if let Some(hw) = &hw {
            hw.sync(robot, &q, cycles as f64 * cfg.dt);
        }
        on_cycle(&CycleView {
            t: cycles as f64 * cfg.dt,
            q: &q,
            controller,
            ticked,
            outcome: &outcome,
            robot: &*robot,
        });
        if done_at.is_some_and(|d| t - d >= cfg.settle_time) {
            end = RunEnd::Completed;
            break;
        }
    }
    if done_at.is_some() {
        end = RunEnd::Completed;
    }
    // Zero velocity first, whatever ended the run; then the tree is halted, so its
    // `_onHalted` scripts run and its tasks leave the stack.
    robot.command(&zeros, cfg.dt);
    if end != RunEnd::Completed {
        let halted = tree.halt_tree();
        stack.commit();
        failure = failure.or(halted.err());
    }
    if let Some(e) = failure {
        return Err(e);
    }
    Ok(RunResult {
        status,
        end,
        ticks,
        cycles,
        time: cycles as f64 * cfg.dt,
        solve_failures: controller.failures,
        cycle_median_us: times.quantile(0.5),
        cycle_p99_us: times.quantile(0.99),
        deadline_misses: 0,
        max_gap_us: cfg.dt * 1e6,
        tick_median_us: tick_times.quantile(0.5),
        tick_p99_us: tick_times.quantile(0.99),
    })
}

/// Threaded settings.
#[derive(Debug, Clone)]
pub struct Threaded {
    /// BT period; `None` ticks as fast as ticks complete (as in the paper).
    pub bt_period: Option<Duration>,
    /// Control period (default 1 ms).
    pub control_period: Duration,
    /// Stop after this long.
    pub max_time: Duration,
    /// Set it to stop the run (see [`Lockstep::stop`]).
    pub stop: Option<Arc<AtomicBool>>,
}

impl Default for Threaded {
    fn default() -> Self {
        Self {
            bt_period: Some(Duration::from_millis(20)),
            control_period: Duration::from_millis(1),
            max_time: Duration::from_secs(30),
            stop: None,
        }
    }
}

/// Runs the BT on this thread and the controller on its own thread at a fixed rate. The
/// controller never waits on the BT: it reads the latest stack snapshot wait-free.
/// `on_cycle` runs on the control thread after each cycle.
pub fn run_threaded<R: RobotInterface + 'static>(
    tree: &mut Tree,
    stack: Arc<SharedStack>,
    clock: Arc<BtClock>,
    controller: Controller,
    robot: R,
    cfg: Threaded,
    mut on_cycle: impl FnMut(&Controller, &[f64]) + Send + 'static,
) -> Result<(RunResult, Controller, R), TickError> {
    run_threaded_with(
        tree,
        stack,
        clock,
        controller,
        robot,
        cfg,
        move |c, q, _, _| on_cycle(c, q),
        |_| {},
    )
}

/// [`run_threaded`] with the cycle's time and the robot passed to `on_cycle` (control
/// thread), and `on_bt`
/// called on this (the BT) thread after every tick (`true`) and at least every 50 ms while it
/// waits for the next one (`false`).
#[allow(clippy::too_many_arguments)]
pub fn run_threaded_with<R: RobotInterface + 'static>(
    tree: &mut Tree,
    stack: Arc<SharedStack>,
    clock: Arc<BtClock>,
    mut controller: Controller,
    mut robot: R,
    cfg: Threaded,
    mut on_cycle: impl FnMut(&Controller, &[f64], f64, &R) + Send + 'static,
    mut on_bt: impl FnMut(bool),
) -> Result<(RunResult, Controller, R), TickError> {
    let stop = Arc::new(AtomicBool::new(false));
    // Set by the control thread when the robot reports a fault; the BT thread then ends the
    // run.
    let faulted = Arc::new(AtomicBool::new(false));
    let start = Instant::now();
    let deadline = start.checked_add(cfg.max_time);
    let hw = controller.hardware().cloned();
    let period = cfg.control_period;
    let control = {
        let stop = stop.clone();
        let faulted = faulted.clone();
        std::thread::spawn(move || {
            let n = controller.dof();
            let mut q = vec![0.0; n];
            let zeros = vec![0.0; n];
            let mut times = Histogram::new();
            let period_us = period.as_secs_f64() * 1e6;
            let mut deadlines = Deadlines::new(period_us, 0.0);
            let mut cycles = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let t0 = Instant::now();
                let now_us = (t0 - start).as_secs_f64() * 1e6;
                let next_due_us = deadlines.started(now_us);
                robot.read_q(&mut q);
                let t = now_us * 1e-6;
                let (qdot, _) = controller.cycle(&q, t, robot.health());
                robot.command(qdot, period.as_secs_f64());
                if robot.health() == Health::Fault {
                    faulted.store(true, Ordering::Release);
                    break;
                }
                let t_after = start.elapsed().as_secs_f64();
                if let Some(hw) = controller.hardware() {
                    hw.sync(&mut robot, &q, t_after);
                }
                on_cycle(&controller, &q, t_after, &robot);
                times.record(t0.elapsed().as_secs_f64() * 1e6);
                cycles += 1;
                let due = start + Duration::from_secs_f64(next_due_us * 1e-6);
                // In slices: a slow control rate still sees the stop at once.
                loop {
                    let now = Instant::now();
                    if due <= now || stop.load(Ordering::Relaxed) {
                        break;
                    }
                    std::thread::sleep((due - now).min(SLICE));
                }
            }
            // The last command of the run: zero velocity.
            robot.command(&zeros, period.as_secs_f64());
            (controller, robot, times, deadlines, cycles)
        })
    };
    let mut status = NodeStatus::Idle;
    let mut ticks = 0;
    let mut result = Ok(());
    let mut tick_times = Histogram::new();
    let mut end = RunEnd::TimeLimit;
    while start.elapsed() < cfg.max_time {
        if stop_requested(cfg.stop.as_ref()) {
            end = RunEnd::Interrupted;
            break;
        }
        if faulted.load(Ordering::Acquire) {
            break;
        }
        let t0 = Instant::now();
        let now = start.elapsed().as_secs_f64();
        clock.set(now);
        if let Some(hw) = &hw {
            hw.publish(tree, now);
        }
        match tree.tick(TickMode::ExactlyOnce) {
            Ok(s) => status = s,
            Err(e) => {
                result = Err(e);
                break;
            }
        }
        stack.commit();
        tick_times.record(t0.elapsed().as_secs_f64() * 1e6);
        ticks += 1;
        on_bt(true);
        if status != NodeStatus::Running {
            end = RunEnd::Completed;
            break;
        }
        if let Some(p) = cfg.bt_period {
            // Sleep in slices so that a stop request is seen within 50 ms, and wake at the
            // tree's timers: a Timeout halts its child at its deadline, not at the next tick,
            // and the stack loses that child's tasks at once.
            // Never past the time limit, whatever the period.
            let wake = match (t0.checked_add(p), deadline) {
                (Some(w), Some(d)) => w.min(d),
                (Some(w), None) => w,
                (None, Some(d)) => d,
                (None, None) => t0 + Duration::from_secs(3600),
            };
            loop {
                let now = Instant::now();
                if now >= wake
                    || stop_requested(cfg.stop.as_ref())
                    || faulted.load(Ordering::Acquire)
                {
                    break;
                }
                // The tree's timers read BT time: keep it current while the tree sleeps.
                clock.set(start.elapsed().as_secs_f64());
                let until = tree.next_timer().map_or(wake, |t| t.min(wake));
                std::thread::sleep(
                    until
                        .saturating_duration_since(now)
                        .min(Duration::from_millis(50)),
                );
                clock.set(start.elapsed().as_secs_f64());
                if tree.next_timer().is_some_and(|t| t <= Instant::now()) {
                    match tree.poll_timers() {
                        Ok(_) => {
                            stack.commit();
                        }
                        Err(e) => {
                            result = Err(e);
                            break;
                        }
                    }
                    if tree.take_wake_up() {
                        break;
                    }
                }
                on_bt(false);
            }
            if result.is_err() {
                break;
            }
        }
    }
    // Zero velocity first (the control thread's last command), then the tree is halted.
    stop.store(true, Ordering::Relaxed);
    let joined = control.join();
    if end != RunEnd::Completed {
        let halted = tree.halt_tree();
        stack.commit();
        if result.is_ok() {
            result = halted;
        }
    }
    let (controller, robot, times, deadlines, cycles) =
        joined.map_err(|_| TickError("the control thread panicked".into()))?;
    if faulted.load(Ordering::Acquire) && result.is_ok() {
        result = Err(fault_error(&robot));
    }
    result?;
    Ok((
        RunResult {
            status,
            end,
            ticks,
            cycles,
            time: start.elapsed().as_secs_f64(),
            solve_failures: controller.failures,
            cycle_median_us: times.quantile(0.5),
            cycle_p99_us: times.quantile(0.99),
            deadline_misses: deadlines.misses(),
            max_gap_us: deadlines.max_gap_us(),
            tick_median_us: tick_times.quantile(0.5),
            tick_p99_us: tick_times.quantile(0.99),
        },
        controller,
        robot,
    ))
}
