use super::{CommandError, progress_bar};
use crate::cli::RunArgs;
use crate::config::Config;
use crate::frame::Representation;
use crate::publish::{McapSink, NullSink, Sink};
use crate::source::McapSource;
use anyhow::Context;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

/// Resolves the run's configuration: file (or defaults), then flags.
pub fn resolve_config(a: &RunArgs) -> Result<Config, CommandError> {
    let mut cfg = match &a.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if !a.inputs.is_empty() {
        cfg.source.inputs = a.inputs.clone();
    }
    if let Some(t) = &a.topic {
        cfg.source.topic = t.clone();
    }
    if let Some(r) = a.rate {
        cfg.source.rate = r;
    }
    if let Some(m) = a.mode {
        cfg.frame.mode = m;
    }
    if a.plain {
        cfg.frame.representation = Representation::Plain;
    }
    if let Some(o) = &a.output {
        cfg.output.path = o.clone();
    }
    if a.frames {
        cfg.output.frames = true;
    }
    if let Some(p) = a.overload {
        cfg.pipeline.overload = p;
    }
    cfg.validate()?;
    Ok(cfg)
}

pub fn run(a: RunArgs) -> Result<(), CommandError> {
    let cfg = resolve_config(&a)?;
    for p in &cfg.source.inputs {
        if !p.exists() {
            return Err(CommandError::Usage(format!("input {} does not exist", p.display())));
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // A second signal while stopping ends the process at once.
        signal_hook::flag::register_conditional_shutdown(sig, 130, stop.clone()).context("installing signal handler")?;
        signal_hook::flag::register(sig, stop.clone()).context("installing signal handler")?;
    }
    let topic = (!cfg.source.topic.is_empty()).then(|| cfg.source.topic.clone());
    let source = McapSource::new(cfg.source.inputs.clone(), topic, cfg.source.rate);
    let sink: Box<dyn Sink> = if cfg.output.path.as_os_str().is_empty() {
        Box::new(NullSink)
    } else {
        Box::new(McapSink::create(&cfg.output.path, cfg.output.frames, &cfg.output.frame_id).context("creating output")?)
    };
    tracing::info!(
        "frames: {:?} {:?}, {} us windows, {:?}; scans of {} frames; reconstruction: not built yet, the pipeline ends at scans",
        cfg.frame.mode, cfg.frame.representation, cfg.frame.window_us, cfg.frame.out_size(), cfg.scan.frames
    );
    let pb = progress_bar(source.expected_messages(), "packets");
    let report = crate::pipeline::run(&cfg, Box::new(source), sink, &stop, &|| pb.inc(1));
    pb.finish_and_clear();
    eprint!("{report}");
    if report.clean() {
        Ok(())
    } else {
        Err(anyhow::anyhow!("run finished with errors (see above)").into())
    }
}
