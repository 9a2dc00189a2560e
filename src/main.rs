//! The mocapd binary: parses the command line and runs it; an error prints as one line, its whole
//! context chain joined with `: ` (the outermost context names the file or device).

#![forbid(unsafe_code)]

use clap::{CommandFactory, FromArgMatches};

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("MOCAPD_LOG")
                // RustDDS (--ros2) warns about every datagram over 1500 bytes: only its errors by default.
                .unwrap_or_else(|_| "warn,rustdds=error".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let matches = mocapd::cli::Cli::command().get_matches();
    let cli = mocapd::cli::Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let given = mocapd::cli::Given::from_matches(&matches);
    match mocapd::cli::main_with(cli, &given) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{}", mocapd::cli::error_line(&e));
            std::process::ExitCode::from(1)
        }
    }
}
