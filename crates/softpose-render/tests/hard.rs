//! The camera renderer. Needs a wgpu adapter: lavapipe (`mesa-vulkan-drivers`) on CPU machines.

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use softpose_assets::{Mesh, default_can};
use softpose_core::{Pose, RgbaImage, SceneConfig};
use softpose_physics::Physics;
use softpose_render::{Gpu, HardRenderer};

fn gpu() -> Arc<Gpu> {
    static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
    GPU.get_or_init(|| {
        let g = Gpu::new().expect("a wgpu adapter (install mesa-vulkan-drivers)");
        eprintln!("adapter: {}", g.describe());
        Arc::new(g)
    })
    .clone()
}

/// Pixel centroid of where `scene` differs from `empty`, and the pixel count.
fn centroid(scene: &RgbaImage, empty: &RgbaImage) -> (f64, f64, usize) {
    let mask = scene.diff_mask(empty, 2).unwrap();
    let (mut su, mut sv, mut n) = (0.0, 0.0, 0usize);
    for (i, &m) in mask.iter().enumerate() {
        if m {
            su += (i % scene.width as usize) as f64 + 0.5;
            sv += (i / scene.width as usize) as f64 + 0.5;
            n += 1;
        }
    }
    (su / n as f64, sv / n as f64, n)
}

#[test]
fn projected_centre_matches_the_cans_pixel_centroid() {
    let cfg = SceneConfig::default();
    let physics = Physics::new(&cfg).unwrap();
    let mut r = HardRenderer::new(gpu(), &cfg, &default_can::mesh()).unwrap();
    let empty = r.render(None).unwrap();
    let mut worst: f64 = 0.0;
    for i in 0..20 {
        let scene = physics.generate(2024, i).unwrap();
        let pose = scene.settled.pose;
        let img = r.render(Some(&pose)).unwrap();
        let (cu, cv, n) = centroid(&img, &empty);
        let (pu, pv, _) = r
            .camera()
            .project(&Point3::from(pose.translation()))
            .unwrap();
        let err = (cu - pu).hypot(cv - pv);
        worst = worst.max(err);
        assert!(n > 800, "scene {i}: only {n} can pixels");
        assert!(
            err < 1.5,
            "scene {i}: centroid ({cu:.2}, {cv:.2}) vs projection ({pu:.2}, {pv:.2})"
        );
    }
    eprintln!("worst centroid error over 20 scenes: {worst:.3} px");
}

#[test]
fn empty_bin_differs_from_a_scene_only_around_the_can() {
    let cfg = SceneConfig::default();
    let mut r = HardRenderer::new(gpu(), &cfg, &default_can::mesh()).unwrap();
    let empty = r.render(None).unwrap();
    let pose = Pose::lying(0.03, -0.08, cfg.resting_height(), 0.7).unwrap();
    let img = r.render(Some(&pose)).unwrap();
    let mask = img.diff_mask(&empty, 0).unwrap();
    // The can fits in a sphere of radius half its diagonal around its centre.
    let reach = 0.5 * cfg.object.height.hypot(2.0 * cfg.object.radius) + 0.002;
    let cam = *r.camera();
    let c = pose.translation();
    let (pu, pv, depth) = cam.project(&Point3::from(c)).unwrap();
    let radius_px = cam.intrinsics.fx * reach / (depth - reach);
    let mut inside = 0;
    for (i, &m) in mask.iter().enumerate() {
        if m {
            let u = (i % img.width as usize) as f64 + 0.5;
            let v = (i / img.width as usize) as f64 + 0.5;
            assert!(
                (u - pu).hypot(v - pv) <= radius_px,
                "pixel ({u}, {v}) changed far from the can"
            );
            inside += 1;
        }
    }
    assert!(inside > 800);
    // And the image is stable: the same pose renders the same bytes.
    assert_eq!(r.render(Some(&pose)).unwrap(), img);
}

#[test]
fn yaw_turns_the_label_in_the_image() {
    let cfg = SceneConfig::default();
    let mut r = HardRenderer::new(gpu(), &cfg, &default_can::mesh()).unwrap();
    let z = cfg.resting_height();
    let a = r
        .render(Some(&Pose::lying(0.0, 0.0, z, 0.3).unwrap()))
        .unwrap();
    let b = r
        .render(Some(
            &Pose::lying(0.0, 0.0, z, 0.3 + std::f64::consts::PI).unwrap(),
        ))
        .unwrap();
    // Same silhouette, swapped ends: red and cream halves trade places.
    assert!(
        a.mean_l1(&b).unwrap() > 1.0,
        "a half turn in yaw must be visible"
    );
}

