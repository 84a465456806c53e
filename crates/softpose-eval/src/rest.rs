//! The global start of full coordinates: every way the can rests in the bin (on its side at any
//! yaw and roll, upright on either end, leaning on a wall), each placed from the silhouette, so
//! no start needs to be known. The can's collision shape is a cylinder, unchanged by a turn
//! about its own axis or by swapping its ends, so physics settles one pose per rest state and
//! every roll and end of it rests the same way: they are scored already settled.

use nalgebra::{Unit, UnitQuaternion, Vector3};
use softpose_core::{Camera, Pose};
use softpose_physics::Physics;
use softpose_physics::scene::RestKind;

use crate::candidates::{Candidate, Source, around};
use crate::start::{SilhouetteStart, centred_on_silhouette};

/// Tilts from the vertical (radians) over which a leaning can's tilt is solved from the
/// silhouette's distance to the wall: a steeper can stands up, and past the upper end (the
/// farthest reach) the reach shrinks again (see [`LEAN_LOW`]).
const LEAN_RANGE: [f64; 2] = [0.17, 0.98];
/// Tilts (radians from the vertical) of the low leans, past the farthest reach: the upper rim
/// on the wall, the lower on the floor.
const LEAN_LOW: [f64; 2] = [1.15, 1.3];
/// Tilts (radians from the vertical) of the wedged cans: the lower rim in a wall's foot, the
/// top tipped away from the wall (seeds 8 and 9 hold cans so at 0.36-0.48 rad).
const LEAN_WEDGED: [f64; 2] = [0.35, 0.5];
/// Tilts (radians) of the leans into a corner.
const LEAN_CORNER: [f64; 3] = [0.8, 1.0, 1.2];
/// How much farther than the farthest leaning centre the silhouette may be from a wall (m) for
/// that wall to get leaning candidates.
const LEAN_REACH_SLACK: f64 = 0.025;
/// Yaws from a wall's normal (radians) at which the silhouette's long axis gets leaning
/// candidates of its own along it: nearer the normal the lean straight at the wall serves, and
/// farther the can lies along the wall.
const LEAN_OBLIQUE: [f64; 2] = [0.1, 1.0];
/// Tilts tried after the first, this much flatter each (radians).
const LEAN_STEP: f64 = 0.1;
/// Leaning candidates start at the tilt the silhouette's centroid gives and this much either
/// side of it (radians).
const LEAN_SPREAD: f64 = 0.15;

