//! Datasets: the SynthEVox3D layout (written by `evox simulate`, or the real SynthEVox3D-Tiny) and
//! MCAP recordings with ground truth. Samples become scans through the node's own framing code
//! ([`crate::framing`]), so training and serving share one implementation of
//! windows, modes and Sobel.
//!
//! Layout:
//! ```text
//! <root>/<synset>/<model_id>/events.npz            arr_0: float64 (N, 4) = t [s], x, y, polarity +1/-1, sorted by t
//! <root>/<synset>/<model_id>/model_normalized.npz  arr_0: bool (32, 32, 32), index [x][y][z]
//! <root>/data_split/<name>_data_split.csv          rows: synset,model_id,train|val|test
//! ```
//! evox may write `<root>/<synset>/<model_id>/scan.mcap` instead of (or beside) the two .npz files:
//! EVT3 EventPackets on /event_camera/events and the ground truth on /evox/ground_truth
//! (evox_msgs/msg/VoxelGrid). Either form is read; the .npz files win when both exist.

pub mod generate;

use crate::codec::Event;
use crate::sim::Category;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

pub use crate::msgs::GRID;

/// Which part of the data a sample belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Val => "val",
            Self::Test => "test",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim() {
            "train" => Some(Self::Train),
            "val" | "valid" | "validation" => Some(Self::Val),
            "test" => Some(Self::Test),
            _ => None,
        }
    }
    /// The split of sample `i` of `n` in a category: 80 / 10 / 10.
    pub fn of_index(i: usize, n: usize) -> Self {
        let (train, val) = ((n * 8).div_ceil(10), n.div_ceil(10));
        if i < train {
            Self::Train
        } else if i < train + val {
            Self::Val
        } else {
            Self::Test
        }
    }
}

/// One row of the split file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    pub synset: String,
    pub model_id: String,
    pub split: Split,
}

impl Entry {
    pub fn category(&self) -> Option<Category> {
        Category::from_synset(&self.synset)
    }
}

/// Why a dataset file could not be used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    #[error(transparent)]
    Recording(#[from] crate::recording::RecordingError),
}

type Result<T> = std::result::Result<T, DatasetError>;

fn io(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io { path: path.into(), source }
}
fn format(path: &Path, message: impl Into<String>) -> DatasetError {
    DatasetError::Format { path: path.into(), message: message.into() }
}

/// Writes `arr_0` into a zip (.npz) deterministically: fixed timestamps, deflate.
fn write_npz<A: ndarray_npy::WritableElement, D: ndarray::Dimension>(path: &Path, arr: &ndarray::Array<A, D>) -> Result<()> {
    let file = std::fs::File::create(path).map_err(io(path))?;
    let mut npz = ndarray_npy::NpzWriter::new_compressed(std::io::BufWriter::new(file));
    npz.add_array("arr_0", arr).map_err(|e| format(path, e.to_string()))?;
    let mut w = npz.finish().map_err(|e| format(path, e.to_string()))?;
    w.flush().map_err(io(path))
}

/// The `shape` and item size an .npy header declares (`{'descr': '<f8', 'fortran_order': False,
/// 'shape': (N, 4), }`); None where the header has no readable shape.
fn npy_header_shape(header: &str) -> Option<(Vec<u64>, u64)> {
    let after = &header[header.find("'shape'")? + 7..];
    let tuple = &after[after.find('(')? + 1..];
    let tuple = &tuple[..tuple.find(')')?];
    let shape = tuple.split(',').map(str::trim).filter(|s| !s.is_empty()).map(|s| s.trim_end_matches('L').parse().ok()).collect::<Option<Vec<u64>>>()?;
    let descr = header.find("'descr'").map(|i| &header[i + 7..]).and_then(|d| d.split('\'').nth(1)).unwrap_or("");
    let item: u64 = descr.trim_start_matches(|c: char| !c.is_ascii_digit()).parse().unwrap_or(1).max(1);
    Some((shape, item))
}

