//! The `esvo` command-line program (docs/CLI.md).
//!
//! Exit status: 0 on success, 1 on any error (one line on standard error), 141 (128 +
//! SIGPIPE) when the reader of standard output went away, 130 / 143 after SIGINT / SIGTERM
//! (with every temporary output file removed).

#[macro_use]
mod cli;

use clap::{CommandFactory, FromArgMatches};
use std::process::ExitCode;

/// Exit status after a broken pipe on standard output, as a shell reports SIGPIPE.
const EXIT_BROKEN_PIPE: u8 = 141;

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).init();
    if let Err(e) = remove_temps_on_signals() {
        log::warn!("cannot install the SIGINT/SIGTERM handler: {e}");
    }
    let matches = cli::Cli::command().get_matches();
    let mut args = match cli::Cli::from_arg_matches(&matches) {
        Ok(args) => args,
        Err(e) => e.exit(),
    };
    args.global.device_from_env =
        matches.value_source("device") == Some(clap::parser::ValueSource::EnvVariable);
    match cli::run(args).and_then(|()| Ok(cli::flush_stdout()?)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            if err.chain().any(|c| c.downcast_ref::<cli::StdoutError>().is_some_and(|e| e.is_broken_pipe())) {
                return ExitCode::from(EXIT_BROKEN_PIPE);
            }
            // One line: the chain of causes joined, never a backtrace.
            errln!("esvo: {}", cli::one_line(&err));
            ExitCode::FAILURE
        }
    }
}

/// On SIGINT or SIGTERM: remove the temporary output files and exit with 128 + the signal.
/// The handler runs on its own thread, so it may lock and delete files.
fn remove_temps_on_signals() -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
    std::thread::Builder::new().name("esvo signals".into()).spawn(move || {
        if let Some(signal) = signals.forever().next() {
            esvo::output::remove_temps_and_close();
            // `_exit`: no destructors or exit handlers racing the threads still running.
            signal_hook::low_level::exit(128 + signal);
        }
    })?;
    Ok(())
}
