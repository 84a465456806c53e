//! `softpose bop`: refine every target of a BOP-layout dataset into a BOP challenge results CSV,
//! a shard at a time, resuming after an interruption; `softpose bop-merge` joins the shards.
//!
//! Each image is refined with a seed drawn from (`--seed`, scene id, image id), so an image's
//! answer does not depend on the shard it falls in: shards merged give the unsharded CSV, up to
//! the time column (wall-clock seconds).

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use rand::RngCore as _;
use serde::{Deserialize, Serialize};
use softpose_core::dataset::{
    BACKGROUND_FILE, BOP_RESULTS_HEADER, BopGt, OBJ_ID, SCENE_CAMERA_FILE, SCENE_GT_FILE, Shard,
};
use softpose_core::metrics::{PoseErrors, add, add_s};
use softpose_core::{CameraFile, RgbaImage, rng};

use super::refine::RefineFlags;
use crate::{Context, SceneArgs};

/// BOP's test targets file at a dataset's root.
pub const TARGETS_FILE: &str = "test_targets_bop19.json";
/// The suffix of a shard's progress file beside its CSV.
pub const PROGRESS_SUFFIX: &str = ".progress.jsonl";
/// Why an image without a camera pose cannot be refined, and the fix.
const NO_CAMERA_POSE: &str = "scene_camera.json has no cam_R_w2c and cam_t_w2c, and softpose \
    needs the camera's pose in the bin's frame (physics settles the object on the bin's floor): \
    give it with --camera camera.json (README, \"camera.json\"; its K and size are replaced by \
    each image's)";
/// The progress file's format version.
const PROGRESS_VERSION: u32 = 1;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A BOP dataset (DIR/SPLIT/NNNNNN/ scene folders, each with scene_camera.json and rgb/) or
    /// one scene folder holding scene_camera.json and rgb/ (what `softpose generate` writes;
    /// its scene id is 0).
    #[arg(long, value_name = "DIR")]
    pub dataset: PathBuf,
    /// The split folder of a BOP dataset.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// BOP targets: a JSON list of {scene_id, im_id, obj_id, inst_count} (BOP's
    /// test_targets_bop19.json). Default: DIR/test_targets_bop19.json with --split test when it
    /// exists, else every object of scene_gt.json in every image (every image when there is no
    /// scene_gt.json).
    #[arg(long, value_name = "FILE")]
    pub targets: Option<PathBuf>,
    /// The object refined (BOP obj_id of --mesh, or of the default can); targets of other
    /// objects are left out. Default: the only object the targets name (1 without targets or
    /// scene_gt.json).
    #[arg(long, value_name = "N")]
    pub obj_id: Option<u32>,
    /// Refine part I of N of the targets (I counts from 0), e.g. --shard 0/4: a contiguous
    /// range of the targets sorted by scene and image.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// This shard's BOP results CSV. What is done is kept beside it in OUT.progress.jsonl after
    /// every image, so the same command run again goes on where it stopped.
    #[arg(long, value_name = "CSV")]
    pub out: PathBuf,
    /// Start over: discard --out and its progress file.
    #[arg(long)]
    pub force: bool,
    /// The empty scene seen by the camera, for every image: a PNG or a colour #rrggbb. Default:
    /// the scene folder's background.png, else the config's bin rendered by each image's camera.
    #[arg(long, value_name = "IMAGE|#rrggbb")]
    pub background: Option<String>,
    /// Network checkpoint (NAME.json beside NAME.bpk); default: the one shipped in assets/posenet.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    #[command(flatten)]
    pub flags: RefineFlags,
    /// The bin, object and camera. Each image's intrinsics and camera pose come from
    /// scene_camera.json; --camera gives the camera's pose in the bin's frame when
    /// scene_camera.json has no cam_R_w2c and cam_t_w2c.
    #[command(flatten)]
    pub scene: SceneArgs,
}

