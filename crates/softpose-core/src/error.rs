use std::path::PathBuf;

/// Errors a user can act on: each message names the problem and, where there is one, the fix.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("invalid pose: {0}")]
    InvalidPose(String),

    #[error("invalid configuration: {0}")]
    Config(String),

    #[error("could not read {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("could not write {path}: {source} (check that the folder exists and is writable)")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    #[error("image {path}: {msg}")]
    Image { path: PathBuf, msg: String },

    #[error("image size mismatch: expected {expected_w}x{expected_h}, got {got_w}x{got_h}")]
    ImageSize {
        expected_w: u32,
        expected_h: u32,
        got_w: u32,
        got_h: u32,
    },

    #[error("mesh {path}: {msg}")]
    Mesh { path: PathBuf, msg: String },

    #[error("physics: {0}")]
    Physics(String),

    #[error("the settled pose left the bin: {0}")]
    OutOfBin(String),

    #[error("GPU: {0}")]
    Gpu(String),

    /// An output folder that cannot be written to as asked (not empty, locked, not a folder).
    #[error("{0}")]
    Output(String),
    /// A dataset folder that is malformed or was written with other settings.
    #[error("{0}")]
    Dataset(String),
    /// PNG or JPEG encoding failed.
    #[error("{0}")]
    Encode(String),
    /// Pixels that do not fit the stated size.
    #[error("{0}")]
    ImageBuffer(String),
    /// A mesh a renderer cannot draw (degenerate, empty).
    #[error("{0}")]
    InvalidMesh(String),
    /// A path that is not a regular file, or one too large to read.
    #[error("{0}")]
    Unreadable(String),
    /// A call the library cannot serve in its state (an unset observation).
    #[error("{0}")]
    Usage(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
