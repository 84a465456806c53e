//! The `softpose` binary: parses the command line, runs it with [`softpose_cli::run`] and exits
//! with status 1, printing the error chain, when it fails.

use std::process::ExitCode;

/// Mesa's Vulkan loader prints an error on every device creation when `XDG_RUNTIME_DIR` is
/// unset (headless machines, containers). Nothing here uses the directory; give it a private one.
fn quiet_mesa_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("softpose-runtime-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() {
        return;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700));
    }
    // SAFETY: called first thing in main, before any other thread exists.
    unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
}

fn main() -> ExitCode {
    quiet_mesa_runtime_dir();
    let cli = softpose_cli::Cli::parse_args();
    let code = match softpose_cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    };
    if let Some(dir) = std::env::var_os("XDG_RUNTIME_DIR")
        && std::path::Path::new(&dir).file_name().is_some_and(|n| {
            n.to_string_lossy() == format!("softpose-runtime-{}", std::process::id())
        })
    {
        let _ = std::fs::remove_dir_all(dir);
    }
    code
}
