//! Starting poses for an observation: the network where it was trained for this camera,
//! otherwise the silhouette, the pixels that differ from the empty scene.

use std::collections::VecDeque;

use nalgebra::{Matrix2, Vector2, Vector3};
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
    /// Pixels of the largest connected region of the closed mask (pixels that differ from the
    /// background, with gaps up to 2 pixels wide filled).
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
/// `background` (the mask closed by a 3x3 square first), cast onto the horizontal plane at the can's centre height; its centroid is the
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
    // Closed first: a lid's rim as grey as the floor draws a line of background pixels across an
    // upright or tilted can that cuts its region in two (in seed 17 scene 2164 the lid alone
    // would be the region: round, and 7 px off the can's centroid).
    let region = largest_region(&closed(&mask, w, h), w, h);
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
        let cast = Pose::from_parts(
            Vector3::new(m.x, m.y, z),
            nalgebra::UnitQuaternion::identity(),
        )?;
        centred_on_silhouette(
            &cast,
            centroid,
            camera,
            config.object.radius,
            config.object.height,
        )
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

/// Rim points per end in [`cylinder_silhouette_centroid`]: the hull's centroid moves under
/// 0.01 px beyond this many.
const RIM_POINTS: usize = 48;
/// The most [`centred_on_silhouette`] moves a pose (m): farther means the silhouette is not this
/// can's (cut by a wall or the image's edge), and the placement it was given is kept.
const MAX_RECENTRE: f64 = 0.015;
/// Steps of [`centred_on_silhouette`] at most.
const RECENTRE_STEPS: usize = 12;
/// [`centred_on_silhouette`] stops when a step is below this (m); a miss ten times larger keeps
/// the pose as given.
const RECENTRE_TOLERANCE: f64 = 1e-5;

/// The image centroid (pixels) of a cylinder's silhouette, `radius` and `height` about `pose`'s
/// axis: the area centroid of the convex hull of its two rims' images (a cylinder is convex, so
/// the hull is its silhouette). `None` when a rim point is behind the camera.
pub fn cylinder_silhouette_centroid(
    camera: &Camera,
    radius: f64,
    height: f64,
    pose: &Pose,
) -> Option<[f64; 2]> {
    let iso = nalgebra::Isometry3::from_parts(pose.translation().into(), pose.rotation());
    let mut pts = Vec::with_capacity(2 * RIM_POINTS);
    for z in [-0.5 * height, 0.5 * height] {
        for k in 0..RIM_POINTS {
            let a = std::f64::consts::TAU * k as f64 / RIM_POINTS as f64;
            let p = iso * nalgebra::Point3::new(radius * a.cos(), radius * a.sin(), z);
            let (u, v, _) = camera.project(&p)?;
            pts.push(Vector2::new(u, v));
        }
    }
    polygon_centroid(&convex_hull(pts))
}

/// `pose` moved horizontally until its cylinder's silhouette has its centroid at `centroid`
/// (pixels). The centroid of a can's silhouette off the optical axis is not the image of its
/// centre: its near end and its visible side push it outward, which put upright starts cast
/// from the centroid 5 mm off on average (seeds 5, 6 and 8). Kept as given when the move would
/// exceed 15 mm, the solve does not converge, or the silhouette cannot be projected.
pub fn centred_on_silhouette(
    pose: &Pose,
    centroid: [f64; 2],
    camera: &Camera,
    radius: f64,
    height: f64,
) -> Pose {
    let t = pose.translation();
    let at = |q: &Vector2<f64>| Pose::from_parts(Vector3::new(q.x, q.y, t.z), pose.rotation());
    // Where the silhouette's centroid of the can at q casts onto the plane at its height.
    let cast = |q: &Vector2<f64>| {
        at(q)
            .ok()
            .and_then(|p| cylinder_silhouette_centroid(camera, radius, height, &p))
            .and_then(|c| camera.ray_at_height(c[0], c[1], t.z))
            .map(|c| Vector2::new(c.x, c.y))
    };
    let Some(goal) = camera
        .ray_at_height(centroid[0], centroid[1], t.z)
        .map(|g| Vector2::new(g.x, g.y))
    else {
        return *pose;
    };
    // Broyden's method in the plane: the cast moves with the place about one to one.
    let start = Vector2::new(t.x, t.y);
    let mut q = start;
    let Some(mut c) = cast(&q) else {
        return *pose;
    };
    let mut jacobian = Matrix2::identity();
    for _ in 0..RECENTRE_STEPS {
        let Some(step) = jacobian.try_inverse().map(|inv| inv * (goal - c)) else {
            return *pose;
        };
        if step.norm() < RECENTRE_TOLERANCE {
            break;
        }
        q += step;
        let Some(next) = cast(&q) else {
            return *pose;
        };
        jacobian += (next - c - jacobian * step) * step.transpose() / step.norm_squared();
        c = next;
    }
    if (goal - c).norm() > 10.0 * RECENTRE_TOLERANCE || (q - start).norm() > MAX_RECENTRE {
        return *pose;
    }
    at(&q).unwrap_or(*pose)
}

