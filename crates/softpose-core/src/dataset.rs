//! Datasets on disk: the write-up's labels (one JSON line per image with the 7-vector pose) and
//! the BOP layout (`rgb/NNNNNN.png`, `scene_gt.json`, `scene_camera.json`), so existing
//! pose-estimation tools can read them.
//!
//! A dataset of `count` scenes may be written in shards: shard `i` of `n` holds the contiguous
//! indices `[i * count / n, (i + 1) * count / n)`, each scene a pure function of (seed, index),
//! so the union of the shards equals the unsharded dataset file for file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::{Camera, Error, Pose, Result, RgbaImage, SceneConfig};

/// The write-up's labels: one JSON [`Label`] per line.
pub const LABELS_FILE: &str = "labels.jsonl";
/// The dataset's [`Meta`]: what made the folder.
pub const META_FILE: &str = "dataset.json";
/// BOP ground truth: image id to its [`BopGt`] entries.
pub const SCENE_GT_FILE: &str = "scene_gt.json";
/// BOP cameras: image id to its [`BopCamera`].
pub const SCENE_CAMERA_FILE: &str = "scene_camera.json";
/// The camera in the format `--camera` reads (see [`crate::CameraFile`]).
pub const CAMERA_FILE: &str = "camera.json";
/// The empty bin seen by the dataset's camera (the background the renderers draw the can over).
pub const BACKGROUND_FILE: &str = "background.png";
/// BOP object id of the can.
pub const OBJ_ID: u32 = 1;

/// One image's label: the write-up's 7-vector of the settled pose, plus where it was dropped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Label {
    /// Scene index in the whole dataset; the scene is a pure function of (seed, index).
    pub index: u64,
    /// Path relative to the dataset folder.
    pub image: String,
    /// Settled (true) pose `[x, y, z, qw, qx, qy, qz]`, world frame, metres.
    pub pose: Pose,
    /// Pose before settling.
    pub spawn: Pose,
}

/// Which part of a dataset a folder holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard's number, from 0 to `count - 1`.
    pub index: u64,
    /// How many shards the dataset is split into.
    pub count: u64,
}

impl Shard {
    /// The unsharded dataset: shard 0 of 1.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// Parses `I/N` with 0 <= I < N.
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = || {
            Error::Config(format!(
                "shard {s:?}: expected I/N with 0 <= I < N, e.g. 0/4"
            ))
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The scene indices of this shard of a `total`-scene dataset.
    pub fn range(&self, total: u64) -> std::ops::Range<u64> {
        let lo = (self.index as u128 * total as u128 / self.count as u128) as u64;
        let hi = ((self.index + 1) as u128 * total as u128 / self.count as u128) as u64;
        lo..hi
    }
}

/// `dataset.json`: what made this folder.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Meta {
    /// Always [`FORMAT`]; readers refuse anything else.
    pub format: String,
    /// The layout version, [`VERSION`].
    pub version: u32,
    /// The seed every scene is made from.
    pub seed: u64,
    /// Scenes in the whole dataset (all shards).
    pub count: u64,
    /// Which part of the dataset this folder holds.
    pub shard: Shard,
    /// The full scene configuration the scenes were made with.
    pub config: SceneConfig,
    /// The camera the images were rendered with.
    pub camera: CameraRecord,
    /// The program that wrote the folder, e.g. `softpose 0.1.0`; ignored when resuming.
    pub generator: String,
}

/// [`Meta::format`] of a softpose dataset.
pub const FORMAT: &str = "softpose-dataset";
/// The [`Meta::version`] this build writes and reads.
pub const VERSION: u32 = 1;

/// A camera as files record it: intrinsics K (row-major) and the camera-to-world pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraRecord {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// K = [fx, 0, cx, 0, fy, cy, 0, 0, 1] in pixels, row-major.
    pub k: [f64; 9],
    /// Camera-to-world pose (metres).
    pub world_from_camera: Pose,
}

