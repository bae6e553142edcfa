//! What the behaviour tree shares with the robot's devices beside its joints: the gripper and
//! the object tracker (a camera).
//!
//! The robot driver lives with the controller (on the control thread when threaded), so the
//! tree never calls it. Instead:
//! - the gripper nodes (`GripperOpen`, `GripperClose`, `GripperWidth`) post commands to a
//!   [`GripperLink`], and read the state the control side publishes there after each cycle;
//! - the control side copies the tracker's latest estimate into a [`TrackerLink`], and before
//!   each tick the runner writes it to the root blackboard: `<object>_position` (`x;y;z`),
//!   `<object>_orientation` (`w;x;y;z`), `<object>_stamp` and `<object>_age` (seconds), and
//!   `<object>_seen` (`true` once an estimate exists).
//!
//! Both links are atomics: neither side ever waits on the other, and the control side does not
//! allocate.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use bt_core::{
    Behavior, Ctx, Factory, LoadError, NodeKind, NodeManifest, NodeStatus, PortDecl, PortType,
    TickError, Tree, Value,
};
use sot_core::driver::{ObjectEstimate, RobotInterface};

use crate::diagnostics::fail;
use crate::nodes::BtClock;

const OPEN: u64 = 1;
const CLOSE: u64 = 2;

/// Gripper commands from the tree, gripper state from the robot.
#[derive(Debug, Default)]
pub struct GripperLink {
    seq: AtomicU64,
    kind: AtomicU64,
    force: AtomicU64,
    applied: AtomicU64,
    applied_kind: AtomicU64,
    width: AtomicU64,
    moving: AtomicBool,
    present: AtomicBool,
}

/// The gripper as the control side last saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperState {
    /// Whether the robot has a gripper.
    pub present: bool,
    /// The last command the gripper has received (its sequence number).
    pub applied: u64,
    /// Opening, m.
    pub width: f64,
    /// Whether the fingers are moving.
    pub moving: bool,
    /// Whether the last command the gripper took was a close.
    pub closing: bool,
}

impl GripperLink {
    fn post(&self, kind: u64, force: f64) -> u64 {
        self.force.store(force.to_bits(), Ordering::Relaxed);
        self.kind.store(kind, Ordering::Relaxed);
        self.seq.fetch_add(1, Ordering::Release) + 1
    }
    /// Asks the gripper to open; returns the command's sequence number.
    pub fn request_open(&self) -> u64 {
        self.post(OPEN, 0.0)
    }
    /// Asks the gripper to close with `force` N; returns the command's sequence number.
    pub fn request_close(&self, force: f64) -> u64 {
        self.post(CLOSE, force)
    }
    /// The state last published by the control side.
    pub fn state(&self) -> GripperState {
        GripperState {
            present: self.present.load(Ordering::Acquire),
            applied: self.applied.load(Ordering::Acquire),
            width: f64::from_bits(self.width.load(Ordering::Relaxed)),
            moving: self.moving.load(Ordering::Relaxed),
            closing: self.applied_kind.load(Ordering::Relaxed) == CLOSE,
        }
    }
    /// Control side: hands a new command to the robot's gripper, then publishes its state.
    pub fn sync(&self, robot: &mut dyn RobotInterface) {
        let Some(g) = robot.gripper() else {
            self.present.store(false, Ordering::Release);
            return;
        };
        let seq = self.seq.load(Ordering::Acquire);
        let applied = self.applied.load(Ordering::Relaxed);
        if seq != applied {
            let kind = self.kind.load(Ordering::Relaxed);
            match kind {
                OPEN => g.open(),
                CLOSE => g.close(f64::from_bits(self.force.load(Ordering::Relaxed))),
                _ => {}
            }
            self.applied_kind.store(kind, Ordering::Relaxed);
        }
        self.width.store(g.width().to_bits(), Ordering::Relaxed);
        self.moving.store(g.is_moving(), Ordering::Relaxed);
        self.applied.store(seq, Ordering::Release);
        self.present.store(true, Ordering::Release);
    }
}

/// A sequence lock over `N` numbers: one writer (the control side) never waits; a reader
/// retries while a write is under way, and gives up (None) after a few tries rather than spin.
#[derive(Debug)]
struct SeqLock<const N: usize> {
    version: AtomicU64,
    data: [AtomicU64; N],
}