/// Refuses an `arr_0` whose declared shape needs more bytes than the archive holds for it, before
/// the reader allocates for that shape (a 300-byte file can declare 2^31 x 4 doubles).
fn check_npz_shape<R: Read + Seek>(path: &Path, reader: R) -> Result<()> {
    let bad = |m: String| format(path, m);
    let mut zip = zip::ZipArchive::new(reader).map_err(|e| bad(e.to_string()))?;
    let name = zip.file_names().find(|n| n.trim_end_matches(".npy") == "arr_0").map(String::from).ok_or_else(|| bad("no arr_0".into()))?;
    let mut entry = zip.by_name(&name).map_err(|e| bad(format!("arr_0: {e}")))?;
    let size = entry.size();
    let mut pre = [0u8; 12];
    entry.read_exact(&mut pre[..10]).map_err(|e| bad(format!("arr_0: {e}")))?;
    if &pre[..6] != b"\x93NUMPY" {
        return Err(bad("arr_0 is not an .npy array".into()));
    }
    let (len, start) = if pre[6] == 1 {
        (u64::from(u16::from_le_bytes([pre[8], pre[9]])), 10)
    } else {
        entry.read_exact(&mut pre[10..12]).map_err(|e| bad(format!("arr_0: {e}")))?;
        (u64::from(u32::from_le_bytes([pre[8], pre[9], pre[10], pre[11]])), 12)
    };
    if len > 1 << 20 || start + len > size {
        return Err(bad(format!("arr_0: header of {len} bytes in an entry of {size}")));
    }
    let mut header = vec![0u8; len as usize];
    entry.read_exact(&mut header).map_err(|e| bad(format!("arr_0: {e}")))?;
    let header = String::from_utf8_lossy(&header);
    let (shape, item) = npy_header_shape(&header).ok_or_else(|| bad(format!("arr_0: no shape in header {header:?}")))?;
    let need = shape.iter().try_fold(item, |acc, &d| acc.checked_mul(d));
    match need {
        Some(n) if n <= size - start - len => Ok(()),
        _ => Err(bad(format!("arr_0 declares shape {shape:?} of {item}-byte items, more than the {} bytes it holds", size - start - len))),
    }
}

fn read_npz<A: ndarray_npy::ReadableElement, D: ndarray::Dimension, R: Read + Seek>(path: &Path, mut reader: R) -> Result<ndarray::Array<A, D>> {
    check_npz_shape(path, &mut reader)?;
    reader.seek(std::io::SeekFrom::Start(0)).map_err(io(path))?;
    let mut npz = ndarray_npy::NpzReader::new(reader).map_err(|e| format(path, e.to_string()))?;
    let names = npz.names().map_err(|e| format(path, e.to_string()))?;
    let name = names.iter().find(|n| n.trim_end_matches(".npy") == "arr_0").cloned().ok_or_else(|| format(path, format!("no arr_0 (has {names:?})")))?;
    npz.by_name(&name).map_err(|e| format(path, format!("arr_0: {e}")))
}

/// events.npz: float64 (N, 4) = t [s], x, y, polarity +1/-1.
pub fn write_events(path: &Path, events: &[Event]) -> Result<()> {
    let mut a = ndarray::Array2::<f64>::zeros((events.len(), 4));
    for (mut row, e) in a.rows_mut().into_iter().zip(events) {
        row[0] = e.t as f64 * 1e-9;
        row[1] = f64::from(e.x);
        row[2] = f64::from(e.y);
        row[3] = if e.p { 1.0 } else { -1.0 };
    }
    write_npz(path, &a)
}