impl CameraRecord {
    /// The record of camera `c`.
    pub fn new(c: &Camera) -> Self {
        CameraRecord {
            width: c.intrinsics.width,
            height: c.intrinsics.height,
            k: c.intrinsics.k_row_major(),
            world_from_camera: Pose(c.world_from_camera),
        }
    }
}

/// A BOP ground-truth entry (`scene_gt.json`): model-to-camera rotation (row-major) and
/// translation in millimetres (field names are BOP's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct BopGt {
    /// Model-to-camera rotation, 3x3 row-major.
    pub cam_R_m2c: [f64; 9],
    /// Model-to-camera translation in millimetres.
    pub cam_t_m2c: [f64; 3],
    /// BOP object id ([`OBJ_ID`] for the can).
    pub obj_id: u32,
}

/// One line of a BOP challenge results file (`METHOD_DATASET-test.csv`): an estimate of object
/// `obj_id` in image `im_id` of scene `scene_id`, model-to-camera, R row-major, t in mm.
#[derive(Clone, Debug, PartialEq)]
pub struct BopResult {
    /// BOP scene id.
    pub scene_id: u64,
    /// Image id within the scene.
    pub im_id: u64,
    /// BOP object id ([`OBJ_ID`] for the can).
    pub obj_id: u32,
    /// Confidence of the estimate, higher is better (softpose writes exp(-meanL1)).
    pub score: f64,
    /// The estimated pose as a BOP model-to-camera entry (an estimate, despite the name).
    pub gt: BopGt,
    /// Seconds spent on the image.
    pub time: f64,
}

/// The header line of a BOP results CSV, in the column order of [`BopResult::csv_line`].
pub const BOP_RESULTS_HEADER: &str = "scene_id,im_id,obj_id,score,R,t,time";

impl BopResult {
    /// The CSV line (no newline): R and t as space-separated numbers.
    pub fn csv_line(&self) -> String {
        let join = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.6}"))
                .collect::<Vec<_>>()
                .join(" ")
        };
        format!(
            "{},{},{},{:.6},{},{},{:.3}",
            self.scene_id,
            self.im_id,
            self.obj_id,
            self.score,
            join(&self.gt.cam_R_m2c),
            join(&self.gt.cam_t_m2c),
            self.time
        )
    }
}

/// A BOP camera entry (`scene_camera.json`); the world-to-camera transform is included so the
/// world-frame pose can be recovered.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct BopCamera {
    /// Intrinsics K in pixels, row-major.
    pub cam_K: [f64; 9],
    /// BOP's depth-image scale (millimetres per depth unit); softpose writes 1.
    pub depth_scale: f64,
    /// World-to-camera rotation, 3x3 row-major.
    pub cam_R_w2c: [f64; 9],
    /// World-to-camera translation in millimetres.
    pub cam_t_w2c: [f64; 3],
}

fn row_major(m: &Matrix3<f64>) -> [f64; 9] {
    [
        m[(0, 0)],
        m[(0, 1)],
        m[(0, 2)],
        m[(1, 0)],
        m[(1, 1)],
        m[(1, 2)],
        m[(2, 0)],
        m[(2, 1)],
        m[(2, 2)],
    ]
}

impl BopGt {
    /// The entry of an object at `world_from_object` seen by `camera`.
    pub fn new(camera: &Camera, world_from_object: &Pose) -> Self {
        let m2c = camera.camera_from_world() * world_from_object.0;
        let t = m2c.translation.vector * 1000.0;
        BopGt {
            cam_R_m2c: row_major(m2c.rotation.to_rotation_matrix().matrix()),
            cam_t_m2c: [t.x, t.y, t.z],
            obj_id: OBJ_ID,
        }
    }

    /// The world-frame object pose, given the camera.
    pub fn world_pose(&self, camera: &Camera) -> Result<Pose> {
        let r = Matrix3::from_row_slice(&self.cam_R_m2c);
        let rot = nalgebra::UnitQuaternion::from_matrix(&r);
        let t = nalgebra::Vector3::from(self.cam_t_m2c) / 1000.0;
        let m2c = nalgebra::Isometry3::from_parts(t.into(), rot);
        let p = Pose(camera.world_from_camera * m2c);
        p.check_finite()?;
        Ok(p)
    }
}

