//! The scene generator: the can dropped at a uniform random x, y and yaw, lying on its side a
//! little above the floor, then settled.

use rand::Rng;
use softpose_core::{Pose, Result, rng};

use crate::{Physics, Settled};

/// One generated scene: where the can was dropped and where it came to rest.
#[derive(Clone, Copy, Debug)]
pub struct Scene {
    pub seed: u64,
    pub index: u64,
    pub spawn: Pose,
    pub settled: Settled,
}

impl Physics {
    /// A random lying spawn pose from the configured ranges (x, y uniform, yaw uniform in
    /// [0, 2 pi), lowest point `drop_height` above the floor).
    pub fn spawn_pose(&self, rng: &mut impl Rng) -> Result<Pose> {
        let s = &self.config().spawn;
        let x = rng.random_range(s.x_range[0]..=s.x_range[1]);
        let y = rng.random_range(s.y_range[0]..=s.y_range[1]);
        let yaw = rng.random_range(0.0..std::f64::consts::TAU);
        Pose::lying(x, y, self.config().resting_height() + s.drop_height, yaw)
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
