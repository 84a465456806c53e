use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = softpose_cli::Cli::parse();
    match softpose_cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
