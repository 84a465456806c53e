//! `camera.json`: a user's camera, as calibration tools and BOP write it: image size, the 3x3
//! intrinsics K in pixels and the 4x4 camera-to-world pose in metres (OpenCV axes: x right,
//! y down, z forward).
//!
//! ```json
//! {
//!   "width": 320, "height": 240,
//!   "K": [[289.7, 0, 160], [0, 289.7, 120], [0, 0, 1]],
//!   "world_from_camera": [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, -1, 0.65], [0, 0, 0, 1]]
//! }
//! ```
//! `near` and `far` (metres, the raster renderer's depth range) are optional.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::{Camera, Error, Result, SceneConfig};

const HELP: &str = "see \"camera.json\" in README.md for the format";

/// The contents of a `camera.json` file (see the module docs for the format).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFile {
    /// Image width in pixels (1 to 8192).
    pub width: u32,
    /// Image height in pixels (1 to 8192).
    pub height: u32,
    /// [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels; pixel (i, j) has its centre at
    /// (i + 0.5, j + 0.5).
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// Camera-to-world transform, row-major 4x4, metres.
    pub world_from_camera: [[f64; 4]; 4],
    /// Near end of the raster renderer's depth range in metres; `None` keeps the config's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub near: Option<f64>,
    /// Far end of the raster renderer's depth range in metres; `None` keeps the config's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub far: Option<f64>,
}

impl CameraFile {
    /// Reads and validates a camera file; an error names the file and points to the format's help.
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::files::read_text(path)?;
        let cam: CameraFile = serde_json::from_str(&text)
            .map_err(|e| Error::Config(format!("camera file {}: {e}; {HELP}", path.display())))?;
        cam.validate()
            .map_err(|e| Error::Config(format!("camera file {}: {e}; {HELP}", path.display())))?;
        Ok(cam)
    }

    /// Writes this camera to `path` as pretty-printed JSON, replacing any file there.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("a camera file serialises");
        std::fs::write(path, text).map_err(|source| Error::Write {
            path: path.to_owned(),
            source,
        })
    }

    /// The file of a camera (and the raster depth range of `config`).
    pub fn from_camera(camera: &Camera, near: f64, far: f64) -> Self {
        let k = &camera.intrinsics;
        let m = camera.world_from_camera.to_homogeneous();
        let mut w = [[0.0; 4]; 4];
        for (r, row) in w.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = m[(r, c)];
            }
        }
        CameraFile {
            width: k.width,
            height: k.height,
            k: [[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]],
            world_from_camera: w,
            near: Some(near),
            far: Some(far),
        }
    }

    fn rotation(&self) -> Matrix3<f64> {
        let w = &self.world_from_camera;
        Matrix3::from_fn(|r, c| w[r][c])
    }

    /// Checks the size (1 to 8192 pixels), that all numbers are finite, K has positive focal
    /// lengths and no skew, `world_from_camera` is a rigid transform (a rotation with det +1, last
    /// row 0 0 0 1) and, when both are given, 0 < near < far; the error says which check failed.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        if self.width == 0 || self.height == 0 || self.width > 8192 || self.height > 8192 {
            return bad(format!(
                "width and height must be in 1..=8192 pixels, got {}x{}",
                self.width, self.height
            ));
        }
        let all = self
            .k
            .iter()
            .flatten()
            .chain(self.world_from_camera.iter().flatten());
        if all.into_iter().any(|v| !v.is_finite()) {
            return bad("K and world_from_camera must hold finite numbers".into());
        }
        let k = &self.k;
        if !(k[0][0] > 0.0 && k[1][1] > 0.0) {
            return bad(format!(
                "K's focal lengths fx = K[0][0] and fy = K[1][1] must be positive, got {} and {}",
                k[0][0], k[1][1]
            ));
        }
        if k[0][1] != 0.0 || k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
            return bad(format!(
                "K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {k:?}"
            ));
        }
        if self.world_from_camera[3] != [0.0, 0.0, 0.0, 1.0] {
            return bad(format!(
                "world_from_camera's last row must be [0, 0, 0, 1], got {:?}",
                self.world_from_camera[3]
            ));
        }
        let r = self.rotation();
        let off = (r.transpose() * r - Matrix3::identity()).abs().max();
        if off > 1e-4 || r.determinant() < 0.0 {
            return bad(format!(
                "world_from_camera's upper-left 3x3 is not a rotation (|R^T R - I| = {off:.2e}, \
                 det = {:.4}); give the camera-to-world transform with orthonormal columns \
                 (camera x right, y down, z forward in world coordinates)",
                r.determinant()
            ));
        }
        if let (Some(n), Some(f)) = (self.near, self.far)
            && !(n > 0.0 && f > n)
        {
            return bad(format!("need 0 < near < far, got near {n}, far {f}"));
        }
        Ok(())
    }

    /// Puts this camera into `config`. If the soft renderer's size is not the camera's divided
    /// by a whole number, it becomes the largest such size with at most 160 x 120 pixels.
    pub fn apply(&self, config: &mut SceneConfig) -> Result<()> {
        self.validate()?;
        let r = self.rotation();
        let w = &self.world_from_camera;
        let c = &mut config.camera;
        c.width = self.width;
        c.height = self.height;
        c.fx = Some(self.k[0][0]);
        c.fy = Some(self.k[1][1]);
        c.cx = Some(self.k[0][2]);
        c.cy = Some(self.k[1][2]);
        c.position = [w[0][3], w[1][3], w[2][3]];
        let right: Vector3<f64> = r.column(0).into();
        let down: Vector3<f64> = r.column(1).into();
        c.right = right.into();
        c.down = down.into();
        if let Some(n) = self.near {
            c.near = n;
        }
        if let Some(f) = self.far {
            c.far = f;
        }
        let s = &mut config.soft;
        let fits = self.width.is_multiple_of(s.width)
            && self.height.is_multiple_of(s.height)
            && self.width / s.width == self.height / s.height;
        if !fits {
            let (w, h) = soft_size(self.width, self.height);
            s.width = w;
            s.height = h;
        }
        config.validate()
    }
}

