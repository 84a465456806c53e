//! Per-object visibility from the soft renderer: the share of an object's soft coverage that
//! the scene lets through.
//!
//! The blend is linear in the triangles' colours: with a black background, an unshaded light
//! (ambient 1) and object `o` coloured one-hot in one channel (the others black, still hiding
//! what is behind them), that channel of the render is, per pixel, object `o`'s soft weight
//! A * sum_{j in o} e_j / (sum_j e_j + e_b). Summed over the pixels it is the object's visible
//! soft area; the same sum with the other objects out of view is its area alone, and the ratio
//! its visibility (1 when nothing covers it, 0 when hidden). Three objects share one render.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3};
use softpose_core::{Camera, Error, Pose, Result, RgbaImage};

use super::{Light, SoftModel, SoftRenderer};
use crate::Gpu;

/// A pose out of every view of `camera`: in front of it, four image widths to the side. An
/// object there draws nothing, which removes it from a scene of a fixed number of objects.
pub fn parked(camera: &Camera) -> Pose {
    let k = &camera.intrinsics;
    let side = 4.0 * k.width as f64 / k.fx;
    let p = camera.world_from_camera * Point3::new(side, 0.0, 1.0);
    Pose(Isometry3::translation(p.x, p.y, p.z))
}

/// Renderers of a model's objects coloured for [`SoftVisibility::visibility`].
pub struct SoftVisibility {
    /// Group g colours objects 3g, 3g + 1, 3g + 2 red, green and blue, the others black.
    groups: Vec<SoftRenderer>,
    objects: usize,
    park: Pose,
}

impl SoftVisibility {
    /// Renderers for `model`'s objects (its geometry, camera and blur; flat colours).
    pub fn new(gpu: Arc<Gpu>, model: &SoftModel) -> Result<SoftVisibility> {
        let k = model.objects.len();
        let mut groups = vec![];
        for g in 0..k.div_ceil(3) {
            let mut m = model.clone();
            m.background = RgbaImage::filled(m.width, m.height, [0, 0, 0, 255]);
            m.light = Light {
                ambient: 1.0,
                directional: 0.0,
                direction: [0.0, 0.0, 1.0],
            };
            for (o, obj) in m.objects.iter_mut().enumerate() {
                let mut c = [0, 0, 0, 255];
                if o / 3 == g {
                    c[o % 3] = 255;
                }
                obj.texture = RgbaImage::filled(1, 1, c);
                obj.texture_level = 0;
            }
            groups.push(SoftRenderer::from_model(gpu.clone(), m)?);
        }
        Ok(SoftVisibility {
            groups,
            objects: k,
            park: parked(&model.camera),
        })
    }

    /// Per scene (one pose per object), each object's visible share of its soft area: in [0, 1]
    /// up to the blend's rounding, 0 for an object out of view.
    pub fn visibility<S: AsRef<[Pose]>>(&mut self, scenes: &[S]) -> Result<Vec<Vec<f64>>> {
        let k = self.objects;
        for s in scenes {
            if s.as_ref().len() != k {
                return Err(Error::Usage(format!(
                    "a scene of {} poses for {k} objects: give one pose per object",
                    s.as_ref().len()
                )));
            }
        }
        let mut out = vec![vec![0.0; k]; scenes.len()];
        for (g, r) in self.groups.iter_mut().enumerate() {
            let members: Vec<usize> = (3 * g..(3 * g + 3).min(k)).collect();
            // Per scene: the scene, then each member alone.
            let mut batch: Vec<Vec<Pose>> = vec![];
            for s in scenes {
                let s = s.as_ref();
                batch.push(s.to_vec());
                for &o in &members {
                    let mut alone = vec![self.park; k];
                    alone[o] = s[o];
                    batch.push(alone);
                }
            }
            let images = r.render_scenes(&batch)?;
            for (si, chunk) in images.chunks(1 + members.len()).enumerate() {
                for (m, &o) in members.iter().enumerate() {
                    let area = |img: &super::SoftImage| -> f64 {
                        img.data.chunks_exact(4).map(|p| p[o % 3] as f64).sum()
                    };
                    let seen = area(&chunk[0]);
                    let alone = area(&chunk[1 + m]);
                    out[si][o] = if alone > 0.0 {
                        (seen / alone).min(1.0)
                    } else {
                        0.0
                    };
                }
            }
        }
        Ok(out)
    }
}
