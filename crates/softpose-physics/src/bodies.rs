//! Several objects dropped into the bin together: each a rigid body of one or more collision
//! shapes, settled jointly so they come to rest in contact (stacked, leaning, touching).

use nalgebra::{Isometry3, Vector3};
use rapier3d::prelude::*;
use softpose_core::config::ObjectConfig;
use softpose_core::shape::Shape;
use softpose_core::{Error, Pose, Result};

use crate::{Physics, Settled};

/// A rigid object physics can drop: collision shapes placed in its object frame, its mass and
/// its contact.
#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    /// Object-from-shape poses and the shapes; the mass is spread over them by volume.
    pub shapes: Vec<(Isometry3<f64>, Shape)>,
    /// Mass (kg).
    pub mass: f64,
    /// Coulomb friction.
    pub friction: f64,
    /// Restitution in [0, 1].
    pub restitution: f64,
}

impl Body {
    /// A body after checking it: at least one shape, every dimension at least 1 mm, a positive
    /// mass, friction at least 0 and restitution in [0, 1].
    pub fn new(
        shapes: Vec<(Isometry3<f64>, Shape)>,
        mass: f64,
        friction: f64,
        restitution: f64,
    ) -> Result<Body> {
        if shapes.is_empty() {
            return Err(Error::Config(
                "a body needs at least one collision shape".into(),
            ));
        }
        if let Some((_, s)) = shapes.iter().find(|(_, s)| !s.at_least(1e-3)) {
            return Err(Error::Config(format!(
                "collision shape {s:?} is under 1 mm or not finite"
            )));
        }
        if !(mass.is_finite() && mass > 0.0) {
            return Err(Error::Config(format!("body mass {mass} must be > 0")));
        }
        if !(friction.is_finite() && friction >= 0.0 && (0.0..=1.0).contains(&restitution)) {
            return Err(Error::Config(format!(
                "friction {friction} must be >= 0 and restitution {restitution} in [0, 1]"
            )));
        }
        Ok(Body {
            shapes,
            mass,
            friction,
            restitution,
        })
    }

    /// The scene configuration's object: a cylinder along local z, as [`Physics::settle`]
    /// simulates it.
    pub fn can(o: &ObjectConfig) -> Body {
        Body {
            shapes: vec![(
                Isometry3::identity(),
                Shape::Cylinder {
                    radius: o.radius,
                    length: o.height,
                },
            )],
            mass: o.mass,
            friction: o.friction,
            restitution: o.restitution,
        }
    }
}

/// Several bodies dropped together: where each was dropped and where it came to rest.
#[derive(Clone, Debug, PartialEq)]
pub struct Together {
    /// The dataset's seed.
    pub seed: u64,
    /// Scene number within the dataset.
    pub index: u64,
    /// Each body's pose before settling, in order.
    pub spawns: Vec<Pose>,
    /// Each body's resting pose.
    pub settled: Vec<Settled>,
}

/// Clutter scenes drop their bodies over a disc of this radius (m) so that they pile up.
pub const PILE_RADIUS: f64 = 0.08;

/// How far above the walls a start may be (m).
const MAX_DROP: f64 = 1.0;

/// Draws tried for one scene before giving up, when bodies leave the bin.
const TOGETHER_TRIES: u64 = 8;
/// Simulated time (s) a generated pile gets to come to rest, stopping earlier once every body
/// sleeps (with `physics.stop_when_asleep`). Objects dropped one above another land seconds
/// apart, and `physics.duration` (1 s, one can's) left some still moving: settling such a
/// "truth" again moved it by up to 7 mm.
pub const PILE_SETTLE_SECONDS: f64 = 5.0;

impl Body {
    /// Radius (m) of a sphere about the object frame's origin that holds every shape.
    pub fn bounding_radius(&self) -> f64 {
        self.shapes
            .iter()
            .map(|(p, s)| p.translation.vector.norm() + s.bounding_radius())
            .fold(0.0, f64::max)
    }
}

