//! The start search and its nuisance fits (lying candidates, as `refine` runs by default; and
//! every rest state, as full and auto coordinates search), on a foreign image of the YCB can (tests/data/foreign,
//! rendered by Drake) when ../shared/ycb is present, else on the default can's own render: the
//! whole search with the shipped network's candidates too (48: both ends x 12 rolls from the
//! silhouette and from the network; exposure; every candidate scored at the coarse size with its
//! own appearance fit; 15 lights ranked at 3 candidates in one submission; the pool rendered at
//! full soft size under the best 3 lights with its own appearance each), the same without that
//! full-size profile (`profile_lights: 0`: the nuisance's cost), at full size only (`coarse: 1`,
//! the baseline), with the config's light only, with every back face rendered (`cull_back_faces:
//! false`), that and every roll in the first scoring (session 8's search), and its parts; and
//! the polish stage's turn scan at the camera's size against the same scan at the soft size, and
//! its silhouette fit.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use softpose_assets::{Mesh, default_can};
use softpose_core::{CameraFile, RgbaImage, SceneConfig};
use softpose_eval::appearance;
use softpose_eval::candidates::{
    SearchSettings, coarse_renderer, propose, score, score_fitted, search,
};
use softpose_net::PoseEstimator;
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
    let mut soft = SoftRenderer::new(gpu.clone(), &cfg, &mesh, &background).unwrap();
    // As `refine` runs by default: lying coordinates, lying candidates.
    let settings = SearchSettings {
        lying_only: true,
        ..SearchSettings::default()
    };
    let mut coarse = coarse_renderer(&soft, &settings).unwrap().unwrap();
    let checkpoint =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/posenet/posenet.json");
    let estimator = PoseEstimator::load(&checkpoint).unwrap();
    let (matched, _) = appearance::match_background(&observed, &background).unwrap();
    let proposals = propose(
        &matched,
        Some(&background),
        &camera,
        &physics,
        Some(&estimator),
        &settings,
    );
    let n = proposals.candidates.len();
    let mut group = c.benchmark_group(format!("starts/{name}"));
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(8))
        .warm_up_time(Duration::from_secs(1));
    // The default search and its variants; `coarse: 1` runs without the coarse renderer.
    let variants = [
        ("", settings.clone()),
        (
            "_full_size_only",
            SearchSettings {
                coarse: 1,
                ..settings.clone()
            },
        ),
        (
            "_no_profile",
            SearchSettings {
                profile_lights: 0,
                ..settings.clone()
            },
        ),
        (
            "_config_light",
            SearchSettings {
                fit_light: false,
                ..settings.clone()
            },
        ),
        (
            "_back_faces",
            SearchSettings {
                cull_back_faces: false,
                ..settings.clone()
            },
        ),
        (
            "_back_faces_every_roll_first",
            SearchSettings {
                cull_back_faces: false,
                first_stride: 1,
                ..settings.clone()
            },
        ),
    ];
    for (suffix, s) in &variants {
        group.bench_function(format!("search_{n}_candidates{suffix}"), |b| {
            b.iter(|| {
                let c = (s.coarse > 1).then_some(&mut coarse);
                search(
                    &mut soft,
                    c,
                    &physics,
                    &observed,
                    &background,
                    proposals.candidates.clone(),
                    2,
                    s,
                )
                .unwrap()
            })
        });
    }
    // Full or auto coordinates: every rest state from the silhouette (no wall within reach of
    // this can: side and upright), and the network's.
    let rest = SearchSettings {
        lying_only: false,
        ..settings.clone()
    };
    let everywhere = propose(
        &matched,
        Some(&background),
        &camera,
        &physics,
        Some(&estimator),
        &rest,
    );
    group.bench_function(
        format!(
            "search_{}_candidates_every_rest_state",
            everywhere.candidates.len()
        ),
        |b| {
            b.iter(|| {
                search(
                    &mut soft,
                    Some(&mut coarse),
                    &physics,
                    &observed,
                    &background,
                    everywhere.candidates.clone(),
                    2,
                    &rest,
                )
                .unwrap()
            })
        },
    );
    group.bench_function("propose_silhouette_and_network", |b| {
        b.iter(|| {
            propose(
                &matched,
                Some(&background),
                &camera,
                &physics,
                Some(&estimator),
                &settings,
            )
        })
    });
    let mut settled = proposals.candidates.clone();
    for cand in settled.iter_mut() {
        cand.settled = physics.settle(&cand.pose).ok().map(|s| s.pose);
    }
    let (obs_coarse, bg_coarse) = (
        coarse.model().fit_observation(&matched).unwrap(),
        coarse.model().background.clone(),
    );
    group.bench_function(format!("score_{n}_coarse_with_appearance_fits"), |b| {
        b.iter(|| {
            let mut cs = settled.clone();
            score_fitted(&mut cs, &mut coarse, &obs_coarse, &bg_coarse).unwrap();
            cs
        })
    });
    soft.set_observation(&matched).unwrap();
    group.bench_function(format!("score_{n}_full_soft_size"), |b| {
        b.iter(|| {
            let mut cs = settled.clone();
            score(&mut cs, &mut soft).unwrap();
            cs
        })
    });
    group.bench_function("score_8_full_soft_size", |b| {
        b.iter(|| {
            let mut cs = settled[..8].to_vec();
            score(&mut cs, &mut soft).unwrap();
            cs
        })
    });
    group.bench_function(format!("settle_{n}"), |b| {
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
    let best = settled[0].settled.unwrap();
    let render = coarse.render(&[best]).unwrap().remove(0);
    group.bench_function("appearance_fit_coarse", |b| {
        b.iter(|| appearance::fit(&render, &bg_coarse, &obs_coarse).unwrap())
    });
    group.bench_function("render_one_light_hypothesis_coarse", |b| {
        b.iter(|| coarse.render(&[best]).unwrap())
    });
    let lights = softpose_eval::candidates::light_hypotheses(&cfg);
    let poses = vec![best; lights.len()];
    group.bench_function(
        format!(
            "render_{}_light_hypotheses_coarse_one_submission",
            lights.len()
        ),
        |b| b.iter(|| coarse.render_lit(&poses, &lights).unwrap()),
    );
    // The polish stage's turn scan (`refine::turn_scan`, its default turns at both ends) at the
    // camera's size as the polish chains render it (`polish_config`: per-triangle mip levels),
    // as the scan's renderer does (`scan_config`: view mips, hard edges), the same with one mip
    // level for the mesh, and at the chains' soft size as the baseline; the target is emptied
    // before each scan so nothing comes from its cache.
    let fine_cfg = softpose_eval::refine::polish_config(&cfg).unwrap().unwrap();
    let (fw, fh) = (fine_cfg.soft.width, fine_cfg.soft.height);
    let mut one_level = fine_cfg.clone();
    one_level.soft.per_triangle_mips = false;
    let turns = softpose_eval::refine::DEFAULT_POLISH_TURNS;
    let scan_cfg = softpose_eval::refine::scan_config(&fine_cfg);
    for (size, c) in [
        (format!("{fw}x{fh}"), &fine_cfg),
        (format!("{fw}x{fh}_view_mips"), &scan_cfg),
        (format!("{fw}x{fh}_one_mip_level"), &one_level),
        (format!("{}x{}", cfg.soft.width, cfg.soft.height), &cfg),
    ] {
        let mut r = SoftRenderer::new(gpu.clone(), c, &mesh, &background).unwrap();
        r.set_observation(&matched).unwrap();
        let mut target = softpose_eval::PoseTarget::new(
            physics.clone(),
            r,
            softpose_eval::refine::DEFAULT_TAU,
            softpose_eval::Coordinates::Lying,
            best,
        )
        .unwrap();
        group.bench_function(format!("turn_scan_{}_at_{size}", 2 * turns), |b| {
            b.iter(|| {
                target.recentre(best);
                softpose_eval::refine::turn_scan(&mut target, &best, turns)
            })
        });
    }
    // The polish stage's silhouette fit (`softpose_eval::silhouette::fit`) from the search's
    // best moved 2 mm along x and y, by the scan's renderer at the camera's size, settling under
    // the polish chains' target: its cost against the 144-turn scan above.
    let mut scanner = SoftRenderer::new(gpu.clone(), &scan_cfg, &mesh, &background).unwrap();
    let obs = scanner.model().fit_observation(&matched).unwrap();
    let mask = softpose_eval::silhouette::mask(&obs, &scanner.model().background);
    let light = scanner.model().light;
    let mut fine = SoftRenderer::new(gpu.clone(), &fine_cfg, &mesh, &background).unwrap();
    fine.set_observation(&matched).unwrap();
    let mut target = softpose_eval::PoseTarget::new(
        physics.clone(),
        fine,
        softpose_eval::refine::DEFAULT_TAU,
        softpose_eval::Coordinates::Lying,
        best,
    )
    .unwrap();
    let off = softpose_core::Pose::from_parts(
        best.translation() + nalgebra::Vector3::new(0.002, 0.002, 0.0),
        best.rotation(),
    )
    .unwrap();
    group.bench_function(
        format!("silhouette_fit_from_2mm_at_{fw}x{fh}_view_mips"),
        |b| {
            b.iter(|| softpose_eval::silhouette::fit(&mut target, &mut scanner, &off, &mask, light))
        },
    );
    group.finish();
}

criterion_group!(benches, starts);
criterion_main!(benches);