/// Reads events.npz. SynthEVox3D-Tiny releases store time in seconds or in microseconds: a 0.5 s
/// scan whose time column spans more than 1000 units is taken to be in microseconds.
pub fn read_events_npz(path: &Path) -> Result<Vec<Event>> {
    let f = std::fs::File::open(path).map_err(io(path))?;
    let a: ndarray::Array2<f64> = read_npz(path, std::io::BufReader::new(f))?;
    if a.ncols() != 4 {
        return Err(format(path, format!("events array has shape {:?}, expected (N, 4)", a.shape())));
    }
    let (t0, t1) = a.column(0).iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &t| (lo.min(t), hi.max(t)));
    let scale = if t1 - t0 > 1000.0 { 1e3 } else { 1e9 };
    let mut out = Vec::with_capacity(a.nrows());
    for (i, r) in a.rows().into_iter().enumerate() {
        let (t, x, y, p) = (r[0], r[1], r[2], r[3]);
        if !(t.is_finite() && t >= 0.0 && (0.0..65536.0).contains(&x) && (0.0..65536.0).contains(&y)) {
            return Err(format(path, format!("row {i}: bad event ({t}, {x}, {y}, {p})")));
        }
        out.push(Event { t: (t * scale).round() as u64, x: x as u16, y: y as u16, p: p > 0.0 });
    }
    Ok(out)
}

/// A [`generate::DataFormat::Inputs`] sample's network inputs: `arr_0`, uint8 (K, C, T, H, W),
/// value = input x 255; `sample.toml` lists the K input specs in order.
pub const INPUTS_FILE: &str = "inputs.npz";
/// Such a sample's description: what the simulator drew, and the specs of its inputs.
pub const SAMPLE_FILE: &str = "sample.toml";

/// `sample.toml`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SampleInfo {
    /// The settings drawn for the sample (the keys of a recording's `evox.simulation` metadata).
    pub simulation: std::collections::BTreeMap<String, String>,
    /// The input spec of each array of `inputs.npz`, in order.
    pub inputs: Vec<toml::Table>,
}

pub fn write_inputs(path: &Path, inputs: &generate::StoredInputs) -> Result<()> {
    let [c, t, h, w] = inputs.shape;
    let a = ndarray::Array5::from_shape_vec((inputs.specs.len(), c, t, h, w), inputs.data.clone()).map_err(|e| format(path, e.to_string()))?;
    write_npz(path, &a)
}

/// Reads `inputs.npz` as [`generate::StoredInputs`], with the specs of `sample.toml` beside it.
pub fn read_inputs(dir: &Path) -> Result<generate::StoredInputs> {
    let (meta, path) = (dir.join(SAMPLE_FILE), dir.join(INPUTS_FILE));
    let text = crate::text::read(&meta, crate::text::Syntax::Brackets).map_err(|e| format(&meta, e.to_string()))?;
    let info: SampleInfo = toml::from_str(&text).map_err(|e| format(&meta, e.message()))?;
    let f = std::fs::File::open(&path).map_err(io(&path))?;
    let a: ndarray::Array5<u8> = read_npz(&path, std::io::BufReader::new(f))?;
    let &[k, c, t, h, w] = a.shape() else { unreachable!("a 5-D array") };
    if k != info.inputs.len() {
        return Err(format(&path, format!("{k} input arrays, but {} lists {} specs", meta.display(), info.inputs.len())));
    }
    Ok(generate::StoredInputs { specs: info.inputs, shape: [c, t, h, w], data: a.into_iter().collect() })
}

/// model_normalized.npz: bool (n, n, n) in [x][y][z] order.
pub fn write_voxels(path: &Path, grid: &[u8], n: usize) -> Result<()> {
    let a = ndarray::Array3::from_shape_vec((n, n, n), grid.iter().map(|&v| v != 0).collect()).map_err(|e| format(path, e.to_string()))?;
    write_npz(path, &a)
}

/// Reads model_normalized.npz (bool, or f32 with non-zero = occupied) as 0/1 bytes.
pub fn read_voxels(path: &Path) -> Result<Vec<u8>> {
    let open = || std::fs::File::open(path).map(std::io::BufReader::new).map_err(io(path));
    let grid: Vec<u8> = match read_npz::<bool, ndarray::Ix3, _>(path, open()?) {
        Ok(a) => a.iter().map(|&b| u8::from(b)).collect(),
        Err(_) => {
            let a: ndarray::Array3<f32> = read_npz(path, open()?)?;
            a.iter().map(|&v| u8::from(v != 0.0)).collect()
        }
    };
    if grid.len() != GRID * GRID * GRID {
        return Err(format(path, format!("voxel grid has {} cells, expected {GRID}^3", grid.len())));
    }
    Ok(grid)
}

