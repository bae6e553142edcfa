//! Nodes about a tracked object, from the estimate the runner writes to the blackboard
//! (`<object>_position`, `<object>_orientation`, `<object>_age`; see [`hardware`](crate::hardware)):
//!
//! - `ObjectGoal`: a goal relative to the object (above it, behind it), with the tool pointing
//!   down and the fingers square to the object's faces. Ticked again beside a Blocking goal in
//!   a reactive node, it moves that goal when the object moves.
//! - `ObjectInRegion`: is the object inside a box (on the platform, on the table)?
//! - `ObjectNearFrame`: is the object where it should be relative to a robot frame (in front of
//!   the hand while pushing, between the fingers)?
//! - `ObjectSeen`: RUNNING until the camera has a fresh estimate (at the start, after a loss);
//! - `GripperHolding`: were the fingers last told to close, and are they at a width that
//!   means they hold the object?
//! - `FramePoint`: a point (and a tool orientation) in a frame built from blackboard entries
//!   (an origin, a horizontal direction, a tilt): goals and constraints from the scene's
//!   geometry, which the runner writes to the blackboard, rather than literals.
//! - `FramePose`: where a robot frame is now (the hand, to back away from where a failed
//!   attempt left it).
//!
//! The offsets of `ObjectGoal`, `ObjectNearFrame` and the box of `ObjectInRegion` may be given
//! in a frame turned to a horizontal `direction` (x along it, z up), so that a tree works for
//! a ramp in any direction.
//!
//! Each fails when the estimate is missing or older than `max_age`, so a lost object fails the
//! branch that needs it and the tree's recovery takes over.

use std::sync::Arc;

use bt_core::api::FromValue;
use bt_core::{
    Behavior, Ctx, Factory, LoadError, NodeKind, NodeManifest, NodeStatus, PortDecl, PortType,
    TickError, Value,
};
use nalgebra::{Isometry3, Quaternion, UnitQuaternion, Vector3};
use sot_core::RobotModel;

use crate::diagnostics::fail;
use crate::hardware::Hardware;
use crate::nodes::BtClock;

/// The object's estimate as the blackboard holds it.
struct Seen {
    position: Vector3<f64>,
    orientation: UnitQuaternion<f64>,
    /// The estimate's σ along its least certain direction, when the tracker gives one.
    sigma: Option<f64>,
}

fn vec3(ctx: &Ctx<'_>, port: &str) -> Result<Vector3<f64>, TickError> {
    let v: Vec<f64> = ctx.get::<Vec<f64>>(port)?.unwrap_or_default();
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(ctx.error(&format!("port [{port}]: needs three finite numbers x;y;z")));
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// The estimate of the object named by the `object` port, if present and fresh.
/// Why [`seen`] found nothing, for a failure reason.
fn no_estimate(ctx: &Ctx<'_>) -> String {
    let object = ctx
        .get::<String>("object")
        .ok()
        .flatten()
        .unwrap_or_else(|| "cube".into());
    format!(
        "no fresh estimate of `{object}` (blackboard entries {object}_position, \
         {object}_orientation, {object}_age)"
    )
}

fn seen(ctx: &Ctx<'_>) -> Result<Option<Seen>, TickError> {
    let object = ctx
        .get::<String>("object")?
        .unwrap_or_else(|| "cube".into());
    let max_age = ctx.get::<f64>("max_age")?.unwrap_or(0.5);
    let (bbs, bb) = ctx.blackboard();
    let get = |k: &str| {
        bbs.get(bb, &format!("{object}_{k}"))
            .and_then(|e| e.value.clone())
    };
    let (Some(p), Some(q), Some(age)) = (get("position"), get("orientation"), get("age")) else {
        return Ok(None);
    };
    drop(bbs);
    let (Ok(p), Ok(q), Ok(age)) = (
        Vec::<f64>::from_value(&p),
        Vec::<f64>::from_value(&q),
        f64::from_value(&age),
    ) else {
        return Ok(None);
    };
    if p.len() != 3 || q.len() != 4 || age > max_age {
        return Ok(None);
    }
    let sigma = {
        let (bbs, bb) = ctx.blackboard();
        bbs.get(bb, &format!("{object}_sigma"))
            .and_then(|e| e.value.clone())
            .and_then(|v| f64::from_value(&v).ok())
            .filter(|v| v.is_finite())
    };
    Ok(Some(Seen {
        position: Vector3::new(p[0], p[1], p[2]),
        orientation: UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])),
        sigma,
    }))
}