impl<const N: usize> Default for SeqLock<N> {
    fn default() -> Self {
        Self {
            version: AtomicU64::new(0),
            data: std::array::from_fn(|_| AtomicU64::new(0)),
        }
    }
}

impl<const N: usize> SeqLock<N> {
    fn write(&self, vals: &[f64]) {
        let v = self.version.load(Ordering::Relaxed);
        // Odd while writing: a reader that sees it, or sees it change, reads again.
        self.version.store(v | 1, Ordering::Release);
        std::sync::atomic::fence(Ordering::Release);
        for (slot, x) in self.data.iter().zip(vals) {
            slot.store(x.to_bits(), Ordering::Relaxed);
        }
        self.version.store((v | 1) + 1, Ordering::Release);
    }
    fn read(&self) -> Option<[f64; N]> {
        for _ in 0..64 {
            let v0 = self.version.load(Ordering::Acquire);
            if v0 == 0 {
                return None;
            }
            if v0 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let x: [f64; N] =
                std::array::from_fn(|i| f64::from_bits(self.data[i].load(Ordering::Relaxed)));
            std::sync::atomic::fence(Ordering::Acquire);
            if self.version.load(Ordering::Relaxed) == v0 {
                return Some(x);
            }
        }
        None
    }
}

/// The latest estimate of a tracked object, written by the control side and read by the BT
/// side.
#[derive(Debug)]
pub struct TrackerLink {
    object: String,
    // stamp, position (3), orientation (4), whether a covariance follows, covariance (6).
    estimate: SeqLock<15>,
    // The blackboard entries, named once rather than on every tick.
    keys: [String; 6],
}

impl TrackerLink {
    /// A link for the object named `object`.
    pub fn new(object: &str) -> Self {
        Self {
            object: object.to_owned(),
            estimate: SeqLock::default(),
            keys: ["position", "orientation", "stamp", "age", "seen", "sigma"]
                .map(|k| format!("{object}_{k}")),
        }
    }
    /// The object's name.
    pub fn object(&self) -> &str {
        &self.object
    }
    /// Control side: publishes `e`.
    pub fn publish(&self, e: &ObjectEstimate) {
        let c = e.position_covariance.unwrap_or([0.0; 6]);
        self.estimate.write(&[
            e.stamp,
            e.position[0],
            e.position[1],
            e.position[2],
            e.orientation[0],
            e.orientation[1],
            e.orientation[2],
            e.orientation[3],
            if e.position_covariance.is_some() {
                1.0
            } else {
                0.0
            },
            c[0],
            c[1],
            c[2],
            c[3],
            c[4],
            c[5],
        ]);
    }
    /// BT side: the latest estimate, if any was published.
    pub fn latest(&self) -> Option<ObjectEstimate> {
        self.estimate.read().map(|x| ObjectEstimate {
            stamp: x[0],
            position: [x[1], x[2], x[3]],
            orientation: [x[4], x[5], x[6], x[7]],
            position_covariance: (x[8] != 0.0).then(|| [x[9], x[10], x[11], x[12], x[13], x[14]]),
        })
    }
}

/// The joint positions the control side measured last, for nodes that need the robot's
/// state (a frame's pose): up to 16 joints.
#[derive(Debug, Default)]
pub struct JointLink {
    // Slot 0 holds the joint count.
    q: SeqLock<17>,
}

impl JointLink {
    /// Control side: publishes `q` (joints beyond 16 are dropped).
    pub fn publish(&self, q: &[f64]) {
        let n = q.len().min(16);
        let mut vals = [0.0; 17];
        vals[0] = n as f64;
        vals[1..=n].copy_from_slice(&q[..n]);
        self.q.write(&vals[..=n]);
    }
    /// BT side: the last joint positions into `out` (cleared first); false if none yet.
    pub fn read(&self, out: &mut Vec<f64>) -> bool {
        let Some(x) = self.q.read() else {
            return false;
        };
        let n = (x[0] as usize).min(16);
        out.clear();
        out.extend_from_slice(&x[1..=n]);
        true
    }
}

