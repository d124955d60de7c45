use super::{CommandError, config_or_default, progress_bar, stop_on_signals};
use crate::cli::ReplayArgs;
use crate::recording::McapSource;
use crate::source::EventSource;
use std::ops::ControlFlow;

/// Publishes a recording's event packets live, in recorded time at `--rate`, like `ros2 bag play`.
pub fn replay(a: ReplayArgs) -> Result<(), CommandError> {
    let cfg = config_or_default(a.config.as_deref())?;
    if !a.input.exists() {
        return Err(CommandError::Usage(format!("input {} does not exist", a.input.display())));
    }
    if !(a.rate == 0.0 || (1e-3..=1e3).contains(&a.rate)) {
        return Err(CommandError::Usage(format!("--rate {}: must be 0 or in 0.001..=1000", a.rate)));
    }
    let mut sink = crate::connect::packet_sink(a.to, &cfg.output, &cfg.ros2, &cfg.shm)?;
    let stop = stop_on_signals()?;
    // Give discovery time: a volatile topic delivers nothing to readers that are not matched yet.
    std::thread::sleep(std::time::Duration::from_secs_f64(a.start_delay));
    let mut source = McapSource::new(vec![a.input.clone()], a.topic.clone(), a.rate);
    let pb = progress_bar(source.expected_messages(), "packets");
    let mut error = None;
    let mut sent = 0u64;
    let report = source.run(&stop, &mut |p| match sink.packet(&p) {
        Ok(()) => {
            sent += 1;
            pb.inc(1);
            ControlFlow::Continue(())
        }
        Err(e) => {
            error = Some(e);
            ControlFlow::Break(())
        }
    });
    pb.finish_and_clear();
    // Let reliable writers flush before the participant goes away.
    std::thread::sleep(std::time::Duration::from_millis(500));
    eprintln!("evox replay: {sent} packets of {} published to {:?} ({} messages read, {} skipped)", a.input.display(), a.to, report.messages, report.skipped_messages);
    for e in &report.input_errors {
        eprintln!("  input error {e}");
    }
    match error {
        Some(e) => Err(e.into()),
        None if !report.input_errors.is_empty() => Err(anyhow::anyhow!("the recording could not be read to its end").into()),
        None => Ok(()),
    }
}
