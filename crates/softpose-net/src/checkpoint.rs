//! A checkpoint is two files side by side: `NAME.bpk`, the parameters in burn's burnpack record
//! format (optionally stored in half precision), and `NAME.json`, what the network expects
//! (input size and normalisation, position standardisation, the camera size it was trained
//! at) and how it was made.

use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleMapper, Param};
use burn::store::ModuleRecord;
use burn::tensor::{DType, Device, Tensor};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::input::InputSpec;
use crate::model::PoseNet;
use crate::{Error, Result};

/// The `format` field of every checkpoint's `.json`; loading refuses any other.
pub const FORMAT: &str = "softpose-posenet";
/// The checkpoint version this build writes and reads.
pub const VERSION: u32 = 1;
/// The network this build constructs, recorded in every checkpoint and checked on load.
pub const ARCHITECTURE: &str =
    "pointwise-conv4to3+resnet18(1000)+mlp256+heads(3,4)+axis(3)+turn(24)";
/// The network without orientation heads, as checkpoints from before them record it; loaded
/// as such (its estimates then carry no axis or turn).
pub const ARCHITECTURE_POSE_ONLY: &str = "pointwise-conv4to3+resnet18(1000)+mlp256+heads(3,4)";

/// How `NAME.bpk` stores the parameters (`"f32"` or `"f16"` in the `.json`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Single precision, as trained.
    F32,
    /// Half precision: half the file size (training's default); loaded back as f32.
    F16,
}

/// The `.json` half of a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`VERSION`] for checkpoints this build can load.
    pub version: u32,
    /// [`ARCHITECTURE`] for checkpoints this build can load.
    pub architecture: String,
    /// Number of scalar parameters; loading checks it against the network's.
    pub parameters: usize,
    /// How `NAME.bpk` stores the parameters.
    pub precision: Precision,
    /// The network's input size and per-channel normalisation.
    pub input: InputSpec,
    /// Camera image size the network was trained on (the input is this box-filtered down).
    pub source_width: u32,
    /// Height of those camera images (pixels).
    pub source_height: u32,
    /// The camera of the training images (intrinsics and pose), when the data recorded it: the
    /// network's positions are only meaningful for this camera.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<softpose_core::dataset::CameraRecord>,
    /// Mean of the training labels' positions (metres): the position head's offset.
    pub position_mean: [f32; 3],
    /// Their standard deviation per axis (metres, at least 1 mm): the position head's scale.
    pub position_std: [f32; 3],
    /// How it was trained (free-form record: data, seed, epochs, alpha, best epoch, errors).
    pub training: serde_json::Value,
}

/// A network with everything needed to run it.
#[derive(Debug)]
pub struct Checkpoint {
    /// The `.json` half: what the network expects and how it was trained.
    pub meta: CheckpointMeta,
    /// The network with its parameters loaded.
    pub model: PoseNet,
}

/// Paths of the two files for `path` given as `NAME`, `NAME.json` or `NAME.bpk`, or a folder
/// holding `posenet.json`.
pub fn checkpoint_paths(path: &Path) -> (PathBuf, PathBuf) {
    pair_paths(path, "posenet")
}

/// `NAME.json` and `NAME.bpk` for `path` given as `NAME`, `NAME.json` or `NAME.bpk`, or a
/// folder holding `STEM.json`.
pub(crate) fn pair_paths(path: &Path, stem: &str) -> (PathBuf, PathBuf) {
    let base = if path.is_dir() {
        path.join(stem)
    } else if matches!(
        path.extension().and_then(|e| e.to_str()),
        Some("json" | "bpk")
    ) {
        path.with_extension("")
    } else {
        path.to_path_buf()
    };
    (base.with_extension("json"), base.with_extension("bpk"))
}

/// A checkpoint error about `path`.
pub(crate) fn checkpoint_error(path: &Path, msg: impl Into<String>) -> Error {
    Error::Checkpoint {
        path: path.to_path_buf(),
        msg: msg.into(),
    }
}

struct CastFloats(DType);

impl ModuleMapper for CastFloats {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let dtype = self.0;
        param.map(|t| t.cast(dtype))
    }
}

/// Writes `model`'s parameters to `bpk` at `precision`.
fn write_record<M: Module>(
    model: M,
    precision: Precision,
    bpk: &Path,
) -> std::result::Result<(), String> {
    let model = match precision {
        Precision::F32 => model,
        Precision::F16 => model.map(&mut CastFloats(DType::F16)),
    };
    model.into_record().save(bpk).map_err(|e| e.to_string())
}

