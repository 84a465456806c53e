//! The global start of full coordinates on softpose's own full-orientation scenes: for upright
//! cans the best start of the search stands the same way, near the truth; for a tilted can it
//! does not lie on its side.

use std::path::PathBuf;
use std::sync::Arc;

use softpose_assets::default_can;
use softpose_core::SceneConfig;
use softpose_core::config::SpawnOrientation;
use softpose_eval::experiment::{RestFilter, scene_indices};
use softpose_eval::{InitMode, Workbench};
use softpose_net::PoseEstimator;
use softpose_physics::scene::RestKind;
use softpose_render::Gpu;

fn upright(k: RestKind) -> bool {
    matches!(k, RestKind::UprightTopUp | RestKind::UprightTopDown)
}

#[test]
fn the_search_finds_upright_and_leaning_cans_without_a_start() {
    let mut bench = full_bench();
    for (rest, n) in [(RestFilter::Upright, 2), (RestFilter::Leaning, 1)] {
        for i in scene_indices(7, n, rest, &bench.physics).unwrap() {
            let trial = bench.trial(7, i, InitMode::Scored, 2).unwrap();
            let found = trial.search.as_ref().unwrap();
            let best = found.starts[0].settled.unwrap();
            let (want, got) = (RestKind::of(&trial.truth), RestKind::of(&best));
            let d = (best.translation() - trial.truth.translation()).norm();
            let axis = best.axis().dot(&trial.truth.axis()).abs();
            eprintln!(
                "scene {i}: truth {want:?}, best start {got:?} ({}), {:.1} mm off, |axis . axis| \
                 {axis:.3}, {} candidates in {:.2} s",
                found.starts[0].describe(),
                1e3 * d,
                found.candidates.len(),
                found.seconds
            );
            if rest == RestFilter::Upright {
                assert!(upright(got), "scene {i}: {want:?} found as {got:?}");
                assert!(d < 0.01, "scene {i}: {d} m");
                assert!(axis > 0.99, "scene {i}: axis {axis}");
            } else {
                assert_eq!(got, RestKind::Leaning, "scene {i}");
                assert!(d < 0.01, "scene {i}: {d} m");
                assert!(axis > 0.98, "scene {i}: axis {axis}");
            }
        }
    }
    // Lying scenes hold no upright can: the filter says so instead of scanning forever.
    let lying = lying_bench();
    let err = scene_indices(0, 1, RestFilter::Upright, &lying.physics)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--poses full"), "{err}");
}

/// A can wedged at a wall's foot, 0.5 rad from the vertical (seed 17 scene 2164): its lid's rim,
/// as grey as the floor, draws a line of background pixels across its image. The silhouette is
/// the whole can (the lid alone is round and 7 px off, and from it the search stands the can
/// upright 21 mm away), and the best start leans near the truth.
#[test]
fn the_silhouette_of_a_can_cut_by_its_rim_is_the_whole_can() {
    let mut bench = full_bench();
    let (scene, observed) = bench.scene(17, 2164).unwrap();
    let truth = scene.settled.pose;
    let cfg = bench.physics.config().clone();
    let camera = cfg.camera().unwrap();
    let (r, h) = (cfg.object.radius, cfg.object.height);
    let (matched, _) =
        softpose_eval::appearance::match_background(&observed, &bench.background).unwrap();
    let sil =
        softpose_eval::start::silhouette_start(&matched, &bench.background, &camera, &cfg).unwrap();
    let want = softpose_eval::start::cylinder_silhouette_centroid(&camera, r, h, &truth).unwrap();
    let off = ((sil.centroid[0] - want[0]).powi(2) + (sil.centroid[1] - want[1]).powi(2)).sqrt();
    assert!(
        off < 1.0,
        "the silhouette's centroid is {off} px off the can's"
    );
    assert!(!sil.upright, "elongation {}", sil.elongation);
    let trial = bench.trial(17, 2164, InitMode::Scored, 2).unwrap();
    let best = trial.search.as_ref().unwrap().starts[0].settled.unwrap();
    let d = (best.translation() - truth.translation()).norm();
    assert_eq!(RestKind::of(&best), RestKind::Leaning);
    assert!(d < 0.005, "{d} m");
    assert!(best.axis().dot(&truth.axis()) > 0.98);
}

/// The default config (lying scenes), the default can and the shipped network.
fn lying_bench() -> Workbench {
    bench_for(&SceneConfig::default())
}

/// Full-orientation scenes, the default can and the shipped network.
fn full_bench() -> Workbench {
    let mut cfg = SceneConfig::default();
    cfg.spawn.orientation = SpawnOrientation::Full;
    bench_for(&cfg)
}

fn bench_for(cfg: &SceneConfig) -> Workbench {
    let ck = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/posenet/posenet.json");
    Workbench::new(
        cfg,
        &default_can::mesh(),
        Arc::new(Gpu::new().expect("a wgpu adapter")),
        PoseEstimator::load(&ck).unwrap(),
    )
    .unwrap()
}