#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The shards' CSVs (each with its OUT.progress.jsonl beside it when written by `bop`).
    #[arg(required = true, value_name = "CSV")]
    pub shards: Vec<PathBuf>,
    /// The merged BOP results CSV.
    #[arg(long, value_name = "CSV")]
    pub out: PathBuf,
    /// Merge shards that are not finished (by default an unfinished shard is an error).
    #[arg(long)]
    pub partial: bool,
}

/// One BOP target: an object in an image.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Target {
    /// BOP scene id.
    pub scene_id: u64,
    /// Image id within the scene.
    pub im_id: u64,
    /// BOP object id.
    pub obj_id: u32,
    /// Instances of the object in the image.
    #[serde(default = "one")]
    pub inst_count: u32,
}

fn one() -> u32 {
    1
}

/// A `scene_camera.json` entry; BOP's own datasets may leave out the camera's pose.
#[derive(Clone, Debug, Deserialize)]
#[allow(non_snake_case)]
struct SceneCamera {
    cam_K: [f64; 9],
    #[serde(default)]
    cam_R_w2c: Option<[f64; 9]>,
    #[serde(default)]
    cam_t_w2c: Option<[f64; 3]>,
}

/// A scene folder of the dataset.
struct SceneDir {
    id: u64,
    path: PathBuf,
    cameras: BTreeMap<u64, SceneCamera>,
    gt: Option<BTreeMap<u64, Vec<BopGt>>>,
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text = softpose_core::files::read_text(path)?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid BOP JSON", path.display()))
}

impl SceneDir {
    fn read(id: u64, path: &Path) -> anyhow::Result<SceneDir> {
        let cameras: BTreeMap<u64, SceneCamera> = read_json(&path.join(SCENE_CAMERA_FILE))?;
        let gt_path = path.join(SCENE_GT_FILE);
        let gt = gt_path.exists().then(|| read_json(&gt_path)).transpose()?;
        Ok(SceneDir {
            id,
            path: path.to_owned(),
            cameras,
            gt,
        })
    }

    /// rgb/NNNNNN.png (or .jpg).
    fn image(&self, im_id: u64) -> anyhow::Result<RgbaImage> {
        for ext in ["png", "jpg"] {
            let p = self.path.join("rgb").join(format!("{im_id:06}.{ext}"));
            if p.exists() {
                return Ok(RgbaImage::load_png(&p)?);
            }
        }
        anyhow::bail!(
            "{}: no rgb/{im_id:06}.png or .jpg for image {im_id} of scene_camera.json",
            self.path.display()
        )
    }
}

/// The scene folders of `dir`: itself when it holds scene_camera.json, else DIR/SPLIT/NNNNNN/.
fn scenes(dir: &Path, split: &str) -> anyhow::Result<Vec<SceneDir>> {
    if dir.join(SCENE_CAMERA_FILE).exists() {
        return Ok(vec![SceneDir::read(0, dir)?]);
    }
    let split_dir = dir.join(split);
    let entries = std::fs::read_dir(&split_dir).with_context(|| {
        format!(
            "--dataset {}: neither a scene folder (scene_camera.json and rgb/) nor a BOP dataset \
             with a {split}/ folder of scenes (check --dataset and --split)",
            dir.display()
        )
    })?;
    let mut found = vec![];
    for e in entries {
        let e = e?;
        let name = e.file_name().to_string_lossy().into_owned();
        if let Ok(id) = name.parse::<u64>()
            && e.path().join(SCENE_CAMERA_FILE).exists()
        {
            found.push((id, e.path()));
        }
    }
    if found.is_empty() {
        anyhow::bail!(
            "{}: no scene folders (NNNNNN/ with scene_camera.json) in this split",
            split_dir.display()
        );
    }
    found.sort();
    found.iter().map(|(id, p)| SceneDir::read(*id, p)).collect()
}

