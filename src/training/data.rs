//! Training and evaluation data: dataset samples through the node's own framing chain
//! ([`crate::framing`], from [`InputSpec::framing`]) into network inputs, on worker threads; a cache of
//! those inputs per dataset and input spec, so an epoch costs only the network; and the exact
//! quarter-turn augmentation.

use crate::model::{GRID, InputSpec, ModelError, VOXELS, scan_input};
use crate::codec::Event;
use crate::dataset::generate::StoredInputs;
use crate::dataset::{Dataset, Entry, INPUTS_FILE, Split, events_to_packets, read_inputs, read_voxels};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// One sample, ready for the network.
#[derive(Debug, Clone)]
pub struct Sample {
    pub entry: Entry,
    /// [`InputSpec::len`] values: C x T' x H x W.
    pub input: Vec<f32>,
    /// 32^3 occupancy, 0/1, index (x*32 + y)*32 + z.
    pub target: Vec<u8>,
}

impl Sample {
    /// Category name (the synset when unknown).
    pub fn category(&self) -> String {
        self.entry.category().map_or_else(|| self.entry.synset.clone(), |c| c.name().to_string())
    }
}

/// A sample's scan may miss at most 1 / this of its frames at its end.
const MISSING_SHARE: usize = 20;

/// Reads one sample: its stored input for `spec` where it has one ([`INPUTS_FILE`]), else its
/// first scan as network input; and its ground truth.
pub fn load_sample(ds: &Dataset, e: &Entry, spec: &InputSpec) -> Result<Sample, ModelError> {
    let dir = ds.sample_dir(e);
    if dir.join(INPUTS_FILE).exists() {
        let stored = read_inputs(&dir)?;
        let want = spec_table(spec);
        if let Some(k) = stored.specs.iter().position(|s| *s == want) {
            let input = stored.data[k * spec.len()..][..spec.len()].iter().map(|&v| f32::from(v) / 255.0).collect();
            return Ok(Sample { entry: e.clone(), input, target: read_voxels(&dir.join("model_normalized.npz"))? });
        }
    }
    let rec = ds.recording(e)?;
    let input = input_from_events(&rec.events, rec.sensor, rec.revolution_ns, spec, &dir)?;
    Ok(Sample { entry: e.clone(), input, target: rec.ground_truth.expect("recording() checks it") })
}

/// An input spec as a sample's `sample.toml` lists it.
fn spec_table(spec: &InputSpec) -> toml::Table {
    toml::Table::try_from(spec).expect("an input spec is a TOML table")
}

/// The network input of the first scan of `source`'s events, framed as the node frames it.
pub fn input_from_events(events: &[Event], (w, h): (u32, u32), revolution_ns: Option<u64>, spec: &InputSpec, source: &Path) -> Result<Vec<f32>, ModelError> {
    // The window grid starts at the first event, which may come a window or two after the
    // revolution began: the last windows of such a scan, which never opened, are empty frames.
    let framing = crate::framing::FramingConfig { partial: crate::scan::PartialScan::Pad, ..spec.framing().with_revolution(revolution_ns) };
    let (scans, _) = crate::framing::scans_offline(&framing, events_to_packets(events, w, h), 1);
    let scan = scans.first().filter(|s| s.padded <= spec.frames / MISSING_SHARE).ok_or_else(|| ModelError::NoScan { path: source.into(), frames: spec.frames })?;
    scan_input(scan, spec)
}

/// What [`DataFormat::Inputs`](crate::dataset::generate::DataFormat::Inputs) stores for `specs`:
/// each input in 8 bits (a step of 1/255; the inputs lie in [0, 1]).
pub fn stored_inputs(specs: &[InputSpec], events: &[Event], sensor: (u32, u32), revolution_ns: u64) -> Result<StoredInputs, String> {
    let first = specs.first().ok_or("no input spec")?;
    let mut data = Vec::with_capacity(specs.len() * first.len());
    for spec in specs {
        if (spec.channels(), spec.depth(), spec.size) != (first.channels(), first.depth(), first.size) {
            return Err(format!("input specs of different shapes ({:?} and {:?}) cannot share one array", first.mode, spec.mode));
        }
        let input = input_from_events(events, sensor, Some(revolution_ns), spec, Path::new("the simulated scan")).map_err(|e| e.to_string())?;
        data.extend(input.iter().map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8));
    }
    Ok(StoredInputs { specs: specs.iter().map(spec_table).collect(), shape: [first.channels(), first.depth(), first.size, first.size], data })
}