fn collider(place: &Isometry3<f64>, shape: &Shape) -> ColliderBuilder {
    let b = match *shape {
        Shape::Box([x, y, z]) => {
            ColliderBuilder::cuboid(0.5 * x as f32, 0.5 * y as f32, 0.5 * z as f32)
        }
        // rapier's cylinders run along local y; ours along local z.
        Shape::Cylinder { radius, length } => {
            let along_z = Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2);
            return ColliderBuilder::cylinder(0.5 * length as f32, radius as f32)
                .position(crate::to_rapier(&(place * along_z)));
        }
        Shape::Sphere(r) => ColliderBuilder::ball(r as f32),
    };
    b.position(crate::to_rapier(place))
}

impl Physics {
    /// Drops every body of `bodies` at its pose in `starts` (the same length) at once,
    /// simulates `physics.duration` seconds (stopping early once all sleep, if so configured) and
    /// returns each one's resting pose, in order. Bodies push each other: one that lands on
    /// another may move it.
    ///
    /// Errors: lengths that differ, a non-finite start or one whose centre is outside the bin, a
    /// result whose centre left the bin ([`Error::OutOfBin`], naming the body).
    pub fn settle_together(&self, bodies: &[Body], starts: &[Pose]) -> Result<Vec<Settled>> {
        self.settle_together_for(bodies, starts, self.cfg.physics.duration)
    }

    /// [`Physics::settle_together`] for up to `seconds` of simulated time.
    pub fn settle_together_for(
        &self,
        bodies: &[Body],
        starts: &[Pose],
        seconds: f64,
    ) -> Result<Vec<Settled>> {
        self.settle_on(bodies, starts, &vec![false; bodies.len()], seconds)
    }

    /// [`Physics::settle_together_for`] with the bodies marked in `fixed` held where they
    /// start (they push the others but do not move; each is returned at its start): for
    /// dropping one object onto others already placed.
    pub fn settle_on(
        &self,
        bodies: &[Body],
        starts: &[Pose],
        fixed: &[bool],
        seconds: f64,
    ) -> Result<Vec<Settled>> {
        if fixed.len() != bodies.len() {
            return Err(Error::Usage(format!(
                "{} bodies and {} fixed flags: give one flag per body",
                bodies.len(),
                fixed.len()
            )));
        }
        if bodies.len() != starts.len() || bodies.is_empty() {
            return Err(Error::Usage(format!(
                "{} bodies and {} start poses: give one pose per body, at least one",
                bodies.len(),
                starts.len()
            )));
        }
        // Starts may be above the walls (dropped into the bin), not beside or below it.
        let b = &self.cfg.bin;
        for (i, s) in starts.iter().enumerate() {
            s.check_finite()?;
            let t = s.translation();
            if t.x.abs() >= b.inner_half_x
                || t.y.abs() >= b.inner_half_y
                || t.z <= b.floor_top
                || t.z > b.floor_top + b.wall_height + MAX_DROP
            {
                return Err(Error::InvalidPose(format!(
                    "body {i}'s start centre {:?} m is outside the bin (or more than {MAX_DROP} m \
                     above its walls)",
                    t.as_slice()
                )));
            }
        }
        let p = &self.cfg.physics;
        let mut world = self.world();
        let mut handles = Vec::with_capacity(bodies.len());
        for ((body, start), &fix) in bodies.iter().zip(starts).zip(fixed) {
            let builder = if fix {
                rapier3d::prelude::RigidBodyBuilder::fixed().pose(crate::to_rapier(&start.0))
            } else {
                self.dynamic_body(start)
            };
            let h = world.insert_body(builder);
            let volume: f64 = body.shapes.iter().map(|(_, s)| s.volume()).sum();
            for (place, shape) in &body.shapes {
                let c = collider(place, shape)
                    .mass((body.mass * shape.volume() / volume) as f32)
                    .friction(body.friction as f32)
                    .restitution(body.restitution as f32);
                world.insert_collider(c, Some(h));
            }
            handles.push(h);
        }
        if !(seconds.is_finite() && seconds > 0.0 && seconds / p.dt <= 1e6) {
            return Err(Error::Config(format!(
                "settling needs a positive simulated time of at most 1,000,000 steps, not {seconds} s"
            )));
        }
        let max_steps = (seconds / p.dt).round().max(1.0) as usize;
        let (mut steps, mut asleep) = (0, false);
        while steps < max_steps {
            world.step();
            steps += 1;
            asleep = handles
                .iter()
                .zip(fixed)
                .all(|(&h, &fix)| fix || world.bodies[h].is_sleeping());
            if asleep && p.stop_when_asleep {
                break;
            }
        }
        handles
            .iter()
            .enumerate()
            .map(|(i, &h)| {
                let b = &world.bodies[h];
                if fixed[i] {
                    return Ok(Settled {
                        pose: starts[i],
                        steps,
                        asleep: true,
                    });
                }
                let pose = crate::pose_of(b)?;
                if !self.cfg.inside_bin(&pose.translation()) {
                    return Err(Error::OutOfBin(format!(
                        "body {i} settled at {:?} m",
                        pose.translation().as_slice()
                    )));
                }
                Ok(Settled {
                    pose,
                    steps,
                    asleep: b.is_sleeping(),
                })
            })
            .collect::<Result<Vec<_>>>()
            .map(|mut v| {
                for s in &mut v {
                    s.asleep = s.asleep && asleep;
                }
                v
            })
    }
}