/// The targets: --targets, the dataset's test_targets_bop19.json, or every object of
/// scene_gt.json (every image without one), for one object id.
fn targets(a: &Args, scenes: &[SceneDir]) -> anyhow::Result<(Vec<Target>, u32)> {
    let default_file = a.dataset.join(TARGETS_FILE);
    let file = match &a.targets {
        Some(f) => Some(f.clone()),
        None if a.split == "test" && default_file.exists() => Some(default_file),
        None => None,
    };
    let mut all: Vec<Target> = match &file {
        Some(f) => read_json(f)?,
        None => {
            let mut v = vec![];
            for s in scenes {
                for im in s.cameras.keys() {
                    match s.gt.as_ref().and_then(|g| g.get(im)) {
                        Some(entries) => {
                            let mut counts = BTreeMap::<u32, u32>::new();
                            for e in entries {
                                *counts.entry(e.obj_id).or_default() += 1;
                            }
                            v.extend(counts.into_iter().map(|(obj_id, n)| Target {
                                scene_id: s.id,
                                im_id: *im,
                                obj_id,
                                inst_count: n,
                            }));
                        }
                        None => v.push(Target {
                            scene_id: s.id,
                            im_id: *im,
                            obj_id: a.obj_id.unwrap_or(OBJ_ID),
                            inst_count: 1,
                        }),
                    }
                }
            }
            v
        }
    };
    let ids: BTreeSet<u32> = all.iter().map(|t| t.obj_id).collect();
    let obj_id = match a.obj_id {
        Some(id) => id,
        None if ids.len() <= 1 => ids.first().copied().unwrap_or(OBJ_ID),
        None => anyhow::bail!(
            "the targets name objects {ids:?}: choose one with --obj-id (bop refines one kind \
             of object per run, the --mesh)"
        ),
    };
    all.retain(|t| t.obj_id == obj_id);
    if all.is_empty() {
        anyhow::bail!("no target of object {obj_id} (the targets name objects {ids:?})");
    }
    all.sort();
    all.dedup();
    let known: BTreeMap<u64, &SceneDir> = scenes.iter().map(|s| (s.id, s)).collect();
    for t in &all {
        let ok = known
            .get(&t.scene_id)
            .is_some_and(|s| s.cameras.contains_key(&t.im_id));
        if !ok {
            anyhow::bail!(
                "target scene {} image {} is not in the dataset's scene_camera.json files",
                t.scene_id,
                t.im_id
            );
        }
    }
    Ok((all, obj_id))
}

/// The camera of one image: its intrinsics, its size, and its pose from scene_camera.json
/// (or, without one there, the configured camera's).
fn camera_of(
    c: &SceneCamera,
    image: &RgbaImage,
    ctx: &Context,
    given_camera: bool,
) -> anyhow::Result<CameraFile> {
    // Inverted from the raw R and t (not through a quaternion), so a cam_R_w2c that is not a
    // rotation reaches CameraFile::validate as it is and is refused there.
    let m = match (c.cam_R_w2c, c.cam_t_w2c) {
        (Some(r), Some(t)) => {
            let rt = nalgebra::Matrix3::from_row_slice(&r).transpose();
            let pos = -(rt * nalgebra::Vector3::from(t)) / 1000.0;
            let mut m = nalgebra::Matrix4::identity();
            m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
            m.fixed_view_mut::<3, 1>(0, 3).copy_from(&pos);
            m
        }
        _ if given_camera => ctx.config.camera()?.world_from_camera.to_homogeneous(),
        _ => anyhow::bail!("{NO_CAMERA_POSE}"),
    };
    let k = &c.cam_K;
    let file = CameraFile {
        width: image.width,
        height: image.height,
        k: [[k[0], k[1], k[2]], [k[3], k[4], k[5]], [k[6], k[7], k[8]]],
        world_from_camera: std::array::from_fn(|r| std::array::from_fn(|col| m[(r, col)])),
        near: None,
        far: None,
    };
    file.validate().context("the camera of scene_camera.json")?;
    Ok(file)
}