/// The rotation whose x axis is the horizontal `direction` (its vertical part dropped) and
/// whose z axis is up; the identity for a zero direction.
fn heading(direction: &Vector3<f64>) -> UnitQuaternion<f64> {
    let h = Vector3::new(direction.x, direction.y, 0.0);
    if h.norm() < 1e-12 {
        return UnitQuaternion::identity();
    }
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), h.y.atan2(h.x))
}

/// The optional `direction` port's heading (world axes when it is not given).
fn direction_port(ctx: &Ctx<'_>) -> Result<UnitQuaternion<f64>, TickError> {
    match ctx.raw_port("direction") {
        None => Ok(UnitQuaternion::identity()),
        Some(_) => Ok(heading(&vec3(ctx, "direction")?)),
    }
}

fn direction_decl() -> PortDecl {
    PortDecl::input(
        "direction",
        PortType::String,
        None,
        "if given: the offsets are in a frame turned to this horizontal direction x;y;z \
         (x along it, z up), such as {ramp_direction}",
    )
}

fn xyz(v: &Vector3<f64>) -> String {
    format!("{};{};{}", v.x, v.y, v.z)
}

fn wxyz(q: &UnitQuaternion<f64>) -> String {
    let c = q.quaternion();
    format!("{};{};{};{}", c.w, c.i, c.j, c.k)
}

/// The object's yaw about world z, folded to (−45°, 45°]: a cube looks the same every 90°.
fn square_yaw(q: &UnitQuaternion<f64>) -> f64 {
    // The object's x axis projected on the table.
    let x = q * Vector3::x();
    let quarter = std::f64::consts::FRAC_PI_2;
    let yaw = x.y.atan2(x.x);
    yaw - quarter * (yaw / quarter).round()
}

/// Of the four tool yaws square to an object of folded yaw `yaw` (`yaw` + k·90°), the one
/// nearest `reference` (rad).
fn nearest_square_yaw(yaw: f64, reference: f64) -> f64 {
    let quarter = std::f64::consts::FRAC_PI_2;
    let d = yaw - reference;
    reference + (d - quarter * (d / quarter).round())
}

/// The goal's height for an object estimated at height `z` that may rest on a surface holding
/// its centre at `rest`: `rest` while the estimate is below it or at most `tol` above it, the
/// estimate otherwise (the object is on something higher), plus `offset`.
fn goal_height(z: f64, rest: f64, tol: f64, offset: f64) -> f64 {
    // Below the surface is never true (the surface holds the object up), however far the
    // camera's depth error puts it: a goal there would drive the fingers into it.
    if z - rest <= tol {
        rest + offset
    } else {
        z + offset
    }
}

