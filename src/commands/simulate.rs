use super::{CommandError, progress_bar};
use crate::cli::{DataFormat, Noise, Preset, SimulateArgs, UpAxis};
use crate::codec::Event;
use crate::config::Config;
use crate::dataset::{self, Entry, GRID, Split};
use crate::msgs::VoxelGrid;
use crate::publish::McapWriter;
use crate::publish::mcap::EventPacketRecorder;
use crate::sim::mesh::Mesh;
use crate::sim::render::{Camera, Renderer};
use crate::sim::render::Shading;
use crate::sim::{Appearance, Category, EventConfig, Orbit, Rng, SimConfig, simulate as run_sim};
use anyhow::Context;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// One object to simulate.
#[derive(Debug, Clone)]
struct Job {
    category: Category,
    model_id: String,
    split: Split,
    seed: u64,
    /// A user's mesh instead of the category's procedural object.
    mesh: Option<Mesh>,
}

impl Job {
    fn new(category: Category, index: usize, per_category: usize, seed: u64) -> Self {
        let k = (Category::ALL.iter().position(|&c| c == category).expect("listed") * 1_000_000 + index) as u64;
        Self { category, model_id: format!("evox{seed}_{index:04}"), split: Split::of_index(index, per_category), seed: Rng::derive(seed, k).next_u64(), mesh: None }
    }
}

/// A mesh file turned so that `up` becomes +y, normalised again.
fn user_mesh(path: &Path, up: UpAxis) -> Result<Mesh, CommandError> {
    let mut m = crate::sim::mesh::load(path).map_err(|e| CommandError::Usage(e.to_string()))?;
    m = match up {
        UpAxis::Y => m,
        UpAxis::Z => m.rotated(crate::sim::mesh::rotation(0, -std::f64::consts::FRAC_PI_2)),
        UpAxis::X => m.rotated(crate::sim::mesh::rotation(2, std::f64::consts::FRAC_PI_2)),
    };
    m.normalise();
    Ok(m)
}

