use super::{CommandError, progress_bar};
use crate::cli::{Noise, Preset, SimulateArgs};
use crate::dataset::Split;
use crate::dataset::generate::{DataFormat, DatasetRequest, GenerateError, InputMaker, Job, generate_dataset, write_mcap};
use crate::training::TrainConfig;
use crate::sim::render::Shading;
use crate::sim::{Appearance, Category, EventConfig, SimConfig};
use std::path::Path;

fn sim_config(a: &SimulateArgs) -> SimConfig {
    SimConfig {
        width: a.size.unwrap_or(512),
        height: a.size.unwrap_or(512),
        revolutions: a.revolutions,
        revolution_s: a.revolution_s,
        events: match a.noise {
            Noise::Clean => EventConfig::CLEAN,
            Noise::Noisy => EventConfig::NOISY,
        },
        shading: Shading { texture: a.texture, textured_background: a.textured_background, ..Shading::default() },
        ..Default::default()
    }
}

/// `--appearance`: None = fixed settings.
fn appearance(a: &SimulateArgs) -> Result<Option<Appearance>, CommandError> {
    let random = a.preset.is_some() || a.per_category.is_some();
    match a.appearance.as_deref() {
        None if random => Ok(Some(Appearance::default())),
        None | Some("fixed") => Ok(None),
        Some("random") => Ok(Some(Appearance::default())),
        Some(path) => Appearance::load(Path::new(path)).map(Some).map_err(CommandError::Usage),
    }
}

pub fn simulate(a: SimulateArgs) -> Result<(), CommandError> {
    if a.size.is_some_and(|s| s == 0 || s > 2048) || a.revolutions == 0 || !(0.01..=100.0).contains(&a.revolution_s) {
        return Err(CommandError::Usage("--size must be in 1..=2048, --revolutions > 0 and --revolution-s in 0.01..=100".into()));
    }
    if a.mesh.is_some() && (a.preset.is_some() || a.per_category.is_some()) {
        return Err(CommandError::Usage("--mesh makes one recording: leave out --preset and --per-category".into()));
    }
    let mut cfg = sim_config(&a);
    // Users' meshes often have inconsistent winding.
    cfg.shading.two_sided = a.mesh.is_some();
    let mut appearance = appearance(&a)?;
    if let (Some(app), Some(size)) = (&mut appearance, a.size) {
        app.sensors = vec![(size, size, 1.0)];
    }
    match a.preset {
        None if a.per_category.is_none() => single(&a, &cfg, appearance.as_ref()),
        _ => generate(&a, &cfg, appearance.as_ref(), a.preset.unwrap_or(Preset::Tiny)),
    }
}

fn single(a: &SimulateArgs, cfg: &SimConfig, appearance: Option<&Appearance>) -> Result<(), CommandError> {
    let loaded = a.mesh.as_deref().map(|p| crate::sim::mesh::load_upright(p, a.up)).transpose().map_err(|e| CommandError::Usage(e.to_string()))?;
    if let (Some((_, r)), Some(p)) = (&loaded, &a.mesh) {
        let simplified = if r.faces < r.faces_in_file - r.degenerate - r.duplicate { format!(", simplified to {} faces (at most {})", r.faces, crate::sim::mesh::MAX_FACES) } else { String::new() };
        eprintln!("{}: {} faces, {} degenerate and {} duplicate dropped{simplified}; {} on closed surfaces (seen from the front only)", p.display(), r.faces_in_file, r.degenerate, r.duplicate, r.closed);
    }
    let mesh = loaded.map(|(m, _)| m);
    let model_id = match &a.mesh {
        Some(p) => p.file_stem().map_or_else(|| "mesh".into(), |s| s.to_string_lossy().into_owned()),
        None => format!("evox{}_0000", a.seed),
    };
    let job = Job { category: a.category, model_id, split: Split::Test, seed: a.seed, mesh };
    let pb = progress_bar(Some(0), "render steps");
    let progress = |done: u64, total: u64| {
        pb.set_length(total);
        pb.set_position(done);
    };
    let (occupancy, n) = write_mcap(&a.out, &job, cfg, appearance, &progress).map_err(anyhow::Error::from)?;
    pb.finish_and_clear();
    eprintln!("{}: {} {}, {n} events, {} revolution(s), {} occupied voxels", a.out.display(), job.category.name(), job.model_id, cfg.revolutions, occupancy.iter().filter(|&&v| v == 1).count());
    if let Some(dir) = &a.preview {
        write_preview(dir, &job, cfg, appearance)?;
    }
    Ok(())
}

