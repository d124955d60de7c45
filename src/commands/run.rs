use super::{CommandError, config_or_default, progress_bar, stop_on_signals};
use crate::cli::RunArgs;
use crate::config::Config;
use crate::frame::Representation;
use crate::model::reconstruct::Reconstructor;
use crate::model::Model;
use crate::config::{SinkKind, Transport};
use crate::publish::{Fanout, McapSink, NullSink, Ros2Sink, ShmSink, Sink};
use crate::source::{EventSource, McapSource, Ros2Source, ShmSource};
use anyhow::Context;

/// Resolves the run's configuration: file (or defaults), then flags.
pub fn resolve_config(a: &RunArgs) -> Result<Config, CommandError> {
    let mut cfg = config_or_default(a.config.as_deref())?;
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
    if let Some(m) = &a.model {
        cfg.model.path = m.clone();
    }
    if a.no_model {
        cfg.model.path = Default::default();
    }
    if let Some(b) = a.backend {
        cfg.model.backend = b;
    }
    if let Some(s) = a.source {
        cfg.source.transport = s;
    }
    if !a.sink.is_empty() {
        cfg.output.sinks = a.sink.clone();
    }
    if let Some(t) = a.idle_timeout {
        cfg.source.idle_timeout_s = t;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// Loads the configured model (if any) and makes the frame and scan settings the model's own.
pub fn load_reconstructor(cfg: &mut Config) -> Result<Option<Reconstructor>, CommandError> {
    if cfg.model.path.as_os_str().is_empty() {
        return Ok(None);
    }
    let model = Model::load(&cfg.model.path, cfg.model.backend).map_err(|e| CommandError::Usage(format!("{e} (model.path; --no-model runs without reconstruction)")))?;
    let spec = &model.manifest.model.input;
    cfg.adopt_framing(&spec.framing()).map_err(|e| CommandError::Usage(format!("{}: {e}", cfg.model.path.display())))?;
    tracing::info!(
        "model {} (p* = {:.2}): frames {:?} {:?} {}x{}, scans of {} frames",
        model.label(),
        model.manifest.threshold.miou,
        spec.mode,
        spec.representation,
        spec.size,
        spec.size,
        spec.frames
    );
    let recorded = cfg.source.transport == crate::config::Transport::Mcap;
    let truth = if recorded { cfg.source.inputs.iter().find_map(|p| crate::dataset::read_ground_truth(p).ok().flatten()) } else { None };
    if truth.is_some() {
        tracing::info!("the input carries ground truth: per-scan IoU is logged");
    }
    Ok(Some(Reconstructor::new(model, truth)))
}

pub fn run(a: RunArgs) -> Result<(), CommandError> {
    let mut cfg = resolve_config(&a)?;
    if cfg.source.transport == Transport::Mcap {
        for p in &cfg.source.inputs {
            if !p.exists() {
                return Err(CommandError::Usage(format!("input {} does not exist", p.display())));
            }
        }
    }
    let stop = stop_on_signals()?;
    let reconstructor = load_reconstructor(&mut cfg)?;
    let idle = (cfg.source.idle_timeout_s > 0.0).then(|| std::time::Duration::from_secs_f64(cfg.source.idle_timeout_s));
    let (source, expected): (Box<dyn EventSource>, Option<u64>) = match cfg.source.transport {
        Transport::Mcap => {
            let topic = (!cfg.source.topic.is_empty()).then(|| cfg.source.topic.clone());
            let s = McapSource::new(cfg.source.inputs.clone(), topic, cfg.source.rate);
            let n = s.expected_messages();
            (Box::new(s), n)
        }
        Transport::Ros2 => (Box::new(Ros2Source::new(&cfg.ros2, idle)?), None),
        Transport::Shm => (Box::new(ShmSource::new(&cfg.shm.events_service, idle)?), None),
    };
    let mut sinks: Vec<Box<dyn Sink>> = Vec::new();
    let mut outputs: Vec<String> = Vec::new();
    for kind in &cfg.output.sinks {
        outputs.push(match kind {
            SinkKind::Mcap if cfg.output.path.as_os_str().is_empty() => continue,
            SinkKind::Mcap => format!("MCAP {}", cfg.output.path.display()),
            SinkKind::Ros2 => format!("ROS 2 {} and {} (domain {})", cfg.ros2.voxels_topic, cfg.ros2.points_topic, cfg.ros2.domain().map_or_else(|e| e.to_string(), |d| d.to_string())),
            SinkKind::Shm => format!("iceoryx2 service {}", cfg.shm.voxels_service),
        });
        match kind {
            SinkKind::Mcap if cfg.output.path.as_os_str().is_empty() => {}
            SinkKind::Mcap => sinks.push(Box::new(McapSink::create(&cfg.output.path, cfg.output.frames, &cfg.output.frame_id).context("creating output")?)),
            SinkKind::Ros2 => sinks.push(Box::new(Ros2Sink::new(&cfg.ros2, &cfg.output.frame_id)?)),
            SinkKind::Shm => sinks.push(Box::new(ShmSink::new(&cfg.shm.voxels_service)?)),
        }
    }
    let sink: Box<dyn Sink> = match sinks.len() {
        0 => Box::new(NullSink),
        1 => sinks.pop().expect("one"),
        _ => Box::new(Fanout(sinks)),
    };
    if reconstructor.is_none() {
        tracing::info!(
            "no model: frames {:?} {:?}, {} us windows, {:?}; scans of {} frames",
            cfg.frame.mode, cfg.frame.representation, cfg.frame.window_us, cfg.frame.out_size(), cfg.scan.frames
        );
    }
    let pb = progress_bar(expected, "packets");
    let report = crate::pipeline::run(&cfg, source, reconstructor, sink, &stop, &|| pb.inc(1));
    pb.finish_and_clear();
    eprint!("{report}");
    if outputs.is_empty() {
        eprintln!("  output            none: the voxel grids were not kept (--output OUT.mcap writes them, --sink ros2,shm publishes them)");
    } else {
        eprintln!("  output            {}", outputs.join("; "));
    }
    if report.clean() {
        Ok(())
    } else {
        Err(anyhow::anyhow!("run finished with errors (see above)").into())
    }
}
