//! The `strahl` command line: a thin layer over the library (the commands live in `cli/`).

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp(None)
        .format_target(false)
        .init();
    match cli::run(cli::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line, whatever went wrong: the library's errors carry their context.
            eprintln!("strahl: error: {e}");
            ExitCode::FAILURE
        }
    }
}
