//! Recordings and datasets made with the simulator: one object per [`Job`], written as an MCAP
//! recording (EVT3 packets, ground truth, everything drawn as metadata) or in the SynthEVox3D
//! layout, a whole dataset on a pool of threads.

use crate::sim::mesh::Mesh;
use crate::sim::{Appearance, Category, Orbit, Rng, SimConfig, simulate as run_sim};
use crate::codec::Event;
use super::{self as dataset, DatasetError, Entry, GRID, Split};
use crate::msgs::VoxelGrid;
use crate::recording::sink::EventPacketRecorder;
use crate::publish::SinkError;
use crate::recording::{McapWriter, partial_path};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Why a recording or a dataset could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GenerateError {
    #[error("{path}: {source}")]
    Write { path: PathBuf, source: SinkError },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The request selects no object at all.
    #[error("{per_category} per category has no {split} objects (the split is 80/10/10 per category; ask for at least 10 per category)")]
    NoObjects { per_category: usize, split: &'static str },
    #[error("{} of {total} objects failed:\n  {}", .failures.len(), .failures.join("\n  "))]
    Failed { total: usize, failures: Vec<String> },
}

pub type Result<T, E = GenerateError> = std::result::Result<T, E>;

/// What a dataset sample is written as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DataFormat {
    /// events.npz + model_normalized.npz (the SynthEVox3D layout).
    Synthevox,
    /// scan.mcap: EVT3 EventPackets + ground truth + metadata.
    Mcap,
    Both,
    /// Only what training reads: inputs.npz (the network inputs of the scan, as the node frames
    /// its recording, in 8 bits), model_normalized.npz and sample.toml (the settings drawn); no
    /// events on disk, so a sample costs tens of kilobytes instead of megabytes.
    Inputs,
}

/// The network inputs of one sample, as [`DataFormat::Inputs`] stores them: `data` holds
/// `specs.len()` arrays of `shape` (C x T x H x W), each value the input times 255, rounded.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredInputs {
    /// Each array's input spec, as the loader compares it (a TOML table).
    pub specs: Vec<toml::Table>,
    pub shape: [usize; 4],
    pub data: Vec<u8>,
}

/// Makes a sample's [`StoredInputs`] from its events as a recording would hold them, its sensor
/// size and the turntable's period (ns). Given by whoever knows the network's input (training):
/// the dataset only stores the arrays.
pub type InputMaker<'a> = dyn Fn(&[Event], (u32, u32), u64) -> std::result::Result<StoredInputs, String> + Sync + 'a;

/// One object to simulate.
#[derive(Debug, Clone)]
pub struct Job {
    pub category: Category,
    pub model_id: String,
    pub split: Split,
    pub seed: u64,
    /// A user's mesh instead of the category's procedural object.
    pub mesh: Option<Mesh>,
}

impl Job {
    /// Object `index` of `per_category` procedural ones of `category` in the dataset of `seed`.
    pub fn procedural(category: Category, index: usize, per_category: usize, seed: u64) -> Self {
        let k = (category as usize * 1_000_000 + index) as u64;
        Self { category, model_id: format!("evox{seed}_{index:04}"), split: Split::of_index(index, per_category), seed: Rng::derive(seed, k).next_u64(), mesh: None }
    }
}

fn ground_truth(occupancy: &[u8], seq: u64, start_ns: u64, end_ns: u64) -> VoxelGrid {
    VoxelGrid::cube("object", seq, (start_ns, end_ns), GRID, 0.5, occupancy.to_vec(), Vec::new(), "ground-truth")
}

/// One simulated object: its mesh, ground truth, the settings drawn for it and the pose used.
pub struct Simulated {
    pub mesh: Mesh,
    pub occupancy: Vec<u8>,
    pub cfg: SimConfig,
    pub orbit: Orbit,
}

/// A job's object and settings before its scan. With `appearance`, the sample's look and sensor
/// are drawn from their own sub-stream of the job's seed.
pub fn prepare(job: &Job, base: &SimConfig, appearance: Option<&Appearance>) -> (Mesh, SimConfig, Rng) {
    let mut rng = Rng::new(job.seed);
    let mut mesh = job.mesh.clone().unwrap_or_else(|| job.category.generate(&mut rng));
    let cfg = match appearance {
        Some(a) => a.draw(base, &mut mesh, &mut Rng::derive(job.seed, 0xA99E)),
        None => base.clone(),
    };
    (mesh, cfg, rng)
}

/// Simulates a prepared job; events go to `emit` step by step.
pub fn run_job((mesh, cfg, mut rng): (Mesh, SimConfig, Rng), emit: impl FnMut(&[Event])) -> Simulated {
    let occupancy = mesh.voxelize(GRID);
    let orbit = run_sim(&mesh, &cfg, &mut rng, emit);
    Simulated { mesh, occupancy, cfg, orbit }
}

