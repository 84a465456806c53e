//! The orientation network's checkpoint: `NAME.bpk` (parameters, burnpack) beside `NAME.json`
//! (crop size and normalisation, the camera of its rays, how it was trained). In a folder it
//! is `orientnet.json`, next to the pose network's `posenet.json`.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use softpose_core::dataset::CameraRecord;

use super::crop::CropSpec;
use super::model::OrientNet;
use crate::checkpoint::{Precision, write_record};
use crate::{Error, Result};

/// The `format` field of every orientation checkpoint's `.json`.
pub const FORMAT: &str = "softpose-orientnet";
/// The version this build writes and reads.
pub const VERSION: u32 = 1;
/// The network this build constructs, checked on load.
pub const ARCHITECTURE: &str =
    "crop5+conv3(24)+res(32,48,64,96)/2+conv1(32)+mlp128+axis(3)+turn(24)";
/// File stem of the orientation checkpoint in a checkpoint folder.
pub const STEM: &str = "orientnet";

/// The `.json` half of an orientation checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrientMeta {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// [`ARCHITECTURE`].
    pub architecture: String,
    /// Number of scalar parameters; loading checks it.
    pub parameters: usize,
    /// How `NAME.bpk` stores the parameters.
    pub precision: Precision,
    /// The crop's size and colour normalisation.
    pub crop: CropSpec,
    /// The camera of the training images: the rays of the crop's ray channels, and where a
    /// position projects.
    pub camera: CameraRecord,
    /// How it was trained (free-form).
    pub training: serde_json::Value,
}

/// An orientation network with its description.
#[derive(Debug)]
pub struct OrientCheckpoint {
    /// The `.json` half.
    pub meta: OrientMeta,
    /// The network with its parameters.
    pub model: OrientNet,
}

/// Paths of the two files for `path` given as `NAME`, `NAME.json`, `NAME.bpk` or a folder
/// holding `orientnet.json`.
pub fn orient_paths(path: &Path) -> (PathBuf, PathBuf) {
    let base = if path.is_dir() {
        path.join(STEM)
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

impl OrientCheckpoint {
    /// Writes `NAME.json` and `NAME.bpk`; returns the json path.
    pub fn save(&self, path: &Path) -> Result<PathBuf> {
        let (json, bpk) = orient_paths(path);
        let err = |p: &Path, msg: String| Error::Checkpoint {
            path: p.to_path_buf(),
            msg,
        };
        if let Some(dir) = json.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| err(dir, format!("cannot create folder: {e}")))?;
        }
        write_record(self.model.valid(), self.meta.precision, &bpk).map_err(|e| err(&bpk, e))?;
        let text = serde_json::to_string_pretty(&self.meta).expect("meta serialises");
        std::fs::write(&json, text + "\n").map_err(|e| err(&json, format!("cannot write: {e}")))?;
        Ok(json)
    }

    /// Loads and checks an orientation checkpoint.
    pub fn load(path: &Path, device: &Device) -> Result<OrientCheckpoint> {
        let (json, bpk) = orient_paths(path);
        let err = |p: &Path, msg: String| Error::Checkpoint {
            path: p.to_path_buf(),
            msg,
        };
        let text = std::fs::read_to_string(&json).map_err(|e| {
            err(
                &json,
                format!(
                    "cannot read ({e}); an orientation checkpoint is NAME.json + NAME.bpk as \
                     written by `softpose train-orient`"
                ),
            )
        })?;
        let meta: OrientMeta = serde_json::from_str(&text)
            .map_err(|e| err(&json, format!("not a softpose orientation network ({e})")))?;
        if meta.format != FORMAT || meta.version != VERSION || meta.architecture != ARCHITECTURE {
            return Err(err(
                &json,
                format!(
                    "is {:?} version {} ({:?}); this softpose reads {FORMAT:?} version {VERSION} \
                     ({ARCHITECTURE:?}): retrain it with `softpose train-orient`",
                    meta.format, meta.version, meta.architecture
                ),
            ));
        }
        let c = &meta.crop;
        if c.size == 0 || c.size > 512 || !c.size.is_multiple_of(16) {
            return Err(err(
                &json,
                format!("crop size {} must be a multiple of 16 in 16..=512", c.size),
            ));
        }
        if c.std.iter().any(|s| !(s.is_finite() && *s > 0.0))
            || c.mean.iter().any(|m| !m.is_finite())
        {
            return Err(err(
                &json,
                "crop statistics must be finite, standard deviations positive".into(),
            ));
        }
        let record = ModuleRecord::load(&bpk)
            .map_err(|e| err(&bpk, format!("{e} (is it the burnpack file of {json:?}?)")))?;
        let model = {
            let _guard = crate::model::init_lock();
            OrientNet::new(c.size as usize, device)
                .try_load_record(record.cast_to_module_dtype())
                .map_err(|e| err(&bpk, format!("does not fit the network: {e}")))?
        };
        let count = model.parameter_count();
        if count != meta.parameters {
            return Err(err(
                &json,
                format!(
                    "says {} parameters, the network has {count}",
                    meta.parameters
                ),
            ));
        }
        Ok(OrientCheckpoint { meta, model })
    }
}
