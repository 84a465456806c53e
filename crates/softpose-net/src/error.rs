//! The network crate's error type.

use std::path::PathBuf;

/// What can go wrong reading data, running or training a network, or handling a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An image, pose or file error from `softpose-core`.
    #[error(transparent)]
    Core(#[from] softpose_core::Error),

    /// A checkpoint that cannot be written or read, or that does not fit this build.
    #[error("checkpoint {path}: {msg}")]
    Checkpoint {
        /// The file (or folder) concerned.
        path: PathBuf,
        /// What is wrong and, where known, the fix.
        msg: String,
    },

    /// A dataset folder, or one of its images, that cannot be used.
    #[error("dataset {path}: {msg}")]
    Data {
        /// The folder or image concerned.
        path: PathBuf,
        /// What is wrong and, where known, the fix.
        msg: String,
    },

    /// An image the network cannot take (size), or a non-finite network output.
    #[error("network input: {0}")]
    Input(String),

    /// Invalid training settings, an unwritable output folder or log, or a diverged loss.
    #[error("training: {0}")]
    Training(String),
}

/// `Result` with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
