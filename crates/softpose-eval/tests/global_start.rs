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
    let mut cfg = SceneConfig::default();
    cfg.spawn.orientation = SpawnOrientation::Full;
    let ck = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/posenet/posenet.json");
    let estimator = PoseEstimator::load(&ck).unwrap();
    let gpu = Arc::new(Gpu::new().expect("a wgpu adapter"));
    let mut bench = Workbench::new(&cfg, &default_can::mesh(), gpu, estimator).unwrap();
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
                // Seed 7's first leaning scene at rest leans away from the wall on its lower rim
                // (rapier let it sleep so): no leaning candidate leans that way, and the best
                // start stands it near there, upright.
                assert_ne!(got, RestKind::Side, "scene {i}");
                assert!(d < 0.015, "scene {i}: {d} m");
                assert!(axis > 0.8, "scene {i}: axis {axis}");
            }
        }
    }
    // Lying scenes hold no upright can: the filter says so instead of scanning forever.
    let lying = Workbench::new(
        &SceneConfig::default(),
        &default_can::mesh(),
        Arc::new(Gpu::new().unwrap()),
        PoseEstimator::load(&ck).unwrap(),
    )
    .unwrap();
    let err = scene_indices(0, 1, RestFilter::Upright, &lying.physics)
        .unwrap_err()
        .to_string();
    assert!(err.contains("--poses full"), "{err}");
}
