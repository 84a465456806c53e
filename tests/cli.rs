//! End-to-end tests of the `softpose` binary: the main job, the dataset writer and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn softpose(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_softpose"))
        .args(args)
        .output()
        .expect("the softpose binary runs")
}

fn ok(args: &[&str]) -> String {
    let out = softpose(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "softpose {args:?} failed: {stderr}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs a command that must fail cleanly: exit code 1, an `error:` line, no panic.
fn fails(args: &[&str]) -> String {
    let out = softpose(args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(1),
        "softpose {args:?} should fail with 1: {stderr}"
    );
    assert!(stderr.contains("error:"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir.join("rgb"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

#[test]
fn demo_writes_image_and_pose() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let stdout = ok(&["demo", "--seed", "3", "--out", s(&out)]);
    assert!(stdout.contains("true pose"), "{stdout}");
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).unwrap()).unwrap();
    assert_eq!(scene["pose"].as_array().unwrap().len(), 7);
    assert!(scene["pose"][3].as_f64().unwrap() >= 0.0, "qw >= 0");
    for f in ["observed.png", "background.png"] {
        let img = softpose_core::RgbaImage::load_png(&out.join(f)).unwrap();
        assert_eq!((img.width, img.height), (320, 240));
    }
    // A second run into the same folder must not silently overwrite it.
    let e = fails(&["demo", "--seed", "3", "--out", s(&out)]);
    assert!(e.contains("not empty") && e.contains("--force"), "{e}");
    ok(&["demo", "--seed", "3", "--out", s(&out), "--force"]);
}

#[test]
fn dataset_labels_bop_files_and_shards() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    ok(&[
        "generate",
        "--count",
        "5",
        "--seed",
        "9",
        "--out",
        s(&whole),
    ]);
    let labels = softpose_core::dataset::read_labels(&whole).unwrap();
    assert_eq!(
        labels.iter().map(|l| l.index).collect::<Vec<_>>(),
        vec![0, 1, 2, 3, 4]
    );
    let meta = softpose_core::dataset::read_meta(&whole).unwrap();
    let cam = meta.config.camera().unwrap();
    let gt = softpose_core::dataset::read_scene_gt(&whole).unwrap();
    let cams = softpose_core::dataset::read_scene_camera(&whole).unwrap();
    assert_eq!(gt.len(), 5);
    assert_eq!(cams.len(), 5);
    for l in &labels {
        assert!(whole.join(&l.image).exists());
        let from_bop = gt[&l.index][0].world_pose(&cam).unwrap();
        assert!((from_bop.translation() - l.pose.translation()).norm() < 1e-9);
        assert!(from_bop.rotation().angle_to(&l.pose.rotation()) < 1e-9);
        assert_eq!(cams[&l.index].cam_K, cam.intrinsics.k_row_major());
    }

    // Shards 0/2 and 1/2 together are the unsharded dataset, file for file.
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    ok(&[
        "generate",
        "--count",
        "5",
        "--seed",
        "9",
        "--out",
        s(&a),
        "--shard",
        "0/2",
    ]);
    ok(&[
        "generate",
        "--count",
        "5",
        "--seed",
        "9",
        "--out",
        s(&b),
        "--shard",
        "1/2",
    ]);
    let mut union = softpose_core::dataset::read_labels(&a).unwrap();
    union.extend(softpose_core::dataset::read_labels(&b).unwrap());
    assert_eq!(union, labels);
    let mut gt_union = softpose_core::dataset::read_scene_gt(&a).unwrap();
    gt_union.extend(softpose_core::dataset::read_scene_gt(&b).unwrap());
    assert_eq!(gt_union, gt);
    let shard_files: Vec<PathBuf> = files(&a).into_iter().chain(files(&b)).collect();
    let whole_files = files(&whole);
    assert_eq!(shard_files.len(), whole_files.len());
    for (x, y) in shard_files.iter().zip(&whole_files) {
        assert_eq!(x.file_name(), y.file_name());
        assert_eq!(
            std::fs::read(x).unwrap(),
            std::fs::read(y).unwrap(),
            "{}",
            x.display()
        );
    }
}

#[test]
fn bad_input_fails_with_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("out");

    let mesh = d.join("broken.obj");
    std::fs::write(&mesh, "v 0 0\nf 1 2 3\n").unwrap();
    let e = fails(&["demo", "--out", s(&out), "--mesh", s(&mesh)]);
    assert!(e.contains("broken.obj"), "{e}");

    let obj = d.join("can.obj");
    std::fs::write(&obj, softpose_assets::default_can::obj_text()).unwrap();
    std::fs::write(
        d.join("soup_can.mtl"),
        softpose_assets::default_can::mtl_text(),
    )
    .unwrap();
    let e = fails(&["demo", "--out", s(&out), "--mesh", s(&obj)]);
    assert!(e.contains("texture") && e.contains("soup_can.png"), "{e}");

    let cfg = d.join("scene.toml");
    std::fs::write(&cfg, "[physics]\ndt = -0.01\n").unwrap();
    let e = fails(&["demo", "--out", s(&out), "--config", s(&cfg)]);
    assert!(e.contains("physics.dt"), "{e}");

    let e = fails(&[
        "render",
        "--pose",
        "nan,0,0.05,1,0,0,0",
        "--out",
        s(&d.join("x.png")),
    ]);
    assert!(e.contains("finite"), "{e}");
    let e = fails(&["settle", "--pose", "0.9,0,0.05,1,0,0,0"]);
    assert!(e.contains("outside the bin"), "{e}");

    // A file where a folder should be: the output cannot be created.
    let blocker = d.join("file");
    std::fs::write(&blocker, "x").unwrap();
    let e = fails(&["generate", "--count", "1", "--out", s(&blocker.join("sub"))]);
    assert!(e.contains("sub"), "{e}");
    let e = fails(&["render", "--out", s(&blocker.join("img.png"))]);
    assert!(e.contains("img.png"), "{e}");

    let e = fails(&[
        "generate",
        "--count",
        "3",
        "--out",
        s(&d.join("g")),
        "--shard",
        "2/2",
    ]);
    assert!(e.contains("--shard"), "{e}");
}

#[test]
fn same_seed_same_scene() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    ok(&["demo", "--seed", "42", "--out", s(&a)]);
    ok(&["demo", "--seed", "42", "--out", s(&b)]);
    for f in ["observed.png", "scene.json"] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn missing_gpu_adapter_says_what_to_install() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_softpose"))
        .args(["render", "--out", s(&dir.path().join("x.png"))])
        .env("WGPU_BACKEND", "vulkan")
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("mesa-vulkan-drivers") && !stderr.contains("panicked"),
        "{stderr}"
    );
}

