//! Starting poses for an observation: the network where it was trained for this camera,
//! otherwise the silhouette, the pixels that differ from the empty scene.

use std::collections::VecDeque;

use nalgebra::{Matrix2, Vector2};
use softpose_core::config::SpawnOrientation;
use softpose_core::dataset::CameraRecord;
use softpose_core::{Camera, Pose, RgbaImage, SceneConfig};
use softpose_net::PoseEstimator;

use crate::{Error, Result};

/// How [`estimate_start`] finds a start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum StartMethod {
    /// The network when its checkpoint was trained with this camera, else the silhouette.
    Auto,
    /// The network's estimate; an error when its checkpoint was not trained with this camera (see
    /// [`network_mismatch`]).
    Network,
    /// The pose from the silhouette (see [`silhouette_start`]).
    Silhouette,
}

impl StartMethod {
    /// A method by name: auto, network or silhouette.
    pub fn parse(s: &str) -> Result<StartMethod> {
        match s {
            "auto" => Ok(StartMethod::Auto),
            "network" => Ok(StartMethod::Network),
            "silhouette" => Ok(StartMethod::Silhouette),
            o => Err(Error::Usage(format!(
                "unknown start method {o:?}: use auto, network or silhouette"
            ))),
        }
    }
}

/// A pixel differs from the background when any of its RGB channels differs by more than this
/// (0-255): above PNG and lighting noise, below the label's contrast with the bin.
pub const SILHOUETTE_THRESHOLD: u8 = 24;
/// Fewer differing pixels than this is "no object".
const MIN_PIXELS: usize = 12;
/// A silhouette rounder than this (ratio of its principal widths) is taken as an upright can
/// when scenes may hold upright cans.
const ROUND: f64 = 1.2;

/// What the silhouette gave.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SilhouetteStart {
    /// Lying at the resting height along the region's long axis (the yaw known up to the half
    /// turn), or upright at the can's centre height.
    pub pose: Pose,
    /// Pixels of the largest connected region that differs from the background.
    pub pixels: usize,
    /// Ratio of the region's principal widths on the floor plane (about 1.5 for a lying can
    /// seen from above, 1 for an upright one).
    pub elongation: f64,
    /// Whether the region is round enough (elongation under 1.2) to be an upright can; only ever
    /// true when scenes may hold upright cans.
    pub upright: bool,
    /// The region's centroid in the image (pixels, x right and y down).
    pub centroid: [f64; 2],
    /// The region's long axis as a lying can's yaw (known up to the half turn).
    pub lying_yaw: f64,
}

/// A pose from the silhouette: the largest 4-connected region of pixels that differ from
/// `background`, cast onto the horizontal plane at the can's centre height; its centroid is the
/// position and, for a lying can, its long principal axis the can's axis (so the yaw is known up
/// to the half turn, which the refiner's two chains cover).
pub fn silhouette_start(
    observed: &RgbaImage,
    background: &RgbaImage,
    camera: &Camera,
    config: &SceneConfig,
) -> Result<SilhouetteStart> {
    let mask = observed
        .diff_mask(background, SILHOUETTE_THRESHOLD)
        .map_err(|e| {
            Error::SizeMismatch(format!(
                "the background does not match the observation ({e}); give the empty scene seen by \
             the same camera"
            ))
        })?;
    let (w, h) = (observed.width as usize, observed.height as usize);
    let region = largest_region(&mask, w, h);
    if region.len() < MIN_PIXELS {
        return Err(Error::NoObject(format!(
            "no object in the observation: only {} pixels differ from the background by more \
             than {SILHOUETTE_THRESHOLD}/255; check that --background is the empty scene from \
             the same camera, or give a start pose",
            region.len()
        )));
    }
    let lying_z = config.resting_height();
    let floor_points = |z: f64| -> Result<Vec<Vector2<f64>>> {
        let pts: Vec<Vector2<f64>> = region
            .iter()
            .filter_map(|&i| {
                let (u, v) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
                camera
                    .ray_at_height(u, v, z)
                    .map(|p| Vector2::new(p.x, p.y))
            })
            .collect();
        if pts.len() < MIN_PIXELS {
            return Err(Error::Settings(
                "the camera does not look down at the floor: the silhouette's rays do not meet \
                 the bin's plane; give a start pose"
                    .into(),
            ));
        }
        Ok(pts)
    };
    let pts = floor_points(lying_z)?;
    let (mean, cov) = moments(&pts);
    let eig = cov.symmetric_eigen();
    let (big, small) = if eig.eigenvalues[0] >= eig.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let elongation = (eig.eigenvalues[big] / eig.eigenvalues[small].max(1e-18)).sqrt();
    let upright = config.spawn.orientation == SpawnOrientation::Full && elongation < ROUND;
    let centroid = region.iter().fold([0.0, 0.0], |a, &i| {
        [a[0] + (i % w) as f64 + 0.5, a[1] + (i / w) as f64 + 0.5]
    });
    let centroid = centroid.map(|c| c / region.len() as f64);
    let e = eig.eigenvectors.column(big);
    // Lying yaw is the heading of the axis (sin yaw, -cos yaw).
    let lying_yaw = e[0].atan2(-e[1]);
    let pose = if upright {
        let z = config.bin.floor_top + 0.5 * config.object.height;
        let (m, _) = moments(&floor_points(z)?);
        Pose::from_parts(
            nalgebra::Vector3::new(m.x, m.y, z),
            nalgebra::UnitQuaternion::identity(),
        )?
    } else {
        Pose::lying(mean.x, mean.y, lying_z, lying_yaw)?
    };
    Ok(SilhouetteStart {
        pose,
        pixels: region.len(),
        elongation,
        upright,
        centroid,
        lying_yaw,
    })
}