/// Candidates for every rest state from the silhouette `sil` (seen by `camera`): on its side along
/// the silhouette's axis, upright on both ends, and leaning on each wall within reach, each at
/// both ends and `rolls` turns about its axis (about the vertical when upright). Upright and
/// leaning candidates come settled; `notes` says why a rest state gave none.
pub fn rest_candidates(
    sil: &SilhouetteStart,
    camera: &Camera,
    physics: &Physics,
    rolls: usize,
    notes: &mut Vec<String>,
) -> Vec<Candidate> {
    let cfg = physics.config();
    let (r, h) = (cfg.object.radius, cfg.object.height);
    let at = |z: f64| camera.ray_at_height(sil.centroid[0], sil.centroid[1], z);
    let mut out = vec![];
    // On its side: the silhouette's axis (its lying estimate when it is elongated).
    let side = if sil.upright {
        at(cfg.resting_height())
            .and_then(|p| Pose::lying(p.x, p.y, cfg.resting_height(), sil.lying_yaw).ok())
    } else {
        Some(sil.pose)
    };
    if let Some(base) = side {
        out.extend(around(&base, Source::Silhouette, rolls, cfg));
    }
    // Upright: one settle, then both ends and every turn about the vertical.
    let z_up = cfg.bin.floor_top + 0.5 * h;
    match at(z_up)
        .map(|p| Pose::from_parts(Vector3::new(p.x, p.y, z_up), UnitQuaternion::identity()))
        .map(|p| p.map(|p| centred_on_silhouette(&p, sil.centroid, camera, r, h)))
    {
        Some(Ok(stand)) => match physics.settle(&stand) {
            Ok(s) if RestKind::of(&s.pose) == RestKind::UprightTopUp => {
                out.extend(spun(&s.pose, Vector3::z_axis(), rolls));
            }
            Ok(s) => notes.push(format!(
                "upright: a can stood at the silhouette came to rest {:?}",
                RestKind::of(&s.pose)
            )),
            Err(e) => notes.push(format!("upright: {e}")),
        },
        _ => notes.push("upright: the silhouette's ray does not meet the can's height".into()),
    }
    // Leaning on each wall within reach.
    let z_lean = cfg.bin.floor_top + 0.5 * h * 0.5f64.cos() + r * 0.5f64.sin();
    let Some(p) = at(z_lean) else {
        return out;
    };
    let reach = |phi: f64| lean_reach(phi, 1.0, r, h);
    let walls = [
        (Vector3::x(), cfg.bin.inner_half_x - p.x),
        (-Vector3::x(), cfg.bin.inner_half_x + p.x),
        (Vector3::y(), cfg.bin.inner_half_y - p.y),
        (-Vector3::y(), cfg.bin.inner_half_y + p.y),
    ];
    for (n, d) in walls {
        if d > reach(LEAN_RANGE[1]) + LEAN_REACH_SLACK {
            continue;
        }
        let mut why = String::new();
        let mut kept: Vec<Pose> = vec![];
        // Leaning straight at the wall, and along the silhouette's long axis where that points
        // at the wall obliquely: a can leans on a wall at any yaw (seed 16 holds low leans 0.2-0.5
        // rad off the wall's normal), and an elongated silhouette shows the yaw.
        for dir in std::iter::once(n).chain(oblique_lean(sil, n)) {
            let cos_yaw = dir.dot(&n);
            let reach_along = |phi: f64| lean_reach(phi, cos_yaw, r, h);
            // The tilt that puts the centre where the silhouette is, and tilts LEAN_SPREAD
            // either side of it: the silhouette's centroid is not the centre's image on a tilted
            // can seen obliquely near a wall (foreign overhead images put it 0.1-0.2 rad off).
            // From each, flatter ones until physics holds it leaning (a can too upright stands
            // up).
            let first_along = lean_for(d, &reach_along);
            for start in [
                first_along - LEAN_SPREAD,
                first_along,
                first_along + LEAN_SPREAD,
            ] {
                let mut phi = start.clamp(LEAN_RANGE[0], LEAN_RANGE[1]);
                let leaning = loop {
                    match lean_on(
                        dir,
                        phi,
                        Vector3::new(p.x, p.y, 0.0) + (d - reach_along(phi)) * n,
                        physics,
                    ) {
                        Ok(s) if RestKind::of(&s) == RestKind::Leaning => break Some(s),
                        Ok(s) => why = format!("came to rest {:?}", RestKind::of(&s)),
                        Err(e) => why = e.to_string(),
                    }
                    phi += LEAN_STEP;
                    if phi > LEAN_RANGE[1] {
                        break None;
                    }
                };
                keep_new(&mut kept, leaning);
            }
            // Past the tilt of the farthest reach the reach shrinks again (straight at the wall;
            // along an axis more than about 0.6 rad off the normal it still grows): a can lower
            // than that rests its upper rim on the wall (seed 8 holds cans at 1.18-1.33 rad).
            // Its centre is then within a few millimetres of the same distance from the wall at
            // every such tilt, so these are placed touching the wall rather than solved from
            // the silhouette.
            for phi in LEAN_LOW {
                let at_wall = Vector3::new(p.x, p.y, 0.0) + (d - reach_along(phi)) * n;
                match lean_on(dir, phi, at_wall, physics) {
                    Ok(s) if RestKind::of(&s) == RestKind::Leaning => keep_new(&mut kept, Some(s)),
                    Ok(s) => why = format!("came to rest {:?}", RestKind::of(&s)),
                    Err(e) => why = e.to_string(),
                }
            }
        }
        // Wedged: the lower rim in the wall's foot, the top tipped away from the wall, steeper
        // than the balance tilt (the wall stops the can from standing up). Its centre is as far
        // from the wall as a lean onto it at the same tilt.
        for phi in LEAN_WEDGED {
            let at_wall = Vector3::new(p.x, p.y, 0.0) + (d - reach(phi)) * n;
            match lean_on(-n, phi, at_wall, physics) {
                Ok(s) if RestKind::of(&s) == RestKind::Leaning => keep_new(&mut kept, Some(s)),
                Ok(s) => why = format!("came to rest {:?}", RestKind::of(&s)),
                Err(e) => why = e.to_string(),
            }
        }
        if kept.is_empty() {
            notes.push(format!(
                "leaning: a can leant on the wall towards [{:.0}, {:.0}] at tilts from {:.2} \
                 rad (the last: {why})",
                n.x,
                n.y,
                (lean_for(d, &reach) - LEAN_SPREAD).max(LEAN_RANGE[0])
            ));
        }
        for s in kept {
            out.extend(spun(&s, Unit::new_normalize(s.axis()), rolls));
        }
    }
    // Into a corner: a can near two walls can lean across the corner, its rim on both.
    let near = |d: f64| d <= reach(LEAN_RANGE[1]) + LEAN_REACH_SLACK;
    for (a, b) in [(0, 2), (0, 3), (1, 2), (1, 3)] {
        let ((na, da), (nb, db)) = (walls[a], walls[b]);
        if !(near(da) && near(db)) {
            continue;
        }
        let n = (da * na + db * nb).normalize();
        let mut kept: Vec<Pose> = vec![];
        for phi in LEAN_CORNER {
            let xy = Vector3::new(p.x, p.y, 0.0);
            if let Ok(s) = lean_on(n, phi, xy, physics)
                && RestKind::of(&s) == RestKind::Leaning
            {
                keep_new(&mut kept, Some(s));
            }
        }
        for s in kept {
            out.extend(spun(&s, Unit::new_normalize(s.axis()), rolls));
        }
    }
    out
}