/// Which samples to load: `split` of `ds` (at most `limit`), as `spec` frames them, on `workers`
/// threads.
#[derive(Clone, Copy)]
pub struct SplitLoad<'a> {
    pub ds: &'a Dataset,
    pub split: Split,
    pub spec: &'a InputSpec,
    pub limit: Option<usize>,
    pub workers: usize,
}

impl SplitLoad<'_> {
    fn entries(&self) -> Vec<&Entry> {
        self.ds.split(self.split).take(self.limit.unwrap_or(usize::MAX)).collect()
    }

    /// Through the node's framing, in split order; `tick` is called once per sample. Unreadable
    /// samples are returned as errors naming them, never skipped silently.
    pub fn uncached(&self, tick: &(dyn Fn() + Sync)) -> (Vec<Sample>, Vec<String>) {
        load_split(self.ds, &self.entries(), self.spec, self.workers, tick)
    }

    /// Where these inputs are cached: `<root>/.evox-cache/<split>-<key>.bin`, `key` a hash of the
    /// cache format, the input spec, and every sample's name and file sizes and times, so a changed
    /// spec or dataset gets a new file.
    pub fn cache_path(&self) -> PathBuf {
        self.cache_path_of(&self.entries())
    }

    fn cache_path_of(&self, entries: &[&Entry]) -> PathBuf {
        let mut h = Fnv::default();
        h.write(b"evox input cache v2");
        h.write(toml::to_string(self.spec).expect("spec serialises").as_bytes());
        for e in entries {
            h.write(e.synset.as_bytes());
            h.write(e.model_id.as_bytes());
            for f in self.ds.sample_files(e) {
                if let Ok(m) = std::fs::metadata(&f) {
                    h.write(f.to_string_lossy().as_bytes());
                    h.write(&m.len().to_le_bytes());
                    let t = m.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos());
                    h.write(&t.to_le_bytes());
                }
            }
        }
        self.ds.root.join(".evox-cache").join(format!("{}-{:016x}.bin", self.split.as_str(), h.0))
    }

    /// As [`Self::uncached`], through the cache: read when it exists for this dataset and spec,
    /// else built and written (best effort: a read-only dataset is loaded every time, with a
    /// warning).
    pub fn cached(&self, tick: &(dyn Fn() + Sync)) -> (Vec<Sample>, Vec<String>) {
        let entries = self.entries();
        let path = self.cache_path_of(&entries);
        match read_cache(&path, &entries, self.spec) {
            Ok(samples) => {
                tracing::info!("{}: {} {} samples from the input cache", path.display(), samples.len(), self.split.as_str());
                for _ in &samples {
                    tick();
                }
                return (samples, Vec::new());
            }
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => tracing::warn!("{}: {e}; rebuilding it", path.display()),
            Err(_) => {}
        }
        let (samples, errors) = load_split(self.ds, &entries, self.spec, self.workers, tick);
        if errors.is_empty()
            && let Err(e) = write_cache(&path, &samples)
        {
            tracing::warn!("{}: input cache not written ({e}); the next run loads the samples again", path.display());
        }
        (samples, errors)
    }

    /// [`Self::cached`] as one result: every sample, or an error naming each that failed; an
    /// empty split is an error too.
    pub fn all(&self, tick: &(dyn Fn() + Sync)) -> Result<Vec<Sample>, ModelError> {
        let (samples, errors) = self.cached(tick);
        if !errors.is_empty() {
            return Err(ModelError::Samples { split: self.split.as_str(), errors });
        }
        if samples.is_empty() {
            return Err(ModelError::NoSamples { data: self.ds.root.clone(), split: self.split.as_str() });
        }
        Ok(samples)
    }
}

