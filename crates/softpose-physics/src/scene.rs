//! The scene generator: the can dropped at a uniform random x, y and yaw, lying on its side a
//! little above the floor, then settled.

use rand::Rng;
use softpose_core::config::{SpawnOrientation, SpawnRoll};
use softpose_core::{Pose, Result, rng};

use crate::{Physics, Settled};

/// One generated scene: where the can was dropped and where it came to rest.
#[derive(Clone, Copy, Debug)]
pub struct Scene {
    /// The dataset's seed.
    pub seed: u64,
    /// Scene number within the dataset; the draws depend on `seed` and `index` alone.
    pub index: u64,
    /// Where the can was dropped (its pose before settling).
    pub spawn: Pose,
    /// Where and how it came to rest.
    pub settled: Settled,
}

/// A uniform random rotation (Shoemake's method).
pub(crate) fn uniform_rotation(rng: &mut impl Rng) -> nalgebra::UnitQuaternion<f64> {
    let (u1, u2, u3): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    ))
}

impl Physics {
    /// A random lying spawn pose from the configured ranges (x, y uniform, yaw uniform in
    /// [0, 2 pi), then roll uniform in [0, 2 pi) unless fixed; lowest point `drop_height` above
    /// the floor). The roll is drawn last, so a fixed-roll scene is the write-up's scene of the
    /// same seed and index.
    pub fn spawn_pose(&self, rng: &mut impl Rng) -> Result<Pose> {
        let s = &self.config().spawn;
        if s.orientation == SpawnOrientation::Full {
            return self.spawn_full(rng);
        }
        let x = rng.random_range(s.x_range[0]..=s.x_range[1]);
        let y = rng.random_range(s.y_range[0]..=s.y_range[1]);
        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
        let roll = match s.roll {
            SpawnRoll::Uniform => rng.random_range(0.0..std::f64::consts::TAU),
            SpawnRoll::Fixed => 0.0,
        };
        let z = self.config().resting_height() + s.drop_height;
        Pose::lying_rolled(x, y, z, yaw, roll)
    }

    /// A uniform random orientation (Shoemake's method) anywhere over the floor where the tilted
    /// can clears the walls, its lowest point `drop_height` above the floor.
    fn spawn_full(&self, rng: &mut impl Rng) -> Result<Pose> {
        let c = self.config();
        let rot = uniform_rotation(rng);
        let axis = rot * nalgebra::Vector3::z();
        let (r, h) = (c.object.radius, c.object.height);
        // Half-extent of the cylinder along a world axis with direction cosine `d` to its axis.
        let half = |d: f64| d.abs() * h / 2.0 + r * (1.0 - d * d).max(0.0).sqrt();
        let extent = half(axis.z);
        let (hx, hy) = (
            c.bin.inner_half_x - half(axis.x),
            c.bin.inner_half_y - half(axis.y),
        );
        let x = rng.random_range(-hx..=hx);
        let y = rng.random_range(-hy..=hy);
        Pose::from_parts(
            nalgebra::Vector3::new(x, y, c.bin.floor_top + extent + c.spawn.drop_height),
            rot,
        )
    }