impl BopCamera {
    /// The entry of `camera`.
    pub fn new(camera: &Camera) -> Self {
        let w2c = camera.camera_from_world();
        let t = w2c.translation.vector * 1000.0;
        BopCamera {
            cam_K: camera.intrinsics.k_row_major(),
            depth_scale: 1.0,
            cam_R_w2c: row_major(w2c.rotation.to_rotation_matrix().matrix()),
            cam_t_w2c: [t.x, t.y, t.z],
        }
    }
}

/// A command's output folder, held for the command's lifetime: it carries a lock file that a
/// second run writing to the same folder finds (and refuses), removed when this is dropped.
#[derive(Debug)]
pub struct OutputDir {
    path: PathBuf,
    lock: PathBuf,
}

impl OutputDir {
    /// The folder's path, as given.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.lock);
    }
}

/// Held while a command writes the folder; holds the writer's process id.
pub const LOCK_FILE: &str = ".softpose-lock";
/// Left in every folder softpose wrote, so `--force` knows what it may delete.
pub const MARKER_FILE: &str = ".softpose";

/// What `--force` deletes in a folder without [`MARKER_FILE`] (one written by an older
/// softpose): the folders and file kinds softpose writes. Anything else stops it.
fn written_by_softpose(entry: &std::fs::DirEntry) -> bool {
    let name = entry.file_name();
    let name = name.to_string_lossy();
    let is_dir = entry.file_type().is_ok_and(|t| t.is_dir());
    if is_dir {
        return matches!(name.as_ref(), "rgb" | "mask" | "mask_visib" | "depth");
    }
    let ext = Path::new(name.as_ref())
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase());
    matches!(
        ext.as_deref(),
        Some("png" | "jpg" | "json" | "jsonl" | "csv" | "svg" | "bpk" | "txt" | "tmp")
    )
}

fn pid_alive(pid: u32) -> bool {
    if cfg!(target_os = "linux") {
        Path::new("/proc").join(pid.to_string()).exists()
    } else {
        true
    }
}

/// Takes `dir/.softpose-lock` (a lock left by a process that no longer runs is taken over).
fn take_lock(dir: &Path) -> Result<PathBuf> {
    lock_at(&dir.join(LOCK_FILE), dir)
}

/// A lock file held while a command writes `what`, removed when dropped (see [`lock_file`]).
#[derive(Debug)]
pub struct FileLock(PathBuf);

impl Drop for FileLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Takes the lock file `lock` for writing `what`: it holds this process's id, and a second run
/// finds it and stops with an error. A lock whose process no longer runs on this machine is
/// taken over.
pub fn lock_file(lock: &Path, what: &Path) -> Result<FileLock> {
    lock_at(lock, what).map(FileLock)
}

fn lock_at(lock: &Path, dir: &Path) -> Result<PathBuf> {
    use std::io::Write as _;
    let lock = lock.to_owned();
    for _ in 0..2 {
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&lock)
        {
            Ok(mut f) => {
                write!(f, "{}", std::process::id()).map_err(write_err(&lock))?;
                return Ok(lock);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                let holder = std::fs::read_to_string(&lock)
                    .ok()
                    .and_then(|t| t.trim().parse::<u32>().ok());
                match holder {
                    Some(pid) if pid_alive(pid) => {
                        return Err(Error::Output(format!(
                            "another softpose run (process {pid}) is writing to {}; wait for it \
                             to end or choose another folder (if no such run exists, delete {})",
                            dir.display(),
                            lock.display()
                        )));
                    }
                    _ => {
                        let _ = std::fs::remove_file(&lock);
                    }
                }
            }
            Err(e) => return Err(write_err(&lock)(e)),
        }
    }
    Err(Error::Output(format!(
        "cannot take the lock {}; delete it if no softpose run writes there",
        lock.display()
    )))
}