fn sim_config(a: &SimulateArgs) -> SimConfig {
    SimConfig {
        width: a.size.unwrap_or(512),
        height: a.size.unwrap_or(512),
        revolutions: a.revolutions,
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

fn ground_truth(occupancy: &[u8], seq: u64, start_ns: u64, end_ns: u64) -> VoxelGrid {
    VoxelGrid::cube("object", seq, (start_ns, end_ns), GRID, 0.5, occupancy.to_vec(), Vec::new(), "ground-truth")
}

/// One simulated object: its mesh, ground truth, the settings drawn for it and the pose used.
struct Simulated {
    mesh: Mesh,
    occupancy: Vec<u8>,
    cfg: SimConfig,
    orbit: Orbit,
}

/// A job's object and settings before its scan. With `appearance`, the sample's look and sensor
/// are drawn from their own sub-stream of the job's seed.
fn prepare(job: &Job, base: &SimConfig, appearance: Option<&Appearance>) -> (Mesh, SimConfig, Rng) {
    let mut rng = Rng::new(job.seed);
    let mut mesh = job.mesh.clone().unwrap_or_else(|| job.category.generate(&mut rng));
    let cfg = match appearance {
        Some(a) => a.draw(base, &mut mesh, &mut Rng::derive(job.seed, 0xA99E)),
        None => base.clone(),
    };
    (mesh, cfg, rng)
}

/// Simulates a prepared job; events go to `emit` step by step.
fn run_job((mesh, cfg, mut rng): (Mesh, SimConfig, Rng), emit: impl FnMut(&[Event])) -> Simulated {
    let occupancy = mesh.voxelize(GRID);
    let orbit = run_sim(&mesh, &cfg, &mut rng, emit);
    Simulated { mesh, occupancy, cfg, orbit }
}

/// Writes one recording: EVT3 EventPackets (1 ms) on /event_camera/events, the ground truth on
/// /evox/ground_truth at the end of every revolution, object and camera as metadata.
fn write_mcap(path: &Path, job: &Job, base: &SimConfig, appearance: Option<&Appearance>) -> anyhow::Result<(Vec<u8>, u64)> {
    let mut w = McapWriter::create(path)?;
    let prepared = prepare(job, base, appearance);
    let cfg = &prepared.1.clone();
    let mut rec = EventPacketRecorder::new(&mut w, "/event_camera/events", cfg.width, cfg.height, 1_000_000, "event_camera")?;
    let gt = w.channel::<VoxelGrid>("/evox/ground_truth")?;
    let mut n = 0u64;
    let mut result = Ok(());
    let Simulated { occupancy, orbit, mesh, .. } = run_job(prepared, |events| {
        n += events.len() as u64;
        if result.is_ok() {
            result = rec.push(&mut w, events);
        }
    });
    result?;
    rec.flush(&mut w)?;
    let rev_ns = (cfg.revolution_s * 1e9) as u64;
    for r in 0..u64::from(cfg.revolutions) {
        w.write(gt, (r + 1) * rev_ns, &ground_truth(&occupancy, r, r * rev_ns, (r + 1) * rev_ns))?;
    }
    let mut meta = BTreeMap::new();
    for (k, v) in [
        ("category", job.category.name().to_string()),
        ("synset", job.category.synset().to_string()),
        ("model_id", job.model_id.clone()),
        ("seed", job.seed.to_string()),
        ("width", cfg.width.to_string()),
        ("height", cfg.height.to_string()),
        ("revolution_s", cfg.revolution_s.to_string()),
        ("azimuth_deg", format!("{:.4}", orbit.azimuth_deg)),
        ("elevation_deg", format!("{:.4}", orbit.elevation_deg)),
        ("distance", cfg.distance.to_string()),
        ("fov_deg", cfg.fov_deg.to_string()),
        ("render_hz", cfg.render_hz.to_string()),
        ("threshold", cfg.events.threshold.to_string()),
        ("threshold_sigma", cfg.events.threshold_sigma.to_string()),
        ("shot_noise_hz", cfg.events.shot_hz.to_string()),
        ("leak_hz", cfg.events.leak_hz.to_string()),
        ("refractory_us", (cfg.events.refractory_ns as f64 / 1e3).to_string()),
        ("appearance", if appearance.is_some() { "random" } else { "fixed" }.to_string()),
        ("light_camera_frame", format!("{:.4},{:.4},{:.4}", cfg.shading.light[0], cfg.shading.light[1], cfg.shading.light[2])),
        ("light_intensity", format!("{:.4}", cfg.shading.intensity)),
        ("ambient", format!("{:.4}", cfg.shading.ambient)),
        ("shading", if cfg.shading.smooth { "smooth" } else { "flat" }.to_string()),
        ("texture", format!("{:.4}", cfg.shading.texture)),
        ("background", format!("{:.4}", cfg.shading.background)),
        ("textured_background", cfg.shading.textured_background.to_string()),
        ("albedo", mesh.parts.iter().map(|p| format!("{:.3}", p.albedo)).collect::<Vec<_>>().join(",")),
        ("ground_truth_rule", "surface + filled interior (binvox-like)".to_string()),
        ("mesh", if job.mesh.is_some() { job.model_id.clone() } else { "procedural".to_string() }),
    ] {
        meta.insert(k.to_string(), v);
    }
    w.metadata("evox.simulation", meta)?;
    w.finish()?;
    Ok((occupancy, n))
}

fn write_synthevox(dir: &Path, job: &Job, base: &SimConfig, appearance: Option<&Appearance>) -> anyhow::Result<u64> {
    let mut events = Vec::new();
    let sim = run_job(prepare(job, base, appearance), |e| events.extend_from_slice(e));
    dataset::write_events(&dir.join("events.npz"), &events)?;
    dataset::write_voxels(&dir.join("model_normalized.npz"), &sim.occupancy, GRID)?;
    Ok(events.len() as u64)
}

pub fn simulate(a: SimulateArgs) -> Result<(), CommandError> {
    if a.size.is_some_and(|s| s == 0 || s > 2048) || a.revolutions == 0 {
        return Err(CommandError::Usage("--size must be in 1..=2048 and --revolutions > 0".into()));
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
    let mesh = a.mesh.as_deref().map(|p| user_mesh(p, a.up)).transpose()?;
    let model_id = match &a.mesh {
        Some(p) => p.file_stem().map_or_else(|| "mesh".into(), |s| s.to_string_lossy().into_owned()),
        None => format!("evox{}_0000", a.seed),
    };
    let job = Job { category: a.category, model_id, split: Split::Test, seed: a.seed, mesh };
    let pb = progress_bar(None, "simulating");
    let (occupancy, n) = write_mcap(&a.out, &job, cfg, appearance).with_context(|| format!("writing {}", a.out.display()))?;
    pb.finish_and_clear();
    eprintln!("{}: {} {}, {n} events, {} revolution(s), {} occupied voxels", a.out.display(), job.category.name(), job.model_id, cfg.revolutions, occupancy.iter().filter(|&&v| v == 1).count());
    if let Some(dir) = &a.preview {
        preview(dir, &job, cfg, appearance)?;
    }
    Ok(())
}

/// `evox_dataset.toml` beside the split file: how the set was made, ranges included.
#[derive(serde::Serialize)]
struct DatasetInfo<'a> {
    generator: String,
    seed: u64,
    per_category: usize,
    ground_truth: &'static str,
    revolution_s: f64,
    start_azimuth_deg: f64,
    jitter_deg: f64,
    fov_deg: f64,
    appearance: Option<&'a Appearance>,
}

fn generate(a: &SimulateArgs, cfg: &SimConfig, appearance: Option<&Appearance>, preset: Preset) -> Result<(), CommandError> {
    let per_category = a.per_category.unwrap_or(match preset {
        Preset::Tiny => 80,
    });
    if per_category == 0 {
        return Err(CommandError::Usage("--per-category must be > 0".into()));
    }
    let all: Vec<Job> = Category::ALL.iter().flat_map(|&c| (0..per_category).map(move |i| Job::new(c, i, per_category, a.seed))).collect();
    let jobs: Vec<&Job> = all.iter().filter(|j| a.split.is_none_or(|s| s == j.split)).collect();
    if jobs.is_empty() {
        return Err(CommandError::Usage(format!(
            "--per-category {per_category} has no {} objects (the split is 80/10/10 per category; ask for at least 10 per category)",
            a.split.map_or("", Split::as_str)
        )));
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    // Only the rows of objects written now, kept beside rows of other objects already there (a
    // test split generated after the train split adds to the file).
    let mut entries: Vec<Entry> = dataset::Dataset::open(&a.out).map(|d| d.entries).unwrap_or_default();
    entries.retain(|e| !jobs.iter().any(|j| j.model_id == e.model_id && j.category.synset() == e.synset));
    entries.extend(jobs.iter().map(|j| Entry { synset: j.category.synset().into(), model_id: j.model_id.clone(), split: j.split }));
    dataset::write_split(&a.out, "tiny", &entries).context("writing the split file")?;
    let info = DatasetInfo {
        generator: format!("evox {} simulate", env!("CARGO_PKG_VERSION")),
        seed: a.seed,
        per_category,
        ground_truth: "32^3, surface voxels + filled interior (binvox-like)",
        revolution_s: cfg.revolution_s,
        start_azimuth_deg: cfg.azimuth_deg,
        jitter_deg: cfg.jitter_deg,
        fov_deg: cfg.fov_deg,
        appearance,
    };
    let info_path = a.out.join("evox_dataset.toml");
    std::fs::write(&info_path, toml::to_string_pretty(&info).context("dataset info")?).with_context(|| format!("writing {}", info_path.display()))?;
    let threads = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let pb = progress_bar(Some(jobs.len() as u64), "objects");
    let next = AtomicUsize::new(0);
    let events = AtomicUsize::new(0);
    let started = std::time::Instant::now();
    let failures: Vec<String> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut failed = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(job) = jobs.get(k) else { break };
                        let dir = a.out.join(job.category.synset()).join(&job.model_id);
                        let r = std::fs::create_dir_all(&dir).map_err(anyhow::Error::from).and_then(|()| {
                            let mut n = 0;
                            if matches!(a.format, DataFormat::Synthevox | DataFormat::Both) {
                                n = write_synthevox(&dir, job, cfg, appearance)?;
                            }
                            if matches!(a.format, DataFormat::Mcap | DataFormat::Both) {
                                n = write_mcap(&dir.join("scan.mcap"), job, cfg, appearance)?.1;
                            }
                            Ok(n)
                        });
                        match r {
                            Ok(n) => {
                                events.fetch_add(n as usize, Ordering::Relaxed);
                            }
                            Err(e) => failed.push(format!("{}: {e:#}", dir.display())),
                        }
                        pb.inc(1);
                    }
                    failed
                })
            })
            .collect();
        workers.into_iter().flat_map(|w| w.join().expect("worker panicked")).collect()
    });
    pb.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    eprintln!(
        "{}: {} objects ({} categories x {per_category}{}) in {:.1} s on {threads} threads, {} events, {}",
        a.out.display(),
        jobs.len() - failures.len(),
        Category::ALL.len(),
        a.split.map_or(String::new(), |s| format!(", split {}", s.as_str())),
        secs,
        events.load(Ordering::Relaxed),
        if appearance.is_some() { "appearance and sensor drawn per sample".to_string() } else { format!("{}x{}", cfg.width, cfg.height) }
    );
    if let Some(dir) = &a.preview
        && let Some(job) = jobs.first()
    {
        preview(dir, job, cfg, appearance)?;
    }
    if failures.is_empty() {
        Ok(())
    } else {
        for f in &failures {
            eprintln!("failed: {f}");
        }
        Err(anyhow::anyhow!("{} of {} objects failed", failures.len(), jobs.len()).into())
    }
}

