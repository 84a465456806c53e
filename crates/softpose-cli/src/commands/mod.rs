pub mod compare;
pub mod demo;
pub mod estimate;
pub mod experiment;
pub mod generate;
pub mod refine;
pub mod render;
pub mod train;

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} {per_sec} eta {eta} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_owned());
    bar
}

/// Creates `out` unless it holds files and `force` is not set.
pub fn prepare_output(out: &std::path::Path, force: bool) -> anyhow::Result<()> {
    Ok(softpose_core::dataset::prepare_output_dir(out, force)?)
}
