//! The `evox` binary: parses the flags and hands them to the command layer. Exit codes: 0 ok,
//! 1 runtime failure, 2 bad flags or config.

use clap::Parser;

/// The process's one allocator: jemalloc, which hands idle pages back (see `evox::memory`).
#[cfg(feature = "jemalloc")]
#[global_allocator]
static ALLOCATOR: evox::memory::Jemalloc = evox::memory::Jemalloc;

fn main() -> std::process::ExitCode {
    let cli = evox::cli::Cli::parse();
    evox::commands::init_logging(&cli.log);
    evox::commands::log_progress_every(cli.progress_every);
    evox::commands::dispatch(cli.command)
}