    /// Scene `index` of the dataset with `seed`: a pure function of (seed, index), whatever
    /// other scenes are made, so shards of a dataset are reproducible on their own.
    pub fn generate(&self, seed: u64, index: u64) -> Result<Scene> {
        let mut r = rng::seeded(seed, index);
        let spawn = self.spawn_pose(&mut r)?;
        let settled = self.settle(&spawn)?;
        Ok(Scene {
            seed,
            index,
            spawn,
            settled,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softpose_core::SceneConfig;

    #[test]
    fn scenes_are_reproducible_and_vary() {
        let ph = Physics::new(&SceneConfig::default()).unwrap();
        let a = ph.generate(5, 3).unwrap();
        let b = ph.generate(5, 3).unwrap();
        let c = ph.generate(5, 4).unwrap();
        assert_eq!(a.settled.pose.to_vec7(), b.settled.pose.to_vec7());
        assert_ne!(a.spawn.to_vec7(), c.spawn.to_vec7());
        let s = &ph.config().spawn;
        for i in 0..40 {
            let sc = ph.generate(11, i).unwrap();
            let t = sc.spawn.translation();
            assert!((s.x_range[0]..=s.x_range[1]).contains(&t.x));
            assert!((s.y_range[0]..=s.y_range[1]).contains(&t.y));
            assert!(sc.spawn.tilt() < 1e-9);
            let rest = sc.settled.pose.translation();
            assert!((rest.z - ph.config().resting_height()).abs() < 1e-3);
            // Settling rolls the can a little but does not carry it far.
            assert!(
                (rest.xy() - t.xy()).norm() < 0.05,
                "moved {:?} -> {:?}",
                t,
                rest
            );
        }
    }
}

/// How a settled can rests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestKind {
    /// Axis within 10 degrees of horizontal.
    Side,
    /// Axis within 10 degrees of vertical, the object's +z end up.
    UprightTopUp,
    /// Axis within 10 degrees of vertical, the object's +z end down.
    UprightTopDown,
    /// Anything between: leaning (against a wall, in this bin).
    Leaning,
}

impl RestKind {
    /// How a can at `pose` rests, from the angle of its axis to the vertical.
    pub fn of(pose: &Pose) -> RestKind {
        let a = pose.rotation() * nalgebra::Vector3::z();
        let ten = 10f64.to_radians();
        if a.z.abs() <= ten.sin() {
            RestKind::Side
        } else if a.z >= ten.cos() {
            RestKind::UprightTopUp
        } else if a.z <= -ten.cos() {
            RestKind::UprightTopDown
        } else {
            RestKind::Leaning
        }
    }
}

#[cfg(test)]
mod roll_tests {
    use super::*;
    use softpose_core::SceneConfig;
    use softpose_core::config::SpawnRoll;
    use softpose_core::pose::angle_distance;

    /// Lying scenes come at every roll and physics keeps it (a can on its side rests at any
    /// roll); fixed-roll scenes are the write-up's: roll 0 and otherwise the same draws.
    #[test]
    fn lying_scenes_rest_at_any_roll_and_fixed_roll_keeps_the_write_ups() {
        let ph = Physics::new(&SceneConfig::default()).unwrap();
        let mut fixed_cfg = SceneConfig::default();
        fixed_cfg.spawn.roll = SpawnRoll::Fixed;
        let fixed = Physics::new(&fixed_cfg).unwrap();
        let mut bins = [0usize; 4];
        for i in 0..40 {
            let sc = ph.generate(7, i).unwrap();
            let f = fixed.generate(7, i).unwrap();
            assert_eq!(sc.spawn.translation(), f.spawn.translation());
            assert!(angle_distance(sc.spawn.yaw(), f.spawn.yaw()) < 1e-12);
            assert!(f.spawn.roll().abs() < 1e-12);
            let r = sc.settled.pose.roll();
            bins[((r + std::f64::consts::PI) / std::f64::consts::FRAC_PI_2).min(3.0) as usize] += 1;
            // Settling rolls the can by the distance it travels over its radius, no more.
            let travel = (sc.settled.pose.translation() - sc.spawn.translation())
                .xy()
                .norm();
            let turned = angle_distance(r, sc.spawn.roll());
            assert!(
                turned < travel / ph.config().object.radius + 0.05,
                "{i}: {turned} {travel}"
            );
        }
        assert!(bins.iter().all(|&b| b >= 5), "rolls by quarter: {bins:?}");
    }
}

#[cfg(test)]
mod full_tests {
    use super::*;
    use softpose_core::SceneConfig;

    #[test]
    fn full_mode_scenes_rest_every_way() {
        let mut cfg = SceneConfig::default();
        cfg.spawn.orientation = SpawnOrientation::Full;
        let ph = Physics::new(&cfg).unwrap();
        let mut counts = std::collections::BTreeMap::new();
        for i in 0..200 {
            let sc = ph.generate(3, i).unwrap();
            *counts
                .entry(format!("{:?}", RestKind::of(&sc.settled.pose)))
                .or_insert(0) += 1;
        }
        eprintln!("rest kinds over 200 full-mode scenes (seed 3): {counts:?}");
        for kind in ["Side", "UprightTopUp", "UprightTopDown", "Leaning"] {
            assert!(
                counts.get(kind).copied().unwrap_or(0) > 0,
                "{kind} never occurred: {counts:?}"
            );
        }
    }
}
