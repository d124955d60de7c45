//! `evox listen`: the node's voxels as JSON lines, from another process.

use super::{CommandError, config_or_default, stop_on_signals};
use crate::cli::ListenArgs;
use anyhow::Context;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Prints `{"listening": name}` once subscribed, then one [`ReceivedGrid`] per line.
///
/// [`ReceivedGrid`]: crate::listen::ReceivedGrid
pub fn listen(a: ListenArgs) -> Result<(), CommandError> {
    let cfg = config_or_default(a.config.as_deref())?;
    if !(a.timeout >= 0.0 && a.timeout.is_finite()) {
        return Err(CommandError::Usage(format!("--timeout {}: must be >= 0 seconds", a.timeout)));
    }
    let mut listener = crate::listen::open(a.from, &cfg.ros2, &cfg.shm, a.busy_poll)?;
    let stop = stop_on_signals()?;
    let line = |v: serde_json::Value| super::print_stdout(&format_args!("{v}\n"));
    line(serde_json::json!({ "listening": listener.name() }))?;
    let (mut got, mut last) = (0u64, Instant::now());
    while !stop.load(Ordering::Relaxed) && (a.count == 0 || got < a.count) {
        match listener.next(Duration::from_millis(100))? {
            Some(g) => {
                line(serde_json::to_value(g).context("grid as JSON")?)?;
                got += 1;
                last = Instant::now();
            }
            None if a.timeout > 0.0 && last.elapsed().as_secs_f64() >= a.timeout => break,
            None => {}
        }
    }
    eprintln!("evox listen: {got} grids from {}", listener.name());
    if a.count > 0 && got < a.count {
        return Err(anyhow::anyhow!("{}: {got} of {} grids before the timeout", listener.name(), a.count).into());
    }
    Ok(())
}
