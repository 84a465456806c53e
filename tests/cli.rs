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
fn demo_runs_the_whole_pipeline() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let stdout = ok(&[
        "demo",
        "--seed",
        "3",
        "--steps",
        "20",
        "--warmup",
        "5",
        "--out",
        s(&out),
    ]);
    for want in [
        "true pose",
        "network pose",
        "refined pose",
        "position error",
    ] {
        assert!(stdout.contains(want), "{want}: {stdout}");
    }
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("result.json")).unwrap()).unwrap();
    for k in ["truth", "network", "start", "refined"] {
        assert_eq!(r[k].as_array().unwrap().len(), 7, "{k}");
        assert!(r[k][3].as_f64().unwrap() >= 0.0, "qw >= 0");
    }
    // The shipped network puts the can within a few centimetres.
    assert!(
        r["errors"]["network"]["position"].as_f64().unwrap() < 0.05,
        "{r}"
    );
    let panel = softpose_core::RgbaImage::load_png(&out.join("panel.png")).unwrap();
    assert_eq!((panel.width, panel.height), (3 * 320, 240));
    // A second run into the same folder must not silently overwrite it.
    let e = fails(&["demo", "--seed", "3", "--out", s(&out)]);
    assert!(e.contains("not empty") && e.contains("--force"), "{e}");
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

    for (flag, value) in [("--search-misfit", "2"), ("--search-passes", "0")] {
        let e = fails(&[
            "refine",
            "--objects",
            "can,can",
            "--observed",
            "none.png",
            flag,
            value,
        ]);
        assert!(e.contains(flag), "{e}");
    }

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
fn same_seed_same_result() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    let args = |o: &Path| {
        vec![
            "demo".to_string(),
            "--seed".into(),
            "42".into(),
            "--steps".into(),
            "15".into(),
            "--warmup".into(),
            "5".into(),
            "--out".into(),
            s(o).into(),
        ]
    };
    for o in [&a, &b] {
        let v = args(o);
        ok(&v.iter().map(String::as_str).collect::<Vec<_>>());
    }
    assert_eq!(
        std::fs::read(a.join("observed.png")).unwrap(),
        std::fs::read(b.join("observed.png")).unwrap()
    );
    let ja: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("result.json")).unwrap()).unwrap();
    let jb: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("result.json")).unwrap()).unwrap();
    for k in ["truth", "network", "start", "refined", "mean_l1", "renders"] {
        assert_eq!(ja[k], jb[k], "{k}");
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
    ok(&[
        "demo",
        "--seed",
        "4",
        "--steps",
        "2",
        "--warmup",
        "0",
        "--out",
        s(&demo),
    ]);
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(demo.join("result.json")).unwrap()).unwrap();
    let truth: Vec<f64> = scene["truth"]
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
        (&["--render", "hard"][..], "mh", 4),
        (
            &["--render", "hard", "--coordinates", "planar"][..],
            "mh",
            3,
        ),
        (&["--coordinates", "full"][..], "mala", 6),
    ] {
        let out = d.join(format!("{sampler}-{}", extra.join("-")));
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

/// A network trained for one epoch on 24 images at 16x12: tiny, but a real checkpoint.
fn tiny_checkpoint() -> PathBuf {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    let dir = DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        ok(&[
            "generate",
            "--count",
            "24",
            "--seed",
            "5",
            "--out",
            s(&d.path().join("train")),
        ]);
        ok(&[
            "generate",
            "--count",
            "8",
            "--seed",
            "6",
            "--out",
            s(&d.path().join("val")),
        ]);
        let out = ok(&[
            "train",
            "--data",
            s(&d.path().join("train")),
            "--val",
            s(&d.path().join("val")),
            "--epochs",
            "2",
            "--size",
            "16x12",
            "--seed",
            "1",
            "--out",
            s(&d.path().join("net")),
        ]);
        assert!(out.contains("epoch  2"), "{out}");
        d
    });
    dir.path().join("net/posenet.json")
}

#[test]
fn train_writes_a_checkpoint_and_estimate_reads_it() {
    let ck = tiny_checkpoint();
    let log = std::fs::read_to_string(ck.with_file_name("train_log.csv")).unwrap();
    assert_eq!(log.lines().count(), 3, "{log}");
    assert!(
        log.starts_with("epoch,train_loss,val_loss,val_position_error_m"),
        "{log}"
    );
    let dir = tempfile::tempdir().unwrap();
    ok(&[
        "render",
        "--pose",
        "0.01,0.02,0.034,0.5,0.5,-0.5,-0.5",
        "--out",
        s(&dir.path().join("obs.png")),
    ]);
    let est = ok(&[
        "estimate",
        "--observed",
        s(&dir.path().join("obs.png")),
        "--checkpoint",
        s(&ck),
    ]);
    let v: Vec<f64> = est.trim().split(',').map(|x| x.parse().unwrap()).collect();
    assert_eq!(v.len(), 7, "{est}");
    let q = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
    assert!((q - 1.0).abs() < 1e-6 && v[3] >= 0.0, "{est}");
    // The write-up's variant: the network's position, the can lying at a random yaw.
    let pos = ok(&[
        "estimate",
        "--observed",
        s(&dir.path().join("obs.png")),
        "--checkpoint",
        s(&ck),
        "--position-only",
    ]);
    let p: Vec<f64> = pos.trim().split(',').map(|x| x.parse().unwrap()).collect();
    assert_eq!(&p[..2], &v[..2]);
    let pose = softpose_core::Pose::from_vec7(&p).unwrap();
    assert!(pose.tilt() < 1e-6, "lying: {pos}");

    // Bad input: a missing checkpoint, an image of the wrong size, nonsense training flags.
    let e = fails(&[
        "estimate",
        "--observed",
        s(&dir.path().join("obs.png")),
        "--checkpoint",
        s(&dir.path().join("none.json")),
    ]);
    assert!(
        e.contains("none.json") && e.contains("softpose train"),
        "{e}"
    );
    softpose_core::RgbaImage::filled(100, 80, [0, 0, 0, 255])
        .save_png(&dir.path().join("small.png"))
        .unwrap();
    let e = fails(&[
        "estimate",
        "--observed",
        s(&dir.path().join("small.png")),
        "--checkpoint",
        s(&ck),
    ]);
    assert!(e.contains("100x80") && e.contains("320x240"), "{e}");
    let e = fails(&[
        "train",
        "--data",
        s(dir.path()),
        "--val",
        s(dir.path()),
        "--size",
        "80by60",
        "--out",
        s(&dir.path().join("n")),
    ]);
    assert!(e.contains("--size"), "{e}");
    let e = fails(&[
        "train",
        "--data",
        s(&dir.path().join("nothing")),
        "--val",
        s(dir.path()),
        "--out",
        s(&dir.path().join("n2")),
    ]);
    assert!(e.contains("labels.jsonl"), "{e}");
}