/// The devices a tree can reach: the gripper link, the tracker link if the robot has a
/// tracker, and the measured joints.
#[derive(Debug, Default)]
pub struct Hardware {
    /// The gripper.
    pub gripper: GripperLink,
    /// The object tracker.
    pub tracker: Option<TrackerLink>,
    /// The measured joint positions.
    pub joints: JointLink,
}

impl Hardware {
    /// Links for what `robot` provides.
    pub fn for_robot(robot: &mut dyn RobotInterface) -> Arc<Self> {
        let tracker = robot.tracker().map(|t| TrackerLink::new(t.object()));
        let hw = Self {
            gripper: GripperLink::default(),
            tracker,
            joints: JointLink::default(),
        };
        // Whether there is a gripper is known before the first cycle.
        hw.gripper.sync(robot);
        Arc::new(hw)
    }
    /// Control side, after each cycle: gripper commands and state, the joints `q` the cycle
    /// read (the runner has them; reading the robot again would be work done twice), the
    /// tracker's estimate.
    pub fn sync(&self, robot: &mut dyn RobotInterface, q: &[f64], t: f64) {
        self.gripper.sync(robot);
        self.joints.publish(q);
        if let Some(link) = &self.tracker
            && let Some(tr) = robot.tracker()
        {
            tr.poll(t);
            if let Some(e) = tr.latest(t) {
                link.publish(&e);
            }
        }
    }
    /// BT side, before each tick: the tracker's estimate onto the root blackboard.
    pub fn publish(&self, tree: &Tree, t: f64) {
        let Some(link) = &self.tracker else {
            return;
        };
        let [position, orientation, stamp, age, seen, sigma] = &link.keys;
        let mut bbs = tree.blackboards();
        match link.latest() {
            Some(e) => {
                let p = e.position;
                let q = e.orientation;
                let _ = bbs.set(
                    0,
                    position,
                    Value::Str(format!("{};{};{}", p[0], p[1], p[2])),
                );
                let _ = bbs.set(
                    0,
                    orientation,
                    Value::Str(format!("{};{};{};{}", q[0], q[1], q[2], q[3])),
                );
                let _ = bbs.set(0, stamp, Value::Double(e.stamp));
                let _ = bbs.set(0, age, Value::Double(t - e.stamp));
                let _ = bbs.set(0, seen, Value::Str("true".into()));
                // The σ along the least certain direction, when the tracker gives a
                // covariance (a filtered tracker does): goals can widen their thresholds.
                if let Some(c) = &e.position_covariance {
                    let _ = bbs.set(
                        0,
                        sigma,
                        Value::Double(sot_core::perception::worst_sigma(c)),
                    );
                }
            }
            None => {
                let _ = bbs.set(0, seen, Value::Str("false".into()));
            }
        }
    }
}

struct GripperAction {
    hw: Arc<Hardware>,
    clock: Arc<BtClock>,
    close: bool,
    seq: u64,
    started: f64,
}

impl Behavior for GripperAction {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let g = &self.hw.gripper;
        let now = self.clock.now();
        if ctx.status() != NodeStatus::Running {
            if !g.state().present {
                return fail(ctx, "the robot has no gripper");
            }
            self.seq = if self.close {
                let force = ctx.get::<f64>("force")?.unwrap_or(20.0);
                if !(force.is_finite() && force > 0.0) {
                    return Err(
                        ctx.error(&format!("port [force]: {force} is not a positive force"))
                    );
                }
                g.request_close(force)
            } else {
                g.request_open()
            };
            self.started = now;
            return Ok(NodeStatus::Running);
        }
        let s = g.state();
        let timeout = ctx.get::<f64>("timeout")?.unwrap_or(5.0);
        if now - self.started > timeout {
            return fail(
                ctx,
                &format!(
                    "the gripper did not finish within {timeout} s (width {:.4} m)",
                    s.width
                ),
            );
        }
        // Wait until the gripper has taken this command and its fingers have stopped.
        if s.applied < self.seq || s.moving {
            return Ok(NodeStatus::Running);
        }
        if self.close {
            let min_width = ctx.get::<f64>("min_width")?.unwrap_or(0.005);
            // min_width 0 means "closing on nothing is fine" (the closed fingers' width is 0 to
            // within the solver's tolerance, either side).
            if min_width > 0.0 && s.width < min_width {
                return fail(
                    ctx,
                    &format!(
                        "closed on nothing: width {:.4} m < min_width {min_width} m",
                        s.width
                    ),
                );
            }
        }
        Ok(NodeStatus::Success)
    }
}

