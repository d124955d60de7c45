//! The `evox` subcommands, as library functions over the stages (the binary only parses flags).

mod bench;
mod convert;
mod eval;
mod frames;
mod info;
mod recover;
mod listen;
mod run;
mod render;
mod replay;
mod simulate;
mod soak;
mod train;

pub use bench::bench;
pub use convert::convert;
pub use eval::eval;
pub use frames::frames;
pub use crate::recording::McapInfo;
pub use info::info;
pub use recover::recover;
pub use listen::listen;
pub use run::run;
pub use render::render;
pub use replay::replay;
pub use simulate::simulate;
pub use train::train;

use crate::cli::Command;
use std::process::ExitCode;

/// A command's failure: bad usage (exit 2) or a runtime failure (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum CommandError {
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    #[error(transparent)]
    Source(#[from] crate::connect::SourceError),
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
    #[error(transparent)]
    Sink(#[from] crate::publish::SinkError),
    #[error(transparent)]
    Listen(#[from] crate::listen::ListenError),
    #[error(transparent)]
    Bench(#[from] crate::bench::BenchError),
    /// The run ended, but its report lists errors; the first is named.
    #[error("run finished with errors: {0}")]
    Unclean(String),
    /// stdout was closed by its reader (`evox info x | head`): not a failure, exit 0.
    #[error("stdout closed")]
    ClosedPipe,
    #[error("{0:#}")]
    Runtime(#[from] anyhow::Error),
}

impl CommandError {
    /// 2 for bad usage or config, 1 for everything that failed at run time.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Usage(_) | Self::Config(_) | Self::Bench(crate::bench::BenchError::Usage(_)) => 2,
            _ => 1,
        }
    }
}

/// The config file given, else the built-in defaults.
fn config_or_default(path: Option<&std::path::Path>) -> Result<crate::config::Config, CommandError> {
    Ok(match path {
        Some(p) => crate::config::Config::load(p)?,
        None => crate::config::Config::default(),
    })
}

/// A flag that SIGINT and SIGTERM set, so a command can stop cleanly; a second signal while it
/// stops ends the process at once (exit 130).
fn stop_on_signals() -> anyhow::Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    use anyhow::Context;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 130, stop.clone()).context("installing signal handler")?;
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handler")?;
    }
    Ok(stop)
}

pub fn init_logging(filter: &str) {
    use tracing_subscriber::prelude::*;
    // RustDDS logs every discovery step at info, and warns that loopback has no multicast.
    let filter = std::env::var("RUST_LOG").unwrap_or_else(|_| format!("{filter},rustdds=error,ros2_client=warn"));
    let levels = tracing_subscriber::EnvFilter::try_new(&filter).unwrap_or_else(|_| "info".into());
    // Once a DDS entity closes, RustDDS reports the expected parts of closing as errors (see
    // `ros2::closing`); a clean shutdown prints no ERROR line.
    let closing = tracing_subscriber::filter::filter_fn(|meta| !(meta.target().starts_with("rustdds") && crate::ros2::closing()));
    // A filter without a hint makes the `log` crate's max level TRACE, and then every debug! in
    // RustDDS' event loop goes through the filters: 10-15% of its CPU time (docs/transport-hop.md).
    let closing = match levels.max_level_hint() {
        Some(hint) => closing.with_max_level_hint(hint),
        None => closing,
    };
    // Colour only on a terminal: a log file gets plain lines.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let layer = tracing_subscriber::fmt::layer().with_writer(std::io::stderr).with_ansi(ansi).with_target(false).with_filter(levels).with_filter(closing);
    let _ = tracing_subscriber::registry().with(layer).try_init();
}