/// Creates `dir` for a command's output and locks it (see [`OutputDir`]). An existing folder
/// that holds anything is refused unless `overwrite`, so results are never replaced silently;
/// with `overwrite` its contents are deleted first, so nothing stale stays beside the new
/// files, but only when softpose wrote them (see [`MARKER_FILE`]).
pub fn prepare_output_dir(dir: &Path, overwrite: bool) -> Result<OutputDir> {
    if let Ok(m) = std::fs::metadata(dir)
        && !m.is_dir()
    {
        return Err(Error::Output(format!(
            "output {} exists and is not a folder; choose a folder path",
            dir.display()
        )));
    }
    std::fs::create_dir_all(dir).map_err(write_err(dir))?;
    let lock = take_lock(dir)?;
    let guard = OutputDir {
        path: dir.to_owned(),
        lock,
    };
    let read = |dir: &Path| -> Result<Vec<std::fs::DirEntry>> {
        let entries = std::fs::read_dir(dir).map_err(|source| Error::Read {
            path: dir.to_owned(),
            source,
        })?;
        Ok(entries
            .filter_map(|e| e.ok())
            .filter(|e| {
                let n = e.file_name();
                n != LOCK_FILE && n != MARKER_FILE
            })
            .collect())
    };
    let entries = read(dir)?;
    if !entries.is_empty() {
        if !overwrite {
            return Err(Error::Output(format!(
                "output folder {} is not empty; choose a new folder or overwrite it (the \
                 command line's --force)",
                dir.display()
            )));
        }
        let marked = dir.join(MARKER_FILE).exists();
        if !marked && let Some(e) = entries.iter().find(|e| !written_by_softpose(e)) {
            return Err(Error::Output(format!(
                "overwriting would delete {}, which softpose did not write; move it away or \
                 choose another folder",
                e.path().display()
            )));
        }
        for e in entries {
            let p = e.path();
            let r = if e.file_type().is_ok_and(|t| t.is_dir()) {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
            r.map_err(write_err(&p))?;
        }
    }
    let marker = dir.join(MARKER_FILE);
    std::fs::write(&marker, "written by softpose\n").map_err(write_err(&marker))?;
    Ok(guard)
}

/// Writes one dataset folder (one shard). Each image is written, then its label appended to
/// `labels.jsonl` at once, so an interrupted run keeps every finished scene and
/// [`DatasetWriter::resume`] continues it; the BOP files are rewritten every
/// [`BOP_FLUSH_EVERY`] scenes and at the end.
pub struct DatasetWriter {
    dir: PathBuf,
    camera: Camera,
    labels: Vec<Label>,
    gt: BTreeMap<u64, Vec<BopGt>>,
    cams: BTreeMap<u64, BopCamera>,
    label_file: std::fs::File,
    _out: OutputDir,
}

/// Scenes between rewrites of `scene_gt.json` and `scene_camera.json` while generating.
pub const BOP_FLUSH_EVERY: usize = 100;

/// Writes `bytes` to `path` through a temporary file in the same folder, flushed and synced
/// before it is renamed over `path`: a reader never sees a partial file, and every failure
/// (a full disk, a missing folder) is an error naming the path.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write as _;
    if let Ok(m) = std::fs::metadata(path)
        && !m.is_file()
    {
        return Err(Error::Write {
            path: path.to_owned(),
            source: std::io::Error::other("not a regular file; give a file path to write"),
        });
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".softpose-")
        .tempfile_in(dir)
        .map_err(write_err(path))?;
    tmp.write_all(bytes).map_err(write_err(path))?;
    // Temporary files are created private (0600); results are for everyone to read.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644))
            .map_err(write_err(path))?;
    }
    tmp.as_file().sync_all().map_err(write_err(path))?;
    tmp.persist(path).map_err(|e| Error::Write {
        path: path.to_owned(),
        source: e.error,
    })?;
    Ok(())
}

fn write_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Write {
        path: path.to_owned(),
        source,
    }
}