fn argv(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn experiment_table_matches_its_records_and_repeats() {
    let dir = tempfile::tempdir().unwrap();
    let run = |o: &str| {
        ok(&[
            "experiment",
            "--trials",
            "3",
            "--sampler",
            "mh,mala",
            "--steps",
            "6",
            "--warmup",
            "2",
            "--seed",
            "9",
            "--out",
            s(&dir.path().join(o)),
        ])
    };
    run("a");
    run("b");
    let a = dir.path().join("a");
    let j = json(&a.join("trials.json"));
    let trials = j["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 6);
    let table = std::fs::read_to_string(a.join("table.md")).unwrap();
    for sampler in ["mh", "mala"] {
        let mine: Vec<&serde_json::Value> = trials
            .iter()
            .filter(|t| {
                t["sampler"] == sampler && t["start_errors"]["position"].as_f64().unwrap() <= 0.1
            })
            .collect();
        assert!(!mine.is_empty());
        let mean_of = |v: &[&serde_json::Value], k: &str| {
            v.iter().map(|t| t[k].as_f64().unwrap()).sum::<f64>() / v.len() as f64
        };
        let mean = |k: &str, f: &str| {
            mine.iter().map(|t| t[k][f].as_f64().unwrap()).sum::<f64>() / mine.len() as f64
        };
        let row = table
            .lines()
            .find(|l| l.starts_with(&format!("| {sampler} | refined")))
            .unwrap();
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        assert_eq!(
            cells[3],
            format!("{:.3}", mean("refined_errors", "yaw")),
            "{row}"
        );
        assert_eq!(
            cells[4],
            format!("{:.3}", mean("refined_errors", "yaw_symmetric")),
            "{row}"
        );
        assert_eq!(
            cells[5],
            format!("{:.4}", mean("refined_errors", "position")),
            "{row}"
        );
        assert_eq!(
            cells[6],
            format!("{:.3}", mean("refined_errors", "rotation")),
            "{row}"
        );
        let improved = mine
            .iter()
            .filter(|t| {
                t["refined_errors"]["rotation"].as_f64() < t["start_errors"]["rotation"].as_f64()
            })
            .count();
        assert_eq!(cells[11], format!("{improved}/{}", mine.len()), "{row}");
        // The error the image can tell is the error to the nearest of the truth and its twins.
        for t in &mine {
            let seen = t["seen_rotation_error"].as_f64().unwrap();
            assert!(seen <= t["refined_errors"]["rotation"].as_f64().unwrap() + 1e-9);
        }
        assert_eq!(
            cells[12],
            format!("{:.3}", mean_of(&mine, "seen_rotation_error")),
            "{row}"
        );
        let srow = table
            .lines()
            .find(|l| l.starts_with(&format!("| {sampler} | start")))
            .unwrap();
        let scells: Vec<&str> = srow.split('|').map(str::trim).collect();
        assert_eq!(
            scells[3],
            format!("{:.3}", mean("start_errors", "yaw")),
            "{srow}"
        );
    }
    // Same seed, same table (all but its wall-time column) and same trials.
    let no_time = |t: &str| {
        t.lines()
            .map(|l| {
                let mut c: Vec<&str> = l.split('|').collect();
                if c.len() > 9 {
                    c.remove(9);
                }
                c.join("|")
            })
            .collect::<Vec<_>>()
    };
    let table_b = std::fs::read_to_string(dir.path().join("b/table.md")).unwrap();
    assert_eq!(no_time(&table), no_time(&table_b));
    let strip = |v: &serde_json::Value| {
        v["trials"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| {
                (
                    t["truth"].clone(),
                    t["start"].clone(),
                    t["refined"].clone(),
                    t["refined_mean_l1"].clone(),
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(&j), strip(&json(&dir.path().join("b/trials.json"))));
    // BOP results, one file per sampler; ADD-S never exceeds ADD.
    for sampler in ["mh", "mala"] {
        let csv = std::fs::read_to_string(a.join(format!("softpose-{sampler}_synthetic-test.csv")))
            .unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "scene_id,im_id,obj_id,score,R,t,time");
        assert_eq!(lines.len(), 4, "{csv}");
        for l in &lines[1..] {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(
                (f.len(), f[4].split(' ').count(), f[5].split(' ').count()),
                (7, 9, 3),
                "{l}"
            );
        }
    }
    for t in trials {
        let (add, adds) = (
            t["refined_add"].as_f64().unwrap(),
            t["refined_add_s"].as_f64().unwrap(),
        );
        assert!(adds <= add + 1e-12 && add.is_finite(), "{t}");
    }
    let fig = softpose_core::RgbaImage::load_png(&a.join("figure.png")).unwrap();
    assert_eq!((fig.width, fig.height), (3 * 320, 3 * 240));
}

#[test]
fn compare_cuts_every_sampler_at_the_same_budget() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c");
    let stdout = ok(&[
        "compare",
        "--samplers",
        "mh,mala,hmc",
        "--trials",
        "2",
        "--budget",
        "40",
        "--warmup",
        "3",
        "--out",
        s(&out),
    ]);
    assert!(stdout.contains("a gradient counts as"), "{stdout}");
    let csv = std::fs::read_to_string(out.join("traces.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "sampler,trial,step,renders,seconds,best_l1,position_error,yaw_error,rotation_error"
    );
    let runs = json(&out.join("runs.json"));
    let cost = runs["cost"]["gradient_cost"].as_f64().unwrap();
    assert!(cost > 0.5 && cost < 20.0, "{cost}");
    let mut last: std::collections::HashMap<(String, String), (f64, f64)> = Default::default();
    for l in lines {
        let c: Vec<&str> = l.split(',').collect();
        let (renders, best) = (c[3].parse::<f64>().unwrap(), c[5].parse::<f64>().unwrap());
        let e = last
            .entry((c[0].into(), c[1].into()))
            .or_insert((0.0, f64::INFINITY));
        // Best-so-far never gets worse; renders only grow.
        assert!(best <= e.1 + 1e-12 && renders >= e.0, "{l}");
        *e = (renders, best);
    }
    assert_eq!(last.len(), 6);
    for ((sampler, _), (renders, _)) in &last {
        // Each run stops at the first iteration past the budget: at most one iteration over.
        // Two chains (the default) advance per iteration.
        let step = 2.0
            * match sampler.as_str() {
                "mh" => 1.0,
                "mala" => cost,
                _ => 4.0 * cost,
            };
        assert!(
            *renders >= 40.0 && *renders < 40.0 + step + 1e-9,
            "{sampler}: {renders}"
        );
    }
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    for sampler in ["mh", "mala", "hmc"] {
        assert!(summary.contains(&format!("| {sampler} | 2 |")), "{summary}");
    }
    assert!(
        summary.contains("runs reaching the right mode"),
        "{summary}"
    );
    let png = softpose_core::RgbaImage::load_png(&out.join("convergence.png")).unwrap();
    assert_eq!((png.width, png.height), (1120, 1140));
    let e = fails(&[
        "compare",
        "--budget",
        "lots",
        "--out",
        s(&dir.path().join("d")),
    ]);
    assert!(e.contains("--budget"), "{e}");
    // With and without the data-driven proposals: only the +data runs use --proposals.
    let data = dir.path().join("data");
    ok(&[
        "compare",
        "--samplers",
        "mala,mala+data",
        "--proposals",
        "0.5",
        "--trials",
        "1",
        "--budget",
        "40",
        "--warmup",
        "3",
        "--out",
        s(&data),
    ]);
    let runs = json(&data.join("runs.json"));
    let names: Vec<&str> = runs["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["sampler"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["mala", "mala+data"]);
    for (args, want) in [
        (
            vec!["--samplers", "mala", "--proposals", "0.2"],
            "NAME+data",
        ),
        (vec!["--samplers", "mala+data"], "--proposals P"),
        (vec!["--samplers", "mala+dat"], "+data"),
    ] {
        let mut all = vec!["compare", "--trials", "1", "--out"];
        let o = dir.path().join("e");
        all.push(s(&o));
        all.extend(args);
        let e = fails(&all);
        assert!(e.contains(want), "{e}");
    }
}

#[test]
fn shipped_network_locates_the_can_in_fresh_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let ck = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/posenet/posenet.json");
    let est = softpose_net::PoseEstimator::load(&ck).unwrap();
    // Seed 77: none of the training (1, 21) or validation (2, 22) sets. Clean renders, and
    // randomised looks (lights, colours, camera jitter, noise, blur, JPEG), where the network
    // before the randomised fine-tuning averaged 43 mm.
    for (name, extra, bound) in [
        ("clean", None, 0.025),
        ("randomised", Some("--randomize"), 0.03),
    ] {
        let data = dir.path().join(name);
        let mut args = vec![
            "generate",
            "--count",
            "12",
            "--seed",
            "77",
            "--out",
            s(&data),
        ];
        args.extend(extra);
        ok(&args);
        let labels = softpose_core::dataset::read_labels(&data).unwrap();
        let images: Vec<softpose_core::RgbaImage> = labels
            .iter()
            .map(|l| softpose_core::RgbaImage::load_png(&data.join(&l.image)).unwrap())
            .collect();
        let refs: Vec<&softpose_core::RgbaImage> = images.iter().collect();
        let poses = est.estimate(&refs).unwrap();
        let errors: Vec<f64> = poses
            .iter()
            .zip(&labels)
            .map(|(p, l)| (p.translation() - l.pose.translation()).norm())
            .collect();
        let mean = errors.iter().sum::<f64>() / errors.len() as f64;
        eprintln!(
            "shipped network on 12 fresh {name} scenes: mean position error {mean:.4} m, worst {:.4} m",
            errors.iter().fold(0.0f64, |a, b| a.max(*b))
        );
        assert!(mean < bound, "{name}: {errors:?}");
    }
    assert!(est.checkpoint.meta.precision == softpose_net::Precision::F16);
    assert!(std::fs::metadata(ck.with_extension("bpk")).unwrap().len() < 25_000_000);
}

fn pose_of(text: &str) -> softpose_core::Pose {
    softpose_core::Pose::parse(text.trim()).unwrap()
}

fn first_label(dir: &Path) -> (softpose_core::Pose, String) {
    let line = std::fs::read_to_string(dir.join("labels.jsonl")).unwrap();
    let v: serde_json::Value = serde_json::from_str(line.lines().next().unwrap()).unwrap();
    let p: Vec<String> = v["pose"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.to_string())
        .collect();
    let text = p.join(",");
    (pose_of(&text), text)
}

/// A camera that is not the network's: 400x300, 8 degrees off vertical, moved sideways.
fn user_camera(path: &Path) {
    let (c, s) = (8f64.to_radians().cos(), 8f64.to_radians().sin());
    // Columns: image right = +y world, image down = Ry(8 deg) +x, forward = Ry(8 deg) -z.
    let m = serde_json::json!({
        "width": 400, "height": 300,
        "K": [[360.0, 0.0, 200.0], [0.0, 360.0, 150.0], [0.0, 0.0, 1.0]],
        "world_from_camera": [[0.0, c, -s, 0.03], [1.0, 0.0, 0.0, -0.02],
                              [0.0, -s, -c, 0.6], [0.0, 0.0, 0.0, 1.0]],
    });
    std::fs::write(path, m.to_string()).unwrap();
}

#[test]
fn user_camera_background_and_mesh_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cam = d.join("camera.json");
    user_camera(&cam);
    let scene = d.join("scene");
    ok(&[
        "generate",
        "--count",
        "1",
        "--seed",
        "5",
        "--camera",
        s(&cam),
        "--out",
        s(&scene),
    ]);
    // The dataset records its camera in the same format.
    let written = json(&scene.join("camera.json"));
    assert_eq!(written["width"], 400);
    assert_eq!(written["K"][0][0], 360.0);
    let (truth, truth_text) = first_label(&scene);
    let observed = scene.join("rgb/000000.png");
    let background = scene.join("background.png");
    let scene_cam = scene.join("camera.json");
    let user = [
        "--observed",
        s(&observed),
        "--camera",
        s(&scene_cam),
        "--background",
        s(&background),
    ];

    // The network was trained with another camera: auto falls back to the silhouette.
    let out = softpose(&[&["estimate"][..], &user].concat());
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("silhouette") && stderr.contains("320x240"),
        "{stderr}"
    );
    let est = pose_of(&String::from_utf8_lossy(&out.stdout));
    let e = softpose_core::metrics::PoseErrors::between(&est, &truth);
    assert!(e.position < 0.006 && e.yaw_symmetric < 0.1, "{e:?}");
    let e = fails(&[&["estimate"][..], &user, &["--start", "network"]].concat());
    assert!(e.contains("--start silhouette"), "{e}");

    // Refine from there with the same camera; errors against --truth and BOP results.
    let r = d.join("refined");
    ok(&[
        &["refine"][..],
        &user,
        &[
            "--truth",
            &truth_text,
            "--sampler",
            "mala",
            "--steps",
            "40",
            "--warmup",
            "10",
        ],
        &["--out", s(&r)],
    ]
    .concat());
    let report = json(&r.join("report.json"));
    assert_eq!(report["init_method"], "silhouette");
    let err = &report["errors"]["answer"];
    assert!(err["position"].as_f64().unwrap() < 0.004, "{err}");
    assert!(err["yaw_symmetric"].as_f64().unwrap() < 0.1, "{err}");
    assert!(err["add_s"].as_f64().unwrap() <= err["add"].as_f64().unwrap() + 1e-12);
    let csv = std::fs::read_to_string(r.join("softpose-mala_user-test.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "scene_id,im_id,obj_id,score,R,t,time");
    let cells: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(&cells[..3], ["0", "0", "1"]);
    // t is the answer in the camera frame, in mm.
    let answer = pose_of(
        &report["answer"]["pose"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(","),
    );
    let camera = softpose_core::CameraFile::load(&scene.join("camera.json")).unwrap();
    let mut cfg = softpose_core::SceneConfig::default();
    camera.apply(&mut cfg).unwrap();
    let t_cam = cfg.camera().unwrap().camera_from_world() * answer.0;
    let t: Vec<f64> = cells[5].split(' ').map(|x| x.parse().unwrap()).collect();
    assert!((t[2] - 1e3 * t_cam.translation.z).abs() < 1e-3, "{t:?}");

    // An image that did not come from our renderer: a flat colour and a painted bar along the
    // image's u axis (world +y), centred on the default camera's axis.
    let mut img = softpose_core::RgbaImage::filled(320, 240, [64, 64, 64, 255]);
    for v in 108..132u32 {
        for u in 130..190u32 {
            let o = 4 * (v * 320 + u) as usize;
            img.data[o..o + 3].copy_from_slice(&[200, 40, 30]);
        }
    }
    let painted = d.join("painted.png");
    img.save_png(&painted).unwrap();
    let stdout = ok(&[
        "estimate",
        "--observed",
        s(&painted),
        "--start",
        "silhouette",
        "--background",
        "#404040",
    ]);
    let p = pose_of(&stdout);
    assert!(
        p.translation().x.abs() < 0.002 && p.translation().y.abs() < 0.002,
        "{p}"
    );
    // --scene is --config: a bin whose floor is 1 cm higher moves the cast silhouette's centre
    // height, and so the start's z, by that much.
    let toml = d.join("scene.toml");
    std::fs::write(&toml, "[bin]\nfloor_top = 0.025\n").unwrap();
    let raised = pose_of(&ok(&[
        "estimate",
        "--observed",
        s(&painted),
        "--start",
        "silhouette",
        "--background",
        "#404040",
        "--scene",
        s(&toml),
    ]));
    assert!(
        (raised.translation().z - p.translation().z - 0.01).abs() < 1e-9,
        "{raised}"
    );
    assert!(
        p.yaw().sin().abs() < 0.05,
        "axis along world y: yaw {}",
        p.yaw()
    );

    // Bad input.
    let e = fails(&["estimate", "--observed", s(&observed)]);
    assert!(e.contains("400x300") && e.contains("--camera"), "{e}");
    let e = fails(&[
        "estimate",
        "--observed",
        s(&painted),
        "--start",
        "silhouette",
        "--background",
        s(&observed),
    ]);
    assert!(e.contains("--background") && e.contains("400x300"), "{e}");
    let e = fails(&["estimate", "--observed", s(&painted), "--background", "#12"]);
    assert!(e.contains("#rrggbb"), "{e}");
    let mut bad = written.clone();
    bad["K"][0][1] = serde_json::json!(3.0);
    let bad_cam = d.join("skew.json");
    std::fs::write(&bad_cam, bad.to_string()).unwrap();
    let e = fails(&[
        "estimate",
        "--observed",
        s(&observed),
        "--camera",
        s(&bad_cam),
    ]);
    assert!(e.contains("skew.json") && e.contains("no skew"), "{e}");
    std::fs::write(&bad_cam, "{\"width\": 400}").unwrap();
    let e = fails(&[
        "estimate",
        "--observed",
        s(&observed),
        "--camera",
        s(&bad_cam),
    ]);
    assert!(e.contains("missing field") && e.contains("README"), "{e}");
    let obj = d.join("no_uv.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    let e = fails(&["render", "--mesh", s(&obj), "--out", s(&d.join("x.png"))]);
    assert!(e.contains("texture coordinates"), "{e}");
}

/// The issue's YCB check: a scene rendered with the real YCB mesh at a camera given only by
/// camera.json, refined with the default asset and with the YCB mesh.
#[test]
fn ycb_scene_from_a_user_camera_with_both_meshes() {
    let Some(ycb) = ycb_mesh() else { return };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cam = d.join("camera.json");
    user_camera(&cam);
    let mesh_pose = YCB_MESH_POSE;
    let scene = d.join("scene");
    ok(&[
        "generate",
        "--count",
        "1",
        "--seed",
        "5",
        "--camera",
        s(&cam),
        "--mesh",
        s(&ycb),
        "--mesh-pose",
        mesh_pose,
        "--out",
        s(&scene),
    ]);
    let (_, truth_text) = first_label(&scene);
    let (observed, background) = (scene.join("rgb/000000.png"), scene.join("background.png"));
    let base = [
        "refine",
        "--observed",
        s(&observed),
        "--camera",
        s(&cam),
        "--background",
        s(&background),
        "--truth",
        &truth_text,
        "--sampler",
        "mala",
    ];
    let ycb_out = d.join("ycb");
    ok(&[
        &base[..],
        &[
            "--mesh",
            s(&ycb),
            "--mesh-pose",
            mesh_pose,
            "--out",
            s(&ycb_out),
        ],
    ]
    .concat());
    let default_out = d.join("default");
    ok(&[&base[..], &["--out", s(&default_out)]].concat());
    let with_ycb = json(&ycb_out.join("report.json"))["errors"]["answer"].clone();
    let with_default = json(&default_out.join("report.json"))["errors"]["answer"].clone();
    eprintln!("YCB mesh: {with_ycb}\ndefault asset: {with_default}");
    // Its own mesh finds the can, label and all; the default asset is another can (its label
    // differs), so only the silhouette's quantities are asked of it.
    assert!(with_ycb["position"].as_f64().unwrap() < 0.004, "{with_ycb}");
    assert!(with_ycb["rotation"].as_f64().unwrap() < 0.15, "{with_ycb}");
    assert!(
        with_default["position"].as_f64().unwrap() < 0.012,
        "{with_default}"
    );
    assert!(
        with_default["yaw_symmetric"].as_f64().unwrap() < 0.15,
        "{with_default}"
    );
}

/// The YCB soup can's glTF in ../shared, when present. Tests that need it skip with a printed
/// reason without it, unless SOFTPOSE_REQUIRE_YCB is set (CI sets it: CI has ../shared), when
/// a missing mesh fails them.
fn ycb_mesh() -> Option<PathBuf> {
    let ycb = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/ycb/ycb/meshes/005_tomato_soup_can_textured.gltf");
    if ycb.exists() {
        return Some(ycb);
    }
    assert!(
        std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none(),
        "SOFTPOSE_REQUIRE_YCB is set but {} is missing",
        ycb.display()
    );
    eprintln!(
        "skipping: {} not found (../shared/ycb is optional)",
        ycb.display()
    );
    None
}

/// The foreign validation set (tests/data/foreign, made by tools/foreign/render_foreign.py
/// with Drake's VTK renderer, not by softpose): README's user-image command with its defaults
/// on five images (two cameras, four light set-ups, noise, JPEG, blur and an exposure change)
/// finds the can within 5 mm and 0.2 rad, and never half a turn off. oblique/020 and 022 ended
/// 2.0 and 1.2 rad off in roll while the light and appearance were chosen at the coarse size.
#[test]
fn foreign_images_rendered_by_another_engine() {
    let Some(ycb) = ycb_mesh() else { return };
    let set = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/foreign");
    let dir = tempfile::tempdir().unwrap();
    let index = std::fs::read_to_string(set.join("index.jsonl")).unwrap();
    // Both cameras, four lights (sun, headlight, warm point, dim) and the effects (noise, an
    // exposure change with JPEG, blur with noise).
    let want = [
        "overhead/001.png",
        "overhead/004.png",
        "oblique/019.png",
        "oblique/020.png",
        "oblique/022.png",
    ];
    let mut seen = 0;
    for line in index.lines() {
        let rec: serde_json::Value = serde_json::from_str(line).unwrap();
        let image = rec["image"].as_str().unwrap();
        if !want.contains(&image) {
            continue;
        }
        seen += 1;
        let truth: Vec<String> = rec["truth"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.to_string())
            .collect();
        let out = dir.path().join(image.replace('/', "_"));
        let stdout = ok(&[
            "refine",
            "--observed",
            s(&set.join(image)),
            "--camera",
            s(&set.join(rec["camera"].as_str().unwrap())),
            "--background",
            s(&set.join(rec["background"].as_str().unwrap())),
            "--mesh",
            s(&ycb),
            "--mesh-pose",
            YCB_MESH_POSE,
            "--sampler",
            "mala",
            "--truth",
            &truth.join(","),
            "--out",
            s(&out),
        ]);
        let e = json(&out.join("report.json"))["errors"]["answer"].clone();
        eprintln!("{image} ({}, {}): {e}", rec["lights"], rec["effects"]);
        assert!(stdout.contains("answer"), "{stdout}");
        assert!(e["position"].as_f64().unwrap() < 0.005, "{image}: {e}");
        assert!(e["rotation"].as_f64().unwrap() < 0.2, "{image}: {e}");
    }
    assert_eq!(seen, want.len(), "images missing from the set");
}

/// Object-from-glTF pose of the YCB soup can's mesh (softpose_assets::ycb::object_from_gltf).
const YCB_MESH_POSE: &str = "-0.0018,0.084,0.051,0.705333,-0.705894,-0.045948,0.045911";

/// The issue's full-mode check, as docs/RESULTS.md reports it: full-orientation scenes, starts
/// 10 mm and 20 degrees off, 6-DoF chains; each sampler must turn at least 8 of 10 answers
/// closer to the true rotation than the start.
#[test]
fn full_mode_refinement_lowers_the_rotation_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("full");
    ok(&[
        "experiment",
        "--poses",
        "full",
        "--coordinates",
        "full",
        "--init",
        "perturbed",
        "--trials",
        "10",
        "--seed",
        "2",
        "--out",
        s(&out),
    ]);
    let j = json(&out.join("trials.json"));
    assert_eq!(j["config"]["coordinates"], "full");
    assert_eq!(j["config"]["tau"], 0.01);
    for sampler in ["mh", "mala", "hmc"] {
        let mine: Vec<&serde_json::Value> = j["trials"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|t| t["sampler"] == sampler)
            .collect();
        assert_eq!(mine.len(), 10);
        for t in &mine {
            let start = t["start_errors"]["rotation"].as_f64().unwrap();
            assert!((start - 20f64.to_radians()).abs() < 1e-6, "start {start}");
            let p = t["start_errors"]["position"].as_f64().unwrap();
            assert!((p - 0.01).abs() < 1e-9, "start {p}");
        }
        let better = mine
            .iter()
            .filter(|t| {
                t["refined_errors"]["rotation"].as_f64().unwrap()
                    < t["start_errors"]["rotation"].as_f64().unwrap()
            })
            .count();
        assert!(better >= 8, "{sampler}: {better}/10 closer in rotation");
    }
}

/// Work is not lost: an interrupted `generate` resumes to the uninterrupted result; `--force`
/// deletes what it replaces (and nothing softpose did not write); a second run cannot write a
/// locked folder; a file that cannot be written is an error.
#[test]
fn interrupted_work_resumes_and_outputs_are_never_silently_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let gen_args = |out: &Path, count: &str, extra: &[&str]| {
        let mut args = vec!["generate", "--count", count, "--seed", "4", "--out", s(out)];
        args.extend_from_slice(extra);
        args.iter().map(|a| a.to_string()).collect::<Vec<_>>()
    };
    let run = |args: Vec<String>| ok(&argv(&args));
    let whole = d.join("whole");
    run(gen_args(&whole, "6", &[]));

    // Interrupted after scene 3: scenes 4 and 5 missing, the label of 3 cut short; labels are
    // written as scenes finish, so scenes 0-2 survive.
    let cut = d.join("cut");
    run(gen_args(&cut, "6", &[]));
    let labels = std::fs::read_to_string(cut.join("labels.jsonl")).unwrap();
    let lines: Vec<&str> = labels.lines().collect();
    let partial = format!("{}\n{}", lines[..3].join("\n"), &lines[3][..20]);
    std::fs::write(cut.join("labels.jsonl"), partial).unwrap();
    std::fs::remove_file(cut.join("rgb/000004.png")).unwrap();
    std::fs::remove_file(cut.join("rgb/000005.png")).unwrap();
    let e = fails(&argv(&gen_args(&cut, "6", &[])));
    assert!(e.contains("not empty"), "{e}");
    let e = fails(&[
        "generate",
        "--count",
        "6",
        "--seed",
        "5",
        "--out",
        s(&cut),
        "--resume",
    ]);
    assert!(e.contains("other settings"), "{e}");
    let out = softpose(&argv(&gen_args(&cut, "6", &["--resume"])));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("3 of 6 scenes already written, 3 to make"),
        "{stderr}"
    );
    for f in ["labels.jsonl", "scene_gt.json", "scene_camera.json"] {
        assert_eq!(
            std::fs::read(cut.join(f)).unwrap(),
            std::fs::read(whole.join(f)).unwrap(),
            "{f}"
        );
    }
    assert_eq!(files(&cut).len(), 6);
    for (x, y) in files(&cut).iter().zip(&files(&whole)) {
        assert_eq!(std::fs::read(x).unwrap(), std::fs::read(y).unwrap());
    }
    let e = fails(&[
        "generate",
        "--count",
        "2",
        "--resume",
        "--out",
        s(&d.join("none")),
    ]);
    assert!(e.contains("nothing to resume"), "{e}");

    // --force replaces: no stale image stays beside the new ones.
    run(gen_args(&whole, "2", &["--force"]));
    assert_eq!(files(&whole).len(), 2);
    assert_eq!(
        softpose_core::dataset::read_labels(&whole).unwrap().len(),
        2
    );
    // ... but never deletes what softpose did not write.
    let mine = d.join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("thesis.tex"), "x").unwrap();
    let e = fails(&argv(&gen_args(&mine, "1", &["--force"])));
    assert!(
        e.contains("thesis.tex") && e.contains("did not write"),
        "{e}"
    );
    assert!(mine.join("thesis.tex").exists());

    // A folder another live run holds (this test's own process id) is refused.
    let held = d.join("held");
    std::fs::create_dir_all(&held).unwrap();
    std::fs::write(held.join(".softpose-lock"), std::process::id().to_string()).unwrap();
    let e = fails(&argv(&gen_args(&held, "1", &[])));
    assert!(e.contains("another softpose run"), "{e}");
    // A lock left by a process that no longer exists is taken over, and released at the end.
    std::fs::write(held.join(".softpose-lock"), "4000000000").unwrap();
    run(gen_args(&held, "1", &[]));
    assert!(!held.join(".softpose-lock").exists());

    // Files: an existing image needs --force; a device that cannot hold it is an error.
    let png = d.join("x.png");
    ok(&["render", "--out", s(&png)]);
    let e = fails(&["render", "--out", s(&png)]);
    assert!(e.contains("--force"), "{e}");
    ok(&["render", "--out", s(&png), "--force"]);
    if Path::new("/dev/full").exists() {
        let e = fails(&["render", "--out", "/dev/full", "--force"]);
        assert!(e.contains("/dev/full"), "{e}");
    }
}

/// Numbers that would exhaust memory or never end are refused before anything is written,
/// negative values get the value's own message, and a full stdout neither panics nor stops a
/// command before its files are written.
#[test]
fn out_of_range_numbers_are_refused_and_stdout_cannot_break_a_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("out");
    for (args, want) in [
        (vec!["demo", "--steps", "2000000"], "1000000"),
        (vec!["demo", "--chains", "100000"], "chains"),
        (vec!["demo", "--tau", "-1"], "tau"),
        (vec!["experiment", "--tau", "-1"], "tau"),
        (vec!["compare", "--tau", "-1"], "tau"),
        (
            vec!["generate", "--count", "3", "--shard", "-1/2"],
            "--shard",
        ),
    ] {
        let mut a = args.clone();
        a.extend(["--out", s(&out)]);
        let e = fails(&a);
        assert!(e.contains(want), "{args:?}: {e}");
        assert!(!out.exists(), "{args:?} created its output folder");
    }
    // Devices and pipes are not files: refused at once, not read forever.
    if Path::new("/dev/zero").exists() {
        let e = fails(&["refine", "--observed", "/dev/zero", "--out", s(&out)]);
        assert!(e.contains("not a regular file"), "{e}");
        let e = fails(&[
            "settle",
            "--pose",
            "0,0,0.06,1,0,0,0",
            "--config",
            "/dev/zero",
        ]);
        assert!(e.contains("not a regular file"), "{e}");
    }
    let e = softpose(&["generate", "--count", "-3", "--out", s(&out)]);
    let msg = String::from_utf8_lossy(&e.stderr);
    assert!(
        !e.status.success() && msg.contains("invalid value '-3'"),
        "{msg}"
    );
    for (toml, want) in [
        ("[physics]\nduration = 1e9\n", "physics.duration"),
        (
            "[physics]\nsolver_iterations = 100000000\n",
            "physics.solver_iterations",
        ),
        ("[physics]\ndt = 10\n", "physics.dt"),
    ] {
        let cfg = d.join("c.toml");
        std::fs::write(&cfg, toml).unwrap();
        let e = fails(&["settle", "--pose", "0,0,0.06,1,0,0,0", "--config", s(&cfg)]);
        assert!(e.contains(want), "{e}");
    }

    // stdout on a full device: the command still writes its files and succeeds.
    if Path::new("/dev/full").exists() {
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_softpose"))
            .args(["demo", "--steps", "3", "--out", s(&out)])
            .args(["--warmup", "2"])
            .stdout(std::fs::File::create("/dev/full").unwrap())
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&status.stderr);
        assert!(status.status.success(), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(out.join("result.json").exists() && out.join("panel.png").exists());
    }
}

/// An image with no object in it gets no answer: the empty bin and an all-black image are
/// reported as "no object found", with exit 1 and no BOP line; the scene itself is found.
#[test]
fn images_without_the_object_get_no_answer() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (empty, observed) = (d.join("empty.png"), d.join("obs.png"));
    ok(&["render", "--out", s(&empty)]);
    let pose = "0.02,0.03,0.0335,0.7071068,0.7071068,0,0";
    ok(&["render", "--pose", pose, "--settle", "--out", s(&observed)]);
    let black = d.join("black.png");
    softpose_core::RgbaImage::filled(320, 240, [0, 0, 0, 255])
        .save_png(&black)
        .unwrap();
    let refine = |img: &Path, out: &Path| {
        vec![
            "refine".to_string(),
            "--observed".into(),
            s(img).into(),
            "--background".into(),
            s(&empty).into(),
            format!("--init={pose}"),
            "--steps".into(),
            "8".into(),
            "--warmup".into(),
            "4".into(),
            "--polish".into(),
            "4".into(),
            "--out".into(),
            s(out).into(),
        ]
    };
    let found = d.join("found");
    let v = refine(&observed, &found);
    let text = ok(&argv(&v));
    assert!(text.contains("found: over the"), "{text}");
    assert!(found.join("softpose-mh_user-test.csv").exists());
    let report = json(&found.join("report.json"));
    assert!(
        report["detection"]["explained"].as_f64().unwrap() > 0.4,
        "{report}"
    );
    // The polish scan's turn is the best it scored: its margin to the rival is not negative.
    let margin = report["answer"]["turn_margin"].as_f64().unwrap();
    assert!(margin >= 0.0, "{margin}");
    assert!(text.contains("turn margin"), "{text}");
    for (img, name) in [(&empty, "empty"), (&black, "black")] {
        let out = d.join(name);
        let e = fails(&argv(&refine(img, &out)));
        assert!(e.contains("no object found"), "{name}: {e}");
        assert!(!out.join("softpose-mh_user-test.csv").exists(), "{name}");
        let report = json(&out.join("report.json"));
        assert_eq!(report["detection"]["found"], false, "{name}");
    }
    // Without a silhouette the scored start already refuses the empty bin.
    let e = fails(&[
        "refine",
        "--observed",
        s(&empty),
        "--background",
        s(&empty),
        "--out",
        s(&d.join("auto")),
    ]);
    assert!(e.contains("silhouette"), "{e}");
}

