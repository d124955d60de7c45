use super::{CommandError, config_or_default, progress_bar, stop_on_signals};
use crate::cli::RunArgs;
use crate::config::Config;
use crate::frame::Representation;
use crate::reconstruct::Reconstructor;
use crate::model::Model;
use crate::connect::SourceError;
use crate::transport::Transport;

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
    if let Some(n) = a.split_scans {
        cfg.output.split_scans = n;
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
    if let Some(n) = a.model_threads {
        cfg.model.threads = n;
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
    if let Some(r) = a.revolution_s {
        cfg.scan.revolution_s = Some(r);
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
        "model {} (p* = {:.2}): frames {:?} {:?} {}x{} ({:?}), scans of {} frames of {} us",
        model.label(),
        model.manifest.threshold.miou,
        spec.mode,
        spec.representation,
        spec.size,
        spec.size,
        spec.fit,
        spec.frames,
        cfg.window_ns() / 1000
    );
    let recorded = cfg.source.transport == Transport::Mcap;
    let read = |p: &std::path::PathBuf| {
        crate::dataset::read_ground_truth(p).unwrap_or_else(|e| {
            tracing::warn!("{e}: no IoU against it is logged");
            None
        })
    };
    let truth = if recorded { cfg.source.inputs.iter().find_map(read) } else { None };
    if truth.is_some() {
        tracing::info!("the input carries ground truth: per-scan IoU is logged");
    }
    let reconstructor = Reconstructor::new(model, truth, cfg.model.worker_threads())?.with_fusion(cfg.fusion.clone());
    tracing::info!("the model runs on {} worker thread(s) (model.threads)", reconstructor.threads());
    Ok(Some(reconstructor))
}

pub fn run(a: RunArgs) -> Result<(), CommandError> {
    let mut cfg = resolve_config(&a)?;
    // One DDS participant for the run's source and sinks.
    let participant = crate::ros2::Participant::new(&cfg.ros2);
    let (source, expected) = crate::connect::source(&cfg.source, &participant, &cfg.shm).map_err(|e| match e {
        e @ (SourceError::MissingInput { .. } | SourceError::Bag(_)) => CommandError::Usage(e.to_string()),
        e => CommandError::Source(e),
    })?;
    let stop = stop_on_signals()?;
    let reconstructor = load_reconstructor(&mut cfg)?;
    let (sink, outputs) = crate::connect::sinks(&cfg.output, &participant, &cfg.shm, cfg.fusion.scans > 0)?;
    if reconstructor.is_none() {
        tracing::info!(
            "no model: frames {:?} {:?}, {} us windows, {:?}; scans of {} frames",
            cfg.frame.mode, cfg.frame.representation, cfg.window_ns() / 1000, cfg.frame.out_size(), cfg.scan.frames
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
    match report.clean() {
        true => Ok(()),
        false => Err(CommandError::Unclean(report.first_problem())),
    }
}