/// What became of one target.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    /// Refined, and the answer explains the image: a BOP line.
    Found,
    /// Refined, but the answer does not explain the image: no BOP line.
    NotFound,
    /// Not refined: several instances (bop refines one per image).
    Skipped,
    /// An error; retried when the run resumes.
    Failed,
}

/// The errors of an answer against scene_gt.json (metres, radians).
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Scored {
    /// Distance between the centres.
    pub position: f64,
    /// Geodesic rotation angle.
    pub rotation: f64,
    /// ADD.
    pub add: f64,
    /// ADD-S.
    pub add_s: f64,
    /// The model's diameter (recall counts ADD(-S) under a tenth of it).
    pub diameter: f64,
}

/// A progress file line: one target done.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Done {
    /// The target.
    #[serde(flatten)]
    pub target: Target,
    /// What became of it.
    pub status: Status,
    /// Its BOP results line (found answers only).
    pub line: Option<String>,
    /// Why it was not found, skipped or failed.
    pub message: Option<String>,
    /// Its errors, when scene_gt.json has the object once in the image.
    pub errors: Option<Scored>,
    /// Seconds spent on it.
    pub seconds: f64,
}

/// The progress file's first line: which run it belongs to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Header {
    softpose_bop: u32,
    shard: Shard,
    /// Targets in this shard.
    targets: usize,
    /// Targets in the whole dataset.
    total: usize,
    obj_id: u32,
    /// What decides the answers besides the targets: the flags and the scene's arguments (the
    /// same in every shard of a run).
    run: String,
    /// This shard's targets.
    identity: String,
}

fn progress_path(out: &Path) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(PROGRESS_SUFFIX);
    PathBuf::from(s)
}

/// Reads a progress file: its header and the done targets (a later line for a target replaces
/// an earlier one). A last line cut short by an interruption is dropped from the file.
fn read_progress(path: &Path) -> anyhow::Result<(Header, BTreeMap<Target, Done>)> {
    let text = softpose_core::files::read_text(path)?;
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    if complete.len() != text.len() {
        softpose_core::dataset::write_atomic(path, complete.as_bytes())?;
    }
    let mut lines = complete.lines();
    let bad = |what: &str| {
        anyhow::anyhow!(
            "{}: {what}; it is not a softpose bop progress file (remove it, or pass --force to \
             start over)",
            path.display()
        )
    };
    let header: Header = lines
        .next()
        .and_then(|l| serde_json::from_str(l).ok())
        .ok_or_else(|| bad("no header line"))?;
    let mut done = BTreeMap::new();
    for l in lines {
        let d: Done = serde_json::from_str(l).map_err(|_| bad("a line that does not parse"))?;
        done.insert(d.target.clone(), d);
    }
    Ok((header, done))
}

/// The CSV of the done targets' lines, sorted by scene, image and object.
fn csv_of<'a>(done: impl IntoIterator<Item = &'a Done>) -> String {
    let mut lines: Vec<(&Target, &str)> = done
        .into_iter()
        .filter_map(|d| d.line.as_deref().map(|l| (&d.target, l)))
        .collect();
    lines.sort();
    let mut csv = format!("{BOP_RESULTS_HEADER}\n");
    for (_, l) in lines {
        csv += l;
        csv.push('\n');
    }
    csv
}

