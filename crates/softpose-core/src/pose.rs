//! Rigid object poses: object frame to world frame.
//!
//! The object frame of every mesh softpose uses has its symmetry axis along local +z and its centre
//! of mass at the origin. The 7-vector is the write-up's `[x, y, z, qw, qx, qy, qz]`, with metres and
//! a unit quaternion written with `qw >= 0`.

use nalgebra::{Isometry3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

use crate::{Error, Result};

/// A world-from-object rigid transform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose(pub Isometry3<f64>);

/// Axes within this angle (rad) of the vertical use the poles' chart of [`Pose::axis_frame`].
pub const POLE_CHART: f64 = 0.3;

/// Quaternions whose norm differs from 1 by more than this are rejected rather than normalised.
const QUAT_NORM_TOLERANCE: f64 = 1e-3;

impl Pose {
    /// The object frame equal to the world frame.
    pub fn identity() -> Self {
        Pose(Isometry3::identity())
    }

    /// A pose from a world-frame translation (metres) and a rotation; an error if any number is
    /// not finite.
    pub fn from_parts(translation: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Result<Self> {
        let p = Pose(Isometry3::from_parts(
            Translation3::from(translation),
            rotation,
        ));
        p.check_finite()?;
        Ok(p)
    }

    /// The write-up's lying mode: the can's axis horizontal, turned by `yaw` about world +z.
    /// At yaw 0 the can's +z axis points along world -y.
    pub fn lying(x: f64, y: f64, z: f64, yaw: f64) -> Result<Self> {
        Self::from_parts(Vector3::new(x, y, z), Self::lying_rotation(yaw))
    }

    /// The rotation of [`Pose::lying`]: a quarter turn about world +x (the can's +z to world -y),
    /// then `yaw` about world +z.
    pub fn lying_rotation(yaw: f64) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2)
    }

    /// A lying can turned by `roll` about its own axis: `lying_rotation(yaw) Rz(roll)`. Roll 0
    /// is [`Pose::lying`]'s (the write-up's fixed roll).
    pub fn lying_rolled(x: f64, y: f64, z: f64, yaw: f64, roll: f64) -> Result<Self> {
        Self::from_parts(
            Vector3::new(x, y, z),
            Self::lying_rotation(yaw) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll),
        )
    }

    /// Reads `[x, y, z, qw, qx, qy, qz]`. The quaternion must be unit length (to 1e-3); it is then
    /// renormalised. Non-finite numbers are rejected.
    pub fn from_vec7(v: &[f64]) -> Result<Self> {
        if v.len() != 7 {
            return Err(Error::InvalidPose(format!(
                "expected 7 numbers [x, y, z, qw, qx, qy, qz], got {}",
                v.len()
            )));
        }
        if let Some(i) = v.iter().position(|c| !c.is_finite()) {
            return Err(Error::InvalidPose(format!(
                "component {i} of {v:?} is not a finite number"
            )));
        }
        let q = Quaternion::new(v[3], v[4], v[5], v[6]);
        let n = q.norm();
        if (n - 1.0).abs() > QUAT_NORM_TOLERANCE {
            return Err(Error::InvalidPose(format!(
                "quaternion (qw, qx, qy, qz) = ({}, {}, {}, {}) has norm {n:.6}, expected 1",
                v[3], v[4], v[5], v[6]
            )));
        }
        Self::from_parts(Vector3::new(v[0], v[1], v[2]), Unit::new_normalize(q))
    }

    /// Parses comma-separated numbers, as given on the command line.
    pub fn parse(s: &str) -> Result<Self> {
        let v: std::result::Result<Vec<f64>, _> =
            s.split(',').map(|t| t.trim().parse::<f64>()).collect();
        let v = v.map_err(|e| {
            Error::InvalidPose(format!(
                "{s:?} is not 7 comma-separated numbers x,y,z,qw,qx,qy,qz ({e})"
            ))
        })?;
        Self::from_vec7(&v)
    }

    /// `[x, y, z, qw, qx, qy, qz]` with `qw >= 0`.
    pub fn to_vec7(&self) -> [f64; 7] {
        let t = self.0.translation.vector;
        let q = self.0.rotation.quaternion();
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        [t.x, t.y, t.z, s * q.w, s * q.i, s * q.j, s * q.k]
    }

    /// The object's origin (its centre) in world coordinates, metres.
    pub fn translation(&self) -> Vector3<f64> {
        self.0.translation.vector
    }

    /// The world-from-object rotation.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.0.rotation
    }

    /// The object's symmetry axis (local +z) in world coordinates.
    pub fn axis(&self) -> Vector3<f64> {
        self.0.rotation * Vector3::z()
    }

    /// Yaw of a lying can: the heading of its axis in the world xy-plane, in (-pi, pi], matching
    /// [`Pose::lying`]. Rolling about the axis does not change it.
    pub fn yaw(&self) -> f64 {
        let a = self.axis();
        a.x.atan2(-a.y)
    }

    /// Roll of a lying can about its own axis, in (-pi, pi], matching [`Pose::lying_rolled`]: the
    /// turn about the axis that takes `lying_rotation(yaw())` closest to this rotation.
    pub fn roll(&self) -> f64 {
        let m = (Self::lying_rotation(self.yaw()).inverse() * self.0.rotation).to_rotation_matrix();
        let m = m.matrix();
        m[(1, 0)].atan2(m[(0, 0)])
    }

    /// The reference rotation of [`Pose::axis_turn`] for a unit `axis`. Axes within 0.3 rad of
    /// the vertical (upright cans) take the shortest rotation from the nearer pole (local +z onto
    /// the axis, or the half turn about local x and then -z onto it), so the turn is the turn
    /// about the vertical. Every other axis takes [`Pose::lying_rotation`] at the axis's heading,
    /// tipped up to its elevation (`Rz(heading) Rx(pi/2 - elevation)`), so on a lying can the
    /// turn is [`Pose::roll`]: which side of the label faces up, whatever the yaw. Two charts
    /// because no single frame field covers the sphere; they meet 0.3 rad from the vertical, where
    /// no can rests (leaning ones rest beyond 0.59 rad).
    pub fn axis_frame(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
        let a = axis.normalize();
        if a.z.abs() > POLE_CHART.cos() {
            let (pole, end) = if a.z > 0.0 {
                (Vector3::z(), UnitQuaternion::identity())
            } else {
                (
                    -Vector3::z(),
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
                )
            };
            UnitQuaternion::rotation_between(&pole, &a).unwrap_or_else(UnitQuaternion::identity)
                * end
        } else {
            let elevation = a.z.clamp(-1.0, 1.0).asin();
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a.x.atan2(-a.y))
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2 - elevation)
        }
    }

    /// The turn about the can's own axis, in (-pi, pi], of any orientation: the rotation is
    /// `axis_frame(axis()) Rz(turn)` (see [`Pose::axis_frame`]). Unlike [`Pose::roll`] it is
    /// defined for upright and leaning cans too; the network predicts it in bins.
    pub fn axis_turn(&self) -> f64 {
        let m = (Self::axis_frame(&self.axis()).inverse() * self.0.rotation).to_rotation_matrix();
        let m = m.matrix();
        m[(1, 0)].atan2(m[(0, 0)])
    }

    /// The pose with centre `translation`, symmetry axis `axis` (normalised here) and `turn`
    /// about it, the inverse of ([`Pose::axis`], [`Pose::axis_turn`]).
    pub fn from_axis_turn(
        translation: Vector3<f64>,
        axis: &Vector3<f64>,
        turn: f64,
    ) -> Result<Self> {
        if !(axis.norm().is_finite() && axis.norm() > 1e-9) {
            return Err(Error::InvalidPose(format!(
                "axis {axis:?} has no direction"
            )));
        }
        Self::from_parts(
            translation,
            Self::axis_frame(axis) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn),
        )
    }

    /// Angle between the can's axis and the floor plane, in radians (0 when lying).
    pub fn tilt(&self) -> f64 {
        self.axis().z.abs().clamp(0.0, 1.0).asin()
    }

    /// An [`Error::InvalidPose`] if any component of the pose is NaN or infinite.
    pub fn check_finite(&self) -> Result<()> {
        let v = self.to_vec7();
        if v.iter().all(|c| c.is_finite()) {
            Ok(())
        } else {
            Err(Error::InvalidPose(format!(
                "pose {v:?} contains NaN or infinity"
            )))
        }
    }

    /// `self` moved by a world-frame translation and a rotation `exp(omega)` applied on the left
    /// (about the object's centre), the full-mode perturbation.
    pub fn perturbed(&self, dt: Vector3<f64>, omega: Vector3<f64>) -> Pose {
        let r = UnitQuaternion::from_scaled_axis(omega) * self.0.rotation;
        Pose(Isometry3::from_parts(
            Translation3::from(self.0.translation.vector + dt),
            r,
        ))
    }
}