/// A `w;x;y;z` port as a unit quaternion.
fn quat_port(ctx: &Ctx<'_>, port: &str) -> Result<UnitQuaternion<f64>, TickError> {
    let v: Vec<f64> = ctx
        .get::<Vec<f64>>(port)?
        .ok_or_else(|| ctx.error(&format!("port [{port}]: missing")))?;
    let q = Quaternion::new(
        v.first().copied().unwrap_or(f64::NAN),
        v.get(1).copied().unwrap_or(f64::NAN),
        v.get(2).copied().unwrap_or(f64::NAN),
        v.get(3).copied().unwrap_or(f64::NAN),
    );
    if v.len() != 4 || !(q.norm() > 1e-9 && q.norm().is_finite()) {
        return Err(ctx.error(&format!(
            "port [{port}]: needs a quaternion w;x;y;z of four finite numbers, not all zero"
        )));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// Holds back a jump of the estimate until it persists: a marker tracker's occasional outlier
/// (a frame off by centimetres) must not yank a goal, while a cube that was really moved is
/// followed once the new place has been seen for `patience` seconds.
#[derive(Default)]
struct JumpFilter {
    last: Option<(Vector3<f64>, UnitQuaternion<f64>)>,
    jump_since: Option<f64>,
    last_tick: f64,
}

impl JumpFilter {
    #[cfg(test)]
    fn accept(
        &mut self,
        s: &Seen,
        now: f64,
        max_jump: f64,
        patience: f64,
    ) -> (Vector3<f64>, UnitQuaternion<f64>) {
        self.accept_with(s, now, max_jump, patience, 0.0)
    }

    /// [`accept`](Self::accept), holding the last estimate while a new one is within
    /// `deadband` of it (and turned less than 0.05 rad): a goal then settles although the
    /// estimate wanders by its noise, and still follows any move larger than the deadband.
    fn accept_with(
        &mut self,
        s: &Seen,
        now: f64,
        max_jump: f64,
        patience: f64,
        deadband: f64,
    ) -> (Vector3<f64>, UnitQuaternion<f64>) {
        if deadband > 0.0
            && now - self.last_tick <= 0.5
            && let Some((p, q)) = self.last
            && (s.position - p).norm() <= deadband
            && q.angle_to(&s.orientation) < 0.05
        {
            self.last_tick = now;
            self.jump_since = None;
            return (p, q);
        }
        if now - self.last_tick > 0.5 {
            // Not ticked for a while: a new approach starts from what is seen now.
            self.last = None;
        }
        self.last_tick = now;
        match self.last {
            Some((p, _)) if (s.position - p).norm() > max_jump => {
                let since = *self.jump_since.get_or_insert(now);
                if now - since >= patience {
                    self.last = Some((s.position, s.orientation));
                    self.jump_since = None;
                }
            }
            _ => {
                self.last = Some((s.position, s.orientation));
                self.jump_since = None;
            }
        }
        self.last.unwrap_or((s.position, s.orientation))
    }
}

struct ObjectGoal {
    clock: Arc<BtClock>,
    filter: JumpFilter,
}

impl Behavior for ObjectGoal {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let offset = vec3(ctx, "offset")?;
        let yaw_offset = ctx.get::<f64>("yaw")?.unwrap_or(0.0);
        let max_jump = ctx.get::<f64>("max_jump")?.unwrap_or(0.02);
        let patience = ctx.get::<f64>("patience")?.unwrap_or(0.2);
        let Some(mut s) = seen(ctx)? else {
            return fail(ctx, &no_estimate(ctx));
        };
        let deadband = ctx.get::<f64>("deadband")?.unwrap_or(0.0);
        (s.position, s.orientation) =
            self.filter
                .accept_with(&s, self.clock.now(), max_jump, patience, deadband.max(0.0));
        let mut yaw = square_yaw(&s.orientation);
        // A grasp square to the cube is four grasps; the one nearest the orientation the hand
        // must reach next (the place) needs the least turn of the wrist on the way, which near
        // the base or far to the side is more than the wrist has.
        if ctx.raw_port("near_orientation").is_some() {
            let x = quat_port(ctx, "near_orientation")? * Vector3::x();
            yaw = nearest_square_yaw(yaw, x.y.atan2(x.x));
        }
        let yaw = yaw + yaw_offset;
        // Tool z straight down, its x along the object's x (folded): the fingers (tool y)
        // close on two opposite faces.
        let tool = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let mut p = s.position + direction_port(ctx)? * offset;
        // An object resting on a known surface is at a known height: the camera's depth
        // error (its largest) then does not reach the goal.
        // Only while the estimate agrees that it rests there: a cube left on a ramp is taken
        // at the height the camera sees.
        if ctx.raw_port("height").is_some()
            && let Some(hz) = ctx.get::<f64>("height")?
        {
            if !hz.is_finite() {
                return Err(ctx.error(&format!("port [height]: {hz} is not finite")));
            }
            let tol = ctx.get::<f64>("height_tolerance")?.unwrap_or(0.015);
            p.z = goal_height(s.position.z, hz, tol, offset.z);
        }
        // Either output may be left unconnected.
        if ctx.raw_port("position").is_some() {
            ctx.output("position", Value::Str(format!("{};{};{}", p.x, p.y, p.z)))?;
        }
        if ctx.raw_port("orientation").is_some() {
            ctx.output("orientation", Value::Str(wxyz(&tool)))?;
        }
        if ctx.raw_port("threshold").is_some() {
            // A goal's threshold widened by the estimate's uncertainty: a Blocking goal that
            // follows a noisy estimate settles within what the estimate can tell.
            let base = ctx.get::<f64>("base_threshold")?.unwrap_or(0.004);
            let k = ctx.get::<f64>("sigma_gain")?.unwrap_or(0.0);
            let cap = ctx.get::<f64>("max_threshold")?.unwrap_or(f64::INFINITY);
            let thr = (base + k * s.sigma.unwrap_or(0.0)).min(cap);
            ctx.output("threshold", Value::Double(thr))?;
        }
        Ok(NodeStatus::Success)
    }
}

/// `FramePoint`: `origin` + R·(along, across, up), R the frame whose x is the horizontal
/// `direction` tilted up by `tilt` about its y axis (z its normal). Outputs the point, the
/// frame's x and z axes, the offset of the plane through the point normal to z (`z·p`, for a
/// `Plane` task), and R·`orientation`.
#[derive(Default)]
struct FramePoint;

impl Behavior for FramePoint {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let origin = vec3(ctx, "origin")?;
        let dir = vec3(ctx, "direction")?;
        let tilt = ctx.get::<f64>("tilt")?.unwrap_or(0.0);
        let along = ctx.get::<f64>("along")?.unwrap_or(0.0);
        let mut across = ctx.get::<f64>("across")?.unwrap_or(0.0);
        let up = ctx.get::<f64>("up")?.unwrap_or(0.0);
        if ![tilt, along, across, up].iter().all(|v| v.is_finite()) {
            return Err(ctx.error("ports [tilt], [along], [across], [up] must be finite"));
        }
        let r = heading(&dir) * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -tilt);
        if ctx.raw_port("across_of").is_some() {
            // The lateral place of a given point: a line through the frame, moved sideways
            // to pass where that point is.
            let q = vec3(ctx, "across_of")?;
            across = (r.inverse() * (q - origin)).y;
        }
        let mut p = origin + r * Vector3::new(along, across, up);
        if ctx.raw_port("height").is_some()
            && let Some(hz) = ctx.get::<f64>("height")?
        {
            if !hz.is_finite() {
                return Err(ctx.error(&format!("port [height]: {hz} is not finite")));
            }
            p.z = hz;
        }
        let (x, z) = (r * Vector3::x(), r * Vector3::z());
        if ctx.raw_port("position").is_some() {
            ctx.output("position", Value::Str(xyz(&p)))?;
        }
        if ctx.raw_port("z").is_some() {
            ctx.output("z", Value::Double(p.z))?;
        }
        if ctx.raw_port("x_axis").is_some() {
            ctx.output("x_axis", Value::Str(xyz(&x)))?;
        }
        if ctx.raw_port("z_axis").is_some() {
            ctx.output("z_axis", Value::Str(xyz(&z)))?;
        }
        if ctx.raw_port("plane_offset").is_some() {
            ctx.output("plane_offset", Value::Double(z.dot(&p)))?;
        }
        if ctx.raw_port("pose_orientation").is_some() {
            let v: Vec<f64> = ctx
                .get::<Vec<f64>>("orientation")?
                .unwrap_or_else(|| vec![1.0, 0.0, 0.0, 0.0]);
            if v.len() != 4 || v.iter().any(|x| !x.is_finite()) {
                return Err(ctx.error("port [orientation]: needs four finite numbers w;x;y;z"));
            }
            let local = UnitQuaternion::from_quaternion(Quaternion::new(v[0], v[1], v[2], v[3]));
            ctx.output("pose_orientation", Value::Str(wxyz(&(r * local))))?;
        }
        Ok(NodeStatus::Success)
    }
}