impl DatasetWriter {
    /// Creates `dir` (which must be absent or empty unless `overwrite`) and writes `dataset.json`.
    pub fn create(dir: &Path, meta: &Meta, camera: &Camera, overwrite: bool) -> Result<Self> {
        let out = prepare_output_dir(dir, overwrite)?;
        let rgb = dir.join("rgb");
        std::fs::create_dir_all(&rgb).map_err(write_err(&rgb))?;
        let text = serde_json::to_string_pretty(meta).expect("metadata serialises");
        write_atomic(&dir.join(META_FILE), text.as_bytes())?;
        let c = &meta.config.camera;
        crate::CameraFile::from_camera(camera, c.near, c.far).save(&dir.join(CAMERA_FILE))?;
        let labels_path = dir.join(LABELS_FILE);
        let label_file = std::fs::File::create(&labels_path).map_err(write_err(&labels_path))?;
        Ok(DatasetWriter {
            dir: dir.to_owned(),
            camera: *camera,
            labels: vec![],
            gt: BTreeMap::new(),
            cams: BTreeMap::new(),
            label_file,
            _out: out,
        })
    }

    /// Continues an interrupted run in `dir`, which must have been started with the same
    /// `meta` (seed, count, shard, configuration). Returns the writer and the indices already
    /// written (labelled and with their image), which the caller passes to
    /// [`DatasetWriter::add_written`]; a label line cut short by the interruption is dropped
    /// and its scene made again.
    pub fn resume(dir: &Path, meta: &Meta, camera: &Camera) -> Result<(Self, Vec<u64>)> {
        if !dir.join(META_FILE).exists() {
            return Err(Error::Dataset(format!(
                "{} holds no {META_FILE}: nothing to resume (start a new run there instead)",
                dir.display()
            )));
        }
        let lock = take_lock(dir)?;
        let out = OutputDir {
            path: dir.to_owned(),
            lock,
        };
        let old = read_meta(dir)?;
        let same = |m: &Meta| {
            let mut v = serde_json::to_value(m).expect("metadata serialises");
            v.as_object_mut().map(|o| o.remove("generator"));
            v
        };
        if same(&old) != same(meta) {
            return Err(Error::Dataset(format!(
                "{} was started with other settings (seed {}, count {}, shard {:?}, or another \
                 configuration); resume with the same settings, or overwrite it to start over",
                dir.display(),
                old.seed,
                old.count,
                old.shard
            )));
        }
        let labels_path = dir.join(LABELS_FILE);
        let text = match std::fs::read_to_string(&labels_path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(source) => {
                return Err(Error::Read {
                    path: labels_path,
                    source,
                });
            }
        };
        // Kept as written (a parsed and printed pose may differ in the last digit).
        let mut kept: BTreeMap<u64, &str> = BTreeMap::new();
        for line in text.lines() {
            if let Ok(l) = serde_json::from_str::<Label>(line)
                && dir.join(&l.image).is_file()
            {
                kept.entry(l.index).or_insert(line);
            }
        }
        let mut body = String::new();
        for line in kept.values() {
            body.push_str(line);
            body.push('\n');
        }
        write_atomic(&labels_path, body.as_bytes())?;
        let label_file = std::fs::OpenOptions::new()
            .append(true)
            .open(&labels_path)
            .map_err(write_err(&labels_path))?;
        Ok((
            DatasetWriter {
                dir: dir.to_owned(),
                camera: *camera,
                labels: vec![],
                gt: BTreeMap::new(),
                cams: BTreeMap::new(),
                label_file,
                _out: out,
            },
            kept.into_keys().collect(),
        ))
    }

    /// Records scene `index` that an interrupted run already wrote (see
    /// [`DatasetWriter::resume`]): its label and BOP entries, made again from the scene itself so
    /// the finished files equal an uninterrupted run's.
    pub fn add_written(&mut self, index: u64, pose: Pose, spawn: Pose) {
        self.labels.push(Label {
            index,
            image: Self::image_name(index),
            pose,
            spawn,
        });
        self.gt.insert(index, vec![BopGt::new(&self.camera, &pose)]);
        self.cams.insert(index, BopCamera::new(&self.camera));
    }

    /// Path of scene `index`'s image relative to the dataset folder: `rgb/NNNNNN.png`.
    pub fn image_name(index: u64) -> String {
        format!("rgb/{index:06}.png")
    }

