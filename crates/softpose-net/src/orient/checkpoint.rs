//! The orientation network's checkpoint: `NAME.bpk` (parameters, burnpack) beside `NAME.json`
//! (crop size and normalisation, the camera of its rays, how it was trained). In a folder it
//! is `orientnet.json`, next to the pose network's `posenet.json`.

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use softpose_core::dataset::CameraRecord;

use super::crop::CropSpec;
use super::model::OrientNet;
use crate::Result;
use crate::checkpoint::{
    Precision, checkpoint_error, load_params, pair_paths, read_meta, save_pair,
};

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
    pair_paths(path, STEM)
}

impl OrientCheckpoint {
    /// Writes `NAME.json` and `NAME.bpk`; returns the json path.
    pub fn save(&self, path: &Path) -> Result<PathBuf> {
        save_pair(
            &self.model,
            &self.meta,
            self.meta.precision,
            orient_paths(path),
        )
    }

    /// Loads and checks an orientation checkpoint.
    pub fn load(path: &Path, device: &Device) -> Result<OrientCheckpoint> {
        let (json, bpk) = orient_paths(path);
        let err = |p: &Path, msg: String| checkpoint_error(p, msg);
        let meta: OrientMeta = read_meta(&json, "train-orient", "an orientation network")?;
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
        let model = load_params(
            || OrientNet::new(c.size as usize, device),
            OrientNet::parameter_count,
            meta.parameters,
            (&json, &bpk),
        )?;
        Ok(OrientCheckpoint { meta, model })
    }
}
