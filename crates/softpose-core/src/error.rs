//! The error type of every softpose crate, and its `Result` alias.

use std::path::PathBuf;

/// Errors a user can act on: each message names the problem and, where there is one, the fix.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A pose that is not 7 finite numbers with a unit quaternion, or one out of place (a physics
    /// start outside the bin).
    #[error("invalid pose: {0}")]
    InvalidPose(String),

    /// A configuration, camera file or argument value that is malformed or out of range.
    #[error("invalid configuration: {0}")]
    Config(String),

    /// A file or folder that could not be read.
    #[error("could not read {path}: {source}")]
    Read {
        /// The path that could not be read.
        path: PathBuf,
        /// Why it could not be read.
        #[source]
        source: std::io::Error,
    },

    /// A file or folder that could not be created or written.
    #[error("could not write {path}: {source} (check that the folder exists and is writable)")]
    Write {
        /// The path that could not be written.
        path: PathBuf,
        /// Why it could not be written.
        #[source]
        source: std::io::Error,
    },

    /// An image file that could not be decoded.
    #[error("image {path}: {msg}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },

    /// An image whose size differs from the one required (in pixels).
    #[error("image size mismatch: expected {expected_w}x{expected_h}, got {got_w}x{got_h}")]
    ImageSize {
        /// Required width.
        expected_w: u32,
        /// Required height.
        expected_h: u32,
        /// Actual width.
        got_w: u32,
        /// Actual height.
        got_h: u32,
    },

    /// A mesh file that could not be loaded.
    #[error("mesh {path}: {msg}")]
    Mesh {
        /// The mesh file.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },

    /// The physics simulation failed (it diverged).
    #[error("physics: {0}")]
    Physics(String),

    /// A settled pose whose centre left the bin.
    #[error("the settled pose left the bin: {0}")]
    OutOfBin(String),

    /// No usable GPU adapter or device, or a GPU operation (shader, buffer readback) failed.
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

/// `std::result::Result` with softpose's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
