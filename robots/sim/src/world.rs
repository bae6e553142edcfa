//! The physics world: the Panda as a reduced-coordinate multibody built from its URDF, the
//! Franka Hand, the table, the ramp and the cube, stepped by rapier3d-f64.

use std::collections::HashMap;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rapier3d_f64::glamx::{DMat3, DQuat, DVec3};
use rapier3d_f64::math::Pose;
use rapier3d_f64::parry::mass_properties::MassProperties;
use rapier3d_f64::prelude::{
    CoefficientCombineRule, ColliderBuilder, ColliderHandle, GenericJointBuilder, Group,
    InteractionGroups, InteractionTestMode, JointAxesMask, JointAxis, MotorModel,
    MultibodyDofCoupling, MultibodyJointHandle, PhysicsWorld, Ray, RigidBodyBuilder,
    RigidBodyHandle, SpringCoefficients,
};
use sot_core::driver::{Gripper, Health, ObjectEstimate, ObjectTracker, RobotInterface};
use sot_core::perception::FilteredTracker;

use crate::camera::{MarkerTracker, Sight, view_axes};
use crate::scene::{Scene, SceneError};

/// Why the world could not be built or changed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A bad scene.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The robot description is not what the world needs.
    #[error("robot description: {0}")]
    Robot(String),
    /// A pose the cube cannot take.
    #[error("cube: {0}")]
    Cube(String),
}

/// A joint slower than this (rad/s) is stalled.
pub const STALLED_RAD_S: f64 = 0.05;

const ROBOT: Group = Group::GROUP_1;
const ENV: Group = Group::GROUP_2;
const CUBE: Group = Group::GROUP_3;

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

/// The contact pairs of `world` with at least one contact point.
pub(crate) fn touching_pairs(world: &PhysicsWorld) -> usize {
    world
        .narrow_phase
        .contact_pairs()
        .filter(|p| p.has_any_active_contact())
        .count()
}

/// nalgebra → glam.
pub(crate) fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        DVec3::new(t.x, t.y, t.z),
        DQuat::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

/// glam → nalgebra.
pub(crate) fn to_iso(p: &Pose) -> Isometry3<f64> {
    let t = p.translation;
    let r = p.rotation;
    Isometry3::from_parts(
        Translation3::new(t.x, t.y, t.z),
        UnitQuaternion::new_normalize(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}

/// A rotation taking +x to `axis` (rapier's joints move along or about their frame's x).
fn x_to(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), axis).unwrap_or_else(|| {
        // axis = −x: half a turn about z.
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    })
}

/// Triangles: vertices and, per triangle, three indices into them.
pub type TriangleMesh = (Vec<[f64; 3]>, Vec<[u32; 3]>);

/// One robot collider, for contact reports and the occlusion test.
#[derive(Debug, Clone)]
pub struct RobotCollider {
    /// The URDF link it belongs to.
    pub link: String,
    /// Whether it is a finger (fingers may touch the world; other links may not).
    pub finger: bool,
}

/// A contact between a robot link and the environment (table, ramp, platform) or the cube.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvContact {
    /// The robot link.
    pub link: String,
    /// Whether the link is a finger.
    pub finger: bool,
    /// The other body (`table`, `ramp` or `cube`).
    pub other: &'static str,
    /// Normal force of the last step, N.
    pub force: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum GripperMode {
    Idle,
    Opening,
    Closing(f64),
}

/// Joint-velocity tracking so far.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Tracking {
    /// Steps counted.
    pub steps: u64,
    /// RMS of (integrated command − measured joint position) over joints and steps, rad.
    pub rms_rad: f64,
    /// Largest |integrated command − measured| seen, rad.
    pub max_rad: f64,
    /// Commands that held a non-finite velocity (replaced by zero).
    pub rejected_commands: u64,
}

/// The physics world and the robot in it. It is the robot driver of a simulated run:
/// [`RobotInterface`] (the joints are velocity-controlled), [`Gripper`] and
/// [`ObjectTracker`] (the camera).
///
/// ```no_run
/// use sot_core::driver::RobotInterface;
/// let mut sim = sot_sim::SimWorld::new(sot_sim::Scene::embedded(), 7)?;
/// let mut q = [0.0; 7];
/// for _ in 0..100 {
///     sim.command(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2], 1e-3); // turn the wrist
/// }
/// sim.read_q(&mut q);
/// assert!((q[6] - (0.785 + 0.02)).abs() < 1e-3);
/// # Ok::<(), sot_sim::SimError>(())
/// ```
pub struct SimWorld {
    scene: Scene,
    pub(crate) world: PhysicsWorld,
    arm: [MultibodyJointHandle; 7],
    fingers: [MultibodyJointHandle; 2],
    links: Vec<(String, RigidBodyHandle)>,
    robot_colliders: HashMap<ColliderHandle, RobotCollider>,
    table: ColliderHandle,
    ramp: ColliderHandle,
    pub(crate) cube: RigidBodyHandle,
    cube_collider: ColliderHandle,
    limits: sot_core::JointLimits,
    effort: [f64; 7],
    q_cmd: [f64; 7],
    q: [f64; 7],
    time: f64,
    steps: u64,
    sum_sq: f64,
    max_err: f64,
    rejected: u64,
    /// Why the world cannot go on (its state stopped being a number), once it happened.
    fault: Option<String>,
    gripper: GripperMode,
    finger_still: f64,
    finger_prev: f64,
    camera: FilteredTracker<MarkerTracker>,
    hand: Option<(Vector3<f64>, f64)>,
    carry: Option<Carry>,
    // How long each joint's motor has been at its torque limit without a break, s.
    saturated_for: [f64; 7],
}

/// A person's hand carrying the cube from one place to another: up, over, down, in a given
/// time, with a hand-sized ball around it that blocks the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Carry {
    /// When it started, s.
    pub start: f64,
    /// How long it takes, s.
    pub duration: f64,
    /// Where the cube was.
    pub from: Isometry3<f64>,
    /// Where it is put.
    pub to: Isometry3<f64>,
    /// How high it is lifted on the way, m.
    pub lift: f64,
    /// The hand's radius, m (its centre is one radius above the cube's).
    pub hand_radius: f64,
}