/// ADD(-S) recall at 0.1 d and the mean errors over the scored targets, as lines.
fn summary<'a>(done: impl IntoIterator<Item = &'a Done>) -> Vec<String> {
    let all: Vec<&Done> = done.into_iter().collect();
    let count = |s: Status| all.iter().filter(|d| d.status == s).count();
    let mut out = vec![format!(
        "{} targets: {} found, {} not found, {} skipped, {} failed",
        all.len(),
        count(Status::Found),
        count(Status::NotFound),
        count(Status::Skipped),
        count(Status::Failed)
    )];
    let scored: Vec<(&Done, &Scored)> = all
        .iter()
        .filter_map(|d| d.errors.as_ref().map(|e| (*d, e)))
        .collect();
    if !scored.is_empty() {
        let n = scored.len() as f64;
        // A target not found is a miss whatever its answer's error.
        let recall = |f: &dyn Fn(&Scored) -> f64| {
            scored
                .iter()
                .filter(|(d, e)| d.status == Status::Found && f(e) < 0.1 * e.diameter)
                .count() as f64
                / n
        };
        let mean = |f: &dyn Fn(&Scored) -> f64| scored.iter().map(|(_, e)| f(e)).sum::<f64>() / n;
        out.push(format!(
            "against scene_gt.json ({} targets): recall at 0.1 d: ADD-S {:.3}, ADD {:.3}; mean \
             position error {:.1} mm, rotation error {:.3} rad, ADD-S {:.1} mm, ADD {:.1} mm",
            scored.len(),
            recall(&|e| e.add_s),
            recall(&|e| e.add),
            1000.0 * mean(&|e| e.position),
            mean(&|e| e.rotation),
            1000.0 * mean(&|e| e.add_s),
            1000.0 * mean(&|e| e.add)
        ));
    }
    out
}

