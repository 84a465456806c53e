//! Scored starts: candidate poses from the silhouette and from the network, each at both ends
//! of the can's axis and at several rolls about it, settled and scored together in one batched
//! forward render against the observation. The best candidates that differ from each other
//! (distinct modes) seed the chains. Nothing is trusted unscored: a network that has never seen
//! this camera, light or can simply loses.

use nalgebra::{UnitQuaternion, Vector3};
use softpose_core::{Camera, Pose, RgbaImage, SceneConfig};
use softpose_net::PoseEstimator;
use softpose_net::eval::Prediction;
use softpose_net::model::{TURN_BINS, turn_bin_centre};
use softpose_physics::Physics;
use softpose_physics::scene::RestKind;
use softpose_render::{SoftImage, SoftRenderer};

use crate::appearance::Appearance;
use crate::start::{SilhouetteStart, silhouette_start};
use crate::{Error, Result};

/// Where a candidate came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// The background difference's largest region (its axis and centre).
    Silhouette,
    /// The pose network's estimate.
    Network,
    /// A pose the user gave (`--init x,y,z,qw,qx,qy,qz`).
    Given,
}

impl Source {
    /// The name refine and estimate print ("silhouette", "network", "given").
    pub fn name(self) -> &'static str {
        match self {
            Source::Silhouette => "silhouette",
            Source::Network => "network",
            Source::Given => "given",
        }
    }
}

/// One candidate start.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Candidate {
    /// Where it came from.
    pub source: Source,
    /// Turned half a turn (the axis's other end) from its source's estimate.
    pub flipped: bool,
    /// Turn about the can's own axis added to the source's estimate (rad).
    pub roll: f64,
    /// The pose before settling (what a chain starts from).
    pub pose: Pose,
    /// The settled pose, if it stayed in the bin.
    pub settled: Option<Pose>,
    /// meanL1 of the settled pose's soft render against the observation (infinite when the
    /// candidate left the bin).
    pub mean_l1: f64,
    /// The network's probability for this candidate's turn about its axis (its turn bins within
    /// one candidate spacing, see [`network_candidates`]); 0 for other sources and for networks
    /// without orientation heads.
    pub prior: f64,
}

impl Candidate {
    /// A candidate from `source` at `pose`, unsettled and unscored, without a prior.
    pub fn new(source: Source, flipped: bool, roll: f64, pose: Pose) -> Self {
        Candidate {
            source,
            flipped,
            roll,
            pose,
            settled: None,
            mean_l1: f64::INFINITY,
            prior: 0.0,
        }
    }

    /// "silhouette, other end, roll +1.57" (with the rest state when it is not on its side:
    /// "silhouette, upright top down, roll +0.52").
    pub fn describe(&self) -> String {
        let rest = match RestKind::of(&self.settled.unwrap_or(self.pose)) {
            RestKind::Side => "",
            RestKind::UprightTopUp => ", upright top up",
            RestKind::UprightTopDown => ", upright top down",
            RestKind::Leaning => ", leaning",
        };
        format!(
            "{}{}{rest}, roll {:+.2}",
            self.source.name(),
            if self.flipped { ", other end" } else { "" },
            self.roll
        )
    }
}

/// How the start search runs; every knob with its default.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SearchSettings {
    /// Rolls per axis end (default 12: 30 degrees apart, within the basin the label's
    /// likelihood keeps for a chain).
    pub rolls: usize,
    /// Two candidates are the same mode when their settled poses are closer than both
    /// `distinct_m` (default 0.02 m) and `distinct_rad` (default 0.5 rad) apart.
    pub distinct_m: f64,
    /// See `distinct_m`.
    pub distinct_rad: f64,
    /// Candidates scored again at full size after the appearance fit: the best `rescore` by
    /// meanL1 against the corrected observation (default 8) and, when a coarse size is used, the
    /// best `rescore_fitted` by meanL1 after fitting each one's own appearance (default 4).
    pub rescore: usize,
    /// See `rescore`.
    pub rescore_fitted: usize,
    /// The best `rescore_per_rest` of each rest state (on its side, upright on either end,
    /// leaning onto a wall, wedged at a wall's foot) join the full-size pool too (default 2):
    /// from above, a leaning can's coarse render loses to lying ones that its full-size render
    /// beats.
    pub rescore_per_rest: usize,
    /// Choose the renderer's light among [`light_hypotheses`] (default true); false keeps the
    /// config's.
    pub fit_light: bool,
    /// Every candidate is scored, and the light chosen, at the soft size divided by this
    /// (default 2; 1 scores everything at full size) and with the soft mesh's triangles divided
    /// by it; only the best `rescore` are then scored at full size. See [`coarse_renderer`].
    pub coarse: u32,
    /// The light is chosen at the best `light_at` distinct candidates of the first scoring
    /// (default 3): at the first alone, a wrong roll that scored best under the config's light
    /// chose a light that kept it best (foreign image oblique/023, whose truth scores 1.81
    /// under the light it picks and the answer 1.98 under its own).
    pub light_at: usize,
    /// With a coarse renderer the first scoring, which only picks the candidates the lights are
    /// ranked at, scores every `first_stride`-th candidate (default 2: every other roll, 60
    /// degrees apart); every candidate is scored under the chosen light after.
    pub first_stride: usize,
    /// The chains' light and appearance are those of the best (candidate, light) pair when the
    /// pooled candidates are rendered at full size under each of the `profile_lights` best lights
    /// of the coarse choice, each candidate with its own appearance (default 3; 0 keeps the
    /// coarse choice). See [`search`].
    pub profile_lights: usize,
    /// The search's renders skip the back faces that clearly face away (default true; see
    /// `softpose_render::SoftModel::cull_back_faces`): most back faces skipped, for an image
    /// that barely changes. The chains' renderer is left with every triangle.
    pub cull_back_faces: bool,
    /// Every candidate lies on its side (default false): set it when the chains move lying
    /// coordinates, which cannot represent an upright can. An upright base (a network estimate
    /// standing the can on an end) then proposes nothing and leaves a note.
    pub lying_only: bool,
}

impl Default for SearchSettings {
    fn default() -> Self {
        SearchSettings {
            rolls: 12,
            distinct_m: 0.02,
            distinct_rad: 0.5,
            rescore: 8,
            rescore_fitted: 4,
            rescore_per_rest: 2,
            fit_light: true,
            coarse: 2,
            light_at: 3,
            first_stride: 2,
            profile_lights: 3,
            cull_back_faces: true,
            lying_only: false,
        }
    }
}

/// Whether `pose` stands the can on an end: its axis within 0.5 rad of vertical.
pub fn is_upright(pose: &Pose) -> bool {
    pose.axis().z.abs() > 0.5f64.cos()
}