#[test]
fn nan_pose_is_an_error() {
    let cfg = SceneConfig::default();
    let mut r = HardRenderer::new(gpu(), &cfg, &default_can::mesh()).unwrap();
    let bad = Pose(Isometry3::from_parts(
        Translation3::new(f64::NAN, 0.0, 0.0),
        UnitQuaternion::identity(),
    ));
    assert!(
        r.render(Some(&bad))
            .unwrap_err()
            .to_string()
            .contains("NaN")
    );
}

#[test]
fn ycb_mesh_loads_and_renders_where_the_pose_says() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/ycb/ycb/meshes/005_tomato_soup_can_textured.gltf");
    if !p.exists() {
        assert!(
            std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none(),
            "SOFTPOSE_REQUIRE_YCB is set (as CI sets it) but the YCB mesh in ../shared is missing"
        );
        eprintln!(
            "skipping: {} not found (../shared/ycb is optional)",
            p.display()
        );
        return;
    }
    let mesh = Mesh::load(&p)
        .unwrap()
        .transformed(&softpose_assets::ycb::object_from_gltf());
    let (lo, hi) = mesh.bounds();
    assert!(
        ((hi[2] - lo[2]) - 0.1019).abs() < 0.004,
        "can axis along +z: {lo:?} {hi:?}"
    );
    for k in 0..3 {
        assert!(
            (0.5 * (hi[k] + lo[k])).abs() < 0.004,
            "centred: {lo:?} {hi:?}"
        );
    }
    let cfg = SceneConfig::default();
    let mut r = HardRenderer::new(gpu(), &cfg, &mesh).unwrap();
    let empty = r.render(None).unwrap();
    let pose = Pose::lying(-0.02, 0.05, cfg.resting_height(), 1.1).unwrap();
    let img = r.render(Some(&pose)).unwrap();
    let (cu, cv, n) = centroid(&img, &empty);
    let (pu, pv, _) = r
        .camera()
        .project(&Point3::from(pose.translation()))
        .unwrap();
    assert!(n > 800, "{n} can pixels");
    assert!(
        (cu - pu).hypot(cv - pv) < 2.0,
        "centroid ({cu}, {cv}) vs ({pu}, {pv})"
    );
}

#[test]
fn several_objects_occlude_by_depth_and_report_what_is_visible() {
    let cfg = SceneConfig::default();
    let mesh = default_can::mesh();
    let mut one = HardRenderer::new(gpu(), &cfg, &mesh).unwrap();
    let mut two = HardRenderer::with_objects(gpu(), &cfg, &[mesh.clone(), mesh.clone()]).unwrap();
    let z = cfg.resting_height();
    let below = Pose::lying(0.0, 0.0, z, 0.0).unwrap();
    // A second can 7 cm higher (nearer the overhead camera), shifted along x by its radius:
    // it hides part of the first.
    let above = Pose::lying(0.033, 0.0, z + 0.07, 1.2).unwrap();
    // One object through either door: the same bytes.
    let alone = one.render(Some(&below)).unwrap();
    let mut single = HardRenderer::with_objects(gpu(), &cfg, std::slice::from_ref(&mesh)).unwrap();
    assert_eq!(single.render_objects(&[below]).unwrap(), alone);
    let both = two.render_objects(&[below, above]).unwrap();
    let ids = two.object_ids(&[below, above]).unwrap();
    assert_eq!(ids.len(), (both.width * both.height) as usize);
    let count = |id: u8| ids.iter().filter(|&&v| v == id).count();
    let (n1, n2) = (count(1), count(2));
    assert!(n1 > 300 && n2 > 300, "{n1} {n2}");
    assert_eq!(ids.iter().filter(|&&v| v > 2).count(), 0);
    // Where the first can shows, the two-object image is the one-object image.
    let empty = one.render(None).unwrap();
    for (i, &id) in ids.iter().enumerate() {
        let r = 4 * i..4 * i + 4;
        match id {
            1 => assert_eq!(both.data[r.clone()], alone.data[r], "pixel {i}"),
            0 => assert_eq!(both.data[r.clone()], empty.data[r], "pixel {i}"),
            _ => {}
        }
    }
    let vis = two.visibility(&[below, above]).unwrap();
    assert_eq!(vis[0].0, n1);
    assert_eq!(vis[1].0, n2);
    // The upper can is whole; the lower one partly hidden.
    assert_eq!(vis[1].0, vis[1].1, "{vis:?}");
    let lower = vis[0].0 as f64 / vis[0].1 as f64;
    assert!(lower > 0.2 && lower < 0.9, "{vis:?}");
    let e = two.render_objects(&[below]).unwrap_err().to_string();
    assert!(e.contains("one pose per object"), "{e}");
}