/// The convex hull of `pts`, counter-clockwise in (u, v) (Andrew's monotone chain).
fn convex_hull(mut pts: Vec<Vector2<f64>>) -> Vec<Vector2<f64>> {
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>| {
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<Vector2<f64>> = Vec::with_capacity(pts.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for p in iter {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(*p);
        }
        hull.pop();
    }
    hull
}

/// The area centroid of a simple polygon; `None` when its area is zero.
fn polygon_centroid(poly: &[Vector2<f64>]) -> Option<[f64; 2]> {
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for (i, p) in poly.iter().enumerate() {
        let q = poly[(i + 1) % poly.len()];
        let c = p.x * q.y - q.x * p.y;
        a += c;
        cx += (p.x + q.x) * c;
        cy += (p.y + q.y) * c;
    }
    (a.abs() > 1e-12).then(|| [cx / (3.0 * a), cy / (3.0 * a)])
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

/// `mask` (`w` by `h`) closed by a 3x3 square: dilated, then eroded (outside the image counts as
/// set). Holes, notches and gaps up to 2 pixels wide are filled, so regions that close are
/// joined; nothing set is cleared.
fn closed(mask: &[bool], w: usize, h: usize) -> Vec<bool> {
    let square = |m: &[bool], x: usize, y: usize, any: bool| {
        let mut hit = !any;
        for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
            for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                if m[yy * w + xx] == any {
                    hit = any;
                }
            }
        }
        hit
    };
    let dilated: Vec<bool> = (0..w * h)
        .map(|i| square(mask, i % w, i / w, true))
        .collect();
    (0..w * h)
        .map(|i| square(&dilated, i % w, i / w, false))
        .collect()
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

    /// A disc cut by a one-pixel diagonal line of background (a lid's rim as grey as the floor):
    /// its two parts are one region once closed, with the disc's centroid; a blob 3 pixels away
    /// stays apart.
    #[test]
    fn closing_joins_a_region_cut_by_a_thin_line() {
        let (w, h) = (40, 30);
        let disc = |x: usize, y: usize| {
            let (dx, dy) = (x as f64 - 15.5, y as f64 - 14.5);
            dx * dx + dy * dy < 100.0
        };
        let mut m: Vec<bool> = (0..w * h)
            .map(|i| disc(i % w, i / w) && (i % w + i / w) != 28)
            .collect();
        for y in 12..17 {
            for x in 29..32 {
                m[y * w + x] = true;
            }
        }
        let cut = largest_region(&m, w, h);
        let whole = largest_region(&closed(&m, w, h), w, h);
        let n_disc = (0..w * h).filter(|&i| disc(i % w, i / w)).count();
        assert!(cut.len() < n_disc * 3 / 4, "{} of {n_disc}", cut.len());
        assert_eq!(whole.len(), n_disc);
        let c = whole.iter().fold([0.0, 0.0], |a, &i| {
            [a[0] + (i % w) as f64, a[1] + (i / w) as f64]
        });
        assert!((c[0] / n_disc as f64 - 15.5).abs() < 0.1);
        assert!((c[1] / n_disc as f64 - 14.5).abs() < 0.1);
        // The blob 3 px off the disc's edge is not joined.
        assert!(whole.iter().all(|&i| i % w < 29));
    }

    /// At the image's edge the outside counts as set: a region touching the border keeps its
    /// border pixels, and a 1-pixel gap beside the edge is filled.
    #[test]
    fn closing_keeps_a_region_at_the_image_edge() {
        let (w, h) = (6, 5);
        // Columns 0-1 and 3-5 set in every row; column 2 empty: a 1 px gap.
        let m: Vec<bool> = (0..w * h).map(|i| i % w != 2).collect();
        let c = closed(&m, w, h);
        assert!(c.iter().all(|&x| x), "{c:?}");
        // A lone pixel in a corner stays, and nothing else is set.
        let mut one = vec![false; w * h];
        one[0] = true;
        assert_eq!(closed(&one, w, h), one);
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
        // A standing can is an upright can when scenes may hold upright cans, a lying one otherwise.
        let mut full = cfg.clone();
        full.spawn.orientation = SpawnOrientation::Full;
        let zc = full.bin.floor_top + 0.5 * full.object.height;
        let disc = painted_cylinder(&cam, &full, 0.04, -0.06);
        let s = silhouette_start(&disc, &bg, &cam, &full).unwrap();
        assert!(s.upright && s.elongation < ROUND, "{s:?}");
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

    /// An upright cylinder's silhouette, painted by casting each pixel's ray at it.
    fn painted_cylinder(cam: &Camera, cfg: &SceneConfig, x: f64, y: f64) -> RgbaImage {
        let (r, h) = (cfg.object.radius, cfg.object.height);
        let (lo, hi) = (cfg.bin.floor_top, cfg.bin.floor_top + h);
        let mut img = RgbaImage::filled(320, 240, [90, 90, 90, 255]);
        for v in 0..240u32 {
            for u in 0..320u32 {
                let (o, d) = cam.ray(u as f64 + 0.5, v as f64 + 0.5);
                let (ox, oy) = (o.x - x, o.y - y);
                // The side: |(o + t d)_xy| = r with the hit's height on the can.
                let a = d.x * d.x + d.y * d.y;
                let b = 2.0 * (ox * d.x + oy * d.y);
                let c = ox * ox + oy * oy - r * r;
                let disc = b * b - 4.0 * a * c;
                let side = disc >= 0.0 && {
                    let t = (-b - disc.sqrt()) / (2.0 * a);
                    let z = o.z + t * d.z;
                    (lo..=hi).contains(&z)
                };
                // The top: the ray meets its plane inside the rim.
                let t = (hi - o.z) / d.z;
                let top = (ox + t * d.x).hypot(oy + t * d.y) < r;
                if side || top {
                    let o = 4 * (v * 320 + u) as usize;
                    img.data[o..o + 3].copy_from_slice(&[200, 30, 30]);
                }
            }
        }
        img
    }

    /// Off the optical axis an upright can's silhouette reaches outward (its near end, its side),
    /// so the centroid's ray misses the centre by millimetres; the cylinder's own silhouette
    /// brings the start back onto it.
    #[test]
    fn upright_starts_land_on_the_cans_centre_off_the_optical_axis() {
        let mut cfg = SceneConfig::default();
        cfg.spawn.orientation = SpawnOrientation::Full;
        let cam = cfg.camera().unwrap();
        let bg = RgbaImage::filled(320, 240, [90, 90, 90, 255]);
        let zc = cfg.bin.floor_top + 0.5 * cfg.object.height;
        let (r, h) = (cfg.object.radius, cfg.object.height);
        let mut worst_cast: f64 = 0.0;
        for (x, y) in [(0.04, -0.06), (0.12, -0.17), (-0.125, -0.2), (0.08, 0.15)] {
            let img = painted_cylinder(&cam, &cfg, x, y);
            let s = silhouette_start(&img, &bg, &cam, &cfg).unwrap();
            let truth =
                Pose::from_parts(Vector3::new(x, y, zc), nalgebra::UnitQuaternion::identity())
                    .unwrap();
            // The hull's centroid is the painted silhouette's, to a fraction of a pixel.
            let c = cylinder_silhouette_centroid(&cam, r, h, &truth).unwrap();
            assert!(
                (c[0] - s.centroid[0]).hypot(c[1] - s.centroid[1]) < 0.3,
                "{c:?} {:?}",
                s.centroid
            );
            let cast = cam.ray_at_height(s.centroid[0], s.centroid[1], zc).unwrap();
            worst_cast = worst_cast.max((cast.x - x).hypot(cast.y - y));
            let start =
                Pose::from_parts(cast.coords, nalgebra::UnitQuaternion::identity()).unwrap();
            let t = centred_on_silhouette(&start, s.centroid, &cam, r, h).translation();
            assert!(
                (t.x - x).hypot(t.y - y) < 5e-4 && (t.z - zc).abs() < 1e-9,
                "({x}, {y}): {t:?}"
            );
            if s.upright {
                let t = s.pose.translation();
                assert!((t.x - x).hypot(t.y - y) < 5e-4, "({x}, {y}): {t:?}");
            }
        }
        assert!(
            worst_cast > 3e-3,
            "the centroid's ray alone is off by {worst_cast}"
        );
    }
}