impl Carry {
    /// The cube's pose at time `t`.
    pub fn pose_at(&self, t: f64) -> Isometry3<f64> {
        let s = ((t - self.start) / self.duration.max(1e-9)).clamp(0.0, 1.0);
        // Smooth start and stop; the lift is a half sine over the way.
        let u = s * s * (3.0 - 2.0 * s);
        let a = self.from.translation.vector;
        let b = self.to.translation.vector;
        let p =
            a + (b - a) * u + Vector3::new(0.0, 0.0, self.lift * (std::f64::consts::PI * s).sin());
        let r = self.from.rotation.slerp(&self.to.rotation, u);
        Isometry3::from_parts(Translation3::from(p), r)
    }
    /// Whether it is over at `t`.
    pub fn done(&self, t: f64) -> bool {
        t >= self.start + self.duration
    }
}

struct LinkSpec {
    body: usize,
    offset: Isometry3<f64>,
}

impl SimWorld {
    /// Builds the world of `scene`; `seed` drives the camera's noise.
    pub fn new(scene: Scene, seed: u64) -> Result<Self, SimError> {
        scene.check().map_err(|(field, message)| SceneError {
            source_name: "<scene>".into(),
            field,
            message,
        })?;
        let mut world = PhysicsWorld::new();
        let p = &scene.physics;
        world.gravity = DVec3::new(0.0, 0.0, p.gravity);
        let ip = &mut world.integration_parameters;
        ip.dt = p.dt;
        ip.num_solver_iterations = p.solver_iterations;
        ip.num_internal_pgs_iterations = p.pgs_iterations;
        ip.contact_softness = SpringCoefficients::new(p.contact_hz, p.contact_damping_ratio);
        ip.static_contact_softness =
            SpringCoefficients::new(p.static_contact_hz, p.contact_damping_ratio);
        // Recycled contacts turned a grasped cube by 8–30° (measured): always recompute.
        ip.contact_recycling = false;

        let urdf = urdf_rs::read_from_string(sot_panda::URDF)
            .map_err(|e| SimError::Robot(e.to_string()))?;
        let panda = sot_panda::Panda::new();
        let limits = sot_core::RobotModel::limits(&panda).clone();

        // Pass 1: which body each link rides on (fixed joints merge a child into its parent),
        // and every moving joint.
        let root = "panda_link0";
        let mut link_of: HashMap<String, LinkSpec> = HashMap::new();
        let mut bodies: Vec<(String, Isometry3<f64>)> = vec![(root.into(), Isometry3::identity())];
        link_of.insert(
            root.into(),
            LinkSpec {
                body: 0,
                offset: Isometry3::identity(),
            },
        );
        struct Moving {
            name: String,
            parent_body: usize,
            frame1: Isometry3<f64>,
            axis: Vector3<f64>,
            prismatic: bool,
            child_body: usize,
            lower: f64,
            upper: f64,
            effort: f64,
        }
        let mut moving: Vec<Moving> = Vec::new();
        let mut pending: Vec<&urdf_rs::Joint> = urdf.joints.iter().collect();
        while !pending.is_empty() {
            let before = pending.len();
            pending.retain(|j| {
                let Some(parent) = link_of.get(&j.parent.link) else {
                    return true;
                };
                let (pb, poff) = (parent.body, parent.offset);
                let origin = poff * sot_urdf::pose(&j.origin);
                match j.joint_type {
                    urdf_rs::JointType::Fixed => {
                        link_of.insert(
                            j.child.link.clone(),
                            LinkSpec {
                                body: pb,
                                offset: origin,
                            },
                        );
                    }
                    urdf_rs::JointType::Revolute | urdf_rs::JointType::Prismatic => {
                        let world_pose = bodies[pb].1 * origin;
                        bodies.push((j.child.link.clone(), world_pose));
                        let child_body = bodies.len() - 1;
                        link_of.insert(
                            j.child.link.clone(),
                            LinkSpec {
                                body: child_body,
                                offset: Isometry3::identity(),
                            },
                        );
                        let [ax, ay, az] = j.axis.xyz.0;
                        moving.push(Moving {
                            name: j.name.clone(),
                            parent_body: pb,
                            frame1: origin,
                            axis: Vector3::new(ax, ay, az).normalize(),
                            prismatic: j.joint_type == urdf_rs::JointType::Prismatic,
                            child_body,
                            lower: j.limit.lower,
                            upper: j.limit.upper,
                            effort: j.limit.effort,
                        });
                    }
                    _ => {}
                }
                false
            });
            if pending.len() == before {
                return Err(SimError::Robot(format!(
                    "joint `{}` hangs from link `{}`, which no joint reaches from {root}",
                    pending[0].name, pending[0].parent.link
                )));
            }
        }
        // Mass properties per body: every link's inertial, moved into its body's frame.
        let mut mass: Vec<MassProperties> = vec![MassProperties::default(); bodies.len()];
        for l in &urdf.links {
            let Some(spec) = link_of.get(&l.name) else {
                continue;
            };
            let i = &l.inertial;
            if i.mass.value <= 0.0 {
                continue;
            }
            let com_pose = spec.offset * sot_urdf::pose(&i.origin);
            let t = &i.inertia;
            let inertia = DMat3::from_cols_array(&[
                t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
            ]);
            let local = MassProperties::with_inertia_matrix(DVec3::ZERO, i.mass.value, inertia);
            mass[spec.body] += local.transform_by(&to_pose(&com_pose));
        }
        // Pass 2: bodies, joints, colliders.
        let mut handles = Vec::with_capacity(bodies.len());
        for (i, (_, pose)) in bodies.iter().enumerate() {
            let b = if i == 0 {
                RigidBodyBuilder::fixed().pose(to_pose(pose))
            } else {
                RigidBodyBuilder::dynamic()
                    .pose(to_pose(pose))
                    .additional_mass_properties(mass[i])
                    // Writing motor targets does not wake a sleeping body.
                    .can_sleep(false)
            };
            handles.push(world.insert_body(b));
        }
        let mut arm = Vec::new();
        let mut fingers = Vec::new();
        let mut effort = [0.0; 7];
        let rs = &scene.robot;
        let gp = &scene.gripper;
        for m in &moving {
            let r = x_to(&m.axis);
            let frame1 = Isometry3::from_parts(m.frame1.translation, m.frame1.rotation * r);
            let frame2 = Isometry3::from_parts(Translation3::identity(), r);
            let (mask, axis) = if m.prismatic {
                (JointAxesMask::LOCKED_PRISMATIC_AXES, JointAxis::LinX)
            } else {
                (JointAxesMask::LOCKED_REVOLUTE_AXES, JointAxis::AngX)
            };
            let mut b = GenericJointBuilder::new(mask)
                .local_frame1(to_pose(&frame1))
                .local_frame2(to_pose(&frame2))
                .contacts_enabled(false);
            if m.prismatic {
                // The pad faces meet at 0: a finger's travel is half the opening.
                let upper = (gp.max_width / 2.0).min(m.upper);
                b = b
                    .limits(axis, [m.lower, upper])
                    .motor_velocity(axis, 0.0, gp.motor_damping)
                    .motor_max_force(axis, gp.force);
            } else {
                let cap = m.effort * rs.torque_scale;
                effort[arm.len().min(6)] = cap;
                b = b
                    .limits(axis, [m.lower, m.upper])
                    .motor_model(axis, MotorModel::ForceBased)
                    .set_motor(axis, 0.0, 0.0, rs.motor_stiffness, rs.motor_damping)
                    .motor_max_force(axis, cap);
            }
            let h = world
                .insert_multibody_joint(handles[m.parent_body], handles[m.child_body], b.build())
                .ok_or_else(|| {
                    SimError::Robot(format!("joint `{}` could not join the multibody", m.name))
                })?;
            if m.prismatic {
                fingers.push(h);
            } else {
                arm.push(h);
            }
        }
        let arm: [MultibodyJointHandle; 7] = arm
            .try_into()
            .map_err(|v: Vec<_>| SimError::Robot(format!("{} revolute joints, not 7", v.len())))?;
        let fingers: [MultibodyJointHandle; 2] = fingers
            .try_into()
            .map_err(|v: Vec<_>| SimError::Robot(format!("{} finger joints, not 2", v.len())))?;
        // The fingers mirror each other (the URDF's mimic): two independent force-capped
        // fingers are neutrally balanced and drift along the grasp axis (measured).
        let link = |h: MultibodyJointHandle, which: &str| {
            world
                .multibody_joints
                .get(h)
                .map(|(_, l)| l)
                .ok_or_else(|| SimError::Robot(format!("{which} finger is not in a multibody")))
        };
        let (l1, l2) = (
            link(fingers[0], "the first")?,
            link(fingers[1], "the second")?,
        );
        if let Some((mb, _)) = world.multibody_joints.get_mut(fingers[0]) {
            mb.add_dof_coupling(MultibodyDofCoupling {
                link1: l1,
                dof1: 0,
                axis1: 0,
                link2: l2,
                dof2: 0,
                axis2: 0,
                coeff: 1.0,
                offset: 0.0,
            });
        }
        let mut robot_colliders = HashMap::new();
        for l in &urdf.links {
            let Some(spec) = link_of.get(&l.name) else {
                continue;
            };
            let finger = l.name.contains("finger");
            for c in &l.collision {
                let pose = spec.offset * sot_urdf::pose(&c.origin);
                let builder = match &c.geometry {
                    urdf_rs::Geometry::Box { size } => {
                        ColliderBuilder::cuboid(size[0] / 2.0, size[1] / 2.0, size[2] / 2.0)
                    }
                    urdf_rs::Geometry::Capsule { radius, length } => {
                        ColliderBuilder::capsule_z(length / 2.0, *radius)
                    }
                    urdf_rs::Geometry::Sphere { radius } => ColliderBuilder::ball(*radius),
                    urdf_rs::Geometry::Cylinder { radius, length } => {
                        ColliderBuilder::cylinder(length / 2.0, *radius)
                    }
                    urdf_rs::Geometry::Mesh { filename, .. } => {
                        return Err(SimError::Robot(format!(
                            "link `{}`: mesh `{filename}` collisions are not supported; use boxes, capsules, spheres or cylinders",
                            l.name
                        )));
                    }
                };
                let pose = if matches!(c.geometry, urdf_rs::Geometry::Cylinder { .. }) {
                    // rapier's cylinders are along y, URDF's along z.
                    pose * UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0)
                } else {
                    pose
                };
                let mut builder = builder
                    .position(to_pose(&pose))
                    .density(0.0)
                    .collision_groups(groups(ROBOT, ENV | CUBE));
                if finger {
                    builder = builder
                        .friction(gp.pad_friction)
                        .friction_combine_rule(CoefficientCombineRule::Max);
                }
                let h = world.colliders.insert_with_parent(
                    builder,
                    handles[spec.body],
                    &mut world.bodies,
                );
                robot_colliders.insert(
                    h,
                    RobotCollider {
                        link: l.name.clone(),
                        finger,
                    },
                );
            }
        }
        // The environment.
        let t = &scene.table;
        let thick = 0.05;
        let table_body = world.insert_body(RigidBodyBuilder::fixed().translation(DVec3::new(
            t.center[0],
            t.center[1],
            t.top_z - thick / 2.0,
        )));
        let table = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(t.size[0] / 2.0, t.size[1] / 2.0, thick / 2.0)
                .friction(t.friction)
                .collision_groups(groups(ENV, ROBOT | CUBE)),
            table_body,
            &mut world.bodies,
        );
        let ra = &scene.ramp;
        let (h, d) = (ra.height(), ra.dir());
        let (l, w, z0) = (ra.length, ra.width / 2.0, t.top_z - ra.sink);
        // One convex wedge for slope and platform: no seam for the cube's edge to catch.
        let mut pts = Vec::new();
        for (s, z) in [
            (0.0, z0),
            (l, t.top_z + h),
            (l + ra.platform_length, t.top_z + h),
            (l + ra.platform_length, z0),
        ] {
            for c in [-w, w] {
                let x = ra.foot[0] + s * d[0] - c * d[1];
                let y = ra.foot[1] + s * d[1] + c * d[0];
                pts.push(DVec3::new(x, y, z));
            }
        }
        // The foot of the wedge is the sink depth below the table top; so the slope meets the
        // table a little before `foot`. Shift the whole wedge back so it meets at `foot`.
        let back = ra.sink / ra.angle_deg.to_radians().tan();
        for p in &mut pts {
            p.x -= back * d[0];
            p.y -= back * d[1];
        }
        let ramp_body = world.insert_body(RigidBodyBuilder::fixed());
        let ramp_builder = ColliderBuilder::convex_hull(&pts)
            .ok_or_else(|| SimError::Robot("the ramp's wedge is degenerate".into()))?
            .friction(ra.friction)
            .collision_groups(groups(ENV, ROBOT | CUBE));
        let ramp = world
            .colliders
            .insert_with_parent(ramp_builder, ramp_body, &mut world.bodies);
        let c = &scene.cube;
        let hs = c.size / 2.0;
        let cube = world.insert_body(
            RigidBodyBuilder::dynamic().pose(to_pose(&Isometry3::from_parts(
                Translation3::new(c.start[0], c.start[1], t.top_z + hs),
                UnitQuaternion::from_euler_angles(0.0, 0.0, c.start[2]),
            ))),
            // The cube may sleep: a cube at rest costs its contact solve every step otherwise
            // (measured: 12 % of a step). A teleport or a touching hand wakes it.
        );
        let cube_collider = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(hs, hs, hs)
                .mass(c.mass)
                .friction(c.friction)
                .collision_groups(groups(CUBE, ROBOT | ENV | CUBE)),
            cube,
            &mut world.bodies,
        );
        let links = bodies
            .iter()
            .zip(&handles)
            .map(|((n, _), h)| (n.clone(), *h))
            .collect();
        let mut camera = FilteredTracker::new(
            MarkerTracker::new(scene.camera.clone(), seed),
            scene.perception.settings(),
        );
        camera.set_enabled(scene.perception.filter);
        let mut sim = Self {
            q_cmd: [0.0; 7],
            q: [0.0; 7],
            scene,
            world,
            arm,
            fingers,
            links,
            robot_colliders,
            table,
            ramp,
            cube,
            cube_collider,
            limits,
            effort,
            time: 0.0,
            steps: 0,
            sum_sq: 0.0,
            max_err: 0.0,
            rejected: 0,
            fault: None,
            gripper: GripperMode::Idle,
            finger_still: 0.0,
            finger_prev: 0.0,
            camera,
            hand: None,
            carry: None,
            saturated_for: [0.0; 7],
        };
        let q0: [f64; 7] = sim.scene.robot.q0.clone().try_into().unwrap_or_default();
        let w0 = sim.scene.gripper.max_width / 2.0;
        sim.set_configuration(&q0, w0)?;
        Ok(sim)
    }

    /// Puts the arm at `q` and each finger at `finger` metres, at rest, with the motor targets
    /// there.
    pub fn set_configuration(&mut self, q: &[f64; 7], finger: f64) -> Result<(), SimError> {
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(self.arm[0])
            .ok_or_else(|| SimError::Robot("the arm is not a multibody".into()))?;
        mb.forward_kinematics(&self.world.bodies, false);
        let mut disp = vec![0.0; mb.ndofs()];
        let mut targets: Vec<(usize, f64)> = Vec::new();
        for (i, h) in self.arm.iter().chain(&self.fingers).enumerate() {
            if let Some((_, link)) = self.world.multibody_joints.get(*h) {
                targets.push((link, if i < 7 { q[i] } else { finger }));
            }
        }
        let Some((mb, _)) = self.world.multibody_joints.get_mut(self.arm[0]) else {
            return Err(SimError::Robot("the arm is not a multibody".into()));
        };
        for (link, target) in targets {
            if let Some(l) = mb.link(link) {
                let axis = if l.joint().data.locked_axes == JointAxesMask::LOCKED_PRISMATIC_AXES {
                    0
                } else {
                    3
                };
                let current = l.joint().coords()[axis];
                disp[l.assembly_id()] = target - current;
            }
        }
        mb.apply_displacements(&disp);
        mb.forward_kinematics(&self.world.bodies, false);
        mb.generalized_velocity_mut().fill(0.0);
        mb.update_rigid_bodies(&mut self.world.bodies, false);
        self.q_cmd = *q;
        self.refresh_q();
        self.set_arm_motors(&[0.0; 7]);
        Ok(())
    }

    fn refresh_q(&mut self) {
        for (i, h) in self.arm.iter().enumerate() {
            if let Some((mb, link)) = self.world.multibody_joints.get(*h)
                && let Some(l) = mb.link(link)
            {
                self.q[i] = l.joint().coords()[3];
            }
        }
    }

    fn finger_positions(&self) -> [f64; 2] {
        let mut out = [0.0; 2];
        for (i, h) in self.fingers.iter().enumerate() {
            if let Some((mb, link)) = self.world.multibody_joints.get(*h)
                && let Some(l) = mb.link(link)
            {
                out[i] = l.joint().coords()[0];
            }
        }
        out
    }

    fn set_arm_motors(&mut self, qdot: &[f64; 7]) {
        let (k, c) = (
            self.scene.robot.motor_stiffness,
            self.scene.robot.motor_damping,
        );
        for (i, h) in self.arm.iter().enumerate() {
            if let Some((mb, link)) = self.world.multibody_joints.get_mut(*h)
                && let Some(l) = mb.link_mut(link)
            {
                l.joint
                    .data
                    .set_motor(JointAxis::AngX, self.q_cmd[i], qdot[i], k, c);
            }
        }
    }

    fn set_finger_motors(&mut self, vel: f64, force: f64) {
        let damping = self.scene.gripper.motor_damping;
        for h in &self.fingers {
            if let Some((mb, link)) = self.world.multibody_joints.get_mut(*h)
                && let Some(l) = mb.link_mut(link)
            {
                l.joint
                    .data
                    .set_motor_velocity(JointAxis::LinX, vel, damping)
                    .set_motor_max_force(JointAxis::LinX, force);
            }
        }
    }

    /// Whether the arm's joints and the cube's pose are numbers; if not, the world is at
    /// fault from now on, and says where it diverged.
    fn state_is_finite(&mut self) -> bool {
        if let Some(i) = self.q.iter().position(|v| !v.is_finite()) {
            self.fault = Some(format!(
                "the physics world diverged at t = {:.3} s: joint {} is {}",
                self.time,
                i + 1,
                self.q[i]
            ));
            return false;
        }
        let cube = self.cube_pose();
        if !(cube.translation.vector.iter().all(|v| v.is_finite())
            && cube.rotation.coords.iter().all(|v| v.is_finite()))
        {
            self.fault = Some(format!(
                "the physics world diverged at t = {:.3} s: the cube's pose is not a number",
                self.time
            ));
            return false;
        }
        true
    }

    /// One physics step with the arm tracking `qdot`. A world whose state is no longer a
    /// number stops stepping, and says so ([`Health::Fault`]).
    fn step(&mut self, qdot: &[f64; 7]) {
        if self.fault.is_some() || !self.state_is_finite() {
            return;
        }
        let dt = self.scene.physics.dt;
        let lag = self.scene.robot.max_tracking_lag_rad;
        let l = &self.limits;
        let mut v = [0.0; 7];
        for i in 0..7 {
            v[i] = qdot[i].clamp(-l.qd_max[i], l.qd_max[i]);
            self.q_cmd[i] = (self.q_cmd[i] + v[i] * dt)
                .clamp(self.q[i] - lag, self.q[i] + lag)
                .clamp(l.q_min[i], l.q_max[i]);
        }
        self.set_arm_motors(&v);
        self.carry_step();
        let speed = self.scene.gripper.speed;
        match self.gripper {
            GripperMode::Idle => {}
            GripperMode::Opening => self.set_finger_motors(speed, self.scene.gripper.force),
            GripperMode::Closing(f) => self.set_finger_motors(-speed, f),
        }
        self.world.step();
        self.time += dt;
        self.refresh_q();
        if !self.state_is_finite() {
            return;
        }
        let cube = self.cube_pose();
        for i in 0..7 {
            let e = self.q_cmd[i] - self.q[i];
            self.sum_sq += e * e;
            self.max_err = self.max_err.max(e.abs());
        }
        self.steps += 1;
        // The motor's demand, as its spring-damper law gives it: at or above the joint's
        // torque limit, the motor is saturated. Saturated while the joint barely moves, it is
        // pushing against something it cannot move (a fast move saturates the motors too,
        // but then the joint moves).
        let (k, c) = (
            self.scene.robot.motor_stiffness,
            self.scene.robot.motor_damping,
        );
        let qd = self.qdot();
        for i in 0..7 {
            let demand = k * (self.q_cmd[i] - self.q[i]) + c * (v[i] - qd[i]);
            if demand.abs() >= self.effort[i] && qd[i].abs() < STALLED_RAD_S {
                self.saturated_for[i] += dt;
            } else {
                self.saturated_for[i] = 0.0;
            }
        }
        let w = self.width();
        if (w - self.finger_prev).abs() < 0.002 * dt {
            self.finger_still += dt;
        } else {
            self.finger_still = 0.0;
        }
        self.finger_prev = w;
        let pose = cube;
        let sight = if self.camera.inner().frame_due(self.time) {
            self.sight(&pose.translation.vector)
        } else {
            Sight::default()
        };
        self.camera.inner_mut().step_with(self.time, &pose, sight);
    }

    /// What the camera sees of the point `p`: whether the line of sight is clear, and whether
    /// it is near an occlusion edge (a line of sight to a point `edge_margin_m` beside `p`,
    /// across the view, is blocked).
    pub fn sight(&self, p: &Vector3<f64>) -> Sight {
        if !self.line_of_sight(p) {
            return Sight::default();
        }
        let m = self.scene.camera.realistic.edge_margin_m;
        let mut near_edge = false;
        if m > 0.0 && self.scene.camera.model == crate::scene::CameraModel::Realistic {
            let eye = Vector3::from(self.scene.camera.position);
            let [x, y, _] = view_axes(&eye, p);
            near_edge = [x * m, -x * m, y * m, -y * m]
                .iter()
                .any(|d| !self.line_of_sight(&(p + d)));
        }
        Sight {
            visible: true,
            near_edge,
        }
    }

    /// Starts a carry (see [`Carry`]): from now, for `duration` seconds, the cube is moved by
    /// a hand from where it is to `to`, lifted `lift` on the way, passing through the robot
    /// (a person takes it out of the fingers) and hidden from the camera by the hand. `to`
    /// must be free, as for [`set_cube_pose`](Self::set_cube_pose).
    pub fn start_carry(
        &mut self,
        to: &Isometry3<f64>,
        duration: f64,
        lift: f64,
    ) -> Result<Carry, SimError> {
        if !(duration.is_finite() && duration > 0.0 && lift.is_finite() && lift >= 0.0) {
            return Err(SimError::Cube(format!(
                "a carry needs a duration > 0 and a lift ≥ 0, found {duration} s and {lift} m"
            )));
        }
        self.check_cube_free(to)?;
        let c = Carry {
            start: self.time,
            duration,
            from: self.cube_pose(),
            to: *to,
            lift,
            hand_radius: 0.06,
        };
        self.carry = Some(c);
        if let Some(col) = self.world.colliders.get_mut(self.cube_collider) {
            col.set_collision_groups(groups(CUBE, ENV | CUBE));
        }
        Ok(c)
    }

    /// The carry under way, if any.
    pub fn carry(&self) -> Option<Carry> {
        self.carry
    }

    /// A ball that blocks the camera (a hand), or none.
    pub fn set_hand(&mut self, hand: Option<(Vector3<f64>, f64)>) {
        self.hand = hand;
    }

    fn carry_step(&mut self) {
        let Some(c) = self.carry else {
            return;
        };
        let t = self.time + self.scene.physics.dt;
        let pose = c.pose_at(t);
        let next = c.pose_at(t + self.scene.physics.dt);
        let v = (next.translation.vector - pose.translation.vector) / self.scene.physics.dt;
        if let Some(b) = self.world.bodies.get_mut(self.cube) {
            b.set_position(to_pose(&pose), true);
            b.set_linvel(DVec3::new(v.x, v.y, v.z), true);
            b.set_angvel(DVec3::ZERO, true);
        }
        // The hand lets go only where the cube is free: if the arm has come into the place
        // meanwhile, it holds the cube there until the arm has left.
        if c.done(t) && self.check_cube_free(&c.to).is_ok() {
            self.carry = None;
            self.hand = None;
            if let Some(b) = self.world.bodies.get_mut(self.cube) {
                b.set_linvel(DVec3::ZERO, true);
            }
            if let Some(col) = self.world.colliders.get_mut(self.cube_collider) {
                col.set_collision_groups(groups(CUBE, ROBOT | ENV | CUBE));
            }
        } else {
            let r = c.hand_radius;
            self.hand = Some((pose.translation.vector + Vector3::new(0.0, 0.0, r), r));
        }
    }

    /// Whether the camera sees the point `p`: no collider but the cube's crosses the segment
    /// from the camera to it (the last half cube edge excepted: the ray ends inside the cube).
    ///
    /// The colliders are tested one by one rather than through rapier's broad phase, which is
    /// only filled by a step: the answer is right before the first step and after a teleport.
    pub fn line_of_sight(&self, p: &Vector3<f64>) -> bool {
        let c = self.scene.camera.position;
        let o = DVec3::new(c[0], c[1], c[2]);
        let d = DVec3::new(p.x, p.y, p.z) - o;
        let dist = d.length();
        if dist < 1e-9 {
            return true;
        }
        let ray = Ray::new(o, d / dist);
        let max = dist - self.scene.cube.size * 0.5;
        if let Some((hc, r)) = self.hand {
            // Ray against the hand's ball.
            let oc = Vector3::new(o.x, o.y, o.z) - hc;
            let u = Vector3::new(d.x, d.y, d.z) / dist;
            let b = oc.dot(&u);
            let disc = b * b - (oc.norm_squared() - r * r);
            if disc >= 0.0 {
                let t0 = -b - disc.sqrt();
                let t1 = -b + disc.sqrt();
                if t1 >= 0.0 && t0 <= max {
                    return false;
                }
            }
        }
        !self.world.colliders.iter().any(|(h, col)| {
            h != self.cube_collider
                && col
                    .shape()
                    .cast_ray(&self.collider_pose(col), &ray, max, true)
                    .is_some()
        })
    }

    /// A collider's world pose from its body's, which is current even before the step that
    /// syncs rapier's own copy (after `set_configuration` or a teleport).
    fn collider_pose(&self, col: &rapier3d_f64::prelude::Collider) -> Pose {
        match (col.parent(), col.position_wrt_parent()) {
            (Some(b), Some(rel)) => self
                .world
                .bodies
                .get(b)
                .map_or(*col.position(), |body| *body.position() * *rel),
            _ => *col.position(),
        }
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.time
    }
    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }
    /// Joint positions of the arm.
    pub fn q(&self) -> [f64; 7] {
        self.q
    }
    /// Joint velocities of the arm.
    pub fn qdot(&self) -> [f64; 7] {
        let mut out = [0.0; 7];
        for (i, h) in self.arm.iter().enumerate() {
            if let Some((mb, link)) = self.world.multibody_joints.get(*h)
                && let Some(l) = mb.link(link)
            {
                out[i] = mb.joint_velocity(l)[0];
            }
        }
        out
    }
    /// Tracking statistics so far.
    pub fn tracking(&self) -> Tracking {
        Tracking {
            steps: self.steps,
            rms_rad: if self.steps == 0 {
                0.0
            } else {
                (self.sum_sq / (7 * self.steps) as f64).sqrt()
            },
            max_rad: self.max_err,
            rejected_commands: self.rejected,
        }
    }
    /// Resets the tracking statistics.
    pub fn reset_tracking(&mut self) {
        self.steps = 0;
        self.sum_sq = 0.0;
        self.max_err = 0.0;
    }
    /// Torque limits per joint, N·m.
    pub fn effort_limits(&self) -> [f64; 7] {
        self.effort
    }
    /// For each joint, how long (s) its motor has been at its torque limit (the demand of its
    /// spring-damper law at or above the limit) while the joint was stalled (slower than
    /// [`STALLED_RAD_S`]), without a break; 0 when it is not.
    pub fn saturated_for(&self) -> [f64; 7] {
        self.saturated_for
    }
    /// The normal force (N) between the cube and the table or the ramp in the last step.
    pub fn cube_support_force(&self) -> f64 {
        let dt = self.scene.physics.dt;
        let mut f = 0.0;
        for pair in self.world.narrow_phase.contact_pairs() {
            let other = if pair.collider1 == self.cube_collider {
                pair.collider2
            } else if pair.collider2 == self.cube_collider {
                pair.collider1
            } else {
                continue;
            };
            if (other == self.table || other == self.ramp) && pair.has_any_active_contact() {
                f += pair.total_impulse_magnitude() / dt;
            }
        }
        f
    }
    /// The cube's pose.
    pub fn cube_pose(&self) -> Isometry3<f64> {
        self.world
            .bodies
            .get(self.cube)
            .map_or_else(Isometry3::identity, |b| to_iso(b.position()))
    }
    /// The cube's linear velocity.
    pub fn cube_velocity(&self) -> Vector3<f64> {
        self.world
            .bodies
            .get(self.cube)
            .map_or_else(Vector3::zeros, |b| {
                let v = b.linvel();
                Vector3::new(v.x, v.y, v.z)
            })
    }
    /// The world pose of a link body (`panda_link3`, `panda_leftfinger`, ...). Links merged
    /// into a body by a fixed joint (the hand) are found through their body's frame.
    pub fn link_pose(&self, link: &str) -> Option<Isometry3<f64>> {
        let (_, h) = self.links.iter().find(|(n, _)| n == link)?;
        self.world.bodies.get(*h).map(|b| to_iso(b.position()))
    }
    /// The TCP (between the finger pads), from the simulated link7 body.
    pub fn tcp_pose(&self) -> Option<Isometry3<f64>> {
        let l7 = self.link_pose("panda_link7")?;
        let tcp = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.107 + 0.1034),
            UnitQuaternion::from_euler_angles(0.0, 0.0, -std::f64::consts::FRAC_PI_4),
        );
        Some(l7 * tcp)
    }
    /// The contact pairs with at least one contact point, after the last step (for the
    /// bench, beside [`crate::floor::RapierFloor::touching_pairs`]).
    pub fn touching_pairs(&self) -> usize {
        touching_pairs(&self.world)
    }
    /// Every robot collider with its world pose and shape, for drawing.
    pub fn robot_shapes(
        &self,
    ) -> Vec<(
        &RobotCollider,
        Isometry3<f64>,
        &rapier3d_f64::parry::shape::SharedShape,
    )> {
        let mut v: Vec<_> = self
            .robot_colliders
            .iter()
            .filter_map(|(h, rc)| {
                let c = self.world.colliders.get(*h)?;
                Some((
                    h.into_raw_parts(),
                    rc,
                    to_iso(&self.collider_pose(c)),
                    c.shared_shape(),
                ))
            })
            .collect();
        // In insertion order, so that a drawing is the same in every run (a HashMap's order
        // is not).
        v.sort_by_key(|a| a.0);
        v.into_iter()
            .map(|(_, rc, pose, shape)| (rc, pose, shape))
            .collect()
    }
    /// The ramp wedge's vertices (world), for drawing.
    pub fn ramp_vertices(&self) -> Vec<Vector3<f64>> {
        self.world
            .colliders
            .get(self.ramp)
            .and_then(|c| c.shape().as_convex_polyhedron().map(|p| (c, p)))
            .map(|(c, p)| {
                let pose = to_iso(c.position());
                p.points()
                    .iter()
                    .map(|v| pose * nalgebra::Point3::new(v.x, v.y, v.z))
                    .map(|p| p.coords)
                    .collect()
            })
            .unwrap_or_default()
    }

    /// The ramp wedge as triangles in the world frame (vertices and indices), for viewers.
    pub fn ramp_mesh(&self) -> Option<TriangleMesh> {
        let c = self.world.colliders.get(self.ramp)?;
        let poly = c.shape().as_convex_polyhedron()?;
        let pose = to_iso(c.position());
        let (v, idx) = poly.to_trimesh();
        let v = v
            .iter()
            .map(|p| (pose * nalgebra::Point3::new(p.x, p.y, p.z)).coords.into())
            .collect();
        Some((v, idx))
    }

    /// Moves the cube (teleport, velocity zero). It must not intersect the table, the ramp or
    /// the robot.
    pub fn set_cube_pose(&mut self, pose: &Isometry3<f64>) -> Result<(), SimError> {
        self.check_cube_free(pose)?;
        if let Some(b) = self.world.bodies.get_mut(self.cube) {
            b.set_position(to_pose(pose), true);
            b.set_linvel(DVec3::ZERO, true);
            b.set_angvel(DVec3::ZERO, true);
        }
        Ok(())
    }

    /// Gives the cube a velocity (m/s), as a knock would.
    pub fn knock_cube(&mut self, v: [f64; 3]) {
        if let Some(b) = self.world.bodies.get_mut(self.cube)
            && v.iter().all(|x| x.is_finite())
        {
            b.set_linvel(DVec3::new(v[0], v[1], v[2]), true);
        }
    }

    /// Whether the cube could be at `pose`: finite, and inside nothing.
    pub fn check_cube_free(&self, pose: &Isometry3<f64>) -> Result<(), SimError> {
        let t = pose.translation.vector;
        if !t.iter().all(|v| v.is_finite()) || !pose.rotation.coords.iter().all(|v| v.is_finite()) {
            return Err(SimError::Cube(format!("pose {pose} is not finite")));
        }
        let hs = self.scene.cube.size / 2.0;
        let shape = rapier3d_f64::parry::shape::Cuboid::new(DVec3::splat(hs - 1e-4));
        let at = to_pose(pose);
        let hit = self
            .world
            .colliders
            .iter()
            .find(|(h, col)| {
                *h != self.cube_collider
                    && rapier3d_f64::parry::query::intersection_test(
                        &at,
                        &shape,
                        &self.collider_pose(col),
                        col.shape(),
                    )
                    .is_ok_and(|i| i.intersecting)
            })
            .map(|(h, _)| h);
        if let Some(h) = hit {
            let what = if h == self.table {
                "the table".to_owned()
            } else if h == self.ramp {
                "the ramp".to_owned()
            } else if let Some(rc) = self.robot_colliders.get(&h) {
                format!("the robot ({})", rc.link)
            } else {
                "another body".to_owned()
            };
            return Err(SimError::Cube(format!(
                "at ({:.3}, {:.3}, {:.3}) it would be inside {what}",
                t.x, t.y, t.z
            )));
        }
        Ok(())
    }

    /// Shows a recorded moment: the arm at `q`, the fingers `width` apart, the cube at `cube`,
    /// without the checks of [`set_cube_pose`](Self::set_cube_pose) (a held cube touches the
    /// fingers). For drawing and replay, not for simulating on from there.
    pub fn show(
        &mut self,
        q: &[f64; 7],
        width: f64,
        cube: &Isometry3<f64>,
    ) -> Result<(), SimError> {
        let half = (width / 2.0).clamp(0.0, self.scene.gripper.max_width / 2.0);
        self.set_configuration(q, half)?;
        if let Some(b) = self.world.bodies.get_mut(self.cube) {
            b.set_position(to_pose(cube), false);
        }
        Ok(())
    }

    /// Contacts between robot links and the environment in the last step, with their normal
    /// force (N).
    pub fn env_contacts(&self) -> Vec<EnvContact> {
        let dt = self.scene.physics.dt;
        let mut out = Vec::new();
        for pair in self.world.narrow_phase.contact_pairs() {
            let (a, b) = (pair.collider1, pair.collider2);
            let (robot, other) = match (self.robot_colliders.get(&a), self.robot_colliders.get(&b))
            {
                (Some(r), None) => (r, b),
                (None, Some(r)) => (r, a),
                _ => continue,
            };
            let name = if other == self.table {
                "table"
            } else if other == self.ramp {
                "ramp"
            } else if other == self.cube_collider {
                "cube"
            } else {
                continue;
            };
            let force = pair.total_impulse_magnitude() / dt;
            if pair.has_any_active_contact() && force > 0.0 {
                out.push(EnvContact {
                    link: robot.link.clone(),
                    finger: robot.finger,
                    other: name,
                    force,
                });
            }
        }
        out
    }

    /// Whether the cube touches both finger pads.
    pub fn cube_in_fingers(&self) -> bool {
        let mut touched = [false; 2];
        for pair in self.world.narrow_phase.contact_pairs() {
            let other = if pair.collider1 == self.cube_collider {
                pair.collider2
            } else if pair.collider2 == self.cube_collider {
                pair.collider1
            } else {
                continue;
            };
            if !pair.has_any_active_contact() {
                continue;
            }
            if let Some(rc) = self.robot_colliders.get(&other) {
                if rc.link.contains("leftfinger") {
                    touched[0] = true;
                } else if rc.link.contains("rightfinger") {
                    touched[1] = true;
                }
            }
        }
        touched[0] && touched[1]
    }

    /// The camera.
    pub fn camera(&self) -> &MarkerTracker {
        self.camera.inner()
    }
    /// The camera, to change its noise.
    pub fn camera_mut(&mut self) -> &mut MarkerTracker {
        self.camera.inner_mut()
    }
    /// The camera behind its filter: what the controller reads ([`RobotInterface::tracker`]).
    pub fn perception(&self) -> &FilteredTracker<MarkerTracker> {
        &self.camera
    }
    /// The filtered camera, mutable (to turn the filter off, say).
    pub fn perception_mut(&mut self) -> &mut FilteredTracker<MarkerTracker> {
        &mut self.camera
    }

    /// Advances `dt` seconds (rounded to whole physics steps, at least one) with zero
    /// commanded velocity.
    pub fn idle(&mut self, dt: f64) {
        self.command(&[0.0; 7], dt);
    }
}