/// Writes `model` to `bpk` (at `precision`) and `meta` to `json`, creating the folder; returns
/// the json path.
pub(crate) fn save_pair<M: Module, T: Serialize>(
    model: &M,
    meta: &T,
    precision: Precision,
    (json, bpk): (PathBuf, PathBuf),
) -> Result<PathBuf> {
    if let Some(dir) = json.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| checkpoint_error(dir, format!("cannot create folder: {e}")))?;
    }
    write_record(model.valid(), precision, &bpk).map_err(|e| checkpoint_error(&bpk, e))?;
    let text = serde_json::to_string_pretty(meta).expect("meta serialises");
    std::fs::write(&json, text + "\n")
        .map_err(|e| checkpoint_error(&json, format!("cannot write: {e}")))?;
    Ok(json)
}

/// Reads and parses `json`, the description half of a pair written by `softpose WRITER`;
/// `what` names the kind of file in the error.
pub(crate) fn read_meta<T: DeserializeOwned>(json: &Path, writer: &str, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(json).map_err(|e| {
        checkpoint_error(
            json,
            format!("cannot read ({e}); {what} is NAME.json + NAME.bpk as written by `softpose {writer}`"),
        )
    })?;
    serde_json::from_str(&text)
        .map_err(|e| checkpoint_error(json, format!("not {what} description ({e})")))
}

/// Loads `bpk` into the network `build` constructs and checks its parameter count against
/// `parameters`, which `json` states.
pub(crate) fn load_params<M: Module>(
    build: impl FnOnce() -> M,
    count: impl FnOnce(&M) -> usize,
    parameters: usize,
    (json, bpk): (&Path, &Path),
) -> Result<M> {
    let record = ModuleRecord::load(bpk).map_err(|e| {
        checkpoint_error(
            bpk,
            format!(
                "{e} (is it a burnpack file written with {json:?}?)",
                json = json.file_name().unwrap_or_default()
            ),
        )
    })?;
    let model = {
        let _guard = crate::model::init_lock();
        build()
            .try_load_record(record.cast_to_module_dtype())
            .map_err(|e| checkpoint_error(bpk, format!("does not fit the network: {e}")))?
    };
    let count = count(&model);
    if count != parameters {
        return Err(checkpoint_error(
            json,
            format!("says {parameters} parameters, the network has {count}"),
        ));
    }
    Ok(model)
}

impl Checkpoint {
    /// Writes `NAME.json` and `NAME.bpk`; returns the json path.
    pub fn save(&self, path: &Path) -> Result<PathBuf> {
        save_pair(
            &self.model,
            &self.meta,
            self.meta.precision,
            checkpoint_paths(path),
        )
    }

    /// Loads and checks a checkpoint; every mismatch is an error naming the file and the fix.
    pub fn load(path: &Path, device: &Device) -> Result<Checkpoint> {
        let (json, bpk) = checkpoint_paths(path);
        let err = |p: &Path, msg: String| checkpoint_error(p, msg);
        let meta: CheckpointMeta = read_meta(&json, "train", "a softpose network")?;
        if meta.format != FORMAT {
            return Err(err(
                &json,
                format!("format is {:?}, expected {FORMAT:?}", meta.format),
            ));
        }
        if meta.version != VERSION {
            return Err(err(
                &json,
                format!(
                    "version {} but this softpose reads version {VERSION}; retrain with `softpose train` or use the softpose that wrote it",
                    meta.version
                ),
            ));
        }
        let orientation_heads = match meta.architecture.as_str() {
            ARCHITECTURE => true,
            ARCHITECTURE_POSE_ONLY => false,
            other => {
                return Err(err(
                    &json,
                    format!(
                        "architecture {other:?}, this softpose builds {ARCHITECTURE:?} (and \
                         reads {ARCHITECTURE_POSE_ONLY:?})"
                    ),
                ));
            }
        };
        let input = &meta.input;
        if input.width == 0 || input.height == 0 || input.width > 1024 || input.height > 1024 {
            return Err(err(
                &json,
                format!(
                    "input size {}x{} is outside 1..=1024",
                    input.width, input.height
                ),
            ));
        }
        if input
            .std
            .iter()
            .chain(&meta.position_std)
            .any(|s| !(s.is_finite() && *s > 0.0))
            || input
                .mean
                .iter()
                .chain(&meta.position_mean)
                .any(|m| !m.is_finite())
        {
            return Err(err(
                &json,
                "normalisation statistics must be finite, standard deviations positive".into(),
            ));
        }
        let model = load_params(
            || PoseNet::new(device, orientation_heads),
            PoseNet::parameter_count,
            meta.parameters,
            (&json, &bpk),
        )?;
        Ok(Checkpoint { meta, model })
    }
}
