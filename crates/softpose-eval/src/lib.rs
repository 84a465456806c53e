//! Evaluation: one trial (scene, network start, refinement), the write-up's 50-trial experiment,
//! the equal-budget sampler comparison, and their tables, records and plots.

pub mod appearance;
pub mod candidates;
pub mod compare;
pub mod detection;
pub mod experiment;
pub mod plot;
pub mod refine;
pub mod start;
pub mod stats;
pub mod target;
pub mod workbench;

pub use refine::{RefineSettings, Refined, SamplerKind};
pub use target::{Coordinates, Likelihood, PoseTarget, TargetStats};
pub use workbench::{InitMode, Workbench};

pub type Result<T> = std::result::Result<T, Error>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Core(#[from] softpose_core::Error),
    #[error(transparent)]
    Net(#[from] softpose_net::Error),
    #[error(transparent)]
    Sampler(#[from] softpose_sampler::Error),
    #[error("{0}")]
    Other(String),
}
