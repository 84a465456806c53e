pub mod demo;
pub mod generate;
pub mod refine;
pub mod render;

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
    if out.exists() && std::fs::read_dir(out)?.next().is_some() && !force {
        anyhow::bail!(
            "output folder {} is not empty; choose a new folder or pass --force to overwrite it",
            out.display()
        );
    }
    std::fs::create_dir_all(out)
        .map_err(|e| anyhow::anyhow!("cannot create output folder {}: {e}", out.display()))
}