/// A condition that tolerates being false for a while: false only once it has been false
/// without a break for `patience` seconds. One bad frame, or a burst of them, must not end a
/// motion that a guard watches.
#[derive(Debug, Clone, Copy)]
struct Patience {
    false_since: Option<f64>,
    last_tick: f64,
}

impl Default for Patience {
    fn default() -> Self {
        Self {
            false_since: None,
            last_tick: f64::NEG_INFINITY,
        }
    }
}

impl Patience {
    /// The verdict at `now` of a condition that is `ok` now.
    fn verdict(&mut self, now: f64, ok: bool, patience: f64) -> bool {
        // A condition not ticked for a while starts afresh: its last false is another story.
        if now - self.last_tick > 0.5 {
            self.false_since = None;
        }
        self.last_tick = now;
        if ok {
            self.false_since = None;
            return true;
        }
        let since = *self.false_since.get_or_insert(now);
        now - since < patience
    }
}

struct ObjectInRegion {
    clock: Arc<BtClock>,
    patience: Patience,
}

impl Behavior for ObjectInRegion {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let (lo, hi) = (vec3(ctx, "min")?, vec3(ctx, "max")?);
        let patience = ctx.get::<f64>("patience")?.unwrap_or(0.0);
        let now = self.clock.now();
        let Some(s) = seen(ctx)? else {
            return Ok(NodeStatus::Failure);
        };
        let origin = match ctx.raw_port("origin") {
            Some(_) => vec3(ctx, "origin")?,
            None => Vector3::zeros(),
        };
        let p = direction_port(ctx)?.inverse() * (s.position - origin);
        let inside = (0..3).all(|i| p[i] >= lo[i] && p[i] <= hi[i]);
        Ok(if self.patience.verdict(now, inside, patience) {
            NodeStatus::Success
        } else {
            NodeStatus::Failure
        })
    }
}

struct ObjectNearFrame {
    robot: Arc<dyn RobotModel>,
    hw: Arc<Hardware>,
    clock: Arc<BtClock>,
    q: Vec<f64>,
    patience: Patience,
}

impl Behavior for ObjectNearFrame {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        // FAILURE only once the object has been away for `patience` seconds: one outlier frame
        // must not end a push.
        let patience = ctx.get::<f64>("patience")?.unwrap_or(0.2);
        let now = self.clock.now();
        let near = self.near(ctx)?;
        if self.patience.verdict(now, near, patience) {
            return Ok(NodeStatus::Success);
        }
        let frame = ctx.get::<String>("frame")?.unwrap_or_else(|| "tcp".into());
        fail(
            ctx,
            &format!("the object has been away from frame `{frame}` for {patience} s"),
        )
    }
}

