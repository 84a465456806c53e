//! The start search and its nuisance fits, on a foreign image of the YCB can (tests/data/foreign,
//! rendered by Drake) when ../shared/ycb is present, else on the default can's own render:
//! the whole search (48 candidates, exposure, 15 lights, appearance, 8 rescored), and its parts.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use softpose_assets::{Mesh, default_can};
use softpose_core::{CameraFile, RgbaImage, SceneConfig};
use softpose_eval::appearance;
use softpose_eval::candidates::{SearchSettings, coarse_renderer, propose, score, search};
use softpose_physics::Physics;
use softpose_render::{Gpu, HardRenderer, SoftRenderer};

fn scene() -> (SceneConfig, Mesh, RgbaImage, RgbaImage, &'static str) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let ycb = root.join("../../shared/ycb/ycb/meshes/005_tomato_soup_can_textured.gltf");
    let set = root.join("../tests/data/foreign/overhead");
    let mut cfg = SceneConfig::default();
    if ycb.exists() {
        CameraFile::load(&set.join("camera.json"))
            .unwrap()
            .apply(&mut cfg)
            .unwrap();
        let mesh = Mesh::load(&ycb)
            .unwrap()
            .transformed(&softpose_assets::ycb::object_from_gltf());
        let obs = RgbaImage::load_png(&set.join("000.png")).unwrap();
        let bg = RgbaImage::load_png(&set.join("empty_headlight.png")).unwrap();
        return (cfg, mesh, obs, bg, "ycb_foreign");
    }
    let mesh = default_can::mesh();
    let gpu = Arc::new(Gpu::new().unwrap());
    let mut hard = HardRenderer::new(gpu, &cfg, &mesh).unwrap();
    let truth = Physics::new(&cfg)
        .unwrap()
        .generate(1, 0)
        .unwrap()
        .settled
        .pose;
    let (obs, bg) = (
        hard.render(Some(&truth)).unwrap(),
        hard.render(None).unwrap(),
    );
    (cfg, mesh, obs, bg, "default_can_own")
}

fn starts(c: &mut Criterion) {
    let (cfg, mesh, observed, background, name) = scene();
    let gpu = Arc::new(Gpu::new().unwrap());
    let physics = Physics::new(&cfg).unwrap();
    let camera = cfg.camera().unwrap();
    let mut soft = SoftRenderer::new(gpu, &cfg, &mesh, &background).unwrap();
    let settings = SearchSettings::default();
    let (matched, _) = appearance::match_background(&observed, &background).unwrap();
    let proposals = propose(&matched, Some(&background), &camera, &cfg, None, &settings);
    let mut group = c.benchmark_group(format!("starts/{name}"));
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(8))
        .warm_up_time(Duration::from_secs(1));
    group.bench_function("search_24_candidates", |b| {
        b.iter(|| {
            search(
                &mut soft,
                &physics,
                &observed,
                &background,
                proposals.candidates.clone(),
                2,
                &settings,
            )
            .unwrap()
        })
    });
    let no_light = SearchSettings {
        fit_light: false,
        ..settings.clone()
    };
    group.bench_function("search_24_candidates_config_light", |b| {
        b.iter(|| {
            search(
                &mut soft,
                &physics,
                &observed,
                &background,
                proposals.candidates.clone(),
                2,
                &no_light,
            )
            .unwrap()
        })
    });
    let mut settled = proposals.candidates.clone();
    for cand in settled.iter_mut() {
        cand.settled = physics.settle(&cand.pose).ok().map(|s| s.pose);
    }
    soft.set_observation(&matched).unwrap();
    group.bench_function("score_24_settled", |b| {
        b.iter(|| {
            let mut cs = settled.clone();
            score(&mut cs, &mut soft).unwrap();
            cs
        })
    });
    group.bench_function("settle_24", |b| {
        b.iter(|| {
            proposals
                .candidates
                .iter()
                .map(|c| physics.settle(&c.pose).ok())
                .collect::<Vec<_>>()
        })
    });
    group.bench_function("match_background", |b| {
        b.iter(|| appearance::match_background(&observed, &background).unwrap())
    });
    let best = {
        let mut cs = settled.clone();
        score(&mut cs, &mut soft).unwrap();
        cs[0].settled.unwrap()
    };
    let render = soft.render(&[best]).unwrap().remove(0);
    let (obs_soft, bg_soft) = (
        soft.model().fit_observation(&matched).unwrap(),
        soft.model().background.clone(),
    );
    group.bench_function("appearance_fit", |b| {
        b.iter(|| appearance::fit(&render, &bg_soft, &obs_soft).unwrap())
    });
    group.bench_function("render_one_light_hypothesis", |b| {
        b.iter(|| soft.render(&[best]).unwrap())
    });
    group.finish();
}

criterion_group!(benches, starts);
criterion_main!(benches);