/// The polish stage starts at the chains' answer, so under its finer likelihood its answer
/// scores no worse; with the appearance fitted again the stage says what it scored against, and
/// the experiment's record carries the truth's score beside the answer's.
#[test]
fn the_polish_stage_keeps_a_better_answer_and_scores_the_truth_in_its_likelihood() {
    use softpose_eval::Coordinates;
    use softpose_eval::experiment::{self, ExperimentConfig};
    use softpose_eval::refine::{RefineSettings, SamplerKind, default_tau};
    let mut bench = lying_bench();
    let s = RefineSettings {
        warmup: 3,
        steps: 6,
        tau: default_tau(Coordinates::Lying),
        ..RefineSettings::default()
    };
    let trial = bench.trial(0, 0, InitMode::Scored, 2).unwrap();
    let obs = &trial.chain_observation;
    let first = bench
        .refine(obs, &trial.starts, &[], &s, 1, &mut |_| false)
        .unwrap();
    let p = bench
        .polish(
            obs,
            &first.answer,
            &trial.starts[..1],
            &s,
            6,
            36,
            Some(&trial.observed),
            2,
        )
        .unwrap()
        .expect("the default camera is finer than the soft size");
    let corrected = p
        .corrected
        .as_ref()
        .expect("the appearance was fitted again");
    assert_ne!(
        corrected, obs,
        "a new appearance changes the object's pixels"
    );
    // The stage's meanL1 is its own likelihood's: scoring again at that size gives it.
    let again = bench.mean_l1(corrected, &p.refined.answer, true).unwrap();
    let got = p.refined.answer_mean_l1;
    assert!((again - got).abs() < 1e-3 * got, "{again} against {got}");
    let before = bench.mean_l1(corrected, &first.answer, true).unwrap();
    assert!(
        got <= before + 1e-9,
        "polished {got} against its start {before}"
    );
    // At the chains' size the same pose scores differently: the sizes are not mixed up.
    let coarse = bench.mean_l1(corrected, &p.refined.answer, false).unwrap();
    assert!((coarse - got).abs() > 1e-6, "{coarse}");
    // The experiment's record: the polished answer, the chains' one kept apart, the truth scored.
    let exp = ExperimentConfig {
        trials: 1,
        samplers: vec![SamplerKind::Mala],
        init: InitMode::Scored,
        refine: s.clone(),
        polish: 6,
        ..ExperimentConfig::default()
    };
    let r = &experiment::run(&exp, &mut bench, |_, _| {}).unwrap()[0];
    assert!(r.unpolished.is_some() && r.unpolished_errors.is_some());
    let truth = r.truth_mean_l1.unwrap();
    assert!(truth.is_finite() && truth > 0.0 && truth != r.refined_mean_l1);
    // A can lying on the floor is at rest.
    assert_eq!(r.at_rest, Some(true));
}

/// The polish tests' case: a lying bench, its scene 1 (observation and truth), a turn of 3 rad
/// about the can's own axis, and short lying chains.
fn polish_case() -> (
    Workbench,
    softpose_core::RgbaImage,
    softpose_core::Pose,
    nalgebra::UnitQuaternion<f64>,
    softpose_eval::refine::RefineSettings,
) {
    use softpose_eval::Coordinates;
    use softpose_eval::refine::{RefineSettings, default_tau};
    let mut bench = lying_bench();
    let (scene, observed) = bench.scene(0, 1).unwrap();
    let half = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 3.0);
    let s = RefineSettings {
        warmup: 2,
        steps: 4,
        tau: default_tau(Coordinates::Lying),
        ..RefineSettings::default()
    };
    (bench, observed, scene.settled.pose, half, s)
}

/// An answer half a turn off about the can's own axis has the right silhouette, so local moves
/// keep it; the polish stage's turn scan brings it back, and without the scan it stays.
#[test]
fn the_polish_scan_brings_back_an_answer_half_a_turn_off() {
    use softpose_core::metrics::PoseErrors;
    let (mut bench, observed, truth, half, s) = polish_case();
    let wrong =
        softpose_core::Pose::from_parts(truth.translation(), truth.rotation() * half).unwrap();
    let mut rotation = |turns| {
        let p = bench
            .polish(&observed, &wrong, &[], &s, 4, turns, None, 7)
            .unwrap()
            .expect("the default camera is finer than the soft size");
        PoseErrors::between(&p.refined.answer, &truth).rotation
    };
    let (scanned, unscanned) = (rotation(24), rotation(0));
    assert!(scanned < 0.2, "scanned: {scanned} rad");
    assert!(unscanned > 2.0, "without the scan: {unscanned} rad");
}

/// Chains can carry a can millimetres from where its start stood while its turn is wrong; the
/// polish scan at the start's place as well brings back the place and the turn, which a scan at
/// the answer alone leaves when the can moved farther than the place search reaches
/// (`refine::PLACE_STEPS`, three moves a step: 5.25 mm along x).
#[test]
fn the_polish_scan_at_the_start_brings_back_an_answer_that_moved() {
    use nalgebra::Vector3;
    use softpose_core::metrics::PoseErrors;
    let (mut bench, observed, truth, half, s) = polish_case();
    let reach: f64 = 3.0 * softpose_eval::refine::PLACE_STEPS.iter().sum::<f64>();
    let moved = truth.translation() + Vector3::new(reach + 0.003, -0.003, 0.0);
    let wrong = softpose_core::Pose::from_parts(moved, truth.rotation() * half).unwrap();
    // The start stood where the truth does, at the same wrong turn.
    let start =
        softpose_core::Pose::from_parts(truth.translation(), truth.rotation() * half).unwrap();
    let mut errors = |also: &[softpose_core::Pose]| {
        let p = bench
            .polish(&observed, &wrong, also, &s, 4, 24, None, 7)
            .unwrap()
            .expect("the default camera is finer than the soft size");
        PoseErrors::between(&p.refined.answer, &truth)
    };
    let (with, without) = (errors(&[start]), errors(&[]));
    assert!(
        with.position < 1e-3 && with.rotation < 0.2,
        "with the start's place: {with:?}"
    );
    // Not brought back: off in place or in turn.
    assert!(
        without.position > 2e-3 || without.rotation > 0.5,
        "at the answer's place only: {without:?}"
    );
}