impl ObjectNearFrame {
    fn near(&mut self, ctx: &mut Ctx<'_>) -> Result<bool, TickError> {
        let frame = ctx.get::<String>("frame")?.unwrap_or_else(|| "tcp".into());
        let offset = vec3(ctx, "offset")?;
        let tol = ctx.get::<f64>("tolerance")?.unwrap_or(0.02);
        let Some(id) = self.robot.frame_id(&frame) else {
            return Err(ctx.error(&format!("port [frame]: the robot has no frame `{frame}`")));
        };
        let Some(s) = seen(ctx)? else {
            return Ok(false);
        };
        if !self.hw.joints.read(&mut self.q) || self.q.len() != self.robot.dof() {
            return Ok(false);
        }
        let mut pose = Isometry3::identity();
        if self
            .robot
            .frame_kinematics(&self.q, id, &mut pose, None)
            .is_err()
        {
            return Ok(false);
        }
        let d = (s.position - (pose.translation.vector + direction_port(ctx)? * offset)).norm();
        Ok(d <= tol)
    }
}

/// `FramePose`: the current pose of a robot frame, from the joints the robot last reported.
/// RUNNING until a joint state has arrived (the first tick may come before the robot's first
/// report), FAILURE after `timeout` seconds without one.
struct FramePose {
    robot: Arc<dyn RobotModel>,
    hw: Arc<Hardware>,
    clock: Arc<BtClock>,
    q: Vec<f64>,
    started: f64,
}

impl Behavior for FramePose {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let frame = ctx.get::<String>("frame")?.unwrap_or_else(|| "tcp".into());
        let Some(id) = self.robot.frame_id(&frame) else {
            return Err(ctx.error(&format!("port [frame]: the robot has no frame `{frame}`")));
        };
        let now = self.clock.now();
        if ctx.status() != NodeStatus::Running {
            self.started = now;
        }
        if !self.hw.joints.read(&mut self.q) || self.q.len() != self.robot.dof() {
            let timeout = ctx.get::<f64>("timeout")?.unwrap_or(1.0);
            if now - self.started > timeout {
                return fail(
                    ctx,
                    &format!("no joint state from the robot for {timeout} s"),
                );
            }
            return Ok(NodeStatus::Running);
        }
        let mut pose = Isometry3::identity();
        if let Err(e) = self.robot.frame_kinematics(&self.q, id, &mut pose, None) {
            return fail(ctx, &format!("frame `{frame}`: {e}"));
        }
        if ctx.raw_port("position").is_some() {
            ctx.output("position", Value::Str(xyz(&pose.translation.vector)))?;
        }
        if ctx.raw_port("orientation").is_some() {
            ctx.output("orientation", Value::Str(wxyz(&pose.rotation)))?;
        }
        if ctx.raw_port("z").is_some() {
            ctx.output("z", Value::Double(pose.translation.vector.z))?;
        }
        Ok(NodeStatus::Success)
    }
}

/// `ObjectSeen`: RUNNING until a fresh estimate of the object exists, then SUCCESS; FAILURE
/// after `timeout` seconds. Waits for the camera at the start, or after the object was lost.
struct ObjectSeen {
    clock: Arc<BtClock>,
    started: f64,
}

impl Behavior for ObjectSeen {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let now = self.clock.now();
        if ctx.status() != NodeStatus::Running {
            self.started = now;
        }
        if seen(ctx)?.is_some() {
            return Ok(NodeStatus::Success);
        }
        let timeout = ctx.get::<f64>("timeout")?.unwrap_or(5.0);
        if now - self.started > timeout {
            let why = format!("{} for {timeout} s", no_estimate(ctx));
            return fail(ctx, &why);
        }
        Ok(NodeStatus::Running)
    }
}

struct GripperHolding {
    hw: Arc<Hardware>,
}

impl Behavior for GripperHolding {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let lo = ctx.get::<f64>("min_width")?.unwrap_or(0.005);
        let hi = ctx.get::<f64>("max_width")?.unwrap_or(f64::INFINITY);
        let g = self.hw.gripper.state();
        // Not "stopped": a held cube jitters the fingers by micrometres as the arm moves.
        let holding = g.present && g.closing && g.width >= lo && g.width <= hi;
        Ok(if holding {
            NodeStatus::Success
        } else {
            NodeStatus::Failure
        })
    }
}