#[test]
fn render_hard_and_soft_images() {
    let dir = tempfile::tempdir().unwrap();
    let pose = "0.01,0.03,0.0489,0.5,0.5,-0.5,-0.5";
    let hard = dir.path().join("hard.png");
    let soft = dir.path().join("soft.png");
    ok(&["render", "--pose", pose, "--hard", "--out", s(&hard)]);
    ok(&["render", "--pose", pose, "--soft", "--out", s(&soft)]);
    let h = softpose_core::RgbaImage::load_png(&hard).unwrap();
    let sf = softpose_core::RgbaImage::load_png(&soft).unwrap();
    assert_eq!((h.width, h.height), (320, 240));
    assert_eq!((sf.width, sf.height), (160, 120));
    // The soft image is the camera's, blurred at the edges: close to its box-filtered version.
    let diff = sf.mean_l1(&h.downsampled(160, 120).unwrap()).unwrap();
    assert!(diff < 3.0, "soft vs hard mean L1 {diff}");
    let out = softpose(&["render", "--soft", "--hard", "--out", s(&soft)]);
    assert_eq!(out.status.code(), Some(2), "usage errors exit with 2");
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be used with"));
}

#[test]
fn refine_switches_samplers_and_rejects_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let demo = d.join("demo");
    ok(&["demo", "--seed", "4", "--out", s(&demo)]);
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(demo.join("scene.json")).unwrap()).unwrap();
    let truth: Vec<f64> = scene["pose"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let init = format!(
        "{},{},{},{},{},{},{}",
        truth[0] + 0.004,
        truth[1],
        truth[2],
        truth[3],
        truth[4],
        truth[5],
        truth[6]
    );
    let observed = demo.join("observed.png");
    for sampler in ["mh", "mala", "hmc"] {
        let out = d.join(sampler);
        let stdout = ok(&[
            "refine",
            "--observed",
            s(&observed),
            "--init",
            &init,
            "--sampler",
            sampler,
            "--steps",
            "4",
            "--warmup",
            "2",
            "--chains",
            "2",
            "--tau",
            "0.1",
            "--out",
            s(&out),
        ]);
        assert!(
            stdout.contains("answer") && stdout.contains("R-hat"),
            "{stdout}"
        );
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap())
                .unwrap();
        assert_eq!(report["sampler"], sampler);
        assert_eq!(report["chains"].as_array().unwrap().len(), 2);
        assert_eq!(report["chains"][0]["draws"].as_array().unwrap().len(), 4);
        assert_eq!(report["chains"][0]["kernel"], sampler);
        let panel = softpose_core::RgbaImage::load_png(&out.join("panel.png")).unwrap();
        assert_eq!((panel.width, panel.height), (960, 240));
    }
    // The write-up's exact setting (hard renders, MH) and full 6-DoF coordinates.
    for (extra, sampler, dims) in [
        (&["--render", "hard"][..], "mh", 3),
        (&["--coordinates", "full"][..], "mala", 6),
    ] {
        let out = d.join(format!("{sampler}-{}", extra[1]));
        let mut args = vec![
            "refine",
            "--observed",
            s(&observed),
            "--init",
            &init,
            "--sampler",
            sampler,
        ];
        args.extend(extra);
        args.extend(["--steps", "3", "--warmup", "1", "--out", s(&out)]);
        ok(&args);
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap())
                .unwrap();
        assert_eq!(report["coordinates"].as_array().unwrap().len(), dims);
        assert_eq!(
            report["chains"][0]["draws"][0]["x"]
                .as_array()
                .unwrap()
                .len(),
            dims
        );
    }
    let e = fails(&[
        "refine",
        "--observed",
        s(&observed),
        "--init",
        &init,
        "--sampler",
        "hmc",
        "--render",
        "hard",
        "--out",
        s(&d.join("bad")),
    ]);
    assert!(e.contains("--render hard") && e.contains("mh"), "{e}");
    let base = ["refine", "--observed", s(&observed), "--init", &init];
    let with = |extra: &[&str]| -> Vec<String> {
        base.iter()
            .chain(extra)
            .map(|a| a.to_string())
            .chain(["--out".into(), s(&d.join("bad")).into()])
            .collect()
    };
    let run = |args: Vec<String>| {
        let a: Vec<&str> = args.iter().map(|x| x.as_str()).collect();
        fails(&a)
    };
    assert!(run(with(&["--steps", "0"])).contains("--steps"));
    assert!(run(with(&["--tau", "0"])).contains("--tau"));
    assert!(run(with(&["--tau", "-1"])).contains("--tau"));
    let outside = "0.5,0,0.05,0.5,0.5,-0.5,-0.5";
    let e = fails(&[
        "refine",
        "--observed",
        s(&observed),
        "--init",
        outside,
        "--out",
        s(&d.join("bad")),
    ]);
    assert!(e.contains("outside the bin"), "{e}");
    let small = d.join("small.png");
    softpose_core::RgbaImage::filled(100, 80, [0, 0, 0, 255])
        .save_png(&small)
        .unwrap();
    let e = fails(&[
        "refine",
        "--observed",
        s(&small),
        "--init",
        &init,
        "--out",
        s(&d.join("bad")),
    ]);
    assert!(e.contains("100x80") && e.contains("320x240"), "{e}");
    let out = softpose(&[
        "refine",
        "--observed",
        s(&observed),
        "--init",
        &init,
        "--sampler",
        "gibbs",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("mh, mala, hmc"));
}