/// Writes one recording: EVT3 EventPackets (1 ms) on /event_camera/events, the ground truth on
/// /evox/ground_truth at the end of every revolution, object and camera as metadata. `progress`
/// hears (render steps done, of) after every step.
pub fn write_mcap(path: &Path, job: &Job, base: &SimConfig, appearance: Option<&Appearance>, progress: &dyn Fn(u64, u64)) -> Result<(Vec<u8>, u64)> {
    let err = |source| GenerateError::Write { path: path.into(), source };
    let mut w = McapWriter::create(path).map_err(err)?;
    let prepared = prepare(job, base, appearance);
    let cfg = &prepared.1.clone();
    let mut rec = EventPacketRecorder::new(&mut w, "/event_camera/events", cfg.width, cfg.height, 1_000_000, "event_camera").map_err(err)?;
    let gt = w.channel::<VoxelGrid>("/evox/ground_truth").map_err(err)?;
    let (mut n, mut steps, total) = (0u64, 0u64, cfg.steps());
    let mut result = Ok(());
    let Simulated { occupancy, orbit, mesh, .. } = run_job(prepared, |events| {
        steps += 1;
        progress(steps, total);
        n += events.len() as u64;
        if result.is_ok() {
            result = rec.push(&mut w, events);
        }
    });
    result.map_err(err)?;
    rec.flush(&mut w).map_err(err)?;
    let rev_ns = (cfg.revolution_s * 1e9) as u64;
    for r in 0..u64::from(cfg.revolutions) {
        w.write(gt, (r + 1) * rev_ns, &ground_truth(&occupancy, r, r * rev_ns, (r + 1) * rev_ns)).map_err(err)?;
    }
    w.metadata("evox.simulation", simulation_metadata(job, cfg, &orbit, &mesh, appearance.is_some())).map_err(err)?;
    w.finish().map_err(err)?;
    Ok((occupancy, n))
}

/// Everything drawn for a sample, as the recording's `evox.simulation` metadata and an inputs
/// sample's `sample.toml` record it.
fn simulation_metadata(job: &Job, cfg: &SimConfig, orbit: &Orbit, mesh: &Mesh, random: bool) -> BTreeMap<String, String> {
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
        ("roll_deg", format!("{:.4}", cfg.roll_deg)),
        ("offset", format!("{:.4},{:.4}", cfg.offset[0], cfg.offset[1])),
        ("render_hz", cfg.render_hz.to_string()),
        ("threshold", cfg.events.threshold.to_string()),
        ("threshold_sigma", cfg.events.threshold_sigma.to_string()),
        ("shot_noise_hz", cfg.events.shot_hz.to_string()),
        ("leak_hz", cfg.events.leak_hz.to_string()),
        ("refractory_us", (cfg.events.refractory_ns as f64 / 1e3).to_string()),
        ("appearance", if random { "random" } else { "fixed" }.to_string()),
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
    meta
}

pub fn write_synthevox(dir: &Path, job: &Job, base: &SimConfig, appearance: Option<&Appearance>) -> Result<u64> {
    let mut events = Vec::new();
    let sim = run_job(prepare(job, base, appearance), |e| events.extend_from_slice(e));
    let (ev, vox) = (dir.join("events.npz"), dir.join("model_normalized.npz"));
    dataset::write_events(&partial_path(&ev), &events)?;
    dataset::write_voxels(&partial_path(&vox), &sim.occupancy, GRID)?;
    commit_partial(&ev)?;
    commit_partial(&vox)?;
    Ok(events.len() as u64)
}

/// The events as a recording gives them back: EVT3 keeps microseconds, and within one it
/// lists events by row, polarity and column (the encoder's order, which the decoder keeps).
fn as_recorded(events: &mut [Event]) {
    for e in events.iter_mut() {
        e.t -= e.t % 1000;
    }
    events.sort_unstable_by_key(|e| (e.t, e.y, e.p, e.x));
}

