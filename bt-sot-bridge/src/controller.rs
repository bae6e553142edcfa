//! The controller side: applies the latest stack snapshot to a [`HierarchicalSolver`], solves,
//! reports ‖e‖ back, and keeps the robot safe.
//!
//! It never waits on the BT thread: it loads the snapshot wait-free and, if the BT stalls,
//! keeps solving the last stack it saw. A failed or non-finite solve commands zero velocity
//! and is counted. Cycles that apply a new snapshot build the new tasks (and allocate); the
//! others do not allocate.

use std::sync::Arc;

use sot_core::tasks::{JointPositionLimits, JointVelocityLimits};
use sot_core::{HierarchicalSolver, RobotModel, SolveError, TaskId};

use crate::spec::TaskSpec;
use crate::stack::{Feedback, SharedStack, TaskKey};

struct Active {
    key: TaskKey,
    id: Option<TaskId>,
    spec: TaskSpec,
    priority: u32,
    feedback: Arc<Feedback>,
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
            active: Vec::new(),
            version: 0,
            qdot: vec![0.0; n],
            failures: 0,
            last_error: None,
        }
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
            if snap.tasks.iter().any(|e| e.key == self.active[i].key) {
                i += 1;
            } else {
                if let Some(id) = self.active[i].id {
                    self.solver.remove_task(id);
                }
                self.active.swap_remove(i);
            }
        }
        // Add what is new, rebuild what changed.
        for e in &snap.tasks {
            let pos = self.active.iter().position(|a| a.key == e.key);
            if let Some(p) = pos
                && self.active[p].spec == e.spec
                && self.active[p].priority == e.priority
            {
                continue;
            }
            if let Some(p) = pos {
                if let Some(id) = self.active[p].id {
                    self.solver.remove_task(id);
                }
                self.active.swap_remove(p);
            }
            let id = match e.spec.build(&*self.robot, &e.label) {
                Ok(t) => Some(self.solver.add_task(e.priority, t)),
                Err(_) => {
                    e.feedback.report(f64::NAN, true);
                    None
                }
            };
            self.active.push(Active {
                key: e.key,
                id,
                spec: e.spec.clone(),
                priority: e.priority,
                feedback: e.feedback.clone(),
            });
        }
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
                a.feedback.report(norm, false);
            }
        }
        (&self.qdot, outcome)
    }

    /// The active tree tasks: (key, label-free type name, priority, ‖e‖).
    pub fn active_tasks(&self) -> impl Iterator<Item = (TaskKey, &'static str, u32, f64)> + '_ {
        self.active.iter().map(|a| {
            (
                a.key,
                a.spec.type_name(),
                a.priority,
                a.id.and_then(|id| self.solver.error_norm(id))
                    .unwrap_or(f64::NAN),
            )
        })
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.robot.dof()
    }

    /// The robot model.
    pub fn robot(&self) -> &dyn RobotModel {
        &*self.robot
    }

    /// The snapshot version applied last.
    pub fn version(&self) -> u64 {
        self.version
    }
}
