//! The `esvo` command-line program (docs/ARCHITECTURE.md, "Command line").

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            // One line: the chain of causes joined, never a backtrace.
            eprintln!("esvo: {}", cli::one_line(&err));
            std::process::ExitCode::FAILURE
        }
    }
}