/// Writes one [`DataFormat::Inputs`] sample: the object simulated in memory, its events given to
/// `make` as the recording would hold them, and only the inputs, the ground truth and what was
/// drawn written out. Returns the number of events.
pub fn write_inputs(dir: &Path, job: &Job, base: &SimConfig, appearance: Option<&Appearance>, make: &InputMaker) -> Result<u64> {
    let mut events = Vec::new();
    let sim = run_job(prepare(job, base, appearance), |e| events.extend_from_slice(e));
    as_recorded(&mut events);
    let revolution_ns = (sim.cfg.revolution_s * 1e9) as u64;
    let inputs = make(&events, (sim.cfg.width, sim.cfg.height), revolution_ns).map_err(|message| DatasetError::Format { path: dir.into(), message })?;
    let (inp, vox, meta) = (dir.join(dataset::INPUTS_FILE), dir.join("model_normalized.npz"), dir.join(dataset::SAMPLE_FILE));
    dataset::write_inputs(&partial_path(&inp), &inputs)?;
    dataset::write_voxels(&partial_path(&vox), &sim.occupancy, GRID)?;
    let info = dataset::SampleInfo { simulation: simulation_metadata(job, &sim.cfg, &sim.orbit, &sim.mesh, appearance.is_some()), inputs: inputs.specs };
    let text = toml::to_string_pretty(&info).map_err(|e| DatasetError::Format { path: meta.clone(), message: e.to_string() })?;
    std::fs::write(partial_path(&meta), text).map_err(|source| GenerateError::Io { path: meta.clone(), source })?;
    for f in [&inp, &vox, &meta] {
        commit_partial(f)?;
    }
    Ok(events.len() as u64)
}

/// Renames a sample file written under [`crate::recording::partial_path`] (as [`McapWriter`]
/// writes its files) to its name, now that it is whole.
fn commit_partial(path: &Path) -> Result<()> {
    std::fs::rename(partial_path(path), path).map_err(|source| GenerateError::Io { path: path.into(), source })
}

/// Whether a sample's files are all there: each appears under its name only once whole.
fn sample_complete(dir: &Path, format: DataFormat) -> bool {
    let files: &[&str] = match format {
        DataFormat::Mcap => &["scan.mcap"],
        DataFormat::Synthevox => &["events.npz", "model_normalized.npz"],
        DataFormat::Both => &["scan.mcap", "events.npz", "model_normalized.npz"],
        DataFormat::Inputs => &[dataset::INPUTS_FILE, "model_normalized.npz", dataset::SAMPLE_FILE],
    };
    files.iter().all(|f| dir.join(f).is_file())
}

/// One `evox simulate` into a dataset root.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct Request {
    seed: u64,
    per_category: usize,
    /// The only split written, if one was asked for.
    split: Option<String>,
    objects: usize,
}

/// `evox_dataset.toml` beside the split file: how the set was made, ranges included. Its top-level
/// values are the latest request's; `requests` lists every request that wrote into the root, so a
/// set grown in steps (a second seed's train split, say) says so.
#[derive(serde::Serialize)]
struct DatasetInfo<'a> {
    generator: String,
    seed: u64,
    per_category: usize,
    requests: Vec<Request>,
    ground_truth: &'static str,
    revolution_s: f64,
    start_azimuth_deg: f64,
    jitter_deg: f64,
    fov_deg: f64,
    appearance: Option<&'a Appearance>,
}

/// The requests recorded in an earlier `evox_dataset.toml` (none if there is none). A file from
/// before requests were recorded counts as its one top-level request, objects unknown (0).
fn earlier_requests(path: &Path) -> Vec<Request> {
    let Some(info) = crate::text::read(path, crate::text::Syntax::Brackets).ok().and_then(|t| toml::from_str::<toml::Table>(&t).ok()) else {
        return Vec::new();
    };
    if let Some(r) = info.get("requests").and_then(|r| r.clone().try_into().ok()) {
        return r;
    }
    let int = |k: &str| info.get(k).and_then(toml::Value::as_integer).and_then(|v| u64::try_from(v).ok());
    match (int("seed"), int("per_category")) {
        (Some(seed), Some(per_category)) => vec![Request { seed, per_category: per_category as usize, split: None, objects: 0 }],
        _ => Vec::new(),
    }
}

/// A dataset to write: `per_category` procedural objects of every category and `composites`
/// objects of no category (only `split`'s when given), into `out` in the SynthEVox3D layout.
pub struct DatasetRequest<'a> {
    pub out: &'a Path,
    pub seed: u64,
    pub per_category: usize,
    pub composites: usize,
    pub split: Option<Split>,
    pub format: DataFormat,
    pub base: &'a SimConfig,
    pub appearance: Option<&'a Appearance>,
    pub threads: usize,
    /// With [`DataFormat::Inputs`]: what turns a sample's events into its inputs.
    pub inputs: Option<&'a InputMaker<'a>>,
    /// Keep the objects whose files a stopped run finished (they are the same objects: each is
    /// drawn from its own seeded stream) and write only the rest.
    pub resume: bool,
}

impl DatasetRequest<'_> {
    /// The objects this request writes, in order.
    pub fn jobs(&self) -> Vec<Job> {
        let families = Category::ALL.iter().flat_map(|&c| (0..self.per_category).map(move |i| Job::procedural(c, i, self.per_category, self.seed)));
        let composites = (0..self.composites).map(|i| Job::procedural(Category::Composite, i, self.composites, self.seed));
        families
            .chain(composites)
            .filter(|j| self.split.is_none_or(|s| s == j.split))
            .collect()
    }
}

