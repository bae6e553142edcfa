//! A robot driver that records what passes through it (`sotbt serve --mcap`): the robot's
//! side of a link, with no tree and no controller in the process.
//!
//! The control loop only copies a fixed-size sample into a preallocated buffer it
//! `try_lock`s (a sample is dropped and counted rather than waited for); a thread of the
//! recorder's own encodes and writes, so the loop neither allocates nor does I/O.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

use nalgebra::Isometry3;
use sot_core::driver::{Gripper, Health, ObjectEstimate, ObjectTracker, RobotInterface};

use super::{McapLog, McapSetup, StateSample};
use crate::runner::SampleQueue;

const DOF: usize = 16;

const QUEUE: usize = 4096;

/// How the recording ended, once it has: the file, or the first error writing it.
pub type Outcome = Arc<Mutex<Option<Result<std::path::PathBuf, String>>>>;

#[derive(Debug, Clone, Copy)]
struct Sample {
    t: f64,
    q: [f64; DOF],
    qdot: [f64; DOF],
    dof: usize,
    width: f64,
    truth: Option<Isometry3<f64>>,
    estimate: Option<ObjectEstimate>,
}

struct Shared {
    queue: SampleQueue<Sample>,
    done: AtomicBool,
}

/// Wraps a driver; every `every`-th command is recorded with the joint positions read
/// before it, the gripper's opening and, for the physics world, the cube's truth and the
/// camera's estimate. [`finish`](Self::finish) closes the file.
pub struct RecordingRobot {
    inner: Box<dyn RobotInterface>,
    outcome: Outcome,
    shared: Arc<Shared>,
    writer: Option<std::thread::JoinHandle<Result<std::path::PathBuf, String>>>,
    q: [f64; DOF],
    t: f64,
    cycle: u64,
    every: u64,
}

impl RecordingRobot {
    /// Starts recording `inner` to `path`.
    pub fn new(
        inner: Box<dyn RobotInterface>,
        path: &std::path::Path,
        setup: McapSetup,
        every: u64,
    ) -> Result<Self, String> {
        let mut log = McapLog::create(path, setup)?;
        let shared = Arc::new(Shared {
            queue: SampleQueue::new(QUEUE),
            done: AtomicBool::new(false),
        });
        let writer = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("mcap-writer".into())
                .spawn(move || {
                    let mut spare: Vec<Sample> = Vec::with_capacity(QUEUE);
                    loop {
                        let last = shared.done.load(Ordering::Acquire);
                        shared.queue.drain_into(&mut spare);
                        for s in &spare {
                            log.state(&StateSample {
                                t: s.t,
                                q: &s.q[..s.dof],
                                qdot: Some(&s.qdot[..s.dof]),
                                gripper_width: s.width.is_finite().then_some(s.width),
                                cube: s.truth,
                                estimate: s.estimate,
                            });
                            log.tasks(s.t, &[]);
                        }
                        if last {
                            break;
                        }
                        std::thread::sleep(std::time::Duration::from_millis(20));
                    }
                    log.finish()
                })
                .map_err(|e| format!("{}: {e}", path.display()))?
        };
        Ok(Self {
            inner,
            outcome: Arc::default(),
            shared,
            writer: Some(writer),
            q: [0.0; DOF],
            t: 0.0,
            cycle: 0,
            every: every.max(1),
        })
    }

    /// Where the result goes when the recording ends ([`finish`](Self::finish), or the
    /// drop): for an owner that holds the recorder as a `Box<dyn RobotInterface>`.
    pub fn outcome(&self) -> Outcome {
        self.outcome.clone()
    }

    /// Samples dropped because the writer was behind.
    pub fn dropped(&self) -> u64 {
        self.shared.queue.dropped()
    }

    /// Stops recording, closes the file and gives the driver back.
    pub fn finish(mut self) -> (Box<dyn RobotInterface>, Result<std::path::PathBuf, String>) {
        let r = self.stop();
        let inner = std::mem::replace(&mut self.inner, Box::new(Nothing));
        (inner, r)
    }

    fn stop(&mut self) -> Result<std::path::PathBuf, String> {
        self.shared.done.store(true, Ordering::Release);
        let r = match self.writer.take() {
            Some(h) => h
                .join()
                .unwrap_or_else(|_| Err("the MCAP writer thread panicked".into())),
            None => Err("already finished".into()),
        };
        *self.outcome.lock().unwrap_or_else(PoisonError::into_inner) = Some(r.clone());
        r
    }
}

impl Drop for RecordingRobot {
    fn drop(&mut self) {
        if self.writer.is_some() {
            let _ = self.stop();
        }
    }
}

/// What is left in a finished [`RecordingRobot`]: nothing to drive.
struct Nothing;

impl RobotInterface for Nothing {
    fn read_q(&mut self, _: &mut [f64]) {}
    fn command(&mut self, _: &[f64], _: f64) {}
}

impl RobotInterface for RecordingRobot {
    fn read_q(&mut self, q: &mut [f64]) {
        self.inner.read_q(q);
        let n = q.len().min(DOF);
        self.q[..n].copy_from_slice(&q[..n]);
    }
    fn command(&mut self, qdot: &[f64], dt: f64) {
        self.inner.command(qdot, dt);
        self.t += dt;
        self.cycle += 1;
        if !self.cycle.is_multiple_of(self.every) {
            return;
        }
        let dof = qdot.len().min(DOF);
        let mut s = Sample {
            t: self.t,
            q: self.q,
            qdot: [0.0; DOF],
            dof,
            width: f64::NAN,
            truth: None,
            estimate: None,
        };
        s.qdot[..dof].copy_from_slice(&qdot[..dof]);
        if let Some(g) = self.inner.gripper() {
            s.width = g.width();
        }
        let t = self.t;
        s.estimate = self.inner.tracker().and_then(|tr| tr.latest(t));
        s.truth = super::sim_world(&*self.inner).map(sot_sim::SimWorld::cube_pose);
        self.shared.queue.push(s);
    }
    fn gripper(&mut self) -> Option<&mut dyn Gripper> {
        self.inner.gripper()
    }
    fn tracker(&mut self) -> Option<&mut dyn ObjectTracker> {
        self.inner.tracker()
    }
    fn health(&self) -> Health {
        self.inner.health()
    }
    fn fault(&self) -> Option<String> {
        self.inner.fault()
    }
    fn as_any(&self) -> Option<&dyn std::any::Any> {
        self.inner.as_any()
    }
    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        self.inner.as_any_mut()
    }
}