fn generate(a: &SimulateArgs, cfg: &SimConfig, appearance: Option<&Appearance>, preset: Preset) -> Result<(), CommandError> {
    let per_category = a.per_category.unwrap_or(match preset {
        Preset::Tiny => 80,
    });
    if per_category == 0 && a.composites == 0 {
        return Err(CommandError::Usage("--per-category must be > 0 (or --composites, for a set of composites only)".into()));
    }
    let threads = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let specs = input_specs(a)?;
    let make = |events: &[crate::codec::Event], sensor, revolution_ns| crate::training::data::stored_inputs(&specs, events, sensor, revolution_ns);
    let inputs: Option<&InputMaker> = (a.format == DataFormat::Inputs).then_some(&make);
    let req = DatasetRequest { out: &a.out, seed: a.seed, per_category, composites: a.composites, split: a.split, format: a.format, base: cfg, appearance, threads, inputs, resume: a.resume };
    let pb = progress_bar(Some(req.jobs().len() as u64), "objects");
    let summary = match generate_dataset(&req, &|| pb.inc(1)) {
        Ok(s) => s,
        Err(e @ GenerateError::NoObjects { .. }) => return Err(CommandError::Usage(e.to_string())),
        Err(e) => return Err(anyhow::Error::from(e).into()),
    };
    pb.finish_and_clear();
    eprintln!(
        "{}: {} objects ({} categories x {per_category}, {} composites{}){} in {:.1} s on {threads} threads, {} events, {}",
        a.out.display(),
        summary.objects,
        Category::ALL.len(),
        a.composites,
        a.split.map_or(String::new(), |s| format!(", split {}", s.as_str())),
        if a.resume { format!(", {} kept from the earlier run", summary.kept) } else { String::new() },
        summary.seconds,
        summary.events,
        if appearance.is_some() { "appearance and sensor drawn per sample".to_string() } else { format!("{}x{}", cfg.width, cfg.height) }
    );
    if let Some(dir) = &a.preview {
        write_preview(dir, &summary.first, cfg, appearance)?;
    }
    Ok(())
}

/// The input specs `--format inputs` stores: `--inputs-for`'s training config's, else the rig
/// model's (the `cpu` preset with the mirror augmentation).
fn input_specs(a: &SimulateArgs) -> Result<Vec<crate::model::InputSpec>, CommandError> {
    if a.inputs_for.is_some() && a.format != DataFormat::Inputs {
        return Err(CommandError::Usage("--inputs-for goes with --format inputs".into()));
    }
    let cfg = match &a.inputs_for {
        Some(path) => TrainConfig::load(path).map_err(|e| CommandError::Usage(e.to_string()))?,
        None => TrainConfig::rig_inputs(),
    };
    cfg.input_specs().map_err(|e| CommandError::Usage(e.to_string()))
}

fn write_preview(dir: &Path, job: &Job, base: &SimConfig, appearance: Option<&Appearance>) -> Result<(), CommandError> {
    let stem = crate::viz::sample_preview(dir, job, base, appearance).map_err(anyhow::Error::from)?;
    eprintln!("preview: {}/{stem}_{{view,sobel_pos,voxels}}.png", dir.display());
    Ok(())
}
