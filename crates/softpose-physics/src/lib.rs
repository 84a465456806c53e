//! Physics settling with rapier3d: a static bin (floor and four walls) and one dynamic can, or
//! several objects together ([`bodies`]).
//!
//! `settle` builds a fresh world for every call, so it is a pure function of its input: the same
//! pose gives a bit-identical result.

pub mod bodies;
pub mod scene;

pub use bodies::Body;

use std::f32::consts::FRAC_PI_2;

use nalgebra::{Quaternion, Unit, Vector3};
use rapier3d::prelude::*;
use softpose_core::config::SceneConfig;
use softpose_core::{Error, Pose, Result};

/// Physics colliders of the bin are this thick (m), whatever the rendered thickness: thick slabs
/// and continuous collision detection together stop the can tunnelling through.
const SLAB: f32 = 0.2;

/// The outcome of one settle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settled {
    /// The resting pose (world frame).
    pub pose: Pose,
    /// Steps simulated (at most duration / dt).
    pub steps: usize,
    /// Whether the can fell asleep (came to rest) before the time ran out.
    pub asleep: bool,
}

/// Settles the can in the bin of one scene configuration; holds no world between calls.
#[derive(Clone, Debug)]
pub struct Physics {
    cfg: SceneConfig,
}

impl Physics {
    /// Checks `cfg` and keeps a copy of it.
    pub fn new(cfg: &SceneConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Physics { cfg: cfg.clone() })
    }

    /// The scene configuration it settles in.
    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    /// Drops the can at `start` (its pose before settling), simulates `physics.duration` seconds
    /// (stopping early once it sleeps, if so configured) and returns its resting pose.
    ///
    /// Errors: a non-finite start, a start whose centre is outside the bin, or a result whose
    /// centre left the bin ([`Error::OutOfBin`]).
    pub fn settle(&self, start: &Pose) -> Result<Settled> {
        start.check_finite()?;
        let t = start.translation();
        if !self.cfg.inside_bin(&t) {
            return Err(Error::InvalidPose(format!(
                "start position ({:.4}, {:.4}, {:.4}) m is outside the bin (|x| < {}, |y| < {}, \
                 {} < z < {})",
                t.x,
                t.y,
                t.z,
                self.cfg.bin.inner_half_x,
                self.cfg.bin.inner_half_y,
                self.cfg.bin.floor_top,
                self.cfg.bin.floor_top + self.cfg.bin.wall_height
            )));
        }
        if self.at_rest_on_the_floor(start) {
            return Ok(Settled {
                pose: *start,
                steps: 0,
                asleep: true,
            });
        }
        let p = &self.cfg.physics;
        let mut world = self.world();
        let o = &self.cfg.object;
        let body = self.dynamic_body(start);
        // rapier's cylinders run along local y; ours along local z.
        let collider = ColliderBuilder::cylinder(0.5 * o.height as f32, o.radius as f32)
            .rotation(Vector::new(FRAC_PI_2, 0.0, 0.0))
            .mass(o.mass as f32)
            .friction(o.friction as f32)
            .restitution(o.restitution as f32);
        let (handle, _) = world.insert(body, collider);

        let max_steps = (p.duration / p.dt).round().max(1.0) as usize;
        let mut steps = 0;
        let mut asleep = false;
        while steps < max_steps {
            world.step();
            steps += 1;
            if world.bodies[handle].is_sleeping() {
                asleep = true;
                if p.stop_when_asleep {
                    break;
                }
            } else {
                asleep = false;
            }
        }
        let pose = pose_of(&world.bodies[handle])?;
        if !self.cfg.inside_bin(&pose.translation()) {
            return Err(Error::OutOfBin(format!(
                "settled at ({:.4}, {:.4}, {:.4}) m",
                pose.translation().x,
                pose.translation().y,
                pose.translation().z
            )));
        }
        Ok(Settled {
            pose,
            steps,
            asleep,
        })
    }

    /// Whether `pose` is a can lying on the floor at its resting height (to 1 micrometre and
    /// 1 microradian of tilt) clear of the walls by a millimetre: then it is at rest and
    /// settling returns it unchanged. A lying cylinder is in neutral equilibrium; rapier's
    /// contact lets one placed exactly at rest roll 0.3-13 mm before it sleeps (measured), a
    /// numerical drift that would make the settled pose a jagged function of the start.
    pub fn at_rest_on_the_floor(&self, pose: &Pose) -> bool {
        let c = &self.cfg;
        let t = pose.translation();
        let a = pose.axis();
        if (t.z - c.resting_height()).abs() > 1e-6 || a.z.abs() > 1e-6 {
            return false;
        }
        let (r, h) = (c.object.radius, c.object.height);
        let half = |d: f64| d.abs() * h / 2.0 + r * (1.0 - d * d).max(0.0).sqrt();
        let margin = 1e-3;
        t.x.abs() + half(a.x) < c.bin.inner_half_x - margin
            && t.y.abs() + half(a.y) < c.bin.inner_half_y - margin
    }

    /// A fresh world with the configured gravity, step and solver, and the bin in it.
    fn world(&self) -> PhysicsWorld {
        let p = &self.cfg.physics;
        let mut world = PhysicsWorld {
            gravity: Vector::new(0.0, 0.0, -(p.gravity as f32)),
            ..Default::default()
        };
        world.integration_parameters.dt = p.dt as f32;
        world.integration_parameters.num_solver_iterations = p.solver_iterations;
        self.add_bin(&mut world);
        world
    }

    /// A dynamic body at `start` with the configured damping and collision detection.
    fn dynamic_body(&self, start: &Pose) -> RigidBodyBuilder {
        let p = &self.cfg.physics;
        RigidBodyBuilder::dynamic()
            .pose(to_rapier(&start.0))
            .ccd_enabled(p.ccd)
            .angular_damping(p.angular_damping as f32)
            .can_sleep(true)
    }

    fn add_bin(&self, world: &mut PhysicsWorld) {
        let b = &self.cfg.bin;
        let (hx, hy) = (b.inner_half_x as f32, b.inner_half_y as f32);
        let (z0, hgt) = (b.floor_top as f32, b.wall_height as f32);
        let h = SLAB * 0.5;
        let fixed = world.insert_body(RigidBodyBuilder::fixed());
        let friction = self.cfg.object.friction as f32;
        let mut slab = |half: Vector, centre: Vector| {
            let c = ColliderBuilder::cuboid(half.x, half.y, half.z)
                .translation(centre)
                .friction(friction);
            world.insert_collider(c, Some(fixed));
        };
        slab(
            Vector::new(hx + SLAB, hy + SLAB, h),
            Vector::new(0.0, 0.0, z0 - h),
        );
        let zc = z0 + 0.5 * hgt;
        let hz = 0.5 * hgt + SLAB;
        slab(Vector::new(h, hy + SLAB, hz), Vector::new(hx + h, 0.0, zc));
        slab(Vector::new(h, hy + SLAB, hz), Vector::new(-hx - h, 0.0, zc));
        slab(Vector::new(hx + SLAB, h, hz), Vector::new(0.0, hy + h, zc));
        slab(Vector::new(hx + SLAB, h, hz), Vector::new(0.0, -hy - h, zc));
    }
}

