//! A pose placed by its silhouette alone: the pixels that differ from the empty scene against
//! the object's coverage in a render. A body of revolution's silhouette does not change with its
//! turn about its own axis, so this places it whatever its turn; the polish stage scans turns at
//! such places as well as at the chains' answer (see [`crate::refine::polish`]), since a place
//! fitted to a wrong turn's label hides the right turn.

use nalgebra::{UnitQuaternion, Vector3};
use softpose_core::{Pose, RgbaImage};
use softpose_render::{Light, SoftRenderer};

use crate::Result;
use crate::target::PoseTarget;

/// The steps (metres, largest first) of [`fit`]; a turn of [`TILT_PER_M`] times a step goes
/// with each.
pub const STEPS: [f64; 3] = [2.0e-3, 1.0e-3, 0.5e-3];

/// Radians per metre of a [`fit`] step: a 1 mm step turns the pose 0.03 rad, which moves a point
/// 33 mm from the turning axis (the default can's radius) by a millimetre and the ends of its
/// rims, about 60 mm from its centre, by about two.
pub const TILT_PER_M: f64 = 30.0;

/// Moves of [`fit`] at one step at most.
pub const MOVES: usize = 4;

/// The object's silhouette in `observed`: 1 where a channel differs from `background` by more
/// than [`crate::start::SILHOUETTE_THRESHOLD`], else 0; one entry per pixel. The two images
/// must be of one size (the shorter decides).
pub fn mask(observed: &RgbaImage, background: &RgbaImage) -> Vec<f32> {
    observed
        .data
        .chunks_exact(4)
        .zip(background.data.chunks_exact(4))
        .map(|(o, b)| {
            let d = (0..3).map(|k| o[k].abs_diff(b[k])).max().unwrap_or(0);
            if d > crate::start::SILHOUETTE_THRESHOLD {
                1.0
            } else {
                0.0
            }
        })
        .collect()
}

/// Mean |coverage - mask| over the pixels of each pose's render by `renderer` (the light does not
/// change the coverage, any will do). An error unless `mask` has one entry per pixel of the
/// renderer's size.
pub fn loss(
    renderer: &mut SoftRenderer,
    poses: &[Pose],
    mask: &[f32],
    light: Light,
) -> Result<Vec<f64>> {
    let (w, h) = (renderer.model().width, renderer.model().height);
    if mask.len() != (w * h) as usize {
        return Err(crate::Error::Usage(format!(
            "a silhouette mask of {} pixels for a {w}x{h} renderer: make the mask at the \
             renderer's size",
            mask.len()
        )));
    }
    let lights = vec![light; poses.len()];
    Ok(renderer
        .render_lit(poses, &lights)?
        .iter()
        .map(|r| {
            let sum: f64 = r
                .data
                .chunks_exact(4)
                .zip(mask)
                .map(|(c, m)| f64::from((c[3] - m).abs()))
                .sum();
            sum / mask.len().max(1) as f64
        })
        .collect())
}

/// `pose` settled by `target` and fitted to `mask` by a pattern search: at each of [`STEPS`],
/// its neighbours moved that far along x, y and the floor's diagonals, and turned
/// [`TILT_PER_M`] times as far about the world's x, y and z through its centre, are settled and
/// scored in one batch ([`loss`]), and the best is taken while it fits better (at most
/// [`MOVES`] times per step). With the number of poses it rendered; `pose` as it is (none
/// rendered) where physics cannot settle it.
///
/// Seed 29 scene 266 (leaning, nearly upright, lid up): the chains' answer a quarter turn off
/// and 4.5 mm from the truth once settled fits 3.0 mm from it, the start (4.1 mm) 1.4 mm; the
/// scan's best turn at either fitted place is the truth's, at neither unfitted one.
pub fn fit(
    target: &mut PoseTarget,
    renderer: &mut SoftRenderer,
    pose: &Pose,
    mask: &[f32],
    light: Light,
) -> Result<(Pose, usize)> {
    let Some(start) = target.settle_pose(pose) else {
        return Ok((*pose, 0));
    };
    let mut here = (start, loss(renderer, &[start], mask, light)?[0]);
    let mut renders = 1;
    for &h in &STEPS {
        for _ in 0..MOVES {
            let (t, q) = (here.0.translation(), here.0.rotation());
            let mut around = floor_neighbours(&here.0, h);
            for axis in [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()] {
                for a in [h * TILT_PER_M, -h * TILT_PER_M] {
                    let r = UnitQuaternion::from_axis_angle(&axis, a) * q;
                    around.extend(Pose::from_parts(t, r).ok());
                }
            }
            let around: Vec<Pose> = around
                .iter()
                .filter_map(|p| target.settle_pose(p))
                .collect();
            if around.is_empty() {
                break;
            }
            let l = loss(renderer, &around, mask, light)?;
            renders += around.len();
            let best = (0..around.len())
                .min_by(|&a, &b| l[a].total_cmp(&l[b]))
                .unwrap_or(0);
            if l[best] < here.1 {
                here = (around[best], l[best]);
            } else {
                break;
            }
        }
    }
    Ok((here.0, renders))
}

/// `pose` moved `h` metres along x, y and the floor's two diagonals, both ways (eight poses, in
/// raster order of the offsets), its rotation kept: the moves of a pattern search on the floor
/// ([`fit`], and the polish stage's place search).
pub(crate) fn floor_neighbours(pose: &Pose, h: f64) -> Vec<Pose> {
    let (t, q) = (pose.translation(), pose.rotation());
    (-1..=1)
        .flat_map(|i| (-1..=1).map(move |j| (i, j)))
        .filter(|&ij| ij != (0, 0))
        .filter_map(|(i, j)| {
            let d = Vector3::new(f64::from(i) * h, f64::from(j) * h, 0.0);
            Pose::from_parts(t + d, q).ok()
        })
        .collect()
}