/// PNGs of a sample: the rendered first view, the Sobel Pos frames of its scan (through the node's
/// own frame code), and the ground-truth voxels.
fn preview(dir: &Path, job: &Job, base: &SimConfig, appearance: Option<&Appearance>) -> Result<(), CommandError> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let stem = format!("{}_{}", job.category.name(), job.model_id);
    let mut events = Vec::new();
    let Simulated { mesh, occupancy, orbit, cfg } = run_job(prepare(job, base, appearance), |e| events.extend_from_slice(e));
    let cfg = &cfg;
    let mut r = Renderer::new(cfg.width, cfg.height, cfg.fov_deg);
    r.shading = cfg.shading;
    let img = r.render(&mesh, &Camera::orbit(orbit.azimuth_deg.to_radians(), orbit.elevation_deg.to_radians(), cfg.distance));
    let gray = image::GrayImage::from_fn(cfg.width, cfg.height, |x, y| image::Luma([(img[(y * cfg.width + x) as usize] * 255.0) as u8]));
    let p = dir.join(format!("{stem}_view.png"));
    gray.save(&p).with_context(|| format!("writing {}", p.display()))?;
    let mut node = Config::default();
    node.frame.size = [0, 0];
    let (scans, _) = crate::framing::scans_offline(&node.framing(), dataset::events_to_packets(&events, cfg.width, cfg.height));
    if let Some(scan) = scans.first() {
        let p = dir.join(format!("{stem}_sobel_pos.png"));
        crate::viz::contact_sheet(scan).save(&p).with_context(|| format!("writing {}", p.display()))?;
    }
    let p = dir.join(format!("{stem}_voxels.png"));
    crate::viz::voxel_image(GRID, |i| (occupancy[i] != 0).then_some([200, 200, 200])).save(&p).with_context(|| format!("writing {}", p.display()))?;
    eprintln!("preview: {}/{stem}_{{view,sobel_pos,voxels}}.png", dir.display());
    Ok(())
}