/// rapier's pose of an isometry (f32).
fn to_rapier(p: &nalgebra::Isometry3<f64>) -> rapier3d::math::Pose {
    let (t, q) = (p.translation.vector, p.rotation);
    rapier3d::math::Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// A body's pose; an error if the simulation diverged.
fn pose_of(b: &RigidBody) -> Result<Pose> {
    let (tr, rot) = (b.translation(), *b.rotation());
    Pose::from_parts(
        Vector3::new(tr.x as f64, tr.y as f64, tr.z as f64),
        Unit::new_normalize(Quaternion::new(
            rot.w as f64,
            rot.x as f64,
            rot.y as f64,
            rot.z as f64,
        )),
    )
    .map_err(|e| Error::Physics(format!("the simulation diverged: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn physics() -> Physics {
        Physics::new(&SceneConfig::default()).unwrap()
    }

    #[test]
    fn settle_is_deterministic_and_rests_on_the_floor() {
        let ph = physics();
        let cfg = ph.config().clone();
        for k in 0..12 {
            let x = -0.11 + 0.014 * k as f64;
            let y = 0.18 - 0.03 * k as f64;
            let yaw = 0.5 * k as f64;
            let start = Pose::lying(x, y, cfg.resting_height() + 0.01, yaw).unwrap();
            let a = ph.settle(&start).unwrap();
            let b = ph.settle(&start).unwrap();
            assert_eq!(a.pose.to_vec7(), b.pose.to_vec7(), "bit-identical");
            let z = a.pose.translation().z;
            assert!((z - cfg.resting_height()).abs() < 1e-3, "z = {z}");
            assert!(
                a.pose.tilt().to_degrees() < 2.0,
                "tilt {}",
                a.pose.tilt().to_degrees()
            );
            assert!(cfg.inside_bin(&a.pose.translation()));
            assert!(a.asleep, "a dropped can comes to rest within 1 s");
            assert!(a.steps < 240);
        }
    }

    #[test]
    fn a_fast_can_does_not_tunnel_through_the_floor() {
        let ph = physics();
        // Dropped from 0.19 m above the floor it hits at about 1.9 m/s: 8 mm per step at 240 Hz.
        let start = Pose::lying(0.0, 0.0, 0.2, 0.3).unwrap();
        let s = ph.settle(&start).unwrap();
        assert!((s.pose.translation().z - ph.config().resting_height()).abs() < 1e-3);
    }

    #[test]
    fn bad_starts_are_rejected() {
        let ph = physics();
        let nan = Pose(nalgebra::Isometry3::translation(f64::NAN, 0.0, 0.1));
        assert!(ph.settle(&nan).unwrap_err().to_string().contains("NaN"));
        // A can lying at rest clear of the walls is already settled; one touching a wall is not.
        let rest = ph.config().resting_height();
        let free = Pose::lying_rolled(0.01, -0.02, rest, 0.4, 1.1).unwrap();
        let s = ph.settle(&free).unwrap();
        assert_eq!((s.pose, s.steps), (free, 0));
        let at_wall = Pose::lying(ph.config().bin.inner_half_x - 0.02, 0.0, rest, 0.0).unwrap();
        assert!(!ph.at_rest_on_the_floor(&at_wall));
        assert!(ph.settle(&at_wall).unwrap().steps > 0);
        let out = Pose::lying(0.5, 0.0, 0.05, 0.0).unwrap();
        let e = ph.settle(&out).unwrap_err().to_string();
        assert!(e.contains("outside the bin"), "{e}");
        let below = Pose::lying(0.0, 0.0, -0.1, 0.0).unwrap();
        assert!(ph.settle(&below).is_err());
    }
}
