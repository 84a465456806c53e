//! Evaluation: one trial (scene, network start, refinement), the write-up's 50-trial experiment,
//! the equal-budget sampler comparison, and their tables, records and plots.

pub mod appearance;
pub mod candidates;
pub mod clutter;
pub mod compare;
pub mod detection;
pub mod experiment;
pub mod plot;
pub mod refine;
pub mod rest;
pub mod scene_target;
pub mod silhouette;
pub mod start;
pub mod stats;
pub mod target;
pub mod workbench;

pub use refine::{RefineSettings, Refined, SamplerKind};
pub use scene_target::SceneTarget;
pub use target::{Coordinates, Likelihood, PoseTarget, TargetStats};
pub use workbench::{InitMode, Workbench};

/// Results of this crate, with its [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Why an evaluation step failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// From the core crate, or physics and rendering, which share its error: configuration, poses,
    /// images, files, the GPU.
    #[error(transparent)]
    Core(#[from] softpose_core::Error),
    /// From the network crate: its checkpoint or its input.
    #[error(transparent)]
    Net(#[from] softpose_net::Error),
    /// From the sampler crate: a run that cannot start (a gradient kernel on a density without a
    /// gradient, counts or dimensions that do not match).
    #[error(transparent)]
    Sampler(#[from] softpose_sampler::Error),
    /// Settings out of range (refinement, comparison budget, camera).
    #[error("{0}")]
    Settings(String),
    /// Images or renders of different sizes given together.
    #[error("{0}")]
    SizeMismatch(String),
    /// The observation shows nothing the search can start from.
    #[error("{0}")]
    NoObject(String),
    /// No start (or no state) stays in the bin.
    #[error("{0}")]
    NoStart(String),
    /// The renderer failed during a run.
    #[error("{0}")]
    Render(String),
    /// A figure could not be drawn or written.
    #[error("{0}")]
    Plot(String),
    /// A call the library cannot serve in its state (no renderer, an unknown name).
    #[error("{0}")]
    Usage(String),
}