/// What [`generate_dataset`] wrote.
#[derive(Debug, Clone)]
pub struct DatasetSummary {
    pub objects: usize,
    pub events: u64,
    pub seconds: f64,
    /// Objects kept from an earlier run (`resume`).
    pub kept: usize,
    /// The first object written (for previews).
    pub first: Job,
}

/// Writes the dataset of `req`; `tick` is called once per object. The split file gets the rows
/// of the objects written now, beside rows of other objects already there (a test split made
/// after the train split adds to the file); `evox_dataset.toml` records how the set was made.
pub fn generate_dataset(req: &DatasetRequest, tick: &(dyn Fn() + Sync)) -> Result<DatasetSummary> {
    let jobs = req.jobs();
    let Some(first) = jobs.first() else {
        return Err(GenerateError::NoObjects { per_category: req.per_category, split: req.split.map_or("", Split::as_str) });
    };
    std::fs::create_dir_all(req.out).map_err(|source| GenerateError::Io { path: req.out.into(), source })?;
    let mut entries: Vec<Entry> = dataset::Dataset::open(req.out).map(|d| d.entries).unwrap_or_default();
    entries.retain(|e| !jobs.iter().any(|j| j.model_id == e.model_id && j.category.synset() == e.synset));
    entries.extend(jobs.iter().map(|j| Entry { synset: j.category.synset().into(), model_id: j.model_id.clone(), split: j.split }));
    dataset::write_split(req.out, "tiny", &entries)?;
    let info_path = req.out.join("evox_dataset.toml");
    let mut requests = earlier_requests(&info_path);
    let request = Request { seed: req.seed, per_category: req.per_category, split: req.split.map(|s| s.as_str().to_string()), objects: jobs.len() };
    // A resumed request is the one recorded already.
    if !(req.resume && requests.contains(&request)) {
        requests.push(request);
    }
    let info = DatasetInfo {
        generator: format!("evox {} simulate", env!("CARGO_PKG_VERSION")),
        seed: req.seed,
        per_category: req.per_category,
        requests,
        ground_truth: "32^3, surface voxels + filled interior (binvox-like)",
        revolution_s: req.base.revolution_s,
        start_azimuth_deg: req.base.azimuth_deg,
        jitter_deg: req.base.jitter_deg,
        fov_deg: req.base.fov_deg,
        appearance: req.appearance,
    };
    let text = toml::to_string_pretty(&info).expect("dataset info serialises");
    std::fs::write(&info_path, text).map_err(|source| GenerateError::Io { path: info_path.clone(), source })?;
    let next = AtomicUsize::new(0);
    let events = AtomicUsize::new(0);
    let kept = AtomicUsize::new(0);
    let started = std::time::Instant::now();
    let failures: Vec<String> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..req.threads.max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut failed = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(job) = jobs.get(k) else { break };
                        let dir = req.out.join(job.category.synset()).join(&job.model_id);
                        if req.resume && sample_complete(&dir, req.format) {
                            kept.fetch_add(1, Ordering::Relaxed);
                            tick();
                            continue;
                        }
                        let r = std::fs::create_dir_all(&dir).map_err(|source| GenerateError::Io { path: dir.clone(), source }).and_then(|()| {
                            let mut n = 0;
                            if req.format == DataFormat::Inputs {
                                let make = req.inputs.ok_or_else(|| DatasetError::Format { path: dir.clone(), message: "the inputs format needs an input spec to make inputs for".into() })?;
                                n = write_inputs(&dir, job, req.base, req.appearance, make)?;
                            }
                            if matches!(req.format, DataFormat::Synthevox | DataFormat::Both) {
                                n = write_synthevox(&dir, job, req.base, req.appearance)?;
                            }
                            if matches!(req.format, DataFormat::Mcap | DataFormat::Both) {
                                n = write_mcap(&dir.join("scan.mcap"), job, req.base, req.appearance, &|_, _| {})?.1;
                            }
                            Ok(n)
                        });
                        match r {
                            Ok(n) => {
                                events.fetch_add(n as usize, Ordering::Relaxed);
                            }
                            Err(e) => failed.push(e.to_string()),
                        }
                        tick();
                    }
                    failed
                })
            })
            .collect();
        workers.into_iter().flat_map(|w| w.join().expect("worker panicked")).collect()
    });
    if !failures.is_empty() {
        return Err(GenerateError::Failed { total: jobs.len(), failures });
    }
    Ok(DatasetSummary { objects: jobs.len(), events: events.load(Ordering::Relaxed) as u64, seconds: started.elapsed().as_secs_f64(), kept: kept.into_inner(), first: first.clone() })
}