#[test]
fn generate_objects_writes_cluttered_bop_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let ycb = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/ycb");
    let have_ycb = ycb.join("ycb/003_cracker_box.sdf").exists();
    assert!(have_ycb || std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none());
    let objects = if have_ycb {
        "can,cracker_box,gelatin_box"
    } else {
        "can,can,can"
    };
    let run = |name: &str| {
        let out = dir.path().join(name);
        ok(&[
            "generate",
            "--count",
            "3",
            "--seed",
            "4",
            "--objects",
            objects,
            "--ycb",
            s(&ycb),
            "--out",
            s(&out),
        ]);
        out
    };
    let (a, b) = (run("a"), run("b"));
    // Same seed, same scenes.
    for f in ["labels.jsonl", "scene_gt.json", "scene_gt_info.json"] {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
    let labels = std::fs::read_to_string(a.join("labels.jsonl")).unwrap();
    assert_eq!(labels.lines().count(), 3);
    let gt = json(&a.join("scene_gt.json"));
    let info = json(&a.join("scene_gt_info.json"));
    let want_ids: Vec<u64> = if have_ycb {
        vec![1, 2, 8]
    } else {
        vec![1, 1, 1]
    };
    for (im, line) in labels.lines().enumerate() {
        let l: serde_json::Value = serde_json::from_str(line).unwrap();
        let objs = l["objects"].as_array().unwrap();
        assert_eq!(objs.len(), 3);
        let entries = gt[im.to_string()].as_array().unwrap();
        let ids: Vec<u64> = entries
            .iter()
            .map(|e| e["obj_id"].as_u64().unwrap())
            .collect();
        assert_eq!(ids, want_ids);
        for (k, inf) in info[im.to_string()].as_array().unwrap().iter().enumerate() {
            let (all, seen) = (
                inf["px_count_all"].as_u64().unwrap(),
                inf["px_count_visib"].as_u64().unwrap(),
            );
            let f = inf["visib_fract"].as_f64().unwrap();
            assert!(seen <= all && all > 0, "{inf}");
            assert!((f - seen as f64 / all as f64).abs() < 1e-12);
            assert_eq!(objs[k]["visib_fract"].as_f64().unwrap(), f);
            // The masks hold exactly the counted pixels (single-channel, as BOP's), the visible
            // one inside the full one, and the visible box bounds the visible mask.
            let mask = |dir: &str| {
                image::open(a.join(format!("{dir}/{im:06}_{k:06}.png")))
                    .unwrap()
                    .into_luma8()
            };
            let (full, vis) = (mask("mask"), mask("mask_visib"));
            let count = |m: &image::GrayImage| m.pixels().filter(|p| p.0[0] == 255).count() as u64;
            assert_eq!((count(&full), count(&vis)), (all, seen));
            assert!(
                full.pixels()
                    .zip(vis.pixels())
                    .all(|(f, v)| f.0[0] >= v.0[0])
            );
            let b: Vec<i64> = inf["bbox_visib"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_i64().unwrap())
                .collect();
            let inside = vis.enumerate_pixels().filter(|(x, y, p)| {
                p.0[0] == 255
                    && (*x as i64) >= b[0]
                    && (*x as i64) < b[0] + b[2]
                    && (*y as i64) >= b[1]
                    && (*y as i64) < b[1] + b[3]
            });
            assert_eq!(inside.count() as u64, seen, "{inf}");
        }
    }
    // Single-object readers say what the folder is.
    let e = fails(&[
        "train",
        "--data",
        s(&a),
        "--val",
        s(&a),
        "--epochs",
        "1",
        "--out",
        s(&dir.path().join("t")),
    ]);
    assert!(e.contains("several objects"), "{e}");
    for (args, want) in [
        (vec!["--objects", "can,teapot"], "teapot"),
        (vec!["--objects", "cracker_box"], "--ycb"),
        (vec!["--objects", "can", "--randomize"], "--randomize"),
        (vec!["--ycb", "somewhere"], "--objects"),
    ] {
        let out = dir.path().join("bad");
        let mut all = vec!["generate", "--count", "1", "--out", s(&out), "--force"];
        all.extend(args);
        let e = fails(&all);
        assert!(e.contains(want), "{e}");
    }
}