/// How a dataset's samples are laid out on disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `<root>/<synset>/<model_id>/...` with split files (module doc).
    SynthEvox3d,
    /// A folder of `.mcap` recordings with ground truth (e.g. from `evox simulate --mesh`): every
    /// file is a test sample named by its file stem.
    Recordings,
}

/// A dataset in the SynthEVox3D layout, or a folder of recordings.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub root: PathBuf,
    pub entries: Vec<Entry>,
    pub layout: Layout,
}

impl Dataset {
    /// Reads every `data_split/*_data_split.csv` under `root` (header optional); a folder without
    /// `data_split/` that holds `.mcap` files opens as [`Layout::Recordings`].
    pub fn open(root: &Path) -> Result<Self> {
        let dir = root.join("data_split");
        if !dir.exists() && root.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(root)
                .map_err(io(root))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect();
            files.sort();
            if !files.is_empty() {
                let entries = files
                    .iter()
                    .map(|f| Entry {
                        synset: f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
                        model_id: f.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
                        split: Split::Test,
                    })
                    .collect();
                return Ok(Self { root: root.into(), entries, layout: Layout::Recordings });
            }
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(io(&dir))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.to_string_lossy().ends_with("_data_split.csv"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(format(&dir, "no *_data_split.csv file"));
        }
        let mut entries = Vec::new();
        for f in files {
            let text = crate::text::read(&f, crate::text::Syntax::Flat).map_err(|e| format(&f, e.to_string()))?;
            for (n, line) in text.lines().enumerate() {
                let cols: Vec<&str> = line.split(',').map(str::trim).collect();
                if line.trim().is_empty() || (n == 0 && cols.first() == Some(&"synset")) {
                    continue;
                }
                let [synset, model_id, split] = cols[..] else {
                    return Err(format(&f, format!("line {}: expected synset,model_id,split", n + 1)));
                };
                let split = Split::parse(split).ok_or_else(|| format(&f, format!("line {}: unknown split {split:?}", n + 1)))?;
                for id in [synset, model_id] {
                    let mut parts = Path::new(id).components();
                    if !matches!((parts.next(), parts.next()), (Some(std::path::Component::Normal(_)), None)) {
                        return Err(format(&f, format!("line {}: {id:?} is not a name inside the dataset root", n + 1)));
                    }
                }
                entries.push(Entry { synset: synset.into(), model_id: model_id.into(), split });
            }
        }
        Ok(Self { root: root.into(), entries, layout: Layout::SynthEvox3d })
    }

    pub fn split(&self, split: Split) -> impl Iterator<Item = &Entry> {
        self.entries.iter().filter(move |e| e.split == split)
    }

    /// A sample's folder (its recording file in [`Layout::Recordings`]). Ids are names inside the
    /// root, never paths out of it.
    pub fn sample_dir(&self, e: &Entry) -> PathBuf {
        match self.layout {
            Layout::SynthEvox3d => self.root.join(&e.synset).join(&e.model_id),
            Layout::Recordings => self.root.join(&e.model_id),
        }
    }

    /// The files a sample is read from (those that exist).
    pub fn sample_files(&self, e: &Entry) -> Vec<PathBuf> {
        let dir = self.sample_dir(e);
        match self.layout {
            Layout::Recordings => vec![dir],
            Layout::SynthEvox3d => ["events.npz", "model_normalized.npz", "scan.mcap", INPUTS_FILE, SAMPLE_FILE].iter().map(|f| dir.join(f)).filter(|p| p.exists()).collect(),
        }
    }

