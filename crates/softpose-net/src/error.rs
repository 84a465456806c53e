use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Core(#[from] softpose_core::Error),

    #[error("checkpoint {path}: {msg}")]
    Checkpoint { path: PathBuf, msg: String },

    #[error("dataset {path}: {msg}")]
    Data { path: PathBuf, msg: String },

    #[error("network input: {0}")]
    Input(String),

    #[error("training: {0}")]
    Training(String),
}

pub type Result<T> = std::result::Result<T, Error>;