/// The seed of one image's chains: the same whichever shard the image falls in.
fn image_seed(seed: u64, t: &Target) -> u64 {
    rng::seeded(seed, t.scene_id.rotate_left(32) ^ t.im_id).next_u64()
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    super::refine::check(&a.flags)?;
    let shard = match &a.shard {
        Some(s) => Shard::parse(s).context("--shard")?,
        None => Shard::WHOLE,
    };
    let base = Context::new(&a.scene)?;
    let scene_dirs = scenes(&a.dataset, &a.split)?;
    let (all, obj_id) = targets(a, &scene_dirs)?;
    let range = shard.range(all.len() as u64);
    let mine = &all[range.start as usize..range.end as usize];
    let scenes_by_id: BTreeMap<u64, &SceneDir> = scene_dirs.iter().map(|s| (s.id, s)).collect();
    if a.scene.camera.is_none()
        && let Some(t) = mine.iter().find(|t| {
            let c = &scenes_by_id[&t.scene_id].cameras[&t.im_id];
            c.cam_R_w2c.is_none() || c.cam_t_w2c.is_none()
        })
    {
        anyhow::bail!("scene {} image {}: {NO_CAMERA_POSE}", t.scene_id, t.im_id);
    }
    let header = Header {
        softpose_bop: PROGRESS_VERSION,
        shard,
        targets: mine.len(),
        total: all.len(),
        obj_id,
        run: format!(
            "{:?} {:?} {:?} {:?}",
            a.flags, a.scene, a.background, a.checkpoint
        ),
        identity: format!("{mine:?}"),
    };
    let progress = progress_path(&a.out);
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut lock_path = a.out.as_os_str().to_owned();
    lock_path.push(".lock");
    let _lock = softpose_core::dataset::lock_file(Path::new(&lock_path), &a.out)?;
    if a.force {
        for p in [&a.out, &progress] {
            if p.exists() {
                std::fs::remove_file(p)
                    .with_context(|| format!("--force: removing {}", p.display()))?;
            }
        }
    }
    let mut done = if progress.exists() {
        let (h, d) = read_progress(&progress)?;
        if h != header {
            anyhow::bail!(
                "{} was written by another run (other targets, shard, seed or flags): pass \
                 --force to start over, or another --out",
                progress.display()
            );
        }
        d
    } else if a.out.exists() {
        anyhow::bail!(
            "{} exists but has no progress file beside it: pass --force to replace it, or \
             another --out",
            a.out.display()
        );
    } else {
        if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        softpose_core::dataset::write_atomic(
            &progress,
            format!("{}\n", serde_json::to_string(&header)?).as_bytes(),
        )?;
        BTreeMap::new()
    };
    // Failed targets are tried again.
    done.retain(|_, d| d.status != Status::Failed);
    let todo: Vec<&Target> = mine.iter().filter(|t| !done.contains_key(*t)).collect();
    say!(
        "bop: shard {}/{} holds {} of {} targets of object {obj_id}; {} done before, {} to refine",
        shard.index,
        shard.count,
        mine.len(),
        all.len(),
        mine.len() - todo.len(),
        todo.len()
    );
    let points = super::estimate::model_points(&base.mesh);
    let diameter = softpose_core::metrics::diameter(&points);
    let given_background = a
        .background
        .as_deref()
        .map(super::estimate::Background::parse)
        .transpose()?;
    let mut network = super::estimate::Network::new(a.checkpoint.clone());
    let mut journal = std::fs::OpenOptions::new()
        .append(true)
        .open(&progress)
        .with_context(|| format!("opening {}", progress.display()))?;
    let bar = super::progress(todo.len() as u64, "bop");
    let mut last: Option<(CameraFile, Context)> = None;
    for t in todo {
        let scene = scenes_by_id[&t.scene_id];
        let started = std::time::Instant::now();
        let outcome = refine_target(
            a,
            t,
            scene,
            &base,
            &mut last,
            &mut network,
            given_background.as_ref(),
            obj_id,
            &points,
            diameter,
        );
        let d = match outcome {
            Ok(d) => d,
            Err(e) => Done {
                target: t.clone(),
                status: Status::Failed,
                line: None,
                message: Some(format!("{e:#}")),
                errors: None,
                seconds: started.elapsed().as_secs_f64(),
            },
        };
        let note = match (&d.status, &d.message) {
            (Status::Found, _) => String::new(),
            (s, m) => format!(" ({s:?}: {})", m.as_deref().unwrap_or("")),
        };
        let line = format!(
            "scene {} image {}: {:?}{note} in {:.1} s",
            t.scene_id, t.im_id, d.status, d.seconds
        );
        if bar.is_hidden() {
            say!("{line}");
        } else {
            bar.println(line);
        }
        writeln!(journal, "{}", serde_json::to_string(&d)?)
            .and_then(|_| journal.sync_data())
            .with_context(|| format!("writing {}", progress.display()))?;
        done.insert(t.clone(), d);
        softpose_core::dataset::write_atomic(&a.out, csv_of(done.values()).as_bytes())?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    softpose_core::dataset::write_atomic(&a.out, csv_of(done.values()).as_bytes())?;
    for l in summary(done.values()) {
        say!("{l}");
    }
    say!("wrote {} (BOP results)", a.out.display());
    let failed: Vec<&Done> = done
        .values()
        .filter(|d| d.status == Status::Failed)
        .collect();
    if let Some(first) = failed.first() {
        anyhow::bail!(
            "{} target(s) failed, the first (scene {} image {}) with: {}. Every message is in {}; \
             run the same command again to retry them",
            failed.len(),
            first.target.scene_id,
            first.target.im_id,
            first.message.as_deref().unwrap_or("?"),
            progress.display()
        );
    }
    Ok(())
}

/// Refines one target.
#[allow(clippy::too_many_arguments)]
fn refine_target(
    a: &Args,
    t: &Target,
    scene: &SceneDir,
    base: &Context,
    last: &mut Option<(CameraFile, Context)>,
    network: &mut super::estimate::Network,
    given_background: Option<&super::estimate::Background>,
    obj_id: u32,
    points: &[nalgebra::Point3<f64>],
    diameter: f64,
) -> anyhow::Result<Done> {
    let started = std::time::Instant::now();
    let mut done = Done {
        target: t.clone(),
        status: Status::Skipped,
        line: None,
        message: None,
        errors: None,
        seconds: 0.0,
    };
    if t.inst_count != 1 {
        done.message = Some(format!(
            "{} instances of object {obj_id}: bop refines one per image",
            t.inst_count
        ));
        return Ok(done);
    }
    let observed = scene.image(t.im_id)?;
    let camera = camera_of(
        &scene.cameras[&t.im_id],
        &observed,
        base,
        a.scene.camera.is_some(),
    )?;
    if last.as_ref().is_none_or(|(c, _)| *c != camera) {
        *last = Some((camera.clone(), base.with_camera(&camera)?));
    }
    let ctx = &last.as_ref().expect("set above").1;
    let background = match given_background {
        Some(b) => b.image(observed.width, observed.height)?,
        None if scene.path.join(BACKGROUND_FILE).exists() => {
            let b = RgbaImage::load_png(&scene.path.join(BACKGROUND_FILE))?;
            b.check_size(observed.width, observed.height)
                .context("the scene folder's background.png")?;
            b
        }
        None => ctx.hard_renderer()?.render(None)?,
    };
    let cam = ctx.config.camera()?;
    let truth = match scene.gt.as_ref().and_then(|g| g.get(&t.im_id)) {
        Some(entries) => {
            let mine: Vec<&BopGt> = entries.iter().filter(|e| e.obj_id == obj_id).collect();
            match mine.as_slice() {
                [one] => Some(one.world_pose(&cam)?),
                _ => None,
            }
        }
        None => None,
    };
    let flags = RefineFlags {
        seed: image_seed(a.flags.seed, t),
        ..a.flags.clone()
    };
    let candidates = super::estimate::candidates_for(
        "auto",
        &super::refine::search_settings(&flags),
        network,
        ctx,
        &observed,
        &background,
    )?;
    let solved =
        super::refine::solve(&flags, ctx, &observed, &background, candidates, None, false)?;
    done.errors = truth.map(|truth| {
        let answer = solved.refined.answer;
        let e = PoseErrors::between(&answer, &truth);
        Scored {
            position: e.position,
            rotation: e.rotation,
            add: add(&answer, &truth, points),
            add_s: add_s(&answer, &truth, points),
            diameter,
        }
    });
    if solved.detection.found {
        done.status = Status::Found;
        let line = super::refine::bop_line(ctx, &solved, (t.scene_id, t.im_id, obj_id))?;
        done.line = Some(line.csv_line());
    } else {
        done.status = Status::NotFound;
        done.message = Some(format!(
            "{}: {}",
            solved.detection.headline(),
            solved.detection.reason()
        ));
    }
    done.seconds = started.elapsed().as_secs_f64();
    Ok(done)
}

/// The shards of one run, each once, all of them (unless `partial`).
fn check_shards(headers: &[(PathBuf, Header)], partial: bool) -> anyhow::Result<()> {
    let Some((first_path, first)) = headers.first() else {
        return Ok(());
    };
    let mut seen = BTreeSet::new();
    for (p, h) in headers {
        if h.run != first.run || h.shard.count != first.shard.count || h.obj_id != first.obj_id {
            anyhow::bail!(
                "{} and {} were written by different runs (other flags, scene, object or number \
                 of shards): merge the shards of one run",
                first_path.display(),
                p.display()
            );
        }
        if !seen.insert(h.shard.index) {
            anyhow::bail!(
                "shard {}/{} is given twice ({})",
                h.shard.index,
                h.shard.count,
                p.display()
            );
        }
    }
    let missing: Vec<u64> = (0..first.shard.count)
        .filter(|i| !seen.contains(i))
        .collect();
    if !missing.is_empty() && !partial {
        anyhow::bail!(
            "shards {missing:?} of {} are missing: give every shard's CSV, or --partial",
            first.shard.count
        );
    }
    Ok(())
}

/// The key of a BOP results line: scene_id, im_id, obj_id.
fn line_key(line: &str) -> Option<(u64, u64, u32)> {
    let mut f = line.split(',');
    Some((
        f.next()?.trim().parse().ok()?,
        f.next()?.trim().parse().ok()?,
        f.next()?.trim().parse().ok()?,
    ))
}

pub fn merge(a: &MergeArgs) -> anyhow::Result<()> {
    let mut lines: BTreeMap<(u64, u64, u32), String> = BTreeMap::new();
    let mut dones: Vec<Done> = vec![];
    let mut headers: Vec<(PathBuf, Header)> = vec![];
    for path in &a.shards {
        let progress = progress_path(path);
        if progress.exists() {
            let (h, d) = read_progress(&progress)?;
            headers.push((path.clone(), h.clone()));
            let finished = d.values().filter(|d| d.status != Status::Failed).count();
            if finished < h.targets && !a.partial {
                anyhow::bail!(
                    "{} is shard {}/{} with {finished} of its {} targets done: finish it (run \
                     its bop command again) or pass --partial",
                    path.display(),
                    h.shard.index,
                    h.shard.count,
                    h.targets
                );
            }
            dones.extend(d.into_values());
        }
    }
    check_shards(&headers, a.partial)?;
    for path in &a.shards {
        let text = softpose_core::files::read_text(path)?;
        let mut it = text.lines();
        if it.next().map(str::trim) != Some(BOP_RESULTS_HEADER) {
            anyhow::bail!(
                "{}: not a BOP results CSV (its first line is not {BOP_RESULTS_HEADER:?})",
                path.display()
            );
        }
        for l in it.filter(|l| !l.trim().is_empty()) {
            let key = line_key(l).ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: a line that is not scene_id,im_id,obj_id,...: {l:?}",
                    path.display()
                )
            })?;
            if lines.insert(key, l.to_owned()).is_some() {
                anyhow::bail!(
                    "scene {} image {} object {} is in more than one shard (merging {} twice, or \
                     shards of different splits?)",
                    key.0,
                    key.1,
                    key.2,
                    path.display()
                );
            }
        }
    }
    let mut csv = format!("{BOP_RESULTS_HEADER}\n");
    for l in lines.values() {
        csv += l;
        csv.push('\n');
    }
    softpose_core::dataset::write_atomic(&a.out, csv.as_bytes())?;
    if !dones.is_empty() {
        for l in summary(&dones) {
            say!("{l}");
        }
    }
    say!(
        "merged {} shard(s), {} lines, into {}",
        a.shards.len(),
        lines.len(),
        a.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_image_s_seed_does_not_depend_on_its_neighbours() {
        let t = |s, i| Target {
            scene_id: s,
            im_id: i,
            obj_id: 1,
            inst_count: 1,
        };
        assert_eq!(image_seed(3, &t(0, 5)), image_seed(3, &t(0, 5)));
        assert_ne!(image_seed(3, &t(0, 5)), image_seed(3, &t(0, 6)));
        assert_ne!(image_seed(3, &t(0, 5)), image_seed(3, &t(1, 5)));
        assert_ne!(image_seed(3, &t(0, 5)), image_seed(4, &t(0, 5)));
    }

    #[test]
    fn a_progress_line_cut_short_is_dropped_and_later_lines_win() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.csv.progress.jsonl");
        let h = Header {
            softpose_bop: PROGRESS_VERSION,
            shard: Shard::WHOLE,
            targets: 2,
            total: 2,
            obj_id: 1,
            run: "flags".into(),
            identity: "x".into(),
        };
        let d = |im, status| Done {
            target: Target {
                scene_id: 0,
                im_id: im,
                obj_id: 1,
                inst_count: 1,
            },
            status,
            line: None,
            message: None,
            errors: None,
            seconds: 1.0,
        };
        let text = format!(
            "{}\n{}\n{}\n{}",
            serde_json::to_string(&h).unwrap(),
            serde_json::to_string(&d(0, Status::Failed)).unwrap(),
            serde_json::to_string(&d(0, Status::Found)).unwrap(),
            &serde_json::to_string(&d(1, Status::Found)).unwrap()[..20]
        );
        std::fs::write(&p, &text).unwrap();
        let (back, done) = read_progress(&p).unwrap();
        assert_eq!(back, h);
        assert_eq!(done.len(), 1);
        assert_eq!(done.values().next().unwrap().status, Status::Found);
        let kept = std::fs::read_to_string(&p).unwrap();
        assert!(kept.ends_with('\n') && kept.lines().count() == 3, "{kept}");
    }
}