    /// A sample's events, sensor size (from the MCAP, else SynthEVox3D's 512x512) and ground
    /// truth, read once: `events.npz` + `model_normalized.npz` where present, else `scan.mcap`.
    pub fn recording(&self, e: &Entry) -> Result<Recording> {
        let dir = self.sample_dir(e);
        if self.layout == Layout::Recordings {
            let rec = read_recording(&dir)?;
            if rec.ground_truth.is_none() {
                return Err(format(&dir, "no /evox/ground_truth message"));
            }
            return Ok(rec);
        }
        let npz = dir.join("events.npz");
        if npz.exists() {
            let ground_truth = Some(read_voxels(&dir.join("model_normalized.npz"))?);
            return Ok(Recording { events: read_events_npz(&npz)?, sensor: SYNTHEVOX_SENSOR, ground_truth, revolution_ns: Some(SYNTHEVOX_REVOLUTION_NS) });
        }
        let path = dir.join("scan.mcap");
        if !path.exists() && dir.join(INPUTS_FILE).exists() {
            return Err(format(&dir, format!("holds network inputs only ({INPUTS_FILE}, for the specs {SAMPLE_FILE} lists): no events to frame otherwise")));
        }
        let rec = read_recording(&path)?;
        if rec.ground_truth.is_none() {
            return Err(format(&path, "no /evox/ground_truth message"));
        }
        Ok(rec)
    }
}

/// Sensor size of SynthEVox3D's event files, which do not record it.
pub const SYNTHEVOX_SENSOR: (u32, u32) = (512, 512);
/// SynthEVox3D's turntable period: one revolution in 0.5 s.
pub const SYNTHEVOX_REVOLUTION_NS: u64 = 500_000_000;

/// An MCAP recording read whole: decoded events, sensor size, and the first ground-truth grid.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub events: Vec<Event>,
    pub sensor: (u32, u32),
    pub ground_truth: Option<Vec<u8>>,
    /// The turntable's period, from the ground truth's scan span (SynthEVox3D: 0.5 s).
    pub revolution_ns: Option<u64>,
}

/// Reads a recording's events (first event stream, any encoding evox decodes) and ground truth.
pub fn read_recording(path: &Path) -> Result<Recording> {
    use crate::codec::{Encoding, EventVec, StreamDecoder};
    use crate::recording::{EventSchema, McapFile, message_to_packets};
    let file = McapFile::open(path)?;
    let mut rec = Recording::default();
    let mut decoder: Option<(String, StreamDecoder)> = None;
    let mut sink = EventVec::new();
    for m in file.messages()? {
        let m = m?;
        let schema = m.schema();
        if schema == <crate::msgs::VoxelGrid as crate::msgs::RosMessage>::NAME {
            if rec.ground_truth.is_none() {
                let g = ground_truth_grid(path, &m.data)?;
                let span = crate::msgs::time_to_ns(&g.scan_end).saturating_sub(crate::msgs::time_to_ns(&g.scan_start));
                rec.revolution_ns = (span > 0).then_some(span);
                rec.ground_truth = Some(g.occupancy);
            }
            continue;
        }
        let Some(es) = EventSchema::from_name(schema) else { continue };
        for p in message_to_packets(es, m.topic(), &m.data, m.log_time).map_err(|e| format(path, format!("{}: {e}", m.topic())))? {
            let enc = Encoding::parse(&p.encoding).map_err(|e| format(path, e.to_string()))?;
            let (topic, d) = decoder.get_or_insert_with(|| (p.stream.clone(), StreamDecoder::new(enc, p.width, p.height)));
            if *topic != p.stream {
                continue; // a second event stream: not this sample's
            }
            rec.sensor = (p.width, p.height);
            d.decode(&p.payload, p.time_base_ns, &mut sink).map_err(|e| format(path, e.to_string()))?;
        }
    }
    if decoder.is_none() {
        return Err(format(path, "no event messages"));
    }
    rec.events = sink.events;
    Ok(rec)
}