fn moments(pts: &[Vector2<f64>]) -> (Vector2<f64>, Matrix2<f64>) {
    let n = pts.len() as f64;
    let mean = pts.iter().sum::<Vector2<f64>>() / n;
    let cov = pts
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix2<f64>>()
        / n;
    (mean, cov)
}

/// Indices of the largest 4-connected region of `mask`.
fn largest_region(mask: &[bool], w: usize, h: usize) -> Vec<usize> {
    let mut seen = vec![false; mask.len()];
    let mut best: Vec<usize> = vec![];
    let mut queue = VecDeque::new();
    for s in 0..mask.len() {
        if !mask[s] || seen[s] {
            continue;
        }
        let mut region = vec![];
        seen[s] = true;
        queue.push_back(s);
        while let Some(i) = queue.pop_front() {
            region.push(i);
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if mask[j] && !seen[j] {
                    seen[j] = true;
                    queue.push_back(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        if region.len() > best.len() {
            best = region;
        }
    }
    best
}

/// Why the network's estimate is not meaningful for `camera`, if it is not: its image size
/// differs, or its checkpoint recorded another camera (intrinsics or pose).
pub fn network_mismatch(estimator: &PoseEstimator, camera: &Camera) -> Option<String> {
    let meta = &estimator.checkpoint.meta;
    let k = &camera.intrinsics;
    if (k.width, k.height) != (meta.source_width, meta.source_height) {
        return Some(format!(
            "the network was trained on {}x{} images, the camera is {}x{}",
            meta.source_width, meta.source_height, k.width, k.height
        ));
    }
    let trained = meta.camera.as_ref()?;
    let this = CameraRecord::new(camera);
    let k_off = trained
        .k
        .iter()
        .zip(this.k.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    let d = trained.world_from_camera.0.inverse() * this.world_from_camera.0;
    if k_off > 0.5 || d.translation.vector.norm() > 1e-3 || d.rotation.angle() > 1e-3 {
        return Some(format!(
            "the network was trained with another camera (K differs by up to {k_off:.2} px, the \
             pose by {:.1} mm and {:.2} deg)",
            1e3 * d.translation.vector.norm(),
            d.rotation.angle().to_degrees()
        ));
    }
    None
}

/// The chosen start for `observed`, and which method made it.
pub struct Start {
    /// The start, as estimated (not settled).
    pub pose: Pose,
    /// Which method made it: `Network` or `Silhouette`, never `Auto`.
    pub method: StartMethod,
    /// Why `Auto` did not use the network, if it did not.
    pub note: Option<String>,
    /// What the silhouette gave, when it made the start.
    pub silhouette: Option<SilhouetteStart>,
}

/// A start for `observed` by `method`. `Auto` uses the network when `estimator` was trained with
/// this camera, and otherwise the silhouette against `background`, noting why; `Network` fails
/// where `Auto` falls back.
pub fn estimate_start(
    method: StartMethod,
    observed: &RgbaImage,
    background: &RgbaImage,
    camera: &Camera,
    config: &SceneConfig,
    estimator: Option<&PoseEstimator>,
) -> Result<Start> {
    let by_silhouette = |note| -> Result<Start> {
        let s = silhouette_start(observed, background, camera, config)?;
        Ok(Start {
            pose: s.pose,
            method: StartMethod::Silhouette,
            note,
            silhouette: Some(s),
        })
    };
    match method {
        StartMethod::Silhouette => by_silhouette(None),
        StartMethod::Network | StartMethod::Auto => {
            let mismatch = match estimator {
                Some(e) => network_mismatch(e, camera),
                None => Some("no network checkpoint".into()),
            };
            match (method, mismatch, estimator) {
                (StartMethod::Auto, Some(why), _) => by_silhouette(Some(why)),
                (_, Some(why), _) => Err(Error::Usage(format!(
                    "the network cannot estimate this image: {why}; use the silhouette start \
                     or a network trained with this camera"
                ))),
                (_, None, Some(e)) => Ok(Start {
                    pose: e.predict_one(observed)?.best_pose()?,
                    method: StartMethod::Network,
                    note: None,
                    silhouette: None,
                }),
                (_, None, None) => unreachable!("no estimator means a mismatch"),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn largest_region_keeps_the_biggest_blob() {
        let (w, h) = (8, 4);
        let mut m = vec![false; w * h];
        for i in [0, 1, 8, 9, 10, 5, 30] {
            m[i] = true;
        }
        let mut r = largest_region(&m, w, h);
        r.sort();
        assert_eq!(r, vec![0, 1, 8, 9, 10]);
    }

    /// A painted rectangle, long along a known world heading, gives that heading (mod pi) and
    /// its centre.
    #[test]
    fn silhouette_of_a_painted_rectangle() {
        let cfg = SceneConfig::default();
        let cam = cfg.camera().unwrap();
        let bg = RgbaImage::filled(320, 240, [90, 90, 90, 255]);
        for (cx, cy, yaw) in [(0.05, -0.03, 0.3), (-0.1, 0.12, 2.0)] {
            let mut img = bg.clone();
            let axis = nalgebra::Vector2::new(f64::sin(yaw), -f64::cos(yaw));
            let side = nalgebra::Vector2::new(-axis.y, axis.x);
            for v in 0..240u32 {
                for u in 0..320u32 {
                    let p = cam
                        .ray_at_height(u as f64 + 0.5, v as f64 + 0.5, cfg.resting_height())
                        .unwrap();
                    let d = nalgebra::Vector2::new(p.x - cx, p.y - cy);
                    if d.dot(&axis).abs() < 0.05 && d.dot(&side).abs() < 0.033 {
                        let o = 4 * (v * 320 + u) as usize;
                        img.data[o..o + 3].copy_from_slice(&[200, 30, 30]);
                    }
                }
            }
            let s = silhouette_start(&img, &bg, &cam, &cfg).unwrap();
            let t = s.pose.translation();
            assert!((t.x - cx).abs() < 2e-3 && (t.y - cy).abs() < 2e-3, "{t:?}");
            let e = softpose_core::pose::angle_distance(s.pose.yaw(), yaw);
            assert!(
                e.min(std::f64::consts::PI - e) < 0.02,
                "yaw {}",
                s.pose.yaw()
            );
            assert!(s.elongation > 1.3 && !s.upright);
        }
        // A round blob is an upright can when scenes may hold upright cans, a lying one otherwise.
        let mut full = cfg.clone();
        full.spawn.orientation = SpawnOrientation::Full;
        let zc = full.bin.floor_top + 0.5 * full.object.height;
        let mut disc = bg.clone();
        for v in 0..240u32 {
            for u in 0..320u32 {
                let p = cam
                    .ray_at_height(u as f64 + 0.5, v as f64 + 0.5, zc)
                    .unwrap();
                if (p.x - 0.04).hypot(p.y + 0.06) < full.object.radius {
                    let o = 4 * (v * 320 + u) as usize;
                    disc.data[o..o + 3].copy_from_slice(&[200, 30, 30]);
                }
            }
        }
        let s = silhouette_start(&disc, &bg, &cam, &full).unwrap();
        assert!(s.upright && s.elongation < 1.1, "{s:?}");
        let t = s.pose.translation();
        assert!((t.x - 0.04).abs() < 1e-3 && (t.y + 0.06).abs() < 1e-3 && (t.z - zc).abs() < 1e-12);
        assert!(s.pose.tilt() > 1.5, "axis up");
        assert!(!silhouette_start(&disc, &bg, &cam, &cfg).unwrap().upright);
        let e = silhouette_start(&bg, &bg, &cam, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no object"), "{e}");
        let small = RgbaImage::filled(160, 120, [0, 0, 0, 255]);
        let e = silhouette_start(&small, &bg, &cam, &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("background does not match"), "{e}");
    }
}