/// Candidates around `base` at both ends of its axis and `rolls` turns about it. An upright base
/// ([`is_upright`]) gives upright candidates (ends are top up and top down, turns are about the
/// vertical); otherwise it is laid flat at its yaw.
pub fn around(base: &Pose, source: Source, rolls: usize, config: &SceneConfig) -> Vec<Candidate> {
    let t = base.translation();
    let drop = config.spawn.drop_height;
    let mut out = Vec::with_capacity(2 * rolls);
    let upright = is_upright(base);
    for flipped in [false, true] {
        for k in 0..rolls {
            let roll = std::f64::consts::TAU * k as f64 / rolls as f64;
            let pose = if upright {
                let z = config.bin.floor_top + 0.5 * config.object.height + drop;
                let end = if flipped {
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
                } else {
                    UnitQuaternion::identity()
                };
                let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
                Pose::from_parts(Vector3::new(t.x, t.y, z), turn * end)
            } else {
                let yaw = base.yaw() + if flipped { std::f64::consts::PI } else { 0.0 };
                // At rest already (see `Physics::at_rest_on_the_floor`), as lying chains place it.
                let z = config.resting_height();
                // Flipping the axis mirrors the roll's sense; keep the base's own roll at k = 0.
                let base_roll = if flipped { -base.roll() } else { base.roll() };
                Pose::lying_rolled(t.x, t.y, z, yaw, base_roll + roll)
            };
            if let Ok(pose) = pose {
                out.push(Candidate::new(source, flipped, roll, pose));
            }
        }
    }
    out
}

/// What the search was given and found.
pub struct Proposals {
    /// Every candidate, unscored.
    pub candidates: Vec<Candidate>,
    /// The silhouette's own estimate, when it found a region.
    pub silhouette: Option<SilhouetteStart>,
    /// Why a source gave no candidates (for example the silhouette found no object).
    pub notes: Vec<String>,
}

/// Candidates from the silhouette (when a background is given) and from the network (when
/// one is given and accepts the image's size). With `s.lying_only` the silhouette's are lying
/// (both ends, every roll); otherwise every rest state's (see [`crate::rest`]: on its side,
/// upright, leaning on a wall within reach).
pub fn propose(
    observed: &RgbaImage,
    background: Option<&RgbaImage>,
    camera: &Camera,
    physics: &Physics,
    estimator: Option<&PoseEstimator>,
    s: &SearchSettings,
) -> Proposals {
    let config = physics.config();
    let mut p = Proposals {
        candidates: vec![],
        silhouette: None,
        notes: vec![],
    };
    if let Some(bg) = background {
        match silhouette_start(observed, bg, camera, config) {
            Ok(sil) => {
                if s.lying_only {
                    p.candidates
                        .extend(around(&sil.pose, Source::Silhouette, s.rolls, config));
                } else {
                    p.candidates.extend(crate::rest::rest_candidates(
                        &sil,
                        camera,
                        physics,
                        s.rolls,
                        &mut p.notes,
                    ));
                }
                p.silhouette = Some(sil);
            }
            Err(e) => p.notes.push(format!("silhouette: {e}")),
        }
    }
    if let Some(est) = estimator {
        // The orientation network's crop is centred on the silhouette's can when there is one
        // (closer than the pose network's position on images unlike its training set).
        let at = p
            .silhouette
            .as_ref()
            .and_then(|sil| camera.project(&nalgebra::Point3::from(sil.pose.translation())));
        let prediction = match at {
            Some((u, v, _)) => est.predict_one_at(observed, u, v),
            None => est.predict_one(observed),
        };
        match prediction {
            Ok(prediction) => {
                match network_candidates(&prediction, s.rolls, config, s.lying_only) {
                    Ok(c) => p.candidates.extend(c),
                    Err(note) => p.notes.push(format!("network: {note}")),
                }
            }
            Err(e) => p.notes.push(format!("network: {e}")),
        }
    }
    p
}

/// The network's candidates: at both ends of its axis and `rolls` turns about it, as
/// [`around`] places them (upright cans stood up, others laid flat) or, with orientation heads
/// whose axis leans (between 0.3 rad and 1.07 rad, 60 degrees, from the floor) and without
/// `lying_only`, at the network's tilt for physics to settle. With orientation heads the
/// leaning and lying turns start at its best turn (upright ones at turn 0, as [`around`] stands
/// them), and each candidate at its end carries a prior: the turn bins' probability weighted by
/// a triangle one candidate spacing wide, the candidate's turn taken in the network axis's chart
/// (see `Pose::axis_frame`), so the priors of the candidates at one end sum to 1. The error is the note to print when it proposes nothing.
pub fn network_candidates(
    prediction: &Prediction,
    rolls: usize,
    config: &SceneConfig,
    lying_only: bool,
) -> std::result::Result<Vec<Candidate>, String> {
    let base = match prediction.orientation_pose() {
        Some(p) => p,
        None => prediction.pose(),
    }
    .map_err(|e| e.to_string())?;
    if lying_only && is_upright(&base) {
        return Err(
            "its estimate stands the can upright, which lying coordinates cannot \
                    represent; its candidates are left out"
                .into(),
        );
    }
    let Some(o) = &prediction.orientation else {
        return Ok(around(&base, Source::Network, rolls, config));
    };
    let tilt = base.tilt();
    let mut out = if !lying_only && (0.3..1.07).contains(&tilt) {
        let a = base.axis();
        let turn = base.axis_turn();
        let mut c = Vec::with_capacity(2 * rolls);
        for flipped in [false, true] {
            let end = if flipped { -a } else { a };
            for k in 0..rolls {
                let roll = std::f64::consts::TAU * k as f64 / rolls as f64;
                if let Ok(pose) = Pose::from_axis_turn(base.translation(), &end, turn + roll) {
                    c.push(Candidate::new(Source::Network, flipped, roll, pose));
                }
            }
        }
        c
    } else {
        around(&base, Source::Network, rolls, config)
    };
    let spacing = std::f64::consts::TAU / rolls.max(1) as f64;
    let net_axis = base.axis();
    for c in out
        .iter_mut()
        .filter(|c| c.pose.axis().dot(&net_axis) > 0.0)
    {
        // The turn in the network axis's chart, as its bins are: a candidate stood upright (or
        // laid flat) from a tilted estimate has its own axis, whose chart may differ.
        let align = UnitQuaternion::rotation_between(&c.pose.axis(), &net_axis)
            .unwrap_or_else(UnitQuaternion::identity);
        let turn = Pose(nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            align * c.pose.rotation(),
        ))
        .axis_turn();
        c.prior = (0..TURN_BINS)
            .map(|b| {
                let d = softpose_core::pose::angle_distance(turn_bin_centre(b), turn);
                o.turn_probabilities[b] as f64 * (1.0 - d / spacing).max(0.0)
            })
            .sum();
    }
    Ok(out)
}

/// The indices and settled poses of the candidates that stayed in the bin.
fn settled_poses(cands: &[Candidate]) -> (Vec<usize>, Vec<Pose>) {
    cands
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.settled.map(|p| (i, p)))
        .unzip()
}

