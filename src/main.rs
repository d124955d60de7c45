//! The `evox` binary: parses the flags and hands them to the command layer. Exit codes: 0 ok,
//! 1 runtime failure, 2 bad flags or config.

use clap::Parser;

/// The process's one allocator: jemalloc, which hands idle pages back (see `evox::memory`).
#[cfg(feature = "jemalloc")]
#[global_allocator]
static ALLOCATOR: evox::memory::Jemalloc = evox::memory::Jemalloc;

fn main() -> std::process::ExitCode {
    let cli = evox::cli::Cli::parse();
    // ros2-client warns at every context when ROS_DISTRO is unset: evox is a build for one
    // distribution, so it answers for itself (a ROS_DISTRO that is set is kept, and checked).
    if std::env::var_os("ROS_DISTRO").is_none() {
        // SAFETY: no other thread exists yet.
        unsafe { std::env::set_var("ROS_DISTRO", ros2_client::distributions::COMPILED_ROS_DISTRO.as_str()) };
    }
    evox::commands::init_logging(&cli.log);
    evox::commands::log_progress_every(cli.progress_every);
    evox::commands::dispatch(cli.command)
}
