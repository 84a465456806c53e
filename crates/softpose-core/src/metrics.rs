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
    /// Angle between the can's axes (rad, [0, pi]): the rotation error that ignores the roll
    /// about the axis, which only the label's texture shows.
    #[serde(default)]
    pub axis: f64,
    /// Yaw difference wrapped to [0, pi] (rad).
    pub yaw: f64,
    /// Yaw difference modulo the can's half-turn symmetry, [0, pi/2] (rad).
    pub yaw_symmetric: f64,
}

impl PoseErrors {
    /// The errors of `estimate` against `truth`.
    pub fn between(estimate: &Pose, truth: &Pose) -> Self {
        let yaw = angle_distance(estimate.yaw(), truth.yaw());
        PoseErrors {
            position: (estimate.translation() - truth.translation()).norm(),
            rotation: estimate.rotation().angle_to(&truth.rotation()),
            axis: estimate.axis().angle(&truth.axis()),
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
            s.axis += e.axis;
            s.yaw += e.yaw;
            s.yaw_symmetric += e.yaw_symmetric;
            n += 1;
        }
        let n = n.max(1) as f64;
        PoseErrors {
            position: s.position / n,
            rotation: s.rotation / n,
            axis: s.axis / n,
            yaw: s.yaw / n,
            yaw_symmetric: s.yaw_symmetric / n,
        }
    }
}

/// The largest distance between two of `points` (a model's diameter, BOP's d of ADD(-S) recall
/// at 0.1 d).
pub fn diameter(points: &[nalgebra::Point3<f64>]) -> f64 {
    let mut d: f64 = 0.0;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            d = d.max((a - b).norm());
        }
    }
    d
}

/// ADD (BOP toolkit, Hinterstoisser et al.): the mean distance between the model's points moved
/// by the estimate and by the truth. `points` are in the object frame (metres).
pub fn add(estimate: &Pose, truth: &Pose, points: &[nalgebra::Point3<f64>]) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    points
        .iter()
        .map(|p| (estimate.0 * p - truth.0 * p).norm())
        .sum::<f64>()
        / points.len() as f64
}

/// ADD-S: for each point moved by the estimate, the distance to the *nearest* point moved by the
/// truth, averaged; the metric for objects whose shape (here the silhouette) is symmetric.
/// O(n^2) in the points: pass a subsample of a big mesh.
pub fn add_s(estimate: &Pose, truth: &Pose, points: &[nalgebra::Point3<f64>]) -> f64 {
    if points.is_empty() {
        return f64::NAN;
    }
    let moved: Vec<_> = points.iter().map(|p| truth.0 * p).collect();
    points
        .iter()
        .map(|p| {
            let e = estimate.0 * p;
            moved
                .iter()
                .map(|q| (e - q).norm_squared())
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        })
        .sum::<f64>()
        / points.len() as f64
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

    #[test]
    fn add_and_add_s_of_known_motions() {
        use nalgebra::Point3;
        // The two ends of a 0.1 m axis, and a point on the axis.
        let pts = [
            Point3::new(0.0, 0.0, -0.05),
            Point3::new(0.0, 0.0, 0.05),
            Point3::origin(),
        ];
        let truth = Pose::lying(0.0, 0.0, 0.03, 0.0).unwrap();
        // A pure 2 mm shift: every point moves 2 mm, for both metrics.
        let shifted = Pose::lying(0.002, 0.0, 0.03, 0.0).unwrap();
        assert!((add(&shifted, &truth, &pts) - 0.002).abs() < 1e-12);
        assert!(add_s(&shifted, &truth, &pts) <= 0.002 + 1e-12);
        // A half turn about the vertical swaps the ends: ADD is 2/3 of the axis length
        // (0.1, 0.1 and 0), ADD-S is 0 (the point set maps onto itself).
        let flipped = Pose::lying(0.0, 0.0, 0.03, std::f64::consts::PI).unwrap();
        assert!((add(&flipped, &truth, &pts) - 0.2 / 3.0).abs() < 1e-9);
        assert!(add_s(&flipped, &truth, &pts) < 1e-9);
    }
}
