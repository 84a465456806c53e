//! Pose errors as users report them.

use serde::{Deserialize, Serialize};

use crate::Pose;
use crate::pose::angle_distance;

/// Errors of an estimate against the truth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseErrors {
    /// Euclidean distance of the positions (m).
    pub position: f64,
    /// Geodesic angle between the rotations (rad, [0, pi]).
    pub rotation: f64,
    /// Yaw difference wrapped to [0, pi] (rad).
    pub yaw: f64,
    /// Yaw difference modulo the can's half-turn symmetry, [0, pi/2] (rad).
    pub yaw_symmetric: f64,
}

impl PoseErrors {
    pub fn between(estimate: &Pose, truth: &Pose) -> Self {
        let yaw = angle_distance(estimate.yaw(), truth.yaw());
        PoseErrors {
            position: (estimate.translation() - truth.translation()).norm(),
            rotation: estimate.rotation().angle_to(&truth.rotation()),
            yaw,
            yaw_symmetric: yaw.min(std::f64::consts::PI - yaw),
        }
    }

    /// Component-wise mean.
    pub fn mean<'a>(all: impl IntoIterator<Item = &'a PoseErrors>) -> PoseErrors {
        let mut s = PoseErrors::default();
        let mut n = 0usize;
        for e in all {
            s.position += e.position;
            s.rotation += e.rotation;
            s.yaw += e.yaw;
            s.yaw_symmetric += e.yaw_symmetric;
            n += 1;
        }
        let n = n.max(1) as f64;
        PoseErrors {
            position: s.position / n,
            rotation: s.rotation / n,
            yaw: s.yaw / n,
            yaw_symmetric: s.yaw_symmetric / n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_of_known_offsets() {
        let a = Pose::lying(0.0, 0.0, 0.03, 0.1).unwrap();
        let b = Pose::lying(0.003, 0.004, 0.03, 0.1 + 3.0).unwrap();
        let e = PoseErrors::between(&a, &b);
        assert!((e.position - 0.005).abs() < 1e-12);
        assert!((e.yaw - 3.0).abs() < 1e-9);
        assert!((e.yaw_symmetric - (std::f64::consts::PI - 3.0)).abs() < 1e-9);
        // A lying can turned about the vertical by 3 rad: the geodesic angle is 3 rad.
        assert!((e.rotation - 3.0).abs() < 1e-9);
        let m = PoseErrors::mean(&[e, PoseErrors::default()]);
        assert!((m.position - 0.0025).abs() < 1e-12);
    }
}