impl Physics {
    /// Scene `index` of `seed` with these bodies: each dropped at a uniform random orientation,
    /// at a uniform point of a disc of [`PILE_RADIUS`] around a random centre (kept where its
    /// bounding sphere clears the walls), the bodies stacked in height in a random order so that
    /// no two overlap at the start (`spawn.drop_height` between bounding
    /// spheres), then settled together for up to [`PILE_SETTLE_SECONDS`]. A pure function of
    /// (seed, index); a draw whose settle leaves the bin is drawn again, up to 8 times.
    pub fn generate_together(&self, bodies: &[Body], seed: u64, index: u64) -> Result<Together> {
        let c = &self.cfg;
        let mut last = None;
        for attempt in 0..TOGETHER_TRIES {
            let mut r = softpose_core::rng::seeded(seed ^ attempt.wrapping_mul(0x9e37_79b9), index);
            // The stacking order is drawn too: the first body dropped lands lowest and is the
            // one most often covered.
            let mut order: Vec<usize> = (0..bodies.len()).collect();
            {
                use rand::seq::SliceRandom as _;
                order.shuffle(&mut r);
            }
            use rand::Rng as _;
            // A pile: every body over a disc of PILE_RADIUS around a centre drawn where the disc
            // fits, so they land on and against each other.
            let (px, py) = (
                (c.bin.inner_half_x - PILE_RADIUS).max(0.0),
                (c.bin.inner_half_y - PILE_RADIUS).max(0.0),
            );
            let centre = (r.random_range(-px..=px), r.random_range(-py..=py));
            let mut z = c.bin.floor_top;
            let mut spawns = vec![Pose::identity(); bodies.len()];
            for &i in &order {
                let rad = bodies[i].bounding_radius();
                let (hx, hy) = (
                    (c.bin.inner_half_x - rad).max(0.0),
                    (c.bin.inner_half_y - rad).max(0.0),
                );
                let (dist, angle) = (
                    PILE_RADIUS * r.random::<f64>().sqrt(),
                    r.random_range(0.0..std::f64::consts::TAU),
                );
                let x = (centre.0 + dist * angle.cos()).clamp(-hx, hx);
                let y = (centre.1 + dist * angle.sin()).clamp(-hy, hy);
                let rot = crate::scene::uniform_rotation(&mut r);
                z += c.spawn.drop_height + rad;
                spawns[i] = Pose::from_parts(Vector3::new(x, y, z), rot)?;
                z += rad;
            }
            if z > c.bin.floor_top + c.bin.wall_height + MAX_DROP {
                return Err(Error::Config(format!(
                    "{} bodies stacked for the drop reach {z:.2} m: too many for this bin",
                    bodies.len()
                )));
            }
            match self.settle_together_for(
                bodies,
                &spawns,
                PILE_SETTLE_SECONDS.max(c.physics.duration),
            ) {
                Ok(settled) => {
                    return Ok(Together {
                        seed,
                        index,
                        spawns,
                        settled,
                    });
                }
                Err(e @ Error::OutOfBin(_)) => last = Some(e),
                Err(e) => return Err(e),
            }
        }
        Err(last.expect("at least one attempt"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softpose_core::SceneConfig;

    fn physics() -> Physics {
        Physics::new(&SceneConfig::default()).unwrap()
    }

    fn crate_box() -> Body {
        Body::new(
            vec![(Isometry3::identity(), Shape::Box([0.16, 0.21, 0.066]))],
            0.411,
            0.6,
            0.0,
        )
        .unwrap()
    }

    /// The lowest point of a box body at `pose` (m).
    fn lowest_of_box(pose: &Pose, size: [f64; 3]) -> f64 {
        let mut z = f64::INFINITY;
        for c in 0..8 {
            let corner = Vector3::new(
                if c & 1 == 0 { -0.5 } else { 0.5 } * size[0],
                if c & 2 == 0 { -0.5 } else { 0.5 } * size[1],
                if c & 4 == 0 { -0.5 } else { 0.5 } * size[2],
            );
            z = z.min((pose.0 * nalgebra::Point3::from(corner)).z);
        }
        z
    }

    /// A generated pile is at rest: every body asleep, and settling it again moves the bodies
    /// by under half a millimetre on average and none by 3 mm (what joint inference's target
    /// relies on: the truth is nearly a fixed point of its settling; a can may still roll a
    /// little, 1.8 mm at most here).
    #[test]
    fn generated_piles_come_to_rest() {
        let ph = physics();
        let cfg = ph.config().clone();
        let can = Body::can(&cfg.object);
        let bodies = [can.clone(), crate_box(), can.clone(), can];
        let (mut worst, mut sum, mut n): (f64, f64, usize) = (0.0, 0.0, 0);
        for index in 0..4 {
            let scene = ph.generate_together(&bodies, 17, index).unwrap();
            assert!(
                scene.settled.iter().all(|s| s.asleep),
                "scene {index}: a body still moves"
            );
            let truth: Vec<Pose> = scene.settled.iter().map(|s| s.pose).collect();
            let again = ph.settle_together(&bodies, &truth).unwrap();
            for (a, t) in again.iter().zip(&truth) {
                let d = (a.pose.translation() - t.translation()).norm();
                (worst, sum, n) = (worst.max(d), sum + d, n + 1);
            }
        }
        let mean = sum / n as f64;
        eprintln!(
            "settling a generated pile again moves a body {mean:.2e} m on average, {worst:.2e} at most"
        );
        assert!(worst < 3e-3 && mean < 5e-4, "{worst} {mean}");
        let e = ph
            .settle_together_for(
                &bodies[..1],
                &[Pose::lying(0.0, 0.0, 0.1, 0.0).unwrap()],
                0.0,
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("positive simulated time"), "{e}");
    }

    #[test]
    fn a_box_dropped_on_a_can_rests_on_it_and_both_stay_in_the_bin() {
        let ph = physics();
        let cfg = ph.config().clone();
        let can = Body::can(&cfg.object);
        let can_start = Pose::lying(0.0, 0.0, cfg.resting_height() + 0.005, 0.3).unwrap();
        // The box flat, 8 cm above the can, over it.
        let box_start = Pose::from_parts(
            Vector3::new(0.01, 0.0, 0.17),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
        )
        .unwrap();
        let bodies = [can.clone(), crate_box()];
        let starts = [can_start, box_start];
        let a = ph.settle_together(&bodies, &starts).unwrap();
        let b = ph.settle_together(&bodies, &starts).unwrap();
        assert_eq!(a, b, "bit-identical");
        let (can_end, box_end) = (a[0].pose, a[1].pose);
        // The box does not fall through the can nor the floor: its lowest corner is above the
        // floor, and it came to rest higher than it would on the floor alone, or beside the can.
        let floor = cfg.bin.floor_top;
        let low = lowest_of_box(&box_end, [0.16, 0.21, 0.066]);
        assert!(
            low > floor - 0.002,
            "box corner {low} below the floor {floor}"
        );
        let on_can = box_end.translation().z > floor + 0.033 + 0.01;
        let beside = (box_end.translation().xy() - can_end.translation().xy()).norm() > 0.08;
        assert!(on_can || beside, "box {box_end} can {can_end}");
        // The can was pushed, not passed through: it still lies on the floor.
        assert!((can_end.translation().z - cfg.resting_height()).abs() < 0.004);
        // Alone, the can would not have moved at all (it starts 5 mm above rest, clear of walls).
        let alone = ph.settle_together(&[can], &[can_start]).unwrap()[0].pose;
        assert!((alone.translation().xy() - can_start.translation().xy()).norm() < 0.005);
        // (Neither sleeps within the default second: a pushed can rolls on, rapier having no
        // rolling resistance.)
    }

    /// A box dropped onto a can held still rests on it, and the can does not move, where the
    /// same drop with the can free moves the can.
    #[test]
    fn a_body_held_still_does_not_move_under_one_dropped_on_it() {
        let ph = physics();
        let cfg = ph.config().clone();
        let can = Body::can(&cfg.object);
        let can_start = Pose::lying(0.0, 0.0, cfg.resting_height() + 0.005, 0.3).unwrap();
        let box_start = Pose::from_parts(
            Vector3::new(0.01, 0.0, 0.17),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
        )
        .unwrap();
        let bodies = [can.clone(), crate_box()];
        let starts = [can_start, box_start];
        let held = ph
            .settle_on(&bodies, &starts, &[true, false], cfg.physics.duration)
            .unwrap();
        assert_eq!(held[0].pose, can_start);
        let low = lowest_of_box(&held[1].pose, [0.16, 0.21, 0.066]);
        assert!(
            low > cfg.bin.floor_top - 0.002,
            "box corner {low} under the floor"
        );
        assert!(held[1].pose.translation().z < box_start.translation().z - 0.03);
        let free = ph.settle_together(&bodies, &starts).unwrap();
        assert!(
            (free[0].pose.translation() - can_start.translation()).norm() > 1e-3,
            "the free can should have been pushed"
        );
        let e = ph
            .settle_on(&bodies, &starts, &[true], 1.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("one flag per body"), "{e}");
    }

    #[test]
    fn generated_clutter_is_reproducible_and_rests_in_the_bin() {
        let ph = physics();
        let cfg = ph.config().clone();
        let bodies = [Body::can(&cfg.object), crate_box(), Body::can(&cfg.object)];
        let a = ph.generate_together(&bodies, 3, 1).unwrap();
        assert_eq!(a, ph.generate_together(&bodies, 3, 1).unwrap());
        assert_ne!(
            a.spawns,
            ph.generate_together(&bodies, 3, 2).unwrap().spawns
        );
        for s in &a.settled {
            let t = s.pose.translation();
            assert!(cfg.inside_bin(&t), "{t}");
            // Fell: every body ends lower than it was dropped.
        }
        for (sp, s) in a.spawns.iter().zip(&a.settled) {
            assert!(s.pose.translation().z < sp.translation().z);
        }
        // Dropped stacked: no two bounding spheres overlap at the start.
        for i in 0..3 {
            for j in i + 1..3 {
                let d = (a.spawns[i].translation() - a.spawns[j].translation()).norm();
                assert!(d > bodies[i].bounding_radius() + bodies[j].bounding_radius());
            }
        }
    }

    #[test]
    fn one_can_alone_settles_as_settle_does() {
        let ph = physics();
        let cfg = ph.config().clone();
        let start = Pose::lying(0.05, -0.1, 0.12, 1.0).unwrap();
        let one = ph.settle(&start).unwrap().pose;
        let together = ph
            .settle_together(&[Body::can(&cfg.object)], &[start])
            .unwrap()[0]
            .pose;
        assert!((one.translation() - together.translation()).norm() < 1e-4);
        assert!(one.rotation().angle_to(&together.rotation()) < 1e-3);
    }

    #[test]
    fn bad_bodies_and_starts_say_what_is_wrong() {
        let ph = physics();
        let e = Body::new(vec![], 1.0, 0.5, 0.0).unwrap_err().to_string();
        assert!(e.contains("at least one"), "{e}");
        let tiny = vec![(Isometry3::identity(), Shape::Sphere(1e-7))];
        assert!(
            Body::new(tiny, 1.0, 0.5, 0.0)
                .unwrap_err()
                .to_string()
                .contains("1 mm")
        );
        let e = ph
            .settle_together(&[crate_box()], &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("one pose per body"), "{e}");
        let out = Pose::lying(0.5, 0.0, 0.1, 0.0).unwrap();
        let e = ph
            .settle_together(&[crate_box()], &[out])
            .unwrap_err()
            .to_string();
        assert!(e.contains("body 0") && e.contains("outside the bin"), "{e}");
    }
}