#[test]
fn experiment_objects_refines_every_object_and_writes_one_bop_line_each() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("clutter");
    let args = |out: &Path| -> Vec<String> {
        [
            "experiment",
            "--objects",
            "can,can",
            "--init",
            "perturbed",
            "--sampler",
            "mala",
            "--trials",
            "1",
            "--warmup",
            "6",
            "--steps",
            "6",
            "--seed",
            "5",
            "--out",
            s(out),
        ]
        .map(String::from)
        .to_vec()
    };
    let a = args(&out);
    let stdout = ok(&a.iter().map(|x| x.as_str()).collect::<Vec<_>>());
    assert!(stdout.contains("| all |"), "{stdout}");
    for f in [
        "table.md",
        "scenes.json",
        "figure.png",
        "softpose-mala_clutter-test.csv",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(out.join("softpose-mala_clutter-test.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        3,
        "a header and one line per object: {csv}"
    );
    let scenes = json(&out.join("scenes.json"));
    let objs = scenes["scenes"][0]["objects"].as_array().unwrap();
    assert_eq!(objs.len(), 2);
    for o in objs {
        let start = o["start_errors"]["position"].as_f64().unwrap();
        assert!((start - 0.01).abs() < 1e-9, "{o}");
        assert!(
            o["refined_errors"]["position"]
                .as_f64()
                .unwrap()
                .is_finite()
        );
    }
    // The same seed gives the same answer.
    let again = dir.path().join("again");
    let b = args(&again);
    ok(&b.iter().map(|x| x.as_str()).collect::<Vec<_>>());
    assert_eq!(
        std::fs::read_to_string(again.join("softpose-mala_clutter-test.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect::<Vec<_>>(),
        csv.lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect::<Vec<_>>(),
        "same poses and scores (times differ)"
    );
    // From the image alone: the scene search's starts, re-seeding from its candidates.
    let auto = dir.path().join("auto");
    ok(&[
        "experiment",
        "--objects",
        "can,can",
        "--init",
        "auto",
        "--proposals",
        "0.2",
        "--sampler",
        "mh",
        "--trials",
        "1",
        "--warmup",
        "6",
        "--steps",
        "6",
        "--seed",
        "5",
        "--out",
        s(&auto),
    ]);
    let scenes = json(&auto.join("scenes.json"));
    let scene = &scenes["scenes"][0];
    assert!(scene["search_seconds"].as_f64().unwrap() > 0.0, "{scene}");
    assert!(scene["search_candidates"].as_u64().unwrap() > 0, "{scene}");
    // Found, each can: within 15 mm after these 6 + 6 steps (a can elsewhere in the bin is
    // centimetres off; one standing can ends 10.1 mm off with the search's default weights).
    for o in scene["objects"].as_array().unwrap() {
        let e = o["refined_errors"]["position"].as_f64().unwrap();
        assert!(e < 0.015, "{o}");
    }
    for (extra, want) in [
        (vec!["--init", "network"], "--init auto"),
        (
            vec![
                "--init",
                "perturbed",
                "--sampler",
                "mh",
                "--proposals",
                "0.2",
            ],
            "give --init auto",
        ),
        (
            vec!["--init", "perturbed", "--sampler", "all"],
            "one sampler",
        ),
        (
            vec![
                "--init",
                "perturbed",
                "--sampler",
                "mh",
                "--rest",
                "upright",
            ],
            "--rest",
        ),
    ] {
        let bad = dir.path().join("bad");
        let mut all = vec![
            "experiment",
            "--objects",
            "can,can",
            "--trials",
            "1",
            "--force",
            "--out",
            s(&bad),
        ];
        all.extend(extra);
        let e = fails(&all);
        assert!(e.contains(want), "{e}");
    }
    let e = fails(&[
        "experiment",
        "--ycb",
        "somewhere",
        "--out",
        s(&dir.path().join("y")),
    ]);
    assert!(e.contains("--objects"), "{e}");
}

#[test]
fn refine_objects_refines_a_user_image_of_several_objects() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("pile");
    ok(&[
        "generate",
        "--count",
        "1",
        "--seed",
        "9",
        "--objects",
        "can,can",
        "--out",
        s(&data),
    ]);
    let labels = std::fs::read_to_string(data.join("labels.jsonl")).unwrap();
    let l: serde_json::Value = serde_json::from_str(labels.lines().next().unwrap()).unwrap();
    let truth: Vec<Vec<f64>> = l["objects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| {
            o["pose"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        })
        .collect();
    let join = |poses: &[Vec<f64>]| {
        poses
            .iter()
            .map(|p| {
                p.iter()
                    .map(|v| format!("{v}"))
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect::<Vec<_>>()
            .join(";")
    };
    // Each start 7.2 mm off in the floor's plane.
    let starts: Vec<Vec<f64>> = truth
        .iter()
        .map(|p| {
            let mut q = p.clone();
            q[0] += 0.006;
            q[1] -= 0.004;
            q
        })
        .collect();
    let (init, want) = (join(&starts), join(&truth));
    let image = data.join("rgb/000000.png");
    let out = dir.path().join("joint");
    let stdout = ok(&[
        "refine",
        "--objects",
        "can,can",
        "--observed",
        s(&image),
        "--init",
        &init,
        "--truth",
        &want,
        "--sampler",
        "mala",
        "--warmup",
        "10",
        "--steps",
        "20",
        "--out",
        s(&out),
    ]);
    let report = json(&out.join("report.json"));
    let objs = report["objects"].as_array().unwrap();
    assert_eq!(objs.len(), 2, "{stdout}");
    for o in objs {
        let e = o["errors"]["pose"]["position"].as_f64().unwrap();
        assert!(
            e < 0.0072,
            "position error {e} not below the start's: {stdout}"
        );
    }
    assert!(report["loss"].as_f64().unwrap() < report["loss_start"].as_f64().unwrap());
    let csv = std::fs::read_to_string(out.join("softpose-mala_user-test.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(out.join("panel.png").exists());
    for o in objs {
        assert_eq!(o["detection"]["found"], true, "{o}");
    }
    // The empty bin itself: no object is found, no answer is given.
    let empty = dir.path().join("empty.png");
    ok(&["render", "--out", s(&empty)]);
    let none = dir.path().join("none");
    let e = fails(&[
        "refine",
        "--objects",
        "can,can",
        "--observed",
        s(&empty),
        "--init",
        &init,
        "--steps",
        "5",
        "--warmup",
        "2",
        "--out",
        s(&none),
    ]);
    assert!(e.contains("no object found"), "{e}");
    assert!(!none.join("softpose-mh_user-test.csv").exists());
    // Without starts the scene search finds both cans, and refuses the empty bin.
    let auto = dir.path().join("auto");
    let stdout = ok(&[
        "refine",
        "--objects",
        "can,can",
        "--observed",
        s(&image),
        "--truth",
        &want,
        "--proposals",
        "0.2",
        "--warmup",
        "6",
        "--steps",
        "10",
        "--out",
        s(&auto),
    ]);
    assert!(stdout.contains("scene search:"), "{stdout}");
    let report = json(&auto.join("report.json"));
    assert!(report["search"]["silhouettes"].as_u64().unwrap() > 0);
    for o in report["objects"].as_array().unwrap() {
        let e = o["errors"]["pose"]["position"].as_f64().unwrap();
        assert!(
            e < 0.01,
            "position error {e} from the search's start: {stdout}"
        );
    }
    let e = fails(&[
        "refine",
        "--objects",
        "can,can",
        "--observed",
        s(&empty),
        "--out",
        s(&dir.path().join("none2")),
    ]);
    assert!(e.contains("does not differ from the empty bin"), "{e}");
    for (extra, want) in [
        (
            vec!["--init", "nowhere"],
            "one pose x,y,z,qw,qx,qy,qz per object",
        ),
        (
            vec!["--init", &init, "--proposals", "0.2"],
            "give --init auto",
        ),
        (
            vec!["--init", init.split(';').next().unwrap()],
            "1 poses for 2 objects",
        ),
        (
            vec!["--init", &init, "--render", "hard"],
            "soft renderer only",
        ),
    ] {
        let bad = dir.path().join("bad");
        let mut all = vec![
            "refine",
            "--objects",
            "can,can",
            "--observed",
            s(&image),
            "--force",
            "--out",
            s(&bad),
        ];
        all.extend(extra);
        let e = fails(&all);
        assert!(e.contains(want), "{e}");
    }
}

/// The BOP columns of a results CSV but the time (wall-clock seconds differ between runs).
fn bop_without_time(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').map_or(l, |x| x.0).to_owned())
        .collect()
}

#[test]
fn bop_refines_a_dataset_in_shards_that_merge_into_the_whole_and_resume() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let data = d.join("data");
    ok(&[
        "generate",
        "--count",
        "4",
        "--seed",
        "21",
        "--out",
        s(&data),
    ]);
    let quick = [
        "--sampler",
        "mala",
        "--steps",
        "8",
        "--warmup",
        "4",
        "--polish",
        "0",
    ];
    let bop = |extra: &[&str]| {
        let mut a = vec!["bop", "--dataset", s(&data)];
        a.extend_from_slice(&quick);
        a.extend_from_slice(extra);
        a.iter().map(|x| x.to_string()).collect::<Vec<_>>()
    };
    let whole = d.join("whole.csv");
    let stdout = ok(&argv(&bop(&["--out", s(&whole)])));
    assert!(stdout.contains("4 targets: 4 found"), "{stdout}");
    assert!(
        stdout.contains("against scene_gt.json (4 targets): recall at 0.1 d: ADD-S"),
        "{stdout}"
    );
    let lines = bop_without_time(&whole);
    assert_eq!(lines.len(), 5, "{lines:?}");
    assert_eq!(
        lines[0], "scene_id,im_id,obj_id,score,R,t",
        "the BOP header"
    );
    for (i, l) in lines[1..].iter().enumerate() {
        assert!(l.starts_with(&format!("0,{i},1,")), "{l}");
    }

    // Two shards, merged: the unsharded CSV (but for the time column).
    let (s0, s1) = (d.join("s0.csv"), d.join("s1.csv"));
    ok(&argv(&bop(&["--shard", "0/2", "--out", s(&s0)])));
    let out1 = ok(&argv(&bop(&["--shard", "1/2", "--out", s(&s1)])));
    assert!(out1.contains("holds 2 of 4 targets"), "{out1}");
    let merged = d.join("merged.csv");
    let m = ok(&["bop-merge", s(&s0), s(&s1), "--out", s(&merged)]);
    assert!(m.contains("4 targets: 4 found"), "{m}");
    assert_eq!(bop_without_time(&merged), lines);
    let e = fails(&["bop-merge", s(&s0), s(&s0), "--out", s(&merged)]);
    assert!(e.contains("given twice"), "{e}");
    let e = fails(&["bop-merge", s(&s0), "--out", s(&merged)]);
    assert!(e.contains("shards [1] of 2 are missing"), "{e}");

    // Interrupted during its second image: one image done, the next one's line cut short.
    let progress = d.join("s1.csv.progress.jsonl");
    let text = std::fs::read_to_string(&progress).unwrap();
    let kept: Vec<&str> = text.lines().collect();
    std::fs::write(
        &progress,
        format!("{}\n{}\n{}", kept[0], kept[1], &kept[2][..30]),
    )
    .unwrap();
    let e = fails(&["bop-merge", s(&s0), s(&s1), "--out", s(&merged)]);
    assert!(e.contains("1 of its 2 targets done"), "{e}");
    let again = ok(&argv(&bop(&["--shard", "1/2", "--out", s(&s1)])));
    assert!(again.contains("1 done before, 1 to refine"), "{again}");
    ok(&["bop-merge", s(&s0), s(&s1), "--out", s(&merged)]);
    assert_eq!(bop_without_time(&merged), lines);
    // deploy/slurm-bop.sh as a job array's two tasks would run it: the same shards.
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/slurm-bop.sh");
    let slurm = d.join("slurm");
    for task in ["0", "1"] {
        let out = Command::new("bash")
            .arg(&script)
            .args([s(&data), s(&slurm)])
            .env("SOFTPOSE", env!("CARGO_BIN_EXE_softpose"))
            .env("SOFTPOSE_FLAGS", quick.join(" "))
            .env("SLURM_ARRAY_TASK_COUNT", "2")
            .env("SLURM_ARRAY_TASK_ID", task)
            .env("SLURM_ARRAY_TASK_MIN", "0")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    ok(&[
        "bop-merge",
        s(&slurm.join("shard-0000.csv")),
        s(&slurm.join("shard-0001.csv")),
        "--out",
        s(&merged),
    ]);
    assert_eq!(bop_without_time(&merged), lines);
    // A second run writing the same shard (this test's process holds its lock) is refused.
    std::fs::write(d.join("s1.csv.lock"), std::process::id().to_string()).unwrap();
    let e = fails(&argv(&bop(&["--shard", "1/2", "--out", s(&s1)])));
    assert!(e.contains("another softpose run"), "{e}");
    std::fs::remove_file(d.join("s1.csv.lock")).unwrap();
    // Another seed is another run: refused, not mixed in.
    let e = fails(&argv(&bop(&[
        "--shard",
        "1/2",
        "--seed",
        "9",
        "--out",
        s(&s1),
    ])));
    assert!(e.contains("another run") && e.contains("--force"), "{e}");

    // BOP's own layout: DIR/test/000003/ with a targets file, no camera pose in
    // scene_camera.json (BOP's datasets often have none): --camera gives it.
    let bop_dir = d.join("bop");
    let scene = bop_dir.join("test/000003");
    std::fs::create_dir_all(scene.join("rgb")).unwrap();
    for f in [
        "rgb/000001.png",
        "rgb/000002.png",
        "background.png",
        "scene_gt.json",
    ] {
        std::fs::copy(data.join(f), scene.join(f)).unwrap();
    }
    let cams = json(&data.join("scene_camera.json"));
    let k_only: serde_json::Map<String, serde_json::Value> = cams
        .as_object()
        .unwrap()
        .iter()
        .map(|(k, v)| {
            (
                k.clone(),
                serde_json::json!({"cam_K": v["cam_K"], "depth_scale": 1.0}),
            )
        })
        .collect();
    std::fs::write(
        scene.join("scene_camera.json"),
        serde_json::to_string(&k_only).unwrap(),
    )
    .unwrap();
    std::fs::write(
        bop_dir.join("test_targets_bop19.json"),
        r#"[{"im_id": 2, "inst_count": 1, "obj_id": 1, "scene_id": 3},
            {"im_id": 1, "inst_count": 1, "obj_id": 1, "scene_id": 3}]"#,
    )
    .unwrap();
    let real = d.join("real.csv");
    let mut a = vec!["bop", "--dataset", s(&bop_dir), "--out", s(&real)];
    a.extend_from_slice(&quick);
    let e = fails(&a);
    assert!(e.contains("cam_R_w2c") && e.contains("--camera"), "{e}");
    let camera = data.join("camera.json");
    a.extend_from_slice(&["--camera", s(&camera), "--force"]);
    let stdout = ok(&a);
    assert!(stdout.contains("2 targets: 2 found"), "{stdout}");
    let got = bop_without_time(&real);
    assert_eq!(got.len(), 3);
    assert!(
        got[1].starts_with("3,1,1,") && got[2].starts_with("3,2,1,"),
        "{got:?}"
    );
    let e = fails(&[
        "bop",
        "--dataset",
        s(&d.join("nowhere")),
        "--out",
        s(&d.join("x.csv")),
    ]);
    assert!(e.contains("neither a scene folder"), "{e}");
}

/// Seed 16's first upright scene is scene 7: the figure shows the stratum's first trials, not
/// scenes 0-2 (which are not in it), and the run ends cleanly.
#[test]
fn a_rest_stratum_gets_its_figure_of_its_first_trials() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("up");
    ok(&[
        "experiment",
        "--poses",
        "full",
        "--coordinates",
        "auto",
        "--rest",
        "upright",
        "--trials",
        "1",
        "--seed",
        "16",
        "--sampler",
        "mh",
        "--steps",
        "2",
        "--warmup",
        "1",
        "--out",
        s(&out),
    ]);
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("trials.json")).unwrap()).unwrap();
    assert_eq!(rec["trials"][0]["trial"], 7);
    let fig = softpose_core::RgbaImage::load_png(&out.join("figure.png")).unwrap();
    assert!(fig.width > 0 && fig.height > 0);
}

/// The default can on its lid right under the camera shows only its bottom, whose print looks
/// the same half a turn round: `refine` says the image cannot tell the answer from its half
/// turn and lists it in `answer.twin_turns`; standing 12 cm away the can shows a band of label,
/// and no turn is listed.
#[test]
fn refine_names_the_turns_the_image_cannot_tell_apart() {
    let dir = tempfile::tempdir().unwrap();
    let twins = |x: f64, y: f64, name: &str| -> (Vec<f64>, String) {
        let pose = format!("{x},{y},0.06565,0,0.9393727128,0.3428978075,0");
        let observed = dir.path().join(format!("{name}.png"));
        let out = dir.path().join(name);
        ok(&["render", "--pose", &pose, "--hard", "--out", s(&observed)]);
        let text = ok(&[
            "refine",
            "--observed",
            s(&observed),
            "--init",
            &pose,
            "--coordinates",
            "full",
            "--steps",
            "2",
            "--warmup",
            "0",
            "--chains",
            "1",
            "--polish",
            "0",
            "--out",
            s(&out),
        ]);
        let turns = json(&out.join("report.json"))["answer"]["twin_turns"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| a.as_f64().unwrap())
            .collect();
        (turns, text)
    };
    let (under, text) = twins(0.002, -0.003, "under");
    assert_eq!(under.len(), 1, "{under:?}");
    assert!((under[0] - std::f64::consts::PI).abs() < 1e-9, "{under:?}");
    assert!(
        text.contains("turned 3.142 rad about its axis renders the same image"),
        "{text}"
    );
    let (away, text) = twins(0.04, -0.113, "away");
    assert!(away.is_empty(), "{away:?}");
    assert!(!text.contains("renders the same image"), "{text}");
}