/// Difference of two angles wrapped to [0, pi].
pub fn angle_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * PI);
    d.min(2.0 * PI - d)
}

impl Serialize for Pose {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        self.to_vec7().serialize(s)
    }
}

impl<'de> Deserialize<'de> for Pose {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        Pose::from_vec7(&v).map_err(serde::de::Error::custom)
    }
}

impl std::fmt::Display for Pose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.to_vec7();
        write!(
            f,
            "{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            v[0], v[1], v[2], v[3], v[4], v[5], v[6]
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vec7_round_trip_keeps_pose_and_positive_qw() {
        for k in 0..50 {
            let yaw = -3.0 + 0.13 * k as f64;
            let p = Pose::lying(0.01 * k as f64, -0.2, 0.05, yaw).unwrap();
            let v = p.to_vec7();
            assert!(v[3] >= 0.0);
            let q = Pose::from_vec7(&v).unwrap();
            assert!((p.0.translation.vector - q.0.translation.vector).norm() < 1e-12);
            assert!(p.0.rotation.angle_to(&q.0.rotation) < 1e-9);
            assert!(
                angle_distance(q.yaw(), yaw) < 1e-9,
                "yaw {yaw} -> {}",
                q.yaw()
            );
            assert!(q.tilt() < 1e-9);
        }
    }

    #[test]
    fn roll_round_trips_and_turns_about_the_axis() {
        for k in 0..40 {
            let (yaw, roll) = (-3.1 + 0.157 * k as f64, 3.1 - 0.155 * k as f64);
            let p = Pose::lying_rolled(0.01, -0.02, 0.05, yaw, roll).unwrap();
            assert!(
                angle_distance(p.yaw(), yaw) < 1e-9,
                "yaw {yaw} -> {}",
                p.yaw()
            );
            assert!(
                angle_distance(p.roll(), roll) < 1e-9,
                "roll {roll} -> {}",
                p.roll()
            );
            assert!(p.tilt() < 1e-9);
            // Rolling leaves the axis where it was and turns the can about it.
            let q = Pose::lying(0.01, -0.02, 0.05, yaw).unwrap();
            assert!((p.axis() - q.axis()).norm() < 1e-12);
            assert!((p.rotation().angle_to(&q.rotation()) - roll.abs()).abs() < 1e-9);
        }
        assert!(Pose::lying(0.0, 0.0, 0.0, 1.0).unwrap().roll().abs() < 1e-12);
    }

    #[test]
    fn axis_and_turn_round_trip_for_every_orientation() {
        // Upright both ways, lying, leaning on both sides of the charts' seam, and arbitrary.
        let axes = [
            Vector3::z(),
            -Vector3::z(),
            Vector3::new(1.0, 0.3, 0.0),
            Vector3::new(0.2, -1.0, 0.9),
            Vector3::new(0.5, 0.5, -0.6),
            Vector3::new(-0.5, 0.1, -0.5),
            Vector3::new(0.1, 0.0, -1.0),
            // 0.29 and 0.31 rad from the vertical: either side of the charts' seam.
            Vector3::new(0.29f64.sin(), 0.0, 0.29f64.cos()),
            Vector3::new(0.0, 0.31f64.sin(), -(0.31f64.cos())),
        ];
        for a in axes {
            for k in 0..12 {
                let turn = -3.0 + 0.5 * k as f64;
                let t = Vector3::new(0.01, -0.02, 0.05);
                let p = Pose::from_axis_turn(t, &a, turn).unwrap();
                assert!((p.axis() - a.normalize()).norm() < 1e-9, "axis {a:?}");
                assert!(
                    angle_distance(p.axis_turn(), turn) < 1e-9,
                    "axis {a:?} turn {turn} -> {}",
                    p.axis_turn()
                );
                let q = Pose::from_axis_turn(t, &p.axis(), p.axis_turn()).unwrap();
                assert!(p.rotation().angle_to(&q.rotation()) < 1e-9);
            }
            // Turning moves the pose about its own axis only.
            let p0 = Pose::from_axis_turn(Vector3::zeros(), &a, 0.0).unwrap();
            let p1 = Pose::from_axis_turn(Vector3::zeros(), &a, 0.7).unwrap();
            let d = p0.rotation().inverse() * p1.rotation();
            assert!(
                (d.angle() - 0.7).abs() < 1e-9 && (d * Vector3::z() - Vector3::z()).norm() < 1e-9
            );
        }
        assert!(Pose::from_axis_turn(Vector3::zeros(), &Vector3::zeros(), 0.0).is_err());
        // On a lying can the turn is the roll, whatever the yaw.
        for k in 0..20 {
            let (yaw, roll) = (-3.0 + 0.3 * k as f64, 2.9 - 0.29 * k as f64);
            let p = Pose::lying_rolled(0.0, 0.0, 0.05, yaw, roll).unwrap();
            assert!(
                angle_distance(p.axis_turn(), roll) < 1e-9,
                "yaw {yaw} roll {roll}"
            );
        }
    }

    #[test]
    fn negative_qw_is_flipped_on_write() {
        let p = Pose::from_vec7(&[0.0, 0.0, 0.0, -0.5, 0.5, 0.5, 0.5]).unwrap();
        let v = p.to_vec7();
        assert_eq!(&v[3..], &[0.5, -0.5, -0.5, -0.5]);
    }

    #[test]
    fn bad_vectors_are_rejected_with_reasons() {
        let e = Pose::from_vec7(&[0.0; 6]).unwrap_err().to_string();
        assert!(e.contains("expected 7"), "{e}");
        let e = Pose::from_vec7(&[0.0, f64::NAN, 0.0, 1.0, 0.0, 0.0, 0.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a finite"), "{e}");
        let e = Pose::from_vec7(&[0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("norm"), "{e}");
        assert!(Pose::parse("1,2,x").is_err());
        assert!(Pose::lying(f64::NAN, 0.0, 0.0, 0.0).is_err());
    }

    #[test]
    fn parse_and_display_round_trip() {
        let p = Pose::lying(0.01, -0.02, 0.05, 0.7).unwrap();
        let q = Pose::parse(&p.to_string()).unwrap();
        assert!((p.translation() - q.translation()).norm() < 1e-6);
        assert!(p.rotation().angle_to(&q.rotation()) < 1e-5);
    }

    #[test]
    fn json_uses_the_7_vector() {
        let p = Pose::lying(0.1, 0.2, 0.3, 0.4).unwrap();
        let s = serde_json::to_string(&p).unwrap();
        let q: Pose = serde_json::from_str(&s).unwrap();
        assert!(p.rotation().angle_to(&q.rotation()) < 1e-12);
        assert!(serde_json::from_str::<Pose>("[1,2,3]").is_err());
    }

    #[test]
    fn angle_distance_wraps() {
        assert!((angle_distance(0.1, 2.0 * PI - 0.1) - 0.2).abs() < 1e-12);
        assert!((angle_distance(PI, -PI)).abs() < 1e-12);
        assert!((angle_distance(0.0, PI) - PI).abs() < 1e-12);
    }
}
