use super::{CommandError, config_or_default, progress_bar, stop_on_signals};
use crate::cli::RunArgs;
use crate::config::Config;
use crate::frame::Representation;
use crate::reconstruct::Reconstructor;
use crate::model::Model;
use crate::pipeline::Camera;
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
    if !a.cameras.is_empty() {
        cfg.cameras = a.cameras.clone();
    }
    cfg.validate()?;
    Ok(cfg)
}

/// Loads the configured model (if any) and makes the frame and scan settings the model's own.
pub fn load_model(cfg: &mut Config) -> Result<Option<Reconstructor>, CommandError> {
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
    let reconstructor = Reconstructor::new(model, cfg.model.worker_threads())?;
    tracing::info!("the model runs on {} worker thread(s) (model.threads)", reconstructor.threads());
    Ok(Some(reconstructor))
}

/// The ground truth a recorded input carries (the first input that has one), for per-scan IoU.
fn ground_truth(cfg: &Config, camera: &str) -> Option<Vec<u8>> {
    if cfg.source.transport != Transport::Mcap {
        return None;
    }
    let read = |p: &std::path::PathBuf| {
        crate::dataset::read_ground_truth(p).unwrap_or_else(|e| {
            tracing::warn!("{e}: no IoU against it is logged");
            None
        })
    };
    let truth = cfg.source.inputs.iter().find_map(read);
    if truth.is_some() {
        tracing::info!("{}the input carries ground truth: per-scan IoU is logged", camera_prefix(camera));
    }
    truth
}

/// "camera NAME: " before a line about one camera of several; nothing for a node of one.
fn camera_prefix(camera: &str) -> String {
    if camera.is_empty() { String::new() } else { format!("camera {camera}: ") }
}

pub fn run(a: RunArgs) -> Result<(), CommandError> {
    let mut cfg = resolve_config(&a)?;
    // One DDS participant for the run's sources and sinks, whatever the cameras.
    let participant = crate::ros2::Participant::new(&cfg.ros2);
    let mut sources = Vec::new();
    for (name, cam) in cfg.cameras() {
        let (source, expected) = crate::connect::source(&cam.source, &participant.with_config(&cam.ros2), &cam.shm).map_err(|e| match e {
            e @ (SourceError::MissingInput { .. } | SourceError::Bag(_)) => CommandError::Usage(format!("{}{e}", camera_prefix(&name))),
            e => CommandError::Source(e),
        })?;
        sources.push((source, expected));
    }
    let stop = stop_on_signals()?;
    let model = load_model(&mut cfg)?;
    if model.is_none() {
        tracing::info!(
            "no model: frames {:?} {:?}, {} us windows, {:?}; scans of {} frames",
            cfg.frame.mode, cfg.frame.representation, cfg.window_ns() / 1000, cfg.frame.out_size(), cfg.scan.frames
        );
    }
    let mut cameras = Vec::new();
    let mut places = Vec::new();
    let mut expected = Some(0);
    for ((name, cam), (source, n)) in cfg.cameras().into_iter().zip(sources) {
        let (sinks, outputs) = crate::connect::sinks(&cam.output, &participant.with_config(&cam.ros2), &cam.shm, cam.fusion.scans > 0)?;
        expected = expected.zip(n).map(|(a, b)| a + b);
        places.push(outputs);
        let ground_truth = model.as_ref().and_then(|_| ground_truth(&cam, &name));
        cameras.push(Camera { name, cfg: cam, source, sinks, ground_truth });
    }
    let pb = progress_bar(expected, "packets");
    let reports = crate::pipeline::run_cameras(cameras, model, &stop, &|| pb.inc(1));
    pb.finish_and_clear();
    for (report, outputs) in reports.iter().zip(&places) {
        eprint!("{report}");
        if outputs.is_empty() {
            eprintln!("  output            none: the voxel grids were not kept (--output OUT.mcap writes them, --sink ros2,shm publishes them)");
        } else {
            eprintln!("  output            {}", outputs.join("; "));
        }
    }
    match reports.iter().find(|r| !r.clean()) {
        None => Ok(()),
        Some(r) => Err(CommandError::Unclean(format!("{}{}", camera_prefix(&r.camera), r.first_problem()))),
    }
}
