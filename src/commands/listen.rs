//! `evox listen`: the node's voxels as JSON lines, from another process.

use super::{CommandError, config_or_default, stop_on_signals};
use crate::cli::{ListenArgs, LiveTransport};
use crate::publish::listen::{Ros2Listener, ShmListener, VoxelListener};
use anyhow::Context;
use std::io::Write;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// Prints `{"listening": name}` once subscribed, then one [`ReceivedGrid`] per line.
///
/// [`ReceivedGrid`]: crate::publish::listen::ReceivedGrid
pub fn listen(a: ListenArgs) -> Result<(), CommandError> {
    let cfg = config_or_default(a.config.as_deref())?;
    if !(a.timeout >= 0.0 && a.timeout.is_finite()) {
        return Err(CommandError::Usage(format!("--timeout {}: must be >= 0 seconds", a.timeout)));
    }
    let mut listener: Box<dyn VoxelListener> = match a.from {
        LiveTransport::Ros2 => Box::new(Ros2Listener::new(&cfg.ros2)?),
        LiveTransport::Shm => Box::new(ShmListener::new(&cfg.shm.voxels_service, a.busy_poll)?),
    };
    let stop = stop_on_signals()?;
    let mut out = std::io::stdout().lock();
    let line = |out: &mut std::io::StdoutLock, v: serde_json::Value| writeln!(out, "{v}").and_then(|()| out.flush()).context("writing to stdout");
    line(&mut out, serde_json::json!({ "listening": listener.name() }))?;
    let (mut got, mut last) = (0u64, Instant::now());
    while !stop.load(Ordering::Relaxed) && (a.count == 0 || got < a.count) {
        match listener.next(Duration::from_millis(100))? {
            Some(g) => {
                line(&mut out, serde_json::to_value(g).context("grid as JSON")?)?;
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