    /// Writes [`BACKGROUND_FILE`]: `img` should be the empty bin seen by the dataset's camera.
    pub fn write_background(&self, img: &RgbaImage) -> Result<()> {
        img.save_png(&self.dir.join(BACKGROUND_FILE))
    }

    /// Writes the image, then appends its label to `labels.jsonl`.
    pub fn add(&mut self, index: u64, image: &RgbaImage, pose: Pose, spawn: Pose) -> Result<()> {
        use std::io::Write as _;
        let name = Self::image_name(index);
        image.save_png(&self.dir.join(&name))?;
        let label = Label {
            index,
            image: name,
            pose,
            spawn,
        };
        let mut line = serde_json::to_string(&label).expect("label serialises");
        line.push('\n');
        let labels_path = self.dir.join(LABELS_FILE);
        self.label_file
            .write_all(line.as_bytes())
            .and_then(|_| self.label_file.flush())
            .map_err(write_err(&labels_path))?;
        self.labels.push(label);
        self.gt.insert(index, vec![BopGt::new(&self.camera, &pose)]);
        self.cams.insert(index, BopCamera::new(&self.camera));
        if self.labels.len().is_multiple_of(BOP_FLUSH_EVERY) {
            self.write_bop()?;
        }
        Ok(())
    }

    fn write_bop(&self) -> Result<()> {
        // BOP keys are image ids; integer map keys serialise as strings, in numeric order.
        write_atomic(&self.dir.join(SCENE_GT_FILE), bop_json(&self.gt).as_bytes())?;
        write_atomic(
            &self.dir.join(SCENE_CAMERA_FILE),
            bop_json(&self.cams).as_bytes(),
        )
    }

    /// Rewrites `labels.jsonl` in index order and writes `scene_gt.json` and
    /// `scene_camera.json`.
    pub fn finish(mut self) -> Result<PathBuf> {
        self.labels.sort_by_key(|l| l.index);
        let mut lines = String::new();
        for l in &self.labels {
            lines.push_str(&serde_json::to_string(l).expect("label serialises"));
            lines.push('\n');
        }
        write_atomic(&self.dir.join(LABELS_FILE), lines.as_bytes())?;
        self.write_bop()?;
        Ok(self.dir.clone())
    }
}

/// BOP's file style: one image id per line, its value compact.
fn bop_json<T: Serialize>(m: &BTreeMap<u64, T>) -> String {
    let body: Vec<String> = m
        .iter()
        .map(|(k, v)| {
            format!(
                "  \"{k}\": {}",
                serde_json::to_string(v).expect("serialises")
            )
        })
        .collect();
    format!("{{\n{}\n}}\n", body.join(",\n"))
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Read {
        path: path.to_owned(),
        source,
    })?;
    serde_json::from_str(&text)
        .map_err(|e| Error::Dataset(format!("{}: malformed JSON ({e})", path.display())))
}

/// Reads `labels.jsonl` of a dataset folder.
pub fn read_labels(dir: &Path) -> Result<Vec<Label>> {
    let path = dir.join(LABELS_FILE);
    let text = std::fs::read_to_string(&path).map_err(|source| Error::Read {
        path: path.clone(),
        source,
    })?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| {
                let several = serde_json::from_str::<serde_json::Value>(l)
                    .is_ok_and(|v| v.get("objects").is_some());
                Error::Dataset(if several {
                    format!(
                        "{} holds scenes of several objects (`generate --objects`); this \
                         command reads single-object datasets (`generate` without --objects)",
                        dir.display()
                    )
                } else {
                    format!("{} line {}: malformed label ({e})", path.display(), i + 1)
                })
            })
        })
        .collect()
}

/// Reads `dataset.json` of a dataset folder; refuses another [`FORMAT`] or [`VERSION`].
pub fn read_meta(dir: &Path) -> Result<Meta> {
    let m: Meta = read_json(&dir.join(META_FILE))?;
    if m.format != FORMAT || m.version != VERSION {
        return Err(Error::Dataset(format!(
            "{}: format {:?} version {} is not {FORMAT:?} version {VERSION}",
            dir.display(),
            m.format,
            m.version
        )));
    }
    Ok(m)
}