/// The silhouette's long axis as a horizontal direction towards the wall of outward normal `n`,
/// when the silhouette is elongated and its axis is turned from `n` by [`LEAN_OBLIQUE`] (a
/// lean straight at the wall is tried anyway; one along the wall leans on no wall).
fn oblique_lean(sil: &SilhouetteStart, n: Vector3<f64>) -> Option<Vector3<f64>> {
    if sil.upright {
        return None;
    }
    let a = sil.pose.axis();
    let a = Vector3::new(a.x, a.y, 0.0).try_normalize(1e-9)?;
    let a = if a.dot(&n) < 0.0 { -a } else { a };
    let yaw = a.dot(&n).clamp(-1.0, 1.0).acos();
    (LEAN_OBLIQUE[0]..=LEAN_OBLIQUE[1])
        .contains(&yaw)
        .then_some(a)
}

/// Adds `lean` to `kept` unless a kept lean has nearly its axis and place: starts that settle
/// to the same lean give it once.
fn keep_new(kept: &mut Vec<Pose>, lean: Option<Pose>) {
    if let Some(s) = lean.filter(|s| {
        kept.iter().all(|k| {
            k.axis().angle(&s.axis()) > 0.5 * LEAN_SPREAD
                || (k.translation() - s.translation()).norm() > 0.01
        })
    }) {
        kept.push(s);
    }
}

/// The can leaning at tilt `phi` towards the horizontal direction `n` (a wall's outward normal,
/// or oblique to it), its centre at `xy` (horizontally) and its lower rim just above the floor,
/// settled.
fn lean_on(
    n: Vector3<f64>,
    phi: f64,
    xy: Vector3<f64>,
    physics: &Physics,
) -> softpose_core::Result<Pose> {
    let cfg = physics.config();
    let (r, h) = (cfg.object.radius, cfg.object.height);
    let axis = Unit::new_normalize(phi.cos() * Vector3::z() + phi.sin() * n);
    let q = UnitQuaternion::rotation_between(&Vector3::z(), &axis)
        .unwrap_or_else(UnitQuaternion::identity);
    let z = cfg.bin.floor_top + 0.5 * h * phi.cos() + r * phi.sin() + 0.002;
    let start = Pose::from_parts(Vector3::new(xy.x, xy.y, z), q)?;
    Ok(physics.settle(&start)?.pose)
}