struct GripperWidth {
    hw: Arc<Hardware>,
}

impl Behavior for GripperWidth {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let s = self.hw.gripper.state();
        if !s.present {
            return fail(ctx, "the robot has no gripper");
        }
        ctx.output("width", Value::Double(s.width))?;
        Ok(NodeStatus::Success)
    }
}

/// Registers `GripperOpen`, `GripperClose` and `GripperWidth`.
///
/// - `GripperOpen` (`timeout`): RUNNING until the fingers stop, then SUCCESS; FAILURE on
///   timeout or with no gripper.
/// - `GripperClose` (`force`, N per finger, default 20; `min_width`, default 0.005 m;
///   `timeout`): RUNNING until the fingers stop; SUCCESS if they stopped on something at least
///   `min_width` wide, FAILURE if they closed on nothing (`min_width="0"`: no check).
/// - `GripperWidth` (output `width`, m): SUCCESS with the current opening.
pub fn register(
    factory: &mut Factory,
    hw: &Arc<Hardware>,
    clock: &Arc<BtClock>,
) -> Result<(), LoadError> {
    let timeout = PortDecl::input(
        "timeout",
        PortType::Double,
        Some("5"),
        "FAILURE after this many seconds",
    );
    for (id, close) in [("GripperOpen", false), ("GripperClose", true)] {
        let mut ports = vec![timeout.clone()];
        if close {
            ports.push(PortDecl::input(
                "force",
                PortType::Double,
                Some("20"),
                "grasp force per finger, N",
            ));
            ports.push(PortDecl::input(
                "min_width",
                PortType::Double,
                Some("0.005"),
                "FAILURE if the fingers close below this width (m): nothing was grasped",
            ));
        }
        let (hw, clock) = (hw.clone(), clock.clone());
        factory.register(NodeManifest {
            id: id.into(),
            kind: NodeKind::Action,
            ports,
            builder: Box::new(move |_| {
                Ok(Box::new(GripperAction {
                    hw: hw.clone(),
                    clock: clock.clone(),
                    close,
                    seq: 0,
                    started: 0.0,
                }))
            }),
        })?;
    }
    let hw = hw.clone();
    factory.register(NodeManifest {
        id: "GripperWidth".into(),
        kind: NodeKind::Action,
        ports: vec![PortDecl::output(
            "width",
            PortType::Double,
            "the opening, m",
        )],
        builder: Box::new(move |_| Ok(Box::new(GripperWidth { hw: hw.clone() }))),
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A reader racing a writer sees only whole writes: every element of what it reads comes
    /// from the same write.
    #[test]
    fn seqlock_reads_are_never_torn() {
        let lock = Arc::new(SeqLock::<8>::default());
        assert!(lock.read().is_none(), "nothing written yet");
        let w = lock.clone();
        let writer = std::thread::spawn(move || {
            for k in 1..=200_000u32 {
                w.write(&[f64::from(k); 8]);
            }
        });
        let (mut seen, mut last) = (0u32, 0.0);
        while !writer.is_finished() || seen == 0 {
            if let Some(x) = lock.read() {
                assert!(x.iter().all(|v| *v == x[0]), "torn read {x:?}");
                assert!(x[0] >= last, "went back in time: {} after {last}", x[0]);
                last = x[0];
                seen += 1;
            }
        }
        writer.join().unwrap();
        assert_eq!(lock.read().unwrap(), [200_000.0; 8]);
        assert!(seen > 0);
    }

    #[test]
    fn joint_link_round_trips_up_to_16_joints() {
        let l = JointLink::default();
        let mut out = Vec::new();
        assert!(!l.read(&mut out));
        l.publish(&[0.1, -0.2, 0.3]);
        assert!(l.read(&mut out));
        assert_eq!(out, [0.1, -0.2, 0.3]);
        let many: Vec<f64> = (0..20).map(f64::from).collect();
        l.publish(&many);
        assert!(l.read(&mut out));
        assert_eq!(out, many[..16]);
    }
}