fn object_ports() -> Vec<PortDecl> {
    vec![
        PortDecl::input(
            "object",
            PortType::String,
            Some("cube"),
            "the tracked object (the prefix of its blackboard entries)",
        ),
        PortDecl::input(
            "max_age",
            PortType::Double,
            Some("0.5"),
            "FAILURE if the estimate is older than this (s)",
        ),
    ]
}

/// Registers `ObjectGoal`, `ObjectInRegion`, `ObjectNearFrame`, `ObjectSeen`, `FramePoint`,
/// `FramePose` and `GripperHolding`.
pub fn register(
    factory: &mut Factory,
    robot: &Arc<dyn RobotModel>,
    hw: &Arc<Hardware>,
    clock: &Arc<BtClock>,
) -> Result<(), LoadError> {
    let mut ports = object_ports();
    ports.extend([
        PortDecl::input(
            "offset",
            PortType::String,
            Some("0;0;0"),
            "goal = object position + offset (world frame, m)",
        ),
        PortDecl::input(
            "yaw",
            PortType::Double,
            Some("0"),
            "extra turn of the tool about the vertical (rad)",
        ),
        PortDecl::input(
            "near_orientation",
            PortType::String,
            None,
            "if given (w;x;y;z): of the four tool orientations square to the object, the one \
             nearest this (the place's, so that the wrist need not turn while carrying)",
        ),
        PortDecl::input(
            "max_jump",
            PortType::Double,
            Some("0.02"),
            "an estimate this far (m) from the last one is taken only once it persists",
        ),
        PortDecl::input(
            "patience",
            PortType::Double,
            Some("0.2"),
            "how long (s) a jump must persist to be taken",
        ),
        direction_decl(),
        PortDecl::input(
            "deadband",
            PortType::Double,
            Some("0"),
            "the goal stays put while the estimate is within this distance (m) of the one it \
             was built from: it settles despite the camera's noise, and follows larger moves",
        ),
        PortDecl::input(
            "height",
            PortType::Double,
            None,
            "if given: the object's centre is at this height (it rests on a known surface), \
             not the estimate's, while the estimate is below it or within height_tolerance \
             above it",
        ),
        PortDecl::input(
            "height_tolerance",
            PortType::Double,
            Some("0.015"),
            "how far (m) above `height` the estimate may be for `height` to be used",
        ),
        PortDecl::output("position", PortType::String, "the goal position x;y;z"),
        PortDecl::output(
            "orientation",
            PortType::String,
            "the tool pointing down, square to the object: w;x;y;z",
        ),
        PortDecl::input(
            "base_threshold",
            PortType::Double,
            Some("0.004"),
            "the goal's threshold with a certain estimate (m)",
        ),
        PortDecl::input(
            "sigma_gain",
            PortType::Double,
            Some("0"),
            "the threshold grows by this many σ of the estimate (<object>_sigma)",
        ),
        PortDecl::input(
            "max_threshold",
            PortType::Double,
            Some("1"),
            "the threshold's cap (m)",
        ),
        PortDecl::output(
            "threshold",
            PortType::Double,
            "base_threshold + sigma_gain·σ, at most max_threshold: for the Blocking goal",
        ),
    ]);
    let c = clock.clone();
    factory.register(NodeManifest {
        id: "ObjectGoal".into(),
        kind: NodeKind::Action,
        ports,
        builder: Box::new(move |_| {
            Ok(Box::new(ObjectGoal {
                clock: c.clone(),
                filter: JumpFilter::default(),
            }))
        }),
    })?;
    let mut ports = object_ports();
    ports.extend([
        PortDecl::input("min", PortType::String, None, "lower corner x;y;z (m)"),
        PortDecl::input("max", PortType::String, None, "upper corner x;y;z (m)"),
        PortDecl::input(
            "origin",
            PortType::String,
            None,
            "if given: the box is relative to this point x;y;z",
        ),
        PortDecl::input(
            "patience",
            PortType::Double,
            Some("0"),
            "FAILURE only once the estimate has been outside this long (s); SUCCESS until then",
        ),
        direction_decl(),
    ]);
    let c = clock.clone();
    factory.register(NodeManifest {
        id: "ObjectInRegion".into(),
        kind: NodeKind::Condition,
        ports,
        builder: Box::new(move |_| {
            Ok(Box::new(ObjectInRegion {
                clock: c.clone(),
                patience: Patience::default(),
            }))
        }),
    })?;
    let mut ports = object_ports();
    ports.extend([
        PortDecl::input("frame", PortType::String, Some("tcp"), "the robot frame"),
        PortDecl::input(
            "offset",
            PortType::String,
            Some("0;0;0"),
            "where the object should be: the frame's origin + offset (world frame, m)",
        ),
        PortDecl::input(
            "tolerance",
            PortType::Double,
            Some("0.02"),
            "SUCCESS within this distance (m)",
        ),
        PortDecl::input(
            "patience",
            PortType::Double,
            Some("0.2"),
            "FAILURE only once the object has been away this long (s)",
        ),
        direction_decl(),
    ]);
    let (robot2, hw2, c) = (robot.clone(), hw.clone(), clock.clone());
    factory.register(NodeManifest {
        id: "ObjectNearFrame".into(),
        kind: NodeKind::Condition,
        ports,
        builder: Box::new(move |_| {
            Ok(Box::new(ObjectNearFrame {
                robot: robot2.clone(),
                hw: hw2.clone(),
                clock: c.clone(),
                q: Vec::with_capacity(16),
                patience: Patience::default(),
            }))
        }),
    })?;
    let mut ports = object_ports();
    ports.push(PortDecl::input(
        "timeout",
        PortType::Double,
        Some("5"),
        "FAILURE if the object is not seen within this many seconds",
    ));
    let c = clock.clone();
    factory.register(NodeManifest {
        id: "ObjectSeen".into(),
        kind: NodeKind::Action,
        ports,
        builder: Box::new(move |_| {
            Ok(Box::new(ObjectSeen {
                clock: c.clone(),
                started: 0.0,
            }))
        }),
    })?;
    let num = |name: &'static str, what: &'static str| {
        PortDecl::input(name, PortType::Double, Some("0"), what)
    };
    factory.register(NodeManifest::simple::<FramePoint>(
        "FramePoint",
        NodeKind::Action,
        vec![
            PortDecl::input(
                "origin",
                PortType::String,
                None,
                "the frame's origin x;y;z (m)",
            ),
            PortDecl::input(
                "direction",
                PortType::String,
                Some("1;0;0"),
                "the frame's heading: a horizontal direction x;y;z",
            ),
            num(
                "tilt",
                "the frame's x tilted up by this (rad), about its y axis",
            ),
            num("along", "offset along the frame's x (m)"),
            num("across", "offset along the frame's y (m)"),
            num("up", "offset along the frame's z (m)"),
            PortDecl::input(
                "across_of",
                PortType::String,
                None,
                "if given: `across` is this point's (x;y;z) offset along the frame's y",
            ),
            PortDecl::input(
                "height",
                PortType::Double,
                None,
                "if given: the point's height (world z, m), whatever the offsets",
            ),
            PortDecl::input(
                "orientation",
                PortType::String,
                Some("1;0;0;0"),
                "an orientation in the frame w;x;y;z",
            ),
            PortDecl::output("position", PortType::String, "the point x;y;z"),
            PortDecl::output("z", PortType::Double, "the point's height: world z (m)"),
            PortDecl::output("x_axis", PortType::String, "the frame's x axis"),
            PortDecl::output(
                "z_axis",
                PortType::String,
                "the frame's z axis (a plane's normal)",
            ),
            PortDecl::output(
                "plane_offset",
                PortType::Double,
                "z·point: the offset of the plane through the point normal to z",
            ),
            PortDecl::output(
                "pose_orientation",
                PortType::String,
                "the orientation in the world w;x;y;z",
            ),
        ],
    ))?;
    let (robot, hw2, c) = (robot.clone(), hw.clone(), clock.clone());
    factory.register(NodeManifest {
        id: "FramePose".into(),
        kind: NodeKind::Action,
        ports: vec![
            PortDecl::input("frame", PortType::String, Some("tcp"), "the robot frame"),
            PortDecl::input(
                "timeout",
                PortType::Double,
                Some("1"),
                "FAILURE if the robot reports no joint state within this many seconds",
            ),
            PortDecl::output("position", PortType::String, "its position x;y;z (m)"),
            PortDecl::output("orientation", PortType::String, "its orientation w;x;y;z"),
            PortDecl::output("z", PortType::Double, "its height: world z (m)"),
        ],
        builder: Box::new(move |_| {
            Ok(Box::new(FramePose {
                robot: robot.clone(),
                hw: hw2.clone(),
                clock: c.clone(),
                q: Vec::with_capacity(16),
                started: 0.0,
            }))
        }),
    })?;
    let hw = hw.clone();
    factory.register(NodeManifest {
        id: "GripperHolding".into(),
        kind: NodeKind::Condition,
        ports: vec![
            PortDecl::input(
                "min_width",
                PortType::Double,
                Some("0.005"),
                "holding if the stopped fingers are at least this far apart (m)",
            ),
            PortDecl::input(
                "max_width",
                PortType::Double,
                Some("1"),
                "... and at most this far (m)",
            ),
        ],
        builder: Box::new(move |_| Ok(Box::new(GripperHolding { hw: hw.clone() }))),
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use proptest::prelude::*;

    fn seen_at(p: [f64; 3]) -> Seen {
        Seen {
            position: Vector3::from(p),
            orientation: UnitQuaternion::identity(),
            sigma: None,
        }
    }

    proptest! {
        /// Of the four square grasps, the one nearest a reference: it differs from the
        /// object's yaw by whole quarter turns (still square) and lies within 45° of the
        /// reference (no other square yaw is nearer).
        #[test]
        fn nearest_square_yaw_is_square_and_nearest(yaw in -10.0f64..10.0, reference in -4.0f64..4.0) {
            let quarter = std::f64::consts::FRAC_PI_2;
            let n = nearest_square_yaw(yaw, reference);
            let k = (n - yaw) / quarter;
            prop_assert!((k - k.round()).abs() < 1e-9, "{} vs {}", n, yaw);
            prop_assert!((n - reference).abs() <= quarter / 2.0 + 1e-9, "{} vs {}", n, reference);
        }

        /// A goal for an object on a known surface is never below the surface (whatever
        /// the depth error), snaps to it within the tolerance above, and follows an estimate
        /// higher than that.
        #[test]
        fn goal_height_never_goes_below_the_surface(
            z in -0.2f64..0.3, rest in 0.0f64..0.1, tol in 0.0f64..0.03, offset in 0.0f64..0.2,
        ) {
            let g = goal_height(z, rest, tol, offset);
            prop_assert!(g >= rest + offset - 1e-12);
            if z <= rest + tol {
                prop_assert_eq!(g, rest + offset);
            } else {
                prop_assert_eq!(g, z + offset);
            }
        }

        /// A patient condition is false exactly when it has been false without a break for
        /// at least `patience` (ticks 10 ms apart): a shorter run of bad ticks never shows.
        #[test]
        fn patience_fails_only_after_an_unbroken_false_run(
            oks in prop::collection::vec(prop::bool::weighted(0.6), 1..200),
            patience in 0.0f64..0.5,
        ) {
            let mut p = Patience::default();
            let mut run_start: Option<f64> = None;
            for (i, &ok) in oks.iter().enumerate() {
                let now = i as f64 * 0.01;
                run_start = if ok { None } else { Some(run_start.unwrap_or(now)) };
                let expected = run_start.is_none_or(|s| now - s < patience);
                prop_assert_eq!(p.verdict(now, ok, patience), expected, "tick {}", i);
            }
        }

        /// A cube looks the same every quarter turn: the folded yaw is in (−45°, 45°] and
        /// differs from the true yaw by a whole number of quarter turns.
        #[test]
        fn square_yaw_folds_by_quarter_turns(yaw in -10.0f64..10.0) {
            let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            let f = square_yaw(&q);
            let quarter = std::f64::consts::FRAC_PI_2;
            prop_assert!(f > -quarter / 2.0 - 1e-9 && f <= quarter / 2.0 + 1e-9, "{}", f);
            let k = (yaw - f) / quarter;
            prop_assert!((k - k.round()).abs() < 1e-9, "{} vs {}", yaw, f);
        }

        /// The jump filter takes every estimate within `max_jump` of the last one at once, and
        /// a larger jump exactly when it has persisted `patience` seconds: a single outlier
        /// never moves the goal.
        #[test]
        fn jump_filter_holds_outliers_and_follows_real_moves(
            small in prop::collection::vec(-0.009f64..0.009, 3),
            jump in 0.03f64..0.2,
            patience in 0.05f64..0.5,
        ) {
            let mut f = JumpFilter::default();
            let base = [0.4, -0.2, 0.02];
            let (p, _) = f.accept(&seen_at(base), 0.0, 0.02, patience);
            prop_assert_eq!(p, Vector3::from(base));
            let near = [base[0] + small[0], base[1] + small[1], base[2] + small[2]];
            let (p, _) = f.accept(&seen_at(near), 0.01, 0.02, patience);
            prop_assert_eq!(p, Vector3::from(near));
            // One outlier frame: held back, and the next good frame is taken.
            let far = [near[0] + jump, near[1], near[2]];
            let (p, _) = f.accept(&seen_at(far), 0.02, 0.02, patience);
            prop_assert_eq!(p, Vector3::from(near));
            let (p, _) = f.accept(&seen_at(near), 0.03, 0.02, patience);
            prop_assert_eq!(p, Vector3::from(near));
            // A real move: taken once it has been seen for `patience`.
            let mut t = 0.04;
            let start = t;
            loop {
                let (p, _) = f.accept(&seen_at(far), t, 0.02, patience);
                if t - start >= patience {
                    prop_assert_eq!(p, Vector3::from(far));
                    break;
                }
                prop_assert_eq!(p, Vector3::from(near));
                t += 0.01;
            }
        }
    }
}