pub fn dispatch(cmd: Command) -> ExitCode {
    let r = match cmd {
        Command::Run(a) => run(a),
        Command::Frames(a) => frames(a),
        Command::Info(a) => info(a).and_then(|i| {
            print_stdout(&i)?;
            match &i.error {
                Some(e) => Err(CommandError::Runtime(anyhow::anyhow!("{e}"))),
                None => Ok(()),
            }
        }),
        Command::Convert(a) => convert(a),
        Command::Recover(a) => recover(a),
        Command::Simulate(a) => simulate(a),
        Command::Replay(a) => replay(a),
        Command::Train(a) => train(a),
        Command::Eval(a) => eval(a),
        Command::Render(a) => render(a),
        Command::Listen(a) => listen(a),
        Command::Bench(a) => bench(a),
    };
    match r {
        Ok(()) | Err(CommandError::ClosedPipe) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("evox: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Writes a command's result to stdout; a reader that went away ends the command quietly.
pub(crate) fn print_stdout(text: &impl std::fmt::Display) -> Result<(), CommandError> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match write!(out, "{text}").and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Err(CommandError::ClosedPipe),
        r => r.map_err(|e| anyhow::anyhow!("writing to stdout: {e}").into()),
    }
}

/// How often a progress bar that cannot draw (stderr is a log file or a pipe) logs its state
/// instead, so a run in the background shows its progress too; zero: never. `--progress-every`.
static PROGRESS_LOG_EVERY: std::sync::OnceLock<std::time::Duration> = std::sync::OnceLock::new();

/// The progress log's interval where none is given.
const PROGRESS_LOG_DEFAULT: std::time::Duration = std::time::Duration::from_secs(30);

/// Sets the progress log's interval (once, from the command line; `None`: the default, 30 s).
pub fn log_progress_every(every: Option<std::time::Duration>) {
    let _ = PROGRESS_LOG_EVERY.set(every.unwrap_or(PROGRESS_LOG_DEFAULT));
}

/// A progress bar on stderr; where stderr is not a terminal, a log line every
/// [`log_progress_every`] until the bar is finished or dropped.
pub(crate) fn progress_bar(len: Option<u64>, what: &str) -> indicatif::ProgressBar {
    let pb = match len {
        Some(n) => indicatif::ProgressBar::new(n),
        None => indicatif::ProgressBar::new_spinner(),
    };
    let style = if len.is_some() {
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {per_sec} eta {eta}")
    } else {
        indicatif::ProgressStyle::with_template("{prefix} {spinner} {pos} {per_sec}")
    };
    pb.set_style(style.expect("static template").progress_chars("=> "));
    pb.set_prefix(what.to_string());
    let every = *PROGRESS_LOG_EVERY.get_or_init(|| PROGRESS_LOG_DEFAULT);
    if pb.is_hidden() && !every.is_zero() {
        log_progress(&pb, every);
    }
    pb
}

/// Logs `pb`'s position, rate, ETA and message `every` so often from a thread of its own, which
/// ends once the bar is finished or gone.
fn log_progress(pb: &indicatif::ProgressBar, every: std::time::Duration) {
    let weak = pb.downgrade();
    let spawned = std::thread::Builder::new().name("evox-progress".into()).spawn(move || {
        loop {
            std::thread::sleep(every);
            let Some(pb) = weak.upgrade().filter(|pb| !pb.is_finished()) else { return };
            let (done, msg) = (pb.position(), pb.message());
            let msg = if msg.is_empty() { String::new() } else { format!(", {msg}") };
            match pb.length() {
                Some(n) => tracing::info!("{}: {done}/{n}, {:.2}/s, eta {}{msg}", pb.prefix(), pb.per_sec(), indicatif::HumanDuration(pb.eta())),
                None => tracing::info!("{}: {done}, {:.2}/s{msg}", pb.prefix(), pb.per_sec()),
            }
        }
    });
    if let Err(e) = spawned {
        tracing::debug!("no progress log: {e}");
    }
}

#[cfg(test)]
mod tests {
    /// RustDDS logs through the `log` crate, which skips a record at its call site only below its
    /// max level; left at TRACE, every debug! in the DDS event loop went through the filters.
    #[test]
    fn the_log_crates_max_level_follows_the_filter() {
        if std::env::var_os("RUST_LOG").is_some() {
            // RUST_LOG replaces the filter given here.
            eprintln!("skipped: RUST_LOG is set, and it replaces the filter this test gives");
            return;
        }
        super::init_logging("warn");
        assert_eq!(log::max_level(), log::LevelFilter::Warn);
    }
}
