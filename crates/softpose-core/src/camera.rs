//! Pinhole cameras in the OpenCV convention: camera +x is image right, +y image down, +z forward.
//! Pixel (i, j) covers [i, i+1) x [j, j+1); its centre is at (i + 0.5, j + 0.5).

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Pinhole intrinsics in pixels (no skew, no distortion) of a `width` x `height` image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal lengths in pixels.
    pub fx: f64,
    /// Vertical focal length in pixels (equal to `fx` for square pixels).
    pub fy: f64,
    /// Principal point in pixels (image centre = width / 2, height / 2).
    pub cx: f64,
    /// Vertical coordinate of the principal point in pixels, down from the top edge.
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels, principal point at the image centre, the given vertical field of view.
    pub fn from_fov_y(width: u32, height: u32, fov_y: f64) -> Self {
        let f = 0.5 * height as f64 / (0.5 * fov_y).tan();
        Intrinsics {
            width,
            height,
            fx: f,
            fy: f,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
        }
    }

    /// The same camera at another resolution (focal lengths and principal point scale along).
    pub fn resized(&self, width: u32, height: u32) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Intrinsics {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
        }
    }

    /// The 3x3 matrix K, row-major as BOP writes `cam_K`.
    pub fn k_row_major(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// Checks that width, height, fx and fy are positive and cx, cy finite; an [`Error::Config`]
    /// otherwise.
    pub fn validate(&self) -> Result<()> {
        let ok = self.width > 0
            && self.height > 0
            && self.fx.is_finite()
            && self.fy.is_finite()
            && self.fx > 0.0
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite();
        if ok {
            Ok(())
        } else {
            Err(Error::Config(format!(
                "camera intrinsics {self:?} need width, height, fx, fy > 0 and finite cx, cy"
            )))
        }
    }
}

/// A pinhole camera placed in the world: intrinsics and the camera-to-world pose (OpenCV axes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Image size, focal lengths and principal point, in pixels.
    pub intrinsics: Intrinsics,
    /// Camera-to-world transform.
    pub world_from_camera: Isometry3<f64>,
}

