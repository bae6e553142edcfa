//! The controller side: applies the latest stack snapshot to a [`HierarchicalSolver`], solves,
//! reports ‖e‖ back, and keeps the robot safe.
//!
//! It never waits on the BT thread: it loads the snapshot wait-free and, if the BT stalls,
//! keeps solving the last stack it saw. A failed or non-finite solve commands zero velocity
//! and is counted. With a stack made [`SharedStack::with_robot`] the tasks arrive built and
//! what the controller removes goes back to the BT thread, so a cycle that applies a new
//! snapshot does not allocate either (once the solver's workspace and the controller's table
//! have grown to the largest stack seen); with a plain stack it builds them itself.

use std::sync::Arc;

use sot_core::driver::Health;
use sot_core::tasks::{JointPositionLimits, JointVelocityLimits};
use sot_core::{HierarchicalSolver, RobotModel, SolveError, TaskId};

use crate::hardware::Hardware;
use crate::stack::{Buried, SharedStack, StackEntry, TaskKey};

struct Active {
    entry: Arc<StackEntry>,
    id: Option<TaskId>,
}

/// The joint limits the controller always keeps, at priority 1, whatever the tree sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseTasks {
    /// Hard joint velocity limits, as a fraction of the robot's (0 disables them).
    pub velocity_scale: f64,
    /// Joint position limits as a velocity damper: margin (rad) and gain (gain 0 disables).
    pub position_margin: f64,
    /// Damper gain.
    pub position_gain: f64,
}

impl Default for BaseTasks {
    fn default() -> Self {
        Self {
            velocity_scale: 1.0,
            position_margin: 0.05,
            position_gain: 5.0,
        }
    }
}

/// One control cycle's outcome.
#[derive(Debug, Clone, PartialEq)]
pub enum CycleOutcome {
    /// A solution was commanded.
    Solved,
    /// The solve failed; zero velocity was commanded.
    ZeroVelocity(SolveError),
    /// The robot's joint state could not be controlled from (a network robot whose states
    /// stopped, say); zero velocity was commanded without solving.
    Held(Health),
}

/// The controller.
pub struct Controller {
    robot: Arc<dyn RobotModel>,
    stack: Arc<SharedStack>,
    solver: HierarchicalSolver,
    active: Vec<Active>,
    version: u64,
    qdot: Vec<f64>,
    /// Solves that failed (zero velocity was commanded instead).
    pub failures: u64,
    /// The last failure.
    pub last_error: Option<SolveError>,
    /// Control cycles held at zero velocity because the robot was not [`Health::Ok`].
    pub held_cycles: u64,
    /// Times the robot went from healthy to not (each one a stop at zero velocity).
    pub stale_stops: u64,
    /// What the robot reported when it last went unhealthy.
    pub last_health: Option<Health>,
    healthy: bool,
    hardware: Option<Arc<Hardware>>,
}

impl Controller {
    /// A controller for `robot` reading `stack`.
    pub fn new(robot: Arc<dyn RobotModel>, stack: Arc<SharedStack>, base: BaseTasks) -> Self {
        let mut solver = HierarchicalSolver::new();
        if base.velocity_scale > 0.0
            && let Ok(t) = JointVelocityLimits::new(&*robot, base.velocity_scale)
        {
            solver.add_hard_task(1, Box::new(t));
        }
        if base.position_gain > 0.0
            && let Ok(t) =
                JointPositionLimits::new(&*robot, base.position_margin, base.position_gain)
        {
            solver.add_task(1, Box::new(t));
        }
        let n = robot.dof();
        Self {
            robot,
            stack,
            solver,
            // Room for a large tree's tasks, so that applying snapshots does not grow it.
            active: Vec::with_capacity(64),
            version: 0,
            qdot: vec![0.0; n],
            failures: 0,
            held_cycles: 0,
            stale_stops: 0,
            last_health: None,
            healthy: true,
            last_error: None,
            hardware: None,
        }
    }

    /// Connects the robot's devices (gripper, tracker): the runners sync them after every
    /// control cycle and publish the tracker to the blackboard before every tick.
    pub fn set_hardware(&mut self, hw: Arc<Hardware>) {
        self.hardware = Some(hw);
    }

    /// The devices, if connected.
    pub fn hardware(&self) -> Option<&Arc<Hardware>> {
        self.hardware.as_ref()
    }

