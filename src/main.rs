//! The `evox` binary: parses the flags and hands them to the command layer. Exit codes: 0 ok,
//! 1 runtime failure, 2 bad flags or config.

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = evox::cli::Cli::parse();
    evox::commands::init_logging(&cli.log);
    evox::commands::dispatch(cli.command)
}