impl Camera {
    /// A camera at `position` whose image right and image down point along the given world
    /// directions (they are orthonormalised; forward is right x down).
    pub fn looking(
        intrinsics: Intrinsics,
        position: Vector3<f64>,
        right: Vector3<f64>,
        down: Vector3<f64>,
    ) -> Result<Self> {
        intrinsics.validate()?;
        let r = right.try_normalize(1e-9);
        let d = r.and_then(|r| (down - r * r.dot(&down)).try_normalize(1e-9));
        let (Some(r), Some(d)) = (r, d) else {
            return Err(Error::Config(format!(
                "camera right {right:?} and down {down:?} must be non-zero and not parallel"
            )));
        };
        let f = r.cross(&d);
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[r, d, f]));
        Ok(Camera {
            intrinsics,
            world_from_camera: Isometry3::from_parts(
                Translation3::from(position),
                UnitQuaternion::from_rotation_matrix(&rot),
            ),
        })
    }

    /// World-to-camera transform, the inverse of `world_from_camera`.
    pub fn camera_from_world(&self) -> Isometry3<f64> {
        self.world_from_camera.inverse()
    }

    /// Pixel coordinates (u right, v down) and depth along the optical axis of a world point,
    /// or `None` when it is not in front of the camera.
    pub fn project(&self, p_world: &Point3<f64>) -> Option<(f64, f64, f64)> {
        let p = self.camera_from_world() * p_world;
        if p.z <= 1e-9 {
            return None;
        }
        let k = &self.intrinsics;
        Some((k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, p.z))
    }

    /// WebGPU clip-from-camera matrix: NDC x right, y up, depth in [0, 1] between near and far.
    pub fn clip_from_camera(&self, near: f64, far: f64) -> Matrix4<f64> {
        let k = &self.intrinsics;
        let (w, h) = (k.width as f64, k.height as f64);
        let a = far / (far - near);
        Matrix4::new(
            2.0 * k.fx / w,
            0.0,
            2.0 * k.cx / w - 1.0,
            0.0,
            0.0,
            -2.0 * k.fy / h,
            1.0 - 2.0 * k.cy / h,
            0.0,
            0.0,
            0.0,
            a,
            -a * near,
            0.0,
            0.0,
            1.0,
            0.0,
        )
    }

    /// WebGPU clip-from-world matrix: [`Camera::clip_from_camera`] after the world-to-camera
    /// transform; `near` and `far` are depths in metres.
    pub fn clip_from_world(&self, near: f64, far: f64) -> Matrix4<f64> {
        self.clip_from_camera(near, far) * self.camera_from_world().to_homogeneous()
    }

    /// The world-frame ray through pixel coordinates (u right, v down): the camera centre and a
    /// unit direction. `project` of any point on it gives back (u, v).
    pub fn ray(&self, u: f64, v: f64) -> (Point3<f64>, Vector3<f64>) {
        let k = &self.intrinsics;
        let d = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0).normalize();
        let o = self.world_from_camera.translation.vector;
        (Point3::from(o), self.world_from_camera.rotation * d)
    }

    /// Where the ray through (u, v) meets the horizontal plane at height `z`, if in front.
    pub fn ray_at_height(&self, u: f64, v: f64, z: f64) -> Option<Point3<f64>> {
        let (o, d) = self.ray(u, v);
        if d.z.abs() < 1e-9 {
            return None;
        }
        let t = (z - o.z) / d.z;
        (t > 0.0).then(|| o + d * t)
    }

    /// The same camera at another image size.
    pub fn resized(&self, width: u32, height: u32) -> Camera {
        Camera {
            intrinsics: self.intrinsics.resized(width, height),
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_project_back_to_their_pixel() {
        let c = overhead();
        for (u, v) in [(0.5, 0.5), (160.0, 120.0), (300.2, 17.9)] {
            let p = c.ray_at_height(u, v, 0.05).unwrap();
            assert!((p.z - 0.05).abs() < 1e-12);
            let (pu, pv, _) = c.project(&p).unwrap();
            assert!((pu - u).abs() < 1e-9 && (pv - v).abs() < 1e-9);
        }
        assert!(
            c.ray_at_height(160.0, 120.0, 1.0).is_none(),
            "behind the camera"
        );
    }

    fn overhead() -> Camera {
        Camera::looking(
            Intrinsics::from_fov_y(320, 240, std::f64::consts::FRAC_PI_4),
            Vector3::new(0.0, 0.0, 0.65),
            Vector3::y(),
            Vector3::x(),
        )
        .unwrap()
    }

    #[test]
    fn write_up_camera_focal_length() {
        let k = Intrinsics::from_fov_y(320, 240, std::f64::consts::FRAC_PI_4);
        assert!((k.fx - 289.7).abs() < 0.05, "fx = {}", k.fx);
        assert_eq!((k.cx, k.cy), (160.0, 120.0));
    }

    #[test]
    fn overhead_axes_match_the_write_up() {
        let c = overhead();
        let (u0, v0, d0) = c.project(&Point3::new(0.0, 0.0, 0.015)).unwrap();
        assert!((u0 - 160.0).abs() < 1e-9 && (v0 - 120.0).abs() < 1e-9);
        assert!((d0 - 0.635).abs() < 1e-12);
        let (u1, v1, _) = c.project(&Point3::new(0.0, 0.1, 0.015)).unwrap();
        assert!(
            u1 > u0 + 10.0 && (v1 - v0).abs() < 1e-9,
            "+y world is image right"
        );
        let (u2, v2, _) = c.project(&Point3::new(0.1, 0.0, 0.015)).unwrap();
        assert!(
            v2 > v0 + 10.0 && (u2 - u0).abs() < 1e-9,
            "+x world is image down"
        );
        assert!(c.project(&Point3::new(0.0, 0.0, 1.0)).is_none());
    }

    #[test]
    fn clip_matrix_agrees_with_projection() {
        let c = overhead();
        let m = c.clip_from_world(0.05, 2.0);
        let p = Point3::new(0.03, -0.07, 0.04);
        let (u, v, _) = c.project(&p).unwrap();
        let q = m * p.to_homogeneous();
        let (nx, ny, nz) = (q.x / q.w, q.y / q.w, q.z / q.w);
        assert!(((nx + 1.0) * 160.0 - u).abs() < 1e-9);
        assert!(((1.0 - ny) * 120.0 - v).abs() < 1e-9);
        assert!((0.0..=1.0).contains(&nz));
    }

    #[test]
    fn degenerate_directions_are_rejected() {
        let k = Intrinsics::from_fov_y(32, 24, 0.8);
        assert!(Camera::looking(k, Vector3::zeros(), Vector3::x(), Vector3::x()).is_err());
        let bad = Intrinsics { fx: -1.0, ..k };
        assert!(Camera::looking(bad, Vector3::zeros(), Vector3::x(), Vector3::y()).is_err());
    }
}