/// Scores every settled candidate in one batched forward render (`soft` holds the
/// observation; candidates that left the bin score infinity) and sorts them best first.
pub fn score(cands: &mut [Candidate], soft: &mut SoftRenderer) -> Result<()> {
    let (idx, poses) = settled_poses(cands);
    let losses = soft.loss(&poses)?;
    for c in cands.iter_mut() {
        c.mean_l1 = f64::INFINITY;
    }
    for (i, l) in idx.into_iter().zip(losses) {
        cands[i].mean_l1 = l;
    }
    cands.sort_by(|a, b| a.mean_l1.total_cmp(&b.mean_l1));
    Ok(())
}

/// Like [`score`], but each candidate's meanL1 is taken after fitting the object's appearance
/// to it (see [`crate::appearance::fit`]), so a dim or low-contrast observation ranks the
/// candidates by shape and label rather than by brightness. `observed` and `background` are at
/// the renderer's size. Returns the fitted appearance of each candidate, in the new order.
pub fn score_fitted(
    cands: &mut [Candidate],
    soft: &mut SoftRenderer,
    observed: &RgbaImage,
    background: &RgbaImage,
) -> Result<Vec<Appearance>> {
    let (idx, poses) = settled_poses(cands);
    let renders = soft.render(&poses)?;
    let mut fitted = vec![Appearance::IDENTITY; cands.len()];
    for c in cands.iter_mut() {
        c.mean_l1 = f64::INFINITY;
    }
    for (i, r) in idx.into_iter().zip(&renders) {
        let a = crate::appearance::fit(r, background, observed)?;
        cands[i].mean_l1 = predicted_l1(r, background, observed, &a);
        fitted[i] = a;
    }
    let mut order: Vec<usize> = (0..cands.len()).collect();
    order.sort_by(|&a, &b| cands[a].mean_l1.total_cmp(&cands[b].mean_l1));
    let sorted: Vec<Candidate> = order.iter().map(|&i| cands[i].clone()).collect();
    let fitted = order.iter().map(|&i| fitted[i]).collect();
    cands.clone_from_slice(&sorted);
    Ok(fitted)
}

/// Up to `k` candidates, best first, no two in the same mode (see [`SearchSettings`]); when
/// fewer distinct modes exist, the best is repeated to make `k`.
pub fn distinct_best(cands: &[Candidate], k: usize, s: &SearchSettings) -> Result<Vec<Candidate>> {
    let mut out = distinct(cands, k, s);
    if out.is_empty() {
        return Err(Error::NoStart(
            "no candidate start stayed in the bin after settling".into(),
        ));
    }
    while out.len() < k {
        out.push(out[0].clone());
    }
    Ok(out)
}

/// Up to `k` of the best settled candidates, each of another mode (see [`distinct_best`]).
fn distinct(cands: &[Candidate], k: usize, s: &SearchSettings) -> Vec<Candidate> {
    let mut out: Vec<Candidate> = vec![];
    for c in cands.iter().filter(|c| c.mean_l1.is_finite()) {
        if out.len() == k {
            break;
        }
        let sc = c.settled.expect("finite scores are settled");
        let same = out.iter().any(|o| {
            let so = o.settled.expect("picked candidates are settled");
            (so.translation() - sc.translation()).norm() < s.distinct_m
                && so.rotation().angle_to(&sc.rotation()) < s.distinct_rad
        });
        if !same {
            out.push(c.clone());
        }
    }
    out
}

/// What [`search`] found.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Found {
    /// One start per chain, best first.
    pub starts: Vec<Candidate>,
    /// Every candidate, best first (the best `rescore` of them scored again against the
    /// corrected observation under the chosen light).
    pub candidates: Vec<Candidate>,
    /// The whole observation's exposure against the background (undone first).
    pub exposure: Appearance,
    /// The light the renderer now uses (chosen among [`light_hypotheses`]).
    pub light: Light,
    /// The object's appearance under that light, fitted at the best candidate.
    pub appearance: Appearance,
    /// The observation with exposure and appearance undone (what `soft` now holds).
    #[serde(skip)]
    pub corrected: RgbaImage,
    /// What the caller should print (a source left out and why).
    pub notes: Vec<String>,
    /// Wall time of the whole search.
    pub seconds: f64,
    /// Where `seconds` went.
    pub timings: SearchTimings,
}

/// Seconds spent in each part of [`search`].
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct SearchTimings {
    /// Exposure matched to the background and the observation uploaded.
    pub exposure: f64,
    /// Every candidate settled by physics.
    pub settle: f64,
    /// The first batched forward render (with a coarse renderer, of every `first_stride`-th
    /// candidate).
    pub score: f64,
    /// The light hypotheses ranked (each rendered with its appearance fitted).
    pub light: f64,
    /// With a coarse renderer, every candidate ranked again under the best light, plainly and
    /// with its own appearance: the pool.
    pub pool: f64,
    /// The pooled candidates rendered at full size under the best lights, each with its own
    /// appearance fitted.
    pub profile: f64,
    /// The corrected observation uploaded and the pool ranked against it (from the profile's
    /// renders when it ran, else rendered again).
    pub rescore: f64,
}

pub use softpose_render::Light;

/// The lights the search tries: the config's own, then straight above and tilted 40 degrees
/// towards six headings, each with a mostly ambient and a mostly directional mix (the
/// appearance's gain absorbs the overall intensity).
pub fn light_hypotheses(config: &SceneConfig) -> Vec<Light> {
    let l = &config.lights;
    let mut out = vec![Light {
        ambient: l.ambient,
        directional: l.directional,
        direction: l.direction,
    }];
    let tilt = 40f64.to_radians();
    let mut dirs = vec![[0.0, 0.0, 1.0]];
    for k in 0..6 {
        let h = std::f64::consts::TAU * k as f64 / 6.0;
        dirs.push([tilt.sin() * h.cos(), tilt.sin() * h.sin(), tilt.cos()]);
    }
    for d in dirs {
        for (ambient, directional) in [(0.5, 0.5), (0.15, 0.85)] {
            out.push(Light {
                ambient,
                directional,
                direction: d,
            });
        }
    }
    out
}

/// The rendered object with `a` applied to its colour, against `observed`: meanL1 on the
/// 0-255 scale (all three images at the soft size).
fn predicted_l1(
    render: &SoftImage,
    background: &RgbaImage,
    observed: &RgbaImage,
    a: &Appearance,
) -> f64 {
    let mut sum = 0.0;
    for ((c, b), o) in render
        .data
        .chunks_exact(4)
        .zip(background.data.chunks_exact(4))
        .zip(observed.data.chunks_exact(4))
    {
        let al = c[3] as f64;
        for k in 0..3 {
            let bk = b[k] as f64 / 255.0;
            let f = if al > 1e-6 {
                (c[k] as f64 - (1.0 - al) * bk) / al
            } else {
                0.0
            };
            let p = al * (a.gain[k] * f + a.offset[k]) + (1.0 - al) * bk;
            sum += (p - o[k] as f64 / 255.0).abs();
        }
    }
    255.0 * sum / (3.0 * (render.width * render.height) as f64)
}