    /// Applies the latest snapshot if it is new.
    fn sync(&mut self) {
        let snap = self.stack.load();
        if snap.version == self.version {
            return;
        }
        self.version = snap.version;
        // Remove what is gone.
        let mut i = 0;
        while i < self.active.len() {
            if snap.tasks.iter().any(|e| e.key == self.active[i].entry.key) {
                i += 1;
            } else {
                let gone = self.active.swap_remove(i);
                self.retire(gone);
            }
        }
        // Add what is new, replace what changed (a changed task is a new entry).
        for e in &snap.tasks {
            let pos = self.active.iter().position(|a| a.entry.key == e.key);
            if let Some(p) = pos {
                if Arc::ptr_eq(&self.active[p].entry, e) {
                    continue;
                }
                let old = self.active.swap_remove(p);
                self.retire(old);
            }
            let built = match e.take_prebuilt() {
                Some(r) => r,
                None => e.spec.build(&*self.robot, &e.label),
            };
            let id = match built {
                Ok(t) => Some(self.solver.add_task(e.priority, t)),
                Err(_) => {
                    e.feedback.report(f64::NAN, true);
                    None
                }
            };
            self.active.push(Active {
                entry: e.clone(),
                id,
            });
        }
    }

    /// Takes a task off the solver and hands it and its entry back to the BT thread.
    fn retire(&mut self, a: Active) {
        if let Some(task) = a.id.and_then(|id| self.solver.remove_task(id)) {
            self.stack.bury(Buried::Task(task));
        }
        self.stack.bury(Buried::Entry(a.entry));
    }

    /// One control cycle with the robot's `health`: [`step`](Self::step) when it is
    /// [`Health::Ok`], zero velocity without solving when it is not. The stack sees the health
    /// ([`SharedStack::robot_health`]), so that Blocking nodes fail with the reason.
    pub fn cycle(&mut self, q: &[f64], t: f64, health: Health) -> (&[f64], CycleOutcome) {
        if health.is_ok() {
            if !self.healthy {
                self.healthy = true;
                self.stack.set_robot_health(Health::Ok);
            }
            return self.step(q, t);
        }
        // The tree's changes still apply (a node that gives up removes its task), but no
        // solve runs on a state that may be far from the robot's.
        self.sync();
        if self.healthy {
            self.healthy = false;
            self.stale_stops += 1;
            self.last_health = Some(health);
        }
        self.stack.set_robot_health(health);
        self.held_cycles += 1;
        self.qdot.fill(0.0);
        (&self.qdot, CycleOutcome::Held(health))
    }

    /// One control cycle at configuration `q`: returns the velocity to command (zero after a
    /// failed solve).
    pub fn step(&mut self, q: &[f64], t: f64) -> (&[f64], CycleOutcome) {
        self.sync();
        let outcome = match self.solver.solve(&*self.robot, q, t) {
            Ok(qd) if qd.iter().all(|v| v.is_finite()) => {
                self.qdot.copy_from_slice(qd);
                CycleOutcome::Solved
            }
            Ok(_) => {
                self.qdot.fill(0.0);
                CycleOutcome::ZeroVelocity(SolveError::EmptyStack)
            }
            Err(e) => {
                self.qdot.fill(0.0);
                CycleOutcome::ZeroVelocity(e)
            }
        };
        if let CycleOutcome::ZeroVelocity(e) = &outcome {
            self.failures += 1;
            self.last_error = Some(e.clone());
        }
        for a in &self.active {
            if let Some(id) = a.id {
                let norm = self.solver.error_norm(id).unwrap_or(f64::NAN);
                a.entry.feedback.report(norm, false);
            }
        }
        (&self.qdot, outcome)
    }

    /// Whether the active task of node `key` is a constraint (`None` if it has none).
    pub fn is_constraint(&self, key: TaskKey) -> Option<bool> {
        let a = self.active.iter().find(|a| a.entry.key == key)?;
        let task = self.solver.task(a.id?)?;
        Some(task.kind() == sot_core::TaskKind::Constraint)
    }

    /// The margin to its bound of the active constraint of node `key`, as of the last solve
    /// ([`sot_core::Task::margin`]); `None` for a motion task or a node without a task.
    pub fn margin(&self, key: TaskKey) -> Option<f64> {
        let a = self.active.iter().find(|a| a.entry.key == key)?;
        self.solver.task(a.id?)?.margin()
    }

    /// The active tree tasks: (key, label-free type name, priority, ‖e‖).
    pub fn active_tasks(&self) -> impl Iterator<Item = (TaskKey, &'static str, u32, f64)> + '_ {
        self.active.iter().map(|a| {
            (
                a.entry.key,
                a.entry.spec.type_name(),
                a.entry.priority,
                a.id.and_then(|id| self.solver.error_norm(id))
                    .unwrap_or(f64::NAN),
            )
        })
    }

    /// The joint velocities of the last cycle's command (zero before the first and after
    /// a failed solve).
    pub fn qdot(&self) -> &[f64] {
        &self.qdot
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.robot.dof()
    }

    /// The robot model.
    pub fn robot(&self) -> &dyn RobotModel {
        &*self.robot
    }

    /// The robot model, shared.
    pub fn robot_arc(&self) -> Arc<dyn RobotModel> {
        self.robot.clone()
    }

    /// The snapshot version applied last.
    pub fn version(&self) -> u64 {
        self.version
    }
}