/// Reads `scene_gt.json` of a dataset folder: image id to its BOP ground-truth entries.
pub fn read_scene_gt(dir: &Path) -> Result<BTreeMap<u64, Vec<BopGt>>> {
    read_json(&dir.join(SCENE_GT_FILE))
}

/// Reads `scene_camera.json` of a dataset folder: image id to its BOP camera.
pub fn read_scene_camera(dir: &Path) -> Result<BTreeMap<u64, BopCamera>> {
    read_json(&dir.join(SCENE_CAMERA_FILE))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bop_result_lines_have_seven_fields_and_round_trip_the_pose() {
        let camera = crate::SceneConfig::default().camera().unwrap();
        let pose = Pose::lying(0.01, -0.02, 0.034, 0.7).unwrap();
        let r = BopResult {
            scene_id: 0,
            im_id: 3,
            obj_id: OBJ_ID,
            score: 0.5,
            gt: BopGt::new(&camera, &pose),
            time: 1.25,
        };
        let line = r.csv_line();
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), BOP_RESULTS_HEADER.split(',').count(), "{line}");
        assert_eq!((f[0], f[1], f[2], f[6]), ("0", "3", "1", "1.250"));
        let rot: Vec<f64> = f[4].split(' ').map(|x| x.parse().unwrap()).collect();
        let t: Vec<f64> = f[5].split(' ').map(|x| x.parse().unwrap()).collect();
        let back = BopGt {
            cam_R_m2c: rot.try_into().unwrap(),
            cam_t_m2c: t.try_into().unwrap(),
            obj_id: 1,
        }
        .world_pose(&camera)
        .unwrap();
        assert!((back.translation() - pose.translation()).norm() < 1e-5);
        assert!(back.rotation().angle_to(&pose.rotation()) < 1e-5);
    }

    #[test]
    fn shards_partition_the_indices() {
        for total in [0u64, 1, 7, 10, 101] {
            for n in 1..6 {
                let mut all = vec![];
                for i in 0..n {
                    all.extend(Shard { index: i, count: n }.range(total));
                }
                assert_eq!(all, (0..total).collect::<Vec<_>>());
            }
        }
        assert!(Shard::parse("3/3").is_err());
        assert!(Shard::parse("x").is_err());
        assert_eq!(Shard::parse("1/4").unwrap(), Shard { index: 1, count: 4 });
    }

    #[test]
    fn bop_json_round_trip_recovers_the_world_pose() {
        let cfg = SceneConfig::default();
        let cam = cfg.camera().unwrap();
        let p = Pose::lying(0.03, -0.1, 0.0489, 2.2).unwrap();
        let gt = BopGt::new(&cam, &p);
        let text = serde_json::to_string(&gt).unwrap();
        let back: BopGt = serde_json::from_str(&text).unwrap();
        let q = back.world_pose(&cam).unwrap();
        assert!((p.translation() - q.translation()).norm() < 1e-9);
        assert!(p.rotation().angle_to(&q.rotation()) < 1e-9);
        // Camera 0.65 m above, can centre 0.0489 m up: 601 mm in front of the camera.
        assert!((gt.cam_t_m2c[2] - 601.1).abs() < 1e-6);
        let c = BopCamera::new(&cam);
        assert!((c.cam_K[0] - 289.7).abs() < 0.05);
    }
}

#[cfg(test)]
mod atomic_tests {
    use super::*;

    #[test]
    fn atomic_writes_replace_whole_files_readably_and_refuse_special_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.png");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o644);
        }
        // A folder (or a device such as /dev/full) is not replaced; nothing is left behind.
        let e = write_atomic(dir.path(), b"x").unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        let e = write_atomic(&dir.path().join("missing/b.png"), b"x").unwrap_err();
        assert!(e.to_string().contains("missing"), "{e}");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "only a.png remains");
    }
}