/// The camera size divided by the smallest whole factor that brings it to at most 160 x 120
/// pixels, among factors dividing both sides; the camera size itself if none does.
pub fn soft_size(width: u32, height: u32) -> (u32, u32) {
    (1..=width.min(height))
        .filter(|k| width.is_multiple_of(*k) && height.is_multiple_of(*k))
        .map(|k| (width / k, height / k))
        .find(|(w, h)| w * h <= 160 * 120)
        .unwrap_or((width, height))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_camera_round_trips_through_the_file() {
        let cfg = SceneConfig::default();
        let cam = cfg.camera().unwrap();
        let file = CameraFile::from_camera(&cam, cfg.camera.near, cfg.camera.far);
        let text = serde_json::to_string(&file).unwrap();
        let back: CameraFile = serde_json::from_str(&text).unwrap();
        let mut cfg2 = SceneConfig::default();
        cfg2.camera.position = [1.0, 2.0, 3.0];
        back.apply(&mut cfg2).unwrap();
        let cam2 = cfg2.camera().unwrap();
        assert_eq!(cam2.intrinsics.width, 320);
        assert!((cam2.intrinsics.fx - cam.intrinsics.fx).abs() < 1e-9);
        let d = cam2.world_from_camera.inverse() * cam.world_from_camera;
        assert!(d.translation.vector.norm() < 1e-12 && d.rotation.angle() < 1e-9);
        assert_eq!((cfg2.soft.width, cfg2.soft.height), (160, 120));
    }

    #[test]
    fn the_example_in_the_docs_is_the_default_camera() {
        let example = r#"{ "width": 320, "height": 240,
            "K": [[289.7, 0, 160], [0, 289.7, 120], [0, 0, 1]],
            "world_from_camera": [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, -1, 0.65], [0, 0, 0, 1]] }"#;
        let file: CameraFile = serde_json::from_str(example).unwrap();
        let mut cfg = SceneConfig::default();
        file.apply(&mut cfg).unwrap();
        let a = cfg.camera().unwrap();
        let b = SceneConfig::default().camera().unwrap();
        assert!((a.intrinsics.fx - b.intrinsics.fx).abs() < 0.1);
        let d = a.world_from_camera.inverse() * b.world_from_camera;
        assert!(d.translation.vector.norm() < 1e-12 && d.rotation.angle() < 1e-9);
        // A pixel's ray: the bin's centre projects to the image centre.
        let (u, v, _) = a.project(&nalgebra::Point3::new(0.0, 0.0, 0.0)).unwrap();
        assert!((u - 160.0).abs() < 1e-9 && (v - 120.0).abs() < 1e-9);
    }

    #[test]
    fn bad_files_name_the_problem() {
        let good = CameraFile::from_camera(&SceneConfig::default().camera().unwrap(), 0.05, 2.0);
        let mut skew = good.clone();
        skew.k[0][1] = 0.5;
        assert!(skew.validate().unwrap_err().to_string().contains("no skew"));
        let mut scaled = good.clone();
        scaled.world_from_camera[0][0] = 2.0;
        assert!(
            scaled
                .validate()
                .unwrap_err()
                .to_string()
                .contains("not a rotation")
        );
        let mut mirrored = good.clone();
        for row in mirrored.world_from_camera.iter_mut().take(3) {
            row[0] = -row[0];
        }
        assert!(mirrored.validate().unwrap_err().to_string().contains("det"));
        let mut f = good.clone();
        f.k[1][1] = 0.0;
        assert!(f.validate().unwrap_err().to_string().contains("positive"));
        let mut z = good.clone();
        z.width = 0;
        assert!(z.validate().is_err());

        let dir = std::env::temp_dir().join(format!("softpose-camfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("camera.json");
        std::fs::write(
            &p,
            r#"{"width": 320, "height": 240, "K": [[1,0,0],[0,1,0]]}"#,
        )
        .unwrap();
        let e = CameraFile::load(&p).unwrap_err().to_string();
        assert!(e.contains("camera.json") && e.contains("README"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn soft_size_divides_the_camera() {
        assert_eq!(soft_size(320, 240), (160, 120));
        assert_eq!(soft_size(640, 480), (160, 120));
        assert_eq!(soft_size(400, 300), (100, 75));
        assert_eq!(soft_size(160, 120), (160, 120));
        assert_eq!(soft_size(101, 77), (101, 77));
    }
}