/// Soft meshes with at most this many triangles are not clustered further for the coarse size.
pub const COARSE_MIN_TRIANGLES: usize = 500;

/// The renderer [`search`] scores every candidate with first: `soft` at its size and (above
/// [`COARSE_MIN_TRIANGLES`]) its triangles divided by `s.coarse` (dividing the triangles by
/// its square, as the pixels are, made the YCB can's coarse image rank a 5 mm move above the
/// truth: see the render crate's test `coarse_model_ranks_poses_like_the_full_one`), or `None`
/// when the factor is 1 or does not divide the soft size.
pub fn coarse_renderer(soft: &SoftRenderer, s: &SearchSettings) -> Result<Option<SoftRenderer>> {
    let m = soft.model();
    let (w, h, f) = (m.width, m.height, s.coarse);
    if f <= 1 || !w.is_multiple_of(f) || !h.is_multiple_of(f) {
        return Ok(None);
    }
    // Meshes already coarse (the default can's 192 triangles) keep theirs: they cost little,
    // and clustering them further changes their outline.
    let n = m.triangles.len();
    let triangles = if n > COARSE_MIN_TRIANGLES {
        (n / f as usize).max(COARSE_MIN_TRIANGLES)
    } else {
        n
    };
    Ok(Some(soft.resized(w / f, h / f, triangles)?))
}

/// The candidates the full-size profile considers. With a coarse renderer every candidate is
/// rendered again under its light and ranked two ways: against the corrected observation, and
/// each with its own fitted appearance, which ranks the rolls of a dim or low-contrast image
/// better (measured on foreign image oblique/019: the truth's roll was not among the plain
/// ranking's 8) but flatters wrong rolls elsewhere (oblique/020 and 026); the pool is the best
/// `s.rescore` of the first and the best `s.rescore_fitted` of the second. Without one, the best
/// `s.rescore` of the first scoring. `candidates` are left sorted by the plain ranking;
/// `fit_to` is the exposure-matched observation and the background at `first`'s size.
fn pool_under(
    first: &mut SoftRenderer,
    candidates: &mut [Candidate],
    corrected: &RgbaImage,
    fit_to: (&RgbaImage, &RgbaImage),
    is_coarse: bool,
    s: &SearchSettings,
) -> Result<Vec<Candidate>> {
    let (obs_soft, bg_soft) = fit_to;
    let mut fitted = candidates.to_vec();
    if is_coarse {
        first.set_observation(corrected)?;
        let corrected_soft = first.model().fit_observation(corrected)?;
        let (idx, poses) = settled_poses(candidates);
        // Both rankings from one batched render of every candidate under that light.
        let renders = first.render(&poses)?;
        for c in candidates.iter_mut().chain(fitted.iter_mut()) {
            c.mean_l1 = f64::INFINITY;
        }
        for (&i, r) in idx.iter().zip(&renders) {
            candidates[i].mean_l1 = r.mean_l1(&corrected_soft);
            if s.rescore_fitted > 0 {
                let a = crate::appearance::fit(r, bg_soft, obs_soft)?;
                fitted[i].mean_l1 = predicted_l1(r, bg_soft, obs_soft, &a);
            }
        }
        candidates.sort_by(|a, b| a.mean_l1.total_cmp(&b.mean_l1));
        fitted.sort_by(|a, b| a.mean_l1.total_cmp(&b.mean_l1));
    }
    let k = s.rescore.min(candidates.len());
    let mut pool: Vec<Candidate> = candidates[..k].to_vec();
    if is_coarse {
        for c in fitted.iter().take(s.rescore_fitted) {
            if !pool.iter().any(|p| same_candidate(p, c)) {
                pool.push(c.clone());
            }
        }
    }
    // The best few of each rest state (on its side, upright, leaning onto a wall, wedged at its
    // foot), so a state that a coarse render ranks badly (a leaning can looks like a lying one
    // from above) is still judged at full size.
    if s.rescore_per_rest > 0 {
        for group in 0..5 {
            let best = candidates
                .iter()
                .filter(|c| c.mean_l1.is_finite())
                .filter(|c| c.settled.is_some_and(|p| rest_group(&p) == group))
                .take(s.rescore_per_rest);
            for c in best.cloned().collect::<Vec<_>>() {
                if !pool.iter().any(|p| same_candidate(p, &c)) {
                    pool.push(c);
                }
            }
        }
    }
    Ok(pool)
}

/// Leaning cans within this angle of the vertical (radians) are wedged at a wall's foot, tipped
/// away from it: steeper than a can's balance on its rim, so no lean onto a wall holds there.
const WEDGED_TILT: f64 = 0.55;

/// The rest group of a settled pose for the full-size pool: on its side, upright top up,
/// upright top down, leaning onto a wall, wedged.
fn rest_group(p: &Pose) -> usize {
    match RestKind::of(p) {
        RestKind::Side => 0,
        RestKind::UprightTopUp => 1,
        RestKind::UprightTopDown => 2,
        RestKind::Leaning if std::f64::consts::FRAC_PI_2 - p.tilt() < WEDGED_TILT => 4,
        RestKind::Leaning => 3,
    }
}

/// One render of a (light, pose) pair with the object's appearance fitted to it.
pub struct Fitted {
    /// meanL1 (0-255 scale) of the render with that appearance applied to the object.
    pub mean_l1: f64,
    /// The appearance fitted to this render.
    pub appearance: Appearance,
    /// The render.
    pub render: SoftImage,
}

/// Every pose of `poses` under every light of `lights`, in one submission, each render with its
/// own appearance fitted (see [`crate::appearance::fit`]) against `observed` and `background`
/// (at `soft`'s size). Light-major: light `i` with pose `j` is entry `i * poses.len() + j`.
pub fn fitted_renders(
    soft: &mut SoftRenderer,
    poses: &[Pose],
    lights: &[Light],
    observed: &RgbaImage,
    background: &RgbaImage,
) -> Result<Vec<Fitted>> {
    let all: Vec<Pose> = lights.iter().flat_map(|_| poses.iter().copied()).collect();
    let per_pose: Vec<Light> = lights
        .iter()
        .flat_map(|h| std::iter::repeat_n(*h, poses.len()))
        .collect();
    soft.render_lit(&all, &per_pose)?
        .into_iter()
        .map(|render| {
            let appearance = crate::appearance::fit(&render, background, observed)?;
            let mean_l1 = predicted_l1(&render, background, observed, &appearance);
            Ok(Fitted {
                mean_l1,
                appearance,
                render,
            })
        })
        .collect()
}