fn load_split(ds: &Dataset, entries: &[&Entry], spec: &InputSpec, workers: usize, tick: &(dyn Fn() + Sync)) -> (Vec<Sample>, Vec<String>) {
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<Result<Sample, ModelError>>>> = entries.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..workers.max(1) {
            s.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(e) = entries.get(k) else { break };
                    *slots[k].lock().expect("slot") = Some(load_sample(ds, e, spec));
                    tick();
                }
            });
        }
    });
    let (mut samples, mut errors) = (Vec::new(), Vec::new());
    for slot in slots {
        match slot.into_inner().expect("slot").expect("every slot filled") {
            Ok(s) => samples.push(s),
            Err(e) => errors.push(e.to_string()),
        }
    }
    (samples, errors)
}

/// FNV-1a, 64 bit: a hash that stays the same across Rust versions and machines.
struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
        self.0 = (self.0 ^ 0xff).wrapping_mul(0x0100_0000_01b3); // field separator
    }
}

const CACHE_MAGIC: &[u8; 8] = b"EVXCACH1";

fn write_cache(path: &Path, samples: &[Sample]) -> std::io::Result<()> {
    let dir = path.parent().expect("cache file in a folder");
    std::fs::create_dir_all(dir)?;
    let mut tmp = tempfile::NamedTempFile::new_in(dir)?;
    {
        let mut w = std::io::BufWriter::new(tmp.as_file_mut());
        w.write_all(CACHE_MAGIC)?;
        w.write_all(&(samples.len() as u64).to_le_bytes())?;
        for s in samples {
            w.write_all(&(s.input.len() as u64).to_le_bytes())?;
            for v in &s.input {
                w.write_all(&v.to_le_bytes())?;
            }
            w.write_all(&s.target)?;
        }
        w.flush()?;
    }
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

fn read_cache(path: &Path, entries: &[&Entry], spec: &InputSpec) -> std::io::Result<Vec<Sample>> {
    let bad = |what: &str| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("not an evox input cache ({what})"));
    let mut r = std::io::BufReader::new(std::fs::File::open(path)?);
    let mut head = [0u8; 16];
    r.read_exact(&mut head)?;
    if &head[..8] != CACHE_MAGIC {
        return Err(bad("magic"));
    }
    if u64::from_le_bytes(head[8..].try_into().expect("8 bytes")) != entries.len() as u64 {
        return Err(bad("sample count"));
    }
    let mut samples = Vec::with_capacity(entries.len());
    let mut bytes = vec![0u8; spec.len() * 4];
    for e in entries {
        let mut n = [0u8; 8];
        r.read_exact(&mut n)?;
        if u64::from_le_bytes(n) != spec.len() as u64 {
            return Err(bad("input length"));
        }
        r.read_exact(&mut bytes)?;
        let input = bytes.chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes"))).collect();
        let mut target = vec![0u8; VOXELS];
        r.read_exact(&mut target)?;
        samples.push(Sample { entry: (*e).clone(), input, target });
    }
    Ok(samples)
}

/// The mirror augmentation of a scan ([`crate::model::mirror_input`]), from its input in the
/// opposite polarity (`partner`): the mirrored object's input, and the label mirrored to match.
pub fn mirror_sample(partner: &[f32], target: &[u8], spec: &InputSpec) -> (Vec<f32>, Vec<u8>) {
    (crate::model::mirror_input(partner, spec), crate::sim::mesh::mirror_grid_x(target, GRID))
}

/// The exact augmentation of a one-revolution scan: the input as the scan started `k` quarter
/// turns later ([`crate::model::turn_input`]) and the label turned by -k quarter turns to match.
/// Needs `spec.depth()` to be a multiple of 4 ([`InputSpec::quarter_turns_divide`]).
pub fn turn_sample(input: &[f32], target: &[u8], spec: &InputSpec, k: usize) -> (Vec<f32>, Vec<u8>) {
    (crate::model::turn_input(input, spec, k), crate::sim::mesh::turn_grid_about_y(target, GRID, -((k % 4) as i32)))
}