/// How far the centre of a can (radius `r`, height `h`) tilted `phi` from the vertical stands
/// from the wall it leans on, when its axis turns towards the wall's normal with `cos_yaw` (1:
/// straight at it): the upper rim's reach along the normal.
fn lean_reach(phi: f64, cos_yaw: f64, r: f64, h: f64) -> f64 {
    let s = phi.sin() * cos_yaw;
    0.5 * h * s + r * (1.0 - s * s).max(0.0).sqrt()
}

/// The tilt in [`LEAN_RANGE`] at which a leaning can's centre lies `d` from the wall (`reach`
/// gives that distance for a tilt, increasing over the range); the nearer end when out of it.
fn lean_for(d: f64, reach: &dyn Fn(f64) -> f64) -> f64 {
    let (mut lo, mut hi) = (LEAN_RANGE[0], LEAN_RANGE[1]);
    if d <= reach(lo) {
        return lo;
    }
    if d >= reach(hi) {
        return hi;
    }
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if reach(mid) < d {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// `settled` at both ends and `rolls` turns about `axis` (through its centre), already settled:
/// the cylinder occupies the same space in each.
fn spun(settled: &Pose, axis: Unit<Vector3<f64>>, rolls: usize) -> Vec<Candidate> {
    let t = settled.translation();
    // Any horizontal line across the axis swaps the ends in place.
    let across = Unit::try_new(axis.cross(&Vector3::z()), 1e-9).unwrap_or(Vector3::x_axis());
    let mut out = vec![];
    for flipped in [false, true] {
        let end = if flipped {
            UnitQuaternion::from_axis_angle(&across, std::f64::consts::PI)
        } else {
            UnitQuaternion::identity()
        };
        for k in 0..rolls {
            let roll = std::f64::consts::TAU * k as f64 / rolls as f64;
            let q = UnitQuaternion::from_axis_angle(&axis, roll) * end * settled.rotation();
            if let Ok(pose) = Pose::from_parts(t, q) {
                out.push(Candidate {
                    settled: Some(pose),
                    ..Candidate::new(Source::Silhouette, flipped, roll, pose)
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use softpose_core::SceneConfig;
    use softpose_core::config::SpawnOrientation;

    fn full_physics() -> Physics {
        let mut cfg = SceneConfig::default();
        cfg.spawn.orientation = SpawnOrientation::Full;
        Physics::new(&cfg).unwrap()
    }

    /// A silhouette whose centroid is the image of `p` (its region's other fields made up).
    fn silhouette_at(
        camera: &Camera,
        p: Vector3<f64>,
        yaw: f64,
        cfg: &SceneConfig,
    ) -> SilhouetteStart {
        let (u, v, _) = camera.project(&nalgebra::Point3::from(p)).unwrap();
        SilhouetteStart {
            pose: Pose::lying(p.x, p.y, cfg.resting_height(), yaw).unwrap(),
            pixels: 500,
            elongation: 1.5,
            upright: false,
            centroid: [u, v],
            lying_yaw: yaw,
        }
    }

    #[test]
    fn every_rest_state_gets_candidates_that_stay_at_rest() {
        let ph = full_physics();
        let cfg = ph.config().clone();
        let camera = cfg.camera().unwrap();
        // Near the +x wall: side, upright and leaning candidates; 12 rolls x 2 ends each.
        let near_wall = Vector3::new(cfg.bin.inner_half_x - 0.05, 0.03, 0.07);
        let sil = silhouette_at(&camera, near_wall, 1.0, &cfg);
        let mut notes = vec![];
        let c = rest_candidates(&sil, &camera, &ph, 12, &mut notes);
        let kinds = |c: &[Candidate], k: RestKind| {
            c.iter()
                .filter(|c| RestKind::of(&c.settled.unwrap_or(c.pose)) == k)
                .count()
        };
        eprintln!("notes: {notes:?}");
        assert_eq!(kinds(&c, RestKind::Side), 24);
        assert_eq!(kinds(&c, RestKind::UprightTopUp), 12);
        assert_eq!(kinds(&c, RestKind::UprightTopDown), 12);
        // Each lean physics holds (steep and low), at 12 rolls and both ends.
        let leaning = kinds(&c, RestKind::Leaning);
        assert!(leaning >= 24 && leaning % 24 == 0, "{leaning}: {notes:?}");
        // The leaning ones touch the +x wall, and physics keeps each of them where it is.
        for cand in c
            .iter()
            .filter(|c| RestKind::of(&c.pose) == RestKind::Leaning)
        {
            assert!(cand.pose.axis().x.abs() > 0.1);
            let s = ph.settle(&cand.pose).unwrap().pose;
            assert!(
                (s.translation() - cand.pose.translation()).norm() < 0.005,
                "{} from {:?} to {:?}, axis {:?}",
                cand.describe(),
                cand.pose.translation().as_slice(),
                s.translation().as_slice(),
                cand.pose.axis().as_slice()
            );
            assert!(s.axis().dot(&cand.pose.axis()) > 0.99);
        }
        // Every pair of upright or leaning candidates is a different rotation.
        let spun: Vec<&Candidate> = c.iter().filter(|c| c.settled.is_some()).collect();
        for i in 0..spun.len() {
            for j in 0..i {
                let a = spun[i].pose.rotation().angle_to(&spun[j].pose.rotation());
                // Two leans are kept apart by at least half LEAN_SPREAD.
                assert!(a > 0.5 * LEAN_SPREAD, "{i} {j}: {a}");
            }
        }
        // In the middle of the bin no wall is within reach.
        let sil = silhouette_at(&camera, Vector3::new(0.0, 0.0, 0.07), 1.0, &cfg);
        let c = rest_candidates(&sil, &camera, &ph, 12, &mut vec![]);
        assert_eq!(kinds(&c, RestKind::Leaning), 0);
        assert_eq!(c.len(), 48);
    }

    /// For a leaning truth (`x, y, z, qw, qx, qy, qz`) whose silhouette centroid is its
    /// cylinder's: the leaning candidate nearest it, its distance (m) and axis angle (rad). With
    /// `along_truth` the silhouette's long axis is the truth's axis on the floor; without, the
    /// silhouette is round, so only the leans straight at a wall serve.
    fn nearest_leaning_candidate(v: &[f64; 7], along_truth: bool) -> (f64, f64) {
        let ph = full_physics();
        let cfg = ph.config().clone();
        let camera = cfg.camera().unwrap();
        let (r, h) = (cfg.object.radius, cfg.object.height);
        let truth = Pose::from_vec7(v).unwrap();
        assert_eq!(RestKind::of(&truth), RestKind::Leaning);
        // Pose::lying's axis at yaw y is (sin y, -cos y, 0).
        let yaw = truth.axis().x.atan2(-truth.axis().y);
        let mut sil = silhouette_at(&camera, truth.translation(), yaw, &cfg);
        sil.upright = !along_truth;
        sil.centroid = crate::start::cylinder_silhouette_centroid(&camera, r, h, &truth).unwrap();
        rest_candidates(&sil, &camera, &ph, 12, &mut vec![])
            .iter()
            .filter(|c| RestKind::of(&c.pose) == RestKind::Leaning)
            .map(|c| {
                (
                    (c.pose.translation() - truth.translation()).norm(),
                    c.pose.axis().angle(&truth.axis()),
                )
            })
            .min_by(|a, b| (a.0 + 0.02 * a.1).total_cmp(&(b.0 + 0.02 * b.1)))
            .unwrap()
    }

    /// Leaning cans of seed 8 that the search used to miss (its candidates leant only onto
    /// one wall and no lower than the farthest reach): low on a wall, and across a corner. Each
    /// gets a leaning candidate near it.
    #[test]
    fn low_and_corner_leans_get_candidates() {
        for (name, v) in [
            // Low on the -x wall, 1.24 rad from the vertical.
            (
                "750",
                [
                    -0.13592, -0.03796, 0.06337, 0.69106, -0.25037, -0.52513, 0.42894,
                ],
            ),
            // Across the (+x, -y) corner, 1.20 and 1.33 rad.
            (
                "63",
                [
                    0.13611, -0.2062, 0.06498, 0.81834, 0.44809, 0.34174, 0.11295,
                ],
            ),
            (
                "161",
                [
                    0.13846, -0.20421, 0.05995, 0.48808, -0.78664, 0.02977, 0.37695,
                ],
            ),
        ] {
            let (place, axis) = nearest_leaning_candidate(&v, false);
            assert!(place < 0.008 && axis < 0.2, "{name}: {place} m, {axis} rad");
        }
    }

    /// Low leans of seed 16 turned 0.2-0.5 rad from their wall's normal, which the search met
    /// only with leans straight at the wall (their nearest 0.20-0.27 rad off; the answers ended
    /// 0.28-0.32 rad off, two of them 12 mm off on their side): each gets a leaning candidate
    /// near it along the silhouette's axis, and none straight at the wall does.
    #[test]
    fn oblique_leans_get_candidates_along_the_silhouette() {
        for (name, v) in [
            (
                "94",
                [
                    -0.134196, 0.213112, 0.061518, 0.557658, 0.591653, 0.536812, 0.225382,
                ],
            ),
            (
                "121",
                [
                    -0.134580, -0.221787, 0.066210, 0.473429, -0.566702, 0.615639, -0.275141,
                ],
            ),
            (
                "960",
                [
                    -0.142530, -0.204117, 0.062029, 0.083108, -0.213562, -0.556412, 0.798680,
                ],
            ),
            (
                "1228",
                [
                    0.150158, -0.205790, 0.060628, 0.552611, -0.615085, -0.499851, -0.257761,
                ],
            ),
        ] {
            let (place, axis) = nearest_leaning_candidate(&v, true);
            assert!(
                place < 0.008 && axis < 0.15,
                "{name}: {place} m, {axis} rad"
            );
            let (_, straight) = nearest_leaning_candidate(&v, false);
            assert!(
                straight > 0.15,
                "{name}: a straight lean {straight} rad off"
            );
        }
    }

    /// Cans of seeds 8 and 9 wedged at a wall's foot, tipped away from it (the search stood them
    /// upright): each gets a leaning candidate near it.
    #[test]
    fn wedged_cans_get_candidates() {
        for (name, v) in [
            (
                "seed 8, 773",
                [
                    0.06362, 0.21236, 0.07537, 0.72232, 0.13481, -0.18644, 0.65217,
                ],
            ),
            (
                "seed 9, 1889",
                [
                    -0.14238, -0.15427, 0.07535, 0.3676, -0.21512, 0.067, -0.90228,
                ],
            ),
        ] {
            let (place, axis) = nearest_leaning_candidate(&v, false);
            assert!(place < 0.008 && axis < 0.2, "{name}: {place} m, {axis} rad");
        }
    }

    #[test]
    fn the_lean_reach_is_the_rims_farthest_point_along_the_normal() {
        let (r, h) = (0.034, 0.1);
        for phi in [0.2, 0.6, 1.0, 1.3] {
            // Straight at the wall: the familiar h/2 sin + r cos.
            let straight = 0.5 * h * f64::sin(phi) + r * f64::cos(phi);
            assert!((lean_reach(phi, 1.0, r, h) - straight).abs() < 1e-12);
            for yaw in [0.3, 0.7, 1.0] {
                // The axis tilted phi towards a direction yaw off the normal (x); the rims' points
                // farthest along x, by brute force.
                let a = Vector3::new(
                    phi.sin() * f64::cos(yaw),
                    phi.sin() * f64::sin(yaw),
                    phi.cos(),
                );
                let u = a.cross(&Vector3::z()).normalize();
                let v = a.cross(&u);
                let far = (0..3600)
                    .map(|k| {
                        let t = std::f64::consts::TAU * k as f64 / 3600.0;
                        (0.5 * h * a + r * (t.cos() * u + t.sin() * v)).x
                    })
                    .fold(f64::MIN, f64::max);
                let got = lean_reach(phi, f64::cos(yaw), r, h);
                assert!(
                    (got - far).abs() < 1e-5,
                    "phi {phi} yaw {yaw}: {got} vs {far}"
                );
            }
        }
    }

    #[test]
    fn lean_solves_the_wall_distance_within_its_range() {
        let reach = |phi: f64| 0.05 * phi.sin() + 0.034 * phi.cos();
        let phi = lean_for(reach(0.5), &reach);
        assert!((phi - 0.5).abs() < 1e-9);
        assert_eq!(lean_for(0.0, &reach), LEAN_RANGE[0]);
        assert_eq!(lean_for(1.0, &reach), LEAN_RANGE[1]);
    }
}