impl Fitted {
    /// meanL1 (0-255) of this render with another appearance `a` applied, against the same
    /// `observed` and `background` it was fitted to.
    pub fn mean_l1_with(
        &self,
        a: &Appearance,
        observed: &RgbaImage,
        background: &RgbaImage,
    ) -> f64 {
        predicted_l1(&self.render, background, observed, a)
    }
}

/// A mode of the data-driven proposal: a pose (before settling) and its mixture weight.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Mode {
    /// Where the mixture component sits.
    pub pose: Pose,
    /// Its weight (relative to the other modes').
    pub weight: f64,
}

/// Network candidates with at least this prior become modes of their own (see
/// [`Found::modes`]).
pub const MIN_PRIOR: f64 = 0.05;

impl Found {
    /// The modes a data-driven proposal mixes: the poses (before settling) of the best `k`
    /// candidates that differ from each other (see [`SearchSettings`]'s default distinctness),
    /// best first, weight 1 each; and the network's three candidates of highest prior (at
    /// least [`MIN_PRIOR`]) that stayed in the bin, weight `k` times their prior, so the
    /// network's turn distribution holds at most as much weight as `k` search modes.
    pub fn modes(&self, k: usize) -> Vec<Mode> {
        let mut out: Vec<Mode> = distinct(&self.candidates, k, &SearchSettings::default())
            .into_iter()
            .map(|c| Mode {
                pose: c.pose,
                weight: 1.0,
            })
            .collect();
        let mut net: Vec<&Candidate> = self
            .candidates
            .iter()
            .filter(|c| c.prior >= MIN_PRIOR && c.mean_l1.is_finite())
            .collect();
        net.sort_by(|a, b| b.prior.total_cmp(&a.prior));
        out.extend(net.into_iter().take(3).map(|c| Mode {
            pose: c.pose,
            weight: k as f64 * c.prior,
        }));
        out
    }
}

/// A light hypothesis ranked by [`rank_lights`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct RankedLight {
    /// Its best appearance-fitted meanL1 over the candidates.
    pub mean_l1: f64,
    /// The hypothesis.
    pub light: Light,
    /// The appearance fitted at its best candidate.
    pub appearance: Appearance,
    /// Its best candidate's index in `at`.
    pub at: usize,
}

/// Per light hypothesis, its best appearance-fitted meanL1 over the candidates `at`, best
/// first.
pub(crate) fn rank_lights(
    first: &mut SoftRenderer,
    at: &[Pose],
    hypotheses: &[Light],
    obs_soft: &RgbaImage,
    bg_soft: &RgbaImage,
) -> Result<Vec<RankedLight>> {
    let fitted = fitted_renders(first, at, hypotheses, obs_soft, bg_soft)?;
    let n = at.len();
    Ok(rank_fitted(hypotheses, n, |l, i| &fitted[l * n + i]))
}

/// [`rank_lights`] from renders made already: `fitted(l, i)` is light `hypotheses[l]` at
/// candidate `i` of `n`.
pub(crate) fn rank_fitted<'a>(
    hypotheses: &[Light],
    n: usize,
    fitted: impl Fn(usize, usize) -> &'a Fitted,
) -> Vec<RankedLight> {
    let mut per_light: Vec<RankedLight> = hypotheses
        .iter()
        .enumerate()
        .filter_map(|(l, h)| {
            let (i, best) = (0..n)
                .map(|i| (i, fitted(l, i)))
                .min_by(|a, b| a.1.mean_l1.total_cmp(&b.1.mean_l1))?;
            Some(RankedLight {
                mean_l1: best.mean_l1,
                light: *h,
                appearance: best.appearance,
                at: i,
            })
        })
        .collect();
    per_light.sort_by(|a, b| a.mean_l1.total_cmp(&b.mean_l1));
    per_light
}

/// The same candidate (copies of one: its settled pose may differ between scorings). The pose
/// decides, not (source, end, roll): every rest state of the silhouette has the same ends and
/// rolls, and so do leaning candidates at several tilts.
fn same_candidate(a: &Candidate, b: &Candidate) -> bool {
    a.source == b.source && a.flipped == b.flipped && a.roll == b.roll && a.pose == b.pose
}

/// Ranks the pool against `corrected` under `soft`'s light: from the profile's renders under that
/// light when there are some, else by rendering it.
fn rank_pool(
    soft: &mut SoftRenderer,
    pool: &mut [Candidate],
    chosen: Option<Profile>,
    corrected: &RgbaImage,
) -> Result<()> {
    let Some(p) = chosen else {
        return score(pool, soft);
    };
    let target = soft.model().fit_observation(corrected)?;
    for c in pool.iter_mut() {
        c.mean_l1 = f64::INFINITY;
    }
    for (i, r) in p.renders {
        pool[i].mean_l1 = r.mean_l1(&target);
    }
    pool.sort_by(|a, b| a.mean_l1.total_cmp(&b.mean_l1));
    Ok(())
}

/// What [`profile`] chose, and the pool's renders under that light.
struct Profile {
    light: Light,
    appearance: Appearance,
    renders: Vec<(usize, SoftImage)>,
}

/// The light and appearance the chains keep: each pooled candidate at full size under each of
/// the best few lights with its own appearance, the best of them all. At the coarse size the
/// oblique camera's can covers about 100 pixels, too few to fit six appearance values and a
/// light: a wrong roll's fit won there (foreign images oblique/020, 022), while at full size each
/// of the 32 foreign images' truth, given its own light and appearance, beats its other 23 rolls
/// and ends (`softpose-cli/examples/roll_sweep.rs`).
///
/// The light (among `lights`) and appearance of the best (candidate, light) pair of `pool`, each
/// candidate rendered by `soft` under each light with its own appearance fitted (see
/// [`crate::appearance::fit`]) and scored by [`predicted_l1`] against `observed` (the
/// exposure-matched observation), with the renders under that light (pool index, image). None
/// when no candidate of the pool is settled.
fn profile(
    soft: &mut SoftRenderer,
    pool: &[Candidate],
    lights: &[RankedLight],
    observed: &RgbaImage,
) -> Result<Option<Profile>> {
    let (idx, poses) = settled_poses(pool);
    if poses.is_empty() {
        return Ok(None);
    }
    let (obs, bg) = {
        let m = soft.model();
        (m.fit_observation(observed)?, m.background.clone())
    };
    let lights: Vec<Light> = lights.iter().map(|r| r.light).collect();
    let fitted = fitted_renders(soft, &poses, &lights, &obs, &bg)?;
    let Some(k) =
        (0..fitted.len()).min_by(|&a, &b| fitted[a].mean_l1.total_cmp(&fitted[b].mean_l1))
    else {
        return Ok(None);
    };
    let (group, appearance) = (k / poses.len(), fitted[k].appearance);
    let renders = fitted
        .into_iter()
        .skip(group * poses.len())
        .take(poses.len())
        .map(|f| f.render);
    Ok(Some(Profile {
        light: lights[group],
        appearance,
        renders: idx.iter().copied().zip(renders).collect(),
    }))
}