/// The most physics steps one command runs (100 s at the default 1 ms).
pub const MAX_STEPS_PER_COMMAND: u64 = 100_000;

impl RobotInterface for SimWorld {
    fn read_q(&mut self, q: &mut [f64]) {
        for (o, v) in q.iter_mut().zip(self.q) {
            *o = v;
        }
    }
    fn command(&mut self, qdot: &[f64], dt: f64) {
        let mut v = [0.0; 7];
        if qdot.len() == 7 && qdot.iter().all(|x| x.is_finite()) {
            v.copy_from_slice(qdot);
        } else {
            // A bad command holds the arm where it is, never a NaN state.
            self.rejected += 1;
        }
        // At most MAX_STEPS_PER_COMMAND steps: a command for a longer time (a controller
        // at a fraction of a hertz) is cut short rather than hanging the caller.
        let n = ((dt / self.scene.physics.dt).round() as u64).clamp(1, MAX_STEPS_PER_COMMAND);
        for _ in 0..n {
            self.step(&v);
        }
    }
    fn health(&self) -> Health {
        if self.fault.is_some() {
            Health::Fault
        } else {
            Health::Ok
        }
    }
    fn fault(&self) -> Option<String> {
        self.fault.clone()
    }
    fn gripper(&mut self) -> Option<&mut dyn Gripper> {
        Some(self)
    }
    fn tracker(&mut self) -> Option<&mut dyn ObjectTracker> {
        Some(&mut self.camera)
    }
    fn as_any(&self) -> Option<&dyn std::any::Any> {
        Some(self)
    }
    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        Some(self)
    }
}