/// A ground-truth VoxelGrid message, checked to be 32^3.
fn ground_truth_grid(path: &Path, cdr: &[u8]) -> Result<crate::msgs::VoxelGrid> {
    let g = crate::msgs::VoxelGrid::from_cdr(cdr).map_err(|e| format(path, format!("ground truth: {e}")))?;
    if (g.size_x, g.size_y, g.size_z) != (GRID as u32, GRID as u32, GRID as u32) || g.occupancy.len() != GRID * GRID * GRID {
        return Err(format(path, format!("ground truth is {}x{}x{}, expected {GRID}^3", g.size_x, g.size_y, g.size_z)));
    }
    Ok(g)
}

/// The first ground-truth VoxelGrid of a recording, if it has one.
pub fn read_ground_truth(path: &Path) -> Result<Option<Vec<u8>>> {
    for m in crate::recording::McapFile::open(path)?.messages()? {
        let m = m?;
        if m.schema() == <crate::msgs::VoxelGrid as crate::msgs::RosMessage>::NAME {
            return ground_truth_grid(path, &m.data).map(|g| Some(g.occupancy));
        }
    }
    Ok(None)
}

/// Writes `data_split/<name>_data_split.csv`.
pub fn write_split(root: &Path, name: &str, entries: &[Entry]) -> Result<()> {
    let dir = root.join("data_split");
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let path = dir.join(format!("{name}_data_split.csv"));
    let mut text = String::from("synset,model_id,split\n");
    for e in entries {
        text.push_str(&format!("{},{},{}\n", e.synset, e.model_id, e.split.as_str()));
    }
    std::fs::write(&path, text).map_err(io(&path))
}