/// The start search for one observation over `candidates` (from [`propose`] on the
/// exposure-matched observation, see [`crate::appearance::match_background`], or a single given
/// pose):
///
/// 1. score them all under the config's light;
/// 2. rank the light hypotheses by the best appearance-fitted score at the best `s.light_at`
///    distinct candidates (see [`crate::appearance`]);
/// 3. pool the best `s.rescore` against the observation corrected under the best light, and the
///    best `s.rescore_fitted` by their own appearance fit;
/// 4. render the pool at full size under the best `s.profile_lights` lights, each candidate with
///    its own appearance: the best pair's light and appearance are the chains' (an
///    empirical-Bayes plug-in, fixed before the chains run);
/// 5. score the pool against the observation corrected by that appearance and pick `chains`
///    distinct starts (a single candidate is the one start every chain spreads from).
///
/// Steps 1-3 use `coarse` when given (see [`coarse_renderer`]); 4 and 5 use `soft`. `soft` is
/// left with the chosen light and the corrected observation: the target the chains sample.
#[allow(clippy::too_many_arguments)]
pub fn search(
    soft: &mut SoftRenderer,
    coarse: Option<&mut SoftRenderer>,
    physics: &Physics,
    observed: &RgbaImage,
    background: &RgbaImage,
    candidates: Vec<Candidate>,
    chains: usize,
    s: &SearchSettings,
) -> Result<Found> {
    let found = search_steps(
        soft, coarse, physics, observed, background, candidates, chains, s,
    );
    // Every triangle again for whatever renders next, the chains above all, even after an error.
    soft.set_back_face_culling(false);
    found
}

/// [`search`]'s steps, which leave `soft` culling back faces when one fails.
#[allow(clippy::too_many_arguments)]
fn search_steps(
    soft: &mut SoftRenderer,
    mut coarse: Option<&mut SoftRenderer>,
    physics: &Physics,
    observed: &RgbaImage,
    background: &RgbaImage,
    mut candidates: Vec<Candidate>,
    chains: usize,
    s: &SearchSettings,
) -> Result<Found> {
    let t0 = std::time::Instant::now();
    if candidates.is_empty() {
        return Err(Error::NoStart("no candidate start".into()));
    }
    let mut timings = SearchTimings::default();
    let mut lap = std::time::Instant::now();
    let mut split = |slot: &mut f64| {
        *slot = lap.elapsed().as_secs_f64();
        lap = std::time::Instant::now();
    };
    let (observed, exposure) = crate::appearance::match_background(observed, background)?;
    let observed = &observed;
    reset(soft, coarse.as_deref_mut(), physics, observed, s)?;
    split(&mut timings.exposure);
    settle_all(&mut candidates, physics)?;
    split(&mut timings.settle);
    let is_coarse = coarse.is_some();
    let first: &mut SoftRenderer = match coarse {
        Some(c) => c,
        None => &mut *soft,
    };
    let sampled = first_scoring(first, &mut candidates, is_coarse, s)?;
    split(&mut timings.score);
    // The lights ranked by how well they explain one of the best few candidates.
    let (obs_soft, bg_soft) = {
        let m = first.model();
        (m.fit_observation(observed)?, m.background.clone())
    };
    let at: Vec<Pose> = distinct(&sampled, s.light_at.max(1), s)
        .iter()
        .filter_map(|c| c.settled)
        .collect();
    let hypotheses = if s.fit_light {
        light_hypotheses(physics.config())
    } else {
        light_hypotheses(physics.config())[..1].to_vec()
    };
    let per_light = rank_lights(first, &at, &hypotheses, &obs_soft, &bg_soft)?;
    // settle_all keeps at least one candidate in the bin, but none may have scored finitely.
    let Some(&RankedLight {
        light, appearance, ..
    }) = per_light.first()
    else {
        return Err(Error::NoStart(
            "no candidate start could be rendered and scored against the image".into(),
        ));
    };
    first.set_lighting(light.ambient, light.directional, light.direction)?;
    let corrected = crate::appearance::corrected(observed, background, &appearance)?;
    split(&mut timings.light);
    let mut pool = pool_under(
        first,
        &mut candidates,
        &corrected,
        (&obs_soft, &bg_soft),
        is_coarse,
        s,
    )?;
    split(&mut timings.pool);
    let (light, appearance, corrected, chosen) = if s.profile_lights > 0 && pool.len() > 1 {
        let lights = &per_light[..s.profile_lights.min(per_light.len())];
        match profile(soft, &pool, lights, observed)? {
            Some(p) => {
                let c = crate::appearance::corrected(observed, background, &p.appearance)?;
                (p.light, p.appearance, c, Some(p))
            }
            None => (light, appearance, corrected, None),
        }
    } else {
        (light, appearance, corrected, None)
    };
    split(&mut timings.profile);
    // The chains' target: every triangle, the chosen light, the corrected observation.
    soft.set_back_face_culling(false);
    soft.set_lighting(light.ambient, light.directional, light.direction)?;
    soft.set_observation(&corrected)?;
    rank_pool(soft, &mut pool, chosen, &corrected)?;
    split(&mut timings.rescore);
    let (starts, candidates) = starts_from(pool, candidates, chains, s)?;
    Ok(Found {
        starts,
        candidates,
        exposure,
        light,
        appearance,
        corrected,
        notes: vec![],
        seconds: t0.elapsed().as_secs_f64(),
        timings,
    })
}

/// The renderers as the search starts them: the config's light (whatever an earlier search
/// chose), the exposure-matched observation, back faces culled as `s` says.
fn reset(
    soft: &mut SoftRenderer,
    coarse: Option<&mut SoftRenderer>,
    physics: &Physics,
    observed: &RgbaImage,
    s: &SearchSettings,
) -> Result<()> {
    let l = &physics.config().lights;
    for r in std::iter::once(soft).chain(coarse) {
        r.set_lighting(l.ambient, l.directional, l.direction)?;
        r.set_observation(observed)?;
        r.set_back_face_culling(s.cull_back_faces);
    }
    Ok(())
}

/// Settles every candidate that does not come settled (rest states spun about their axis do);
/// an error when none stays in the bin.
fn settle_all(candidates: &mut [Candidate], physics: &Physics) -> Result<()> {
    for c in candidates.iter_mut().filter(|c| c.settled.is_none()) {
        c.settled = physics.settle(&c.pose).ok().map(|s| s.pose);
    }
    if candidates.iter().all(|c| c.settled.is_none()) {
        let why = physics
            .settle(&candidates[0].pose)
            .err()
            .map_or_else(String::new, |e| format!(" (the first: {e})"));
        return Err(Error::NoStart(format!(
            "no candidate start stays in the bin when settled{why}"
        )));
    }
    Ok(())
}

