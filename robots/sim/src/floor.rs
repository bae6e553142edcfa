//! What rapier costs on this scene when the arm has no dynamics: the physics world's colliders
//! in a rapier world of their own, the arm's links kinematic and moved along the trajectory
//! of a [`SimWorld`], the cube copied from it before every step.
//!
//! It answers one question, for the bench: how much of a physics step is rapier's collision
//! detection, contact solve and bookkeeping for these colliders, which any arm simulated
//! inside rapier pays, and how much is the arm's multibody. Nothing simulated here is used:
//! the kinematic links feel no contact, so the cube's motion in this world is not physical
//! (that is why it is copied from the real world before each step, keeping the same contacts).
//!
//! It relies on the real world's bodies being of three kinds: fixed (table, ramp), the cube,
//! and the multibody's links (everything else).
//!
//! ```
//! use sot_core::driver::RobotInterface;
//! let mut sim = sot_sim::SimWorld::new(sot_sim::Scene::embedded(), 1)?;
//! let mut floor = sot_sim::floor::RapierFloor::new(&sim);
//! for _ in 0..10 {
//!     sim.command(&[0.1; 7], 1e-3);
//!     floor.follow(&sim);
//!     floor.step();
//! }
//! assert_eq!(floor.moved_links(), 9); // links 1-7 and two fingers: link0 is fixed, the hand rides on link7
//! # Ok::<(), sot_sim::SimError>(())
//! ```

use std::collections::HashMap;

use rapier3d_f64::prelude::{PhysicsWorld, RigidBodyBuilder, RigidBodyHandle};

use crate::SimWorld;

/// The real world's colliders in a rapier world without the arm's multibody (see the module
/// doc).
pub struct RapierFloor {
    world: PhysicsWorld,
    /// (body in the real world, its kinematic twin here), for every multibody link.
    links: Vec<(RigidBodyHandle, RigidBodyHandle)>,
    /// The cube: (real, here).
    cube: (RigidBodyHandle, RigidBodyHandle),
}

impl RapierFloor {
    /// The twin of `sim` as it is now: same gravity and integration parameters, every
    /// collider with its shape, material and collision groups.
    pub fn new(sim: &SimWorld) -> Self {
        let real = &sim.world;
        let mut world = PhysicsWorld::new();
        world.gravity = real.gravity;
        world.integration_parameters = real.integration_parameters;
        let mut twin = HashMap::new();
        let mut links = Vec::new();
        let mut cube = None;
        for (h, b) in real.bodies.iter() {
            let builder = if h == sim.cube {
                RigidBodyBuilder::dynamic()
                    .pose(*b.position())
                    .linvel(b.linvel())
                    .angvel(b.angvel())
            } else if b.is_fixed() {
                RigidBodyBuilder::fixed().pose(*b.position())
            } else {
                RigidBodyBuilder::kinematic_position_based().pose(*b.position())
            };
            let here = world.insert_body(builder);
            if h == sim.cube {
                cube = Some((h, here));
            } else if !b.is_fixed() {
                links.push((h, here));
            }
            twin.insert(h, here);
        }
        for (_, c) in real.colliders.iter() {
            let Some(parent) = c.parent().and_then(|p| twin.get(&p)) else {
                continue;
            };
            let mut copy = c.clone();
            if let Some(rel) = c.position_wrt_parent() {
                copy.set_position_wrt_parent(*rel);
            }
            world
                .colliders
                .insert_with_parent(copy, *parent, &mut world.bodies);
        }
        // The cube always exists in a SimWorld; the fallback keeps a floor without one usable.
        let cube = cube.unwrap_or((sim.cube, RigidBodyHandle::invalid()));
        Self { world, links, cube }
    }

    /// Puts the links where they are in `sim` at the end of this world's next step, and the
    /// cube where it is now in `sim`, with its velocity.
    pub fn follow(&mut self, sim: &SimWorld) {
        for (real, here) in &self.links {
            if let (Some(r), Some(b)) = (
                sim.world.bodies.get(*real),
                self.world.bodies.get_mut(*here),
            ) {
                b.set_next_kinematic_position(*r.position());
            }
        }
        let (real, here) = self.cube;
        if let (Some(r), Some(b)) = (sim.world.bodies.get(real), self.world.bodies.get_mut(here)) {
            let wake = !r.is_sleeping();
            b.set_position(*r.position(), wake);
            b.set_linvel(r.linvel(), wake);
            b.set_angvel(r.angvel(), wake);
            if !wake {
                b.sleep();
            }
        }
    }

    /// One rapier step.
    pub fn step(&mut self) {
        self.world.step();
    }

    /// How many bodies this world moves kinematically (the multibody's links).
    pub fn moved_links(&self) -> usize {
        self.links.len()
    }

    /// The contact pairs with at least one contact point, after the last step.
    pub fn touching_pairs(&self) -> usize {
        crate::world::touching_pairs(&self.world)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sot_core::driver::RobotInterface;

    /// The floor measures the same colliders on the same trajectory: every collider of the real
    /// world has a twin of the same shape and groups, and after each step every moved link is
    /// where its real body is, so the broad and narrow phases see the same poses.
    #[test]
    fn the_floor_moves_the_real_worlds_colliders_along_its_trajectory() {
        let mut sim = SimWorld::new(crate::Scene::embedded(), 3).expect("the embedded scene");
        let mut floor = RapierFloor::new(&sim);
        assert_eq!(floor.world.colliders.len(), sim.world.colliders.len());
        let groups = |w: &PhysicsWorld| {
            let mut g: Vec<_> = w
                .colliders
                .iter()
                .map(|(_, c)| {
                    let i = c.collision_groups();
                    (
                        i.memberships.bits(),
                        i.filter.bits(),
                        c.shape().shape_type() as u8,
                    )
                })
                .collect();
            g.sort_unstable();
            g
        };
        assert_eq!(groups(&floor.world), groups(&sim.world));
        assert_eq!(floor.moved_links(), 9);
        for k in 0..200 {
            let v = [0.3, -0.2, 0.25, 0.3, -0.4, 0.3, 0.5].map(|x| x * (k as f64 * 0.02).sin());
            sim.command(&v, 1e-3);
            floor.follow(&sim);
            floor.step();
            for (real, here) in &floor.links {
                let a = sim.world.bodies[*real].position();
                let b = floor.world.bodies[*here].position();
                let d = (a.translation - b.translation).length();
                let r = a.rotation.dot(b.rotation).abs();
                assert!(
                    d < 1e-12 && r > 1.0 - 1e-12,
                    "step {k}: a link is {d} m away"
                );
            }
        }
        assert!(sim.q()[0].abs() > 1e-3, "the arm moved");
        assert!(
            floor.touching_pairs() >= 1,
            "the cube still rests on the table"
        );
    }
}