impl Gripper for SimWorld {
    fn open(&mut self) {
        self.gripper = GripperMode::Opening;
        self.finger_still = 0.0;
    }
    fn close(&mut self, force: f64) {
        // A bad force falls back to the default; a large one is capped at the hand's limit.
        let g = &self.scene.gripper;
        let f = if force.is_finite() && force > 0.0 {
            force.min(g.max_force)
        } else {
            g.force
        };
        self.gripper = GripperMode::Closing(f);
        self.finger_still = 0.0;
    }
    fn width(&self) -> f64 {
        let [a, b] = self.finger_positions();
        a + b
    }
    fn is_moving(&self) -> bool {
        // Moving until the fingers have not moved for 20 ms.
        !matches!(self.gripper, GripperMode::Idle) && self.finger_still < 0.02
    }
}

impl ObjectTracker for MarkerTracker {
    fn object(&self) -> &str {
        "cube"
    }
    fn latest(&self, t: f64) -> Option<ObjectEstimate> {
        self.published(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A state that stopped being a number (what gravity 1e12 or a dt of 5e-324 did before
    /// the scene check refused them) used to panic in the next step's clamp. Now the world
    /// is at fault and says why, and it steps no further.
    #[test]
    fn a_world_whose_state_is_not_a_number_is_a_fault_not_a_panic() {
        let mut w = SimWorld::new(Scene::embedded(), 1).expect("the embedded scene");
        w.command(&[0.1; 7], 0.01);
        assert_eq!(w.health(), Health::Ok);
        assert_eq!(w.fault(), None);
        // What a diverged solver leaves: a joint that is NaN.
        w.q[2] = f64::NAN;
        w.command(&[0.1; 7], 0.01);
        assert_eq!(w.health(), Health::Fault);
        let why = w.fault().expect("a reason");
        assert!(why.contains("diverged") && why.contains("joint"), "{why}");
        let t = w.time();
        w.command(&[0.1; 7], 0.01);
        assert_eq!(w.time(), t, "a faulted world steps no further");
    }
}