/// The first scoring, which picks where the lights are ranked: with a coarse renderer (which
/// scores every candidate again under the chosen light) every `s.first_stride`-th candidate,
/// else all of them (and `candidates` are left in its order). Returns the scored candidates,
/// best first.
fn first_scoring(
    first: &mut SoftRenderer,
    candidates: &mut Vec<Candidate>,
    is_coarse: bool,
    s: &SearchSettings,
) -> Result<Vec<Candidate>> {
    let stride = if is_coarse { s.first_stride.max(1) } else { 1 };
    let mut sampled: Vec<Candidate> = candidates.iter().step_by(stride).cloned().collect();
    if !sampled.iter().any(|c| c.settled.is_some()) {
        sampled = candidates.clone();
    }
    score(&mut sampled, first)?;
    if stride == 1 {
        *candidates = sampled.clone();
    }
    Ok(sampled)
}

/// The chains' starts (the best `chains` distinct candidates of the ranked `pool`, or the only
/// candidate) and every candidate, the pool first.
fn starts_from(
    pool: Vec<Candidate>,
    candidates: Vec<Candidate>,
    chains: usize,
    s: &SearchSettings,
) -> Result<(Vec<Candidate>, Vec<Candidate>)> {
    let rest: Vec<Candidate> = candidates
        .into_iter()
        .filter(|c| !pool.iter().any(|p| same_candidate(p, c)))
        .collect();
    let n = pool.len();
    let candidates: Vec<Candidate> = pool.into_iter().chain(rest).collect();
    let starts = if candidates.len() == 1 {
        candidates.clone()
    } else {
        distinct_best(&candidates[..n], chains, s)?
    };
    Ok((starts, candidates))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settling_with_no_candidate_in_the_bin_says_so() {
        let cfg = softpose_core::SceneConfig::default();
        let physics = Physics::new(&cfg).unwrap();
        let outside = |x: f64| {
            let pose = Pose::from_parts(
                nalgebra::Vector3::new(x, 0.0, cfg.bin.floor_top + 0.05),
                nalgebra::UnitQuaternion::identity(),
            )
            .unwrap();
            Candidate::new(Source::Silhouette, false, 0.0, pose)
        };
        let mut cands = vec![outside(1.0), outside(-2.0)];
        let e = settle_all(&mut cands, &physics).unwrap_err();
        assert!(matches!(e, Error::NoStart(_)), "{e:?}");
        let msg = e.to_string();
        assert!(msg.contains("no candidate start stays in the bin"), "{msg}");
        // The first candidate's own error names what is wrong with it.
        assert!(msg.contains("outside the bin"), "{msg}");
        let e = distinct_best(&cands, 2, &SearchSettings::default()).unwrap_err();
        assert!(matches!(e, Error::NoStart(_)), "{e:?}");
        // One candidate in the bin is enough, and it fills every chain's start.
        let inside = physics.generate(3, 0).unwrap().settled.pose;
        cands.push(Candidate::new(Source::Silhouette, false, 0.0, inside));
        settle_all(&mut cands, &physics).unwrap();
        cands[2].mean_l1 = 0.5;
        let best = distinct_best(&cands, 2, &SearchSettings::default()).unwrap();
        assert_eq!(best.len(), 2);
        assert_eq!(best[0].settled, cands[2].settled);
    }

    #[test]
    fn wedged_cans_are_a_rest_group_of_their_own() {
        use nalgebra::{UnitQuaternion, Vector3};
        let tilted = |from_vertical: f64| {
            let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), from_vertical);
            Pose::from_parts(Vector3::new(0.1, 0.2, 0.07), q).unwrap()
        };
        assert_eq!(rest_group(&tilted(0.45)), 4);
        assert_eq!(rest_group(&tilted(1.0)), 3);
        assert_eq!(rest_group(&tilted(0.0)), 1);
        assert_eq!(rest_group(&tilted(std::f64::consts::PI)), 2);
        assert_eq!(rest_group(&tilted(std::f64::consts::FRAC_PI_2)), 0);
    }
    use softpose_core::pose::angle_distance;

    /// A prediction with orientation heads: `axis`, turn probability 0.7 at `bin` and 0.15 at
    /// each neighbour.
    fn oriented(axis: [f32; 3], bin: usize) -> Prediction {
        let mut p = [0f32; TURN_BINS];
        p[bin] = 0.7;
        p[(bin + 1) % TURN_BINS] = 0.15;
        p[(bin + TURN_BINS - 1) % TURN_BINS] = 0.15;
        Prediction {
            row: [0.02, -0.03, 0.06, 1.0, 0.0, 0.0, 0.0],
            orientation: Some(softpose_net::eval::OrientationPrediction {
                axis,
                turn_probabilities: p,
            }),
        }
    }

    #[test]
    fn network_candidates_carry_the_turn_bins_as_priors() {
        let cfg = SceneConfig::default();
        let n = 0.5f32.sqrt();
        // Leaning (45 degrees): kept at the network's tilt, both ends, 12 turns.
        let lean = network_candidates(&oriented([n, 0.0, n], 6), 12, &cfg, false).unwrap();
        assert_eq!(lean.len(), 24);
        let best = lean
            .iter()
            .max_by(|a, b| a.prior.total_cmp(&b.prior))
            .unwrap();
        assert!(!best.flipped && best.roll == 0.0, "{:?}", best.describe());
        assert!(angle_distance(best.pose.axis_turn(), turn_bin_centre(6)) < 0.05);
        let ours: f64 = lean.iter().filter(|c| !c.flipped).map(|c| c.prior).sum();
        let other: f64 = lean.iter().filter(|c| c.flipped).map(|c| c.prior).sum();
        assert!((ours - 1.0).abs() < 1e-6 && other == 0.0, "{ours} {other}");
        for c in &lean {
            assert!((c.pose.tilt() - std::f64::consts::FRAC_PI_4).abs() < 1e-5);
        }
        // Upright: stood up as `around` does; lying coordinates refuse it with a note.
        let up = network_candidates(&oriented([0.0, 0.0, 1.0], 0), 12, &cfg, false).unwrap();
        assert!(up.iter().all(|c| is_upright(&c.pose)));
        assert!(network_candidates(&oriented([0.0, 0.0, 1.0], 0), 12, &cfg, true).is_err());
        // Leaning, lying coordinates: laid flat.
        let flat = network_candidates(&oriented([n, 0.0, n], 6), 12, &cfg, true).unwrap();
        assert!(flat.iter().all(|c| c.pose.tilt() < 1e-9));
        // Without orientation heads: the quaternion's candidates, no priors.
        let plain = Prediction {
            orientation: None,
            ..oriented([1.0, 0.0, 0.0], 0)
        };
        let c = network_candidates(&plain, 12, &cfg, false).unwrap();
        assert_eq!(c.len(), 24);
        assert!(c.iter().all(|c| c.prior == 0.0));
    }

    #[test]
    fn modes_mix_distinct_candidates_with_the_network_s_likeliest_turns() {
        let cfg = SceneConfig::default();
        let mut candidates = network_candidates(&oriented([1.0, 0.0, 0.0], 4), 12, &cfg, false)
            .unwrap()
            .into_iter()
            .enumerate()
            .map(|(i, c)| Candidate {
                settled: Some(c.pose),
                mean_l1: 1.0 + 0.01 * i as f64,
                ..c
            })
            .collect::<Vec<_>>();
        // The likeliest turn left the bin: it is no mode.
        let likeliest = (0..candidates.len())
            .max_by(|&a, &b| candidates[a].prior.total_cmp(&candidates[b].prior))
            .unwrap();
        let gone_prior = candidates[likeliest].prior;
        candidates[likeliest].mean_l1 = f64::INFINITY;
        let found = Found {
            starts: candidates[..1].to_vec(),
            candidates,
            exposure: Appearance::IDENTITY,
            light: Light {
                ambient: 0.5,
                directional: 0.5,
                direction: [0.0, 0.0, 1.0],
            },
            appearance: Appearance::IDENTITY,
            corrected: RgbaImage::filled(2, 2, [0, 0, 0, 255]),
            notes: vec![],
            seconds: 0.0,
            timings: SearchTimings::default(),
        };
        let modes = found.modes(4);
        let (search, net): (Vec<&Mode>, Vec<&Mode>) = modes.iter().partition(|m| m.weight == 1.0);
        assert_eq!(search.len(), 4, "{modes:?}");
        assert!(!net.is_empty() && net.len() <= 3, "{modes:?}");
        for m in &net {
            let c = found.candidates.iter().find(|c| c.pose == m.pose).unwrap();
            assert!(c.mean_l1.is_finite() && c.prior >= MIN_PRIOR);
            assert!((m.weight - 4.0 * c.prior).abs() < 1e-12);
            assert!(c.prior <= gone_prior);
        }
    }

    /// Every rest state of the silhouette has the same ends and rolls: candidates that share
    /// them but not their pose are different candidates, and the pool keeps both.
    #[test]
    fn candidates_with_the_same_end_and_roll_but_another_pose_are_kept() {
        let lying = Pose::lying_rolled(0.01, 0.02, 0.05, 0.4, 0.3).unwrap();
        let upright =
            Pose::from_axis_turn(Vector3::new(0.01, 0.02, 0.066), &Vector3::z(), 0.3).unwrap();
        let a = Candidate::new(Source::Silhouette, false, 0.3, lying);
        let b = Candidate::new(Source::Silhouette, false, 0.3, upright);
        assert!(same_candidate(&a, &a.clone()));
        assert!(!same_candidate(&a, &b));
        let scored = |c: &Candidate, l: f64| Candidate {
            settled: Some(c.pose),
            mean_l1: l,
            ..c.clone()
        };
        let (a, b) = (scored(&a, 1.0), scored(&b, 1.1));
        let (starts, all) = starts_from(
            vec![a.clone()],
            vec![a, b.clone()],
            2,
            &SearchSettings::default(),
        )
        .unwrap();
        assert_eq!(all.len(), 2, "the upright candidate was dropped");
        assert_eq!(all[1].pose, b.pose);
        assert_eq!(starts.len(), 2);
    }

    #[test]
    fn candidates_cover_both_ends_and_every_roll() {
        let cfg = SceneConfig::default();
        let base = Pose::lying_rolled(0.01, 0.02, 0.05, 0.4, 0.3).unwrap();
        let c = around(&base, Source::Silhouette, 8, &cfg);
        assert_eq!(c.len(), 16);
        for cand in &c {
            let t = cand.pose.translation();
            assert!((t.x - 0.01).abs() < 1e-12 && (t.y - 0.02).abs() < 1e-12);
            assert!(cand.pose.tilt() < 1e-9);
            let dyaw = angle_distance(cand.pose.yaw(), 0.4);
            assert!(if cand.flipped {
                (dyaw - std::f64::consts::PI).abs() < 1e-9
            } else {
                dyaw < 1e-9
            });
        }
        // The unflipped k = 0 candidate is the base itself; rolls are 45 degrees apart.
        assert!(c[0].pose.rotation().angle_to(&base.rotation()) < 1e-9);
        assert!(
            (c[1].pose.rotation().angle_to(&c[0].pose.rotation()) - 0.25 * std::f64::consts::PI)
                .abs()
                < 1e-9
        );
        // Every pair of candidates is a different rotation.
        for i in 0..c.len() {
            for j in 0..i {
                assert!(
                    c[i].pose.rotation().angle_to(&c[j].pose.rotation()) > 0.7,
                    "{i} {j}"
                );
            }
        }
        // An upright base gives upright candidates, top up and top down.
        let up =
            Pose::from_parts(Vector3::new(0.0, 0.0, 0.07), UnitQuaternion::identity()).unwrap();
        let c = around(&up, Source::Network, 4, &cfg);
        assert_eq!(c.iter().filter(|c| c.pose.axis().z > 0.99).count(), 4);
        assert_eq!(c.iter().filter(|c| c.pose.axis().z < -0.99).count(), 4);
    }

    #[test]
    fn distinct_best_skips_candidates_of_the_same_mode() {
        let cfg = SceneConfig::default();
        let base = Pose::lying(0.0, 0.0, 0.05, 0.0).unwrap();
        let mut c = around(&base, Source::Silhouette, 12, &cfg);
        for (i, cand) in c.iter_mut().enumerate() {
            cand.settled = Some(cand.pose);
            cand.mean_l1 = i as f64;
        }
        // Neighbouring rolls (30 degrees = 0.52 rad) are distinct at 0.5 rad ...
        let s = SearchSettings::default();
        let b = distinct_best(&c, 3, &s).unwrap();
        assert_eq!(
            b.iter().map(|c| c.mean_l1).collect::<Vec<_>>(),
            vec![0.0, 1.0, 2.0]
        );
        // ... and merge at 0.6 rad.
        let wide = SearchSettings {
            distinct_rad: 0.6,
            ..s.clone()
        };
        let b = distinct_best(&c, 3, &wide).unwrap();
        assert_eq!(
            b.iter().map(|c| c.mean_l1).collect::<Vec<_>>(),
            vec![0.0, 2.0, 4.0]
        );
        // Candidates that left the bin are never picked; one mode is repeated to fill.
        for cand in c.iter_mut().skip(1) {
            cand.mean_l1 = f64::INFINITY;
        }
        let b = distinct_best(&c, 2, &s).unwrap();
        assert_eq!(b.len(), 2);
        assert_eq!(b[1].mean_l1, 0.0);
    }
}