/// Events as `mono` packets (at most `per_packet` events, within 4.29 s of their time base), the
/// form every decoder path of the node accepts.
pub fn events_to_packets(events: &[Event], width: u32, height: u32) -> Vec<crate::payload::SourcePacket> {
    crate::codec::mono::pack(events, 1 << 16)
        .into_iter()
        .enumerate()
        .map(|(k, (base, payload))| crate::payload::SourcePacket {
            stream: "dataset".into(),
            encoding: "mono".into(),
            width,
            height,
            seq: k as u64 + 1,
            time_base_ns: base,
            log_time_ns: base,
            stamp_ns: 0,
            big_endian: false,
            new_stream: false,
            payload,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_truth_written_before_the_crop_fields_still_reads() {
        // The shipped recording's ground truth is a VoxelGrid of the layout before crop_x..height.
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("recordings/default.mcap");
        let file = crate::recording::McapFile::open(&path).unwrap();
        let m = file.messages().unwrap().map(|m| m.unwrap()).find(|m| m.topic() == "/evox/ground_truth").unwrap();
        assert!(crate::msgs::from_cdr::<crate::msgs::VoxelGrid>(&m.data).is_err(), "the recording is of the current layout: this test no longer tests the old one");
        let grid = read_ground_truth(&path).unwrap().unwrap();
        assert_eq!(grid.len(), GRID * GRID * GRID);
        assert!(grid.iter().filter(|&&v| v == 1).count() > 500);
    }

    #[test]
    fn split_of_index_is_80_10_10() {
        let count = |s| (0..80).filter(|&i| Split::of_index(i, 80) == s).count();
        assert_eq!((count(Split::Train), count(Split::Val), count(Split::Test)), (64, 8, 8));
    }

    /// An .npz holding one `arr_0.npy` with this header dict and `data` after it.
    fn npz_with_header(path: &Path, dict: &str, data: &[u8]) {
        let mut header = dict.to_string();
        while !(10 + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut npy = b"\x93NUMPY\x01\x00".to_vec();
        npy.extend_from_slice(&(header.len() as u16).to_le_bytes());
        npy.extend_from_slice(header.as_bytes());
        npy.extend_from_slice(data);
        let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
        zip.start_file("arr_0.npy", zip::write::SimpleFileOptions::default()).unwrap();
        zip.write_all(&npy).unwrap();
        zip.finish().unwrap();
    }

    #[test]
    fn an_npz_whose_shape_the_file_cannot_hold_is_refused_before_allocation() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("events.npz");
        // The reported file: about 300 bytes declaring (2^31, 4) float64, i.e. 64 GiB.
        npz_with_header(&p, "{'descr': '<f8', 'fortran_order': False, 'shape': (2147483648, 4), }", &[0; 64]);
        assert!(std::fs::metadata(&p).unwrap().len() < 400);
        let e = read_events_npz(&p).unwrap_err().to_string();
        assert!(e.contains("events.npz") && e.contains("declares shape [2147483648, 4] of 8-byte items, more than the 64 bytes it holds"), "{e}");
        // Dimensions whose product overflows u64 too.
        npz_with_header(&p, "{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296, 4), }", &[]);
        assert!(read_events_npz(&p).unwrap_err().to_string().contains("declares shape"));
        // The same header with the data there reads.
        let rows: Vec<u8> = [0.0f64, 1.0, 2.0, 1.0, 0.001, 3.0, 4.0, -1.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        npz_with_header(&p, "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 4), }", &rows);
        let ev = read_events_npz(&p).unwrap();
        assert_eq!(ev, vec![Event { t: 0, x: 1, y: 2, p: true }, Event { t: 1_000_000, x: 3, y: 4, p: false }]);
    }

    #[test]
    fn split_rows_that_point_outside_the_root_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let ok = Entry { synset: "02691156".into(), model_id: "a".into(), split: Split::Test };
        for bad in ["../../etc", "/abs", "a/b", ".."] {
            write_split(dir.path(), "tiny", &[ok.clone(), Entry { model_id: bad.into(), ..ok.clone() }]).unwrap();
            let e = Dataset::open(dir.path()).unwrap_err().to_string();
            assert!(e.contains("line 3") && e.contains("not a name inside the dataset root"), "{bad}: {e}");
        }
        write_split(dir.path(), "tiny", std::slice::from_ref(&ok)).unwrap();
        assert_eq!(Dataset::open(dir.path()).unwrap().entries, vec![ok]);
    }

    #[test]
    fn a_folder_of_recordings_opens_as_test_samples_named_by_file() {
        let dir = tempfile::tempdir().unwrap();
        for f in ["b.mcap", "a.mcap", "notes.txt"] {
            std::fs::write(dir.path().join(f), b"").unwrap();
        }
        let ds = Dataset::open(dir.path()).unwrap();
        assert_eq!(ds.layout, Layout::Recordings);
        assert_eq!(ds.entries.iter().map(|e| (e.synset.as_str(), e.model_id.as_str(), e.split)).collect::<Vec<_>>(), [("a", "a.mcap", Split::Test), ("b", "b.mcap", Split::Test)]);
        assert_eq!(ds.sample_files(&ds.entries[0]), vec![dir.path().join("a.mcap")]);
        // An empty file is no recording: the error names it.
        assert!(ds.recording(&ds.entries[0]).unwrap_err().to_string().contains("a.mcap"));
    }

    #[test]
    fn npz_round_trip_and_units() {
        let dir = tempfile::tempdir().unwrap();
        let evs = vec![Event { t: 1_000, x: 3, y: 4, p: true }, Event { t: 499_999_000, x: 511, y: 0, p: false }];
        let p = dir.path().join("events.npz");
        write_events(&p, &evs).unwrap();
        assert_eq!(read_events_npz(&p).unwrap(), evs);
        // Microsecond files (t up to 5e5 "units") are recognised.
        let us = ndarray::arr2(&[[1.0, 3.0, 4.0, 1.0], [499_999.0, 511.0, 0.0, -1.0]]);
        write_npz(&p, &us).unwrap();
        assert_eq!(read_events_npz(&p).unwrap(), evs);
        let g: Vec<u8> = (0..GRID * GRID * GRID).map(|i| u8::from(i % 7 == 0)).collect();
        let v = dir.path().join("model_normalized.npz");
        write_voxels(&v, &g, GRID).unwrap();
        assert_eq!(read_voxels(&v).unwrap(), g);
        let bad = ndarray::arr2(&[[1.0, 2.0, 3.0]]);
        write_npz(&p, &bad).unwrap();
        assert!(read_events_npz(&p).unwrap_err().to_string().contains("events.npz"));
    }
}
