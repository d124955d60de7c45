//! Training and evaluation data: dataset samples through the node's own framing code (framer ->
//! renderer -> scan, `pipeline::scans_offline`) into network inputs, on worker threads.

use super::{InputSpec, ModelError, scan_input};
use crate::config::Config;
use crate::dataset::{Dataset, Entry, Split, events_to_packets};
use crate::scan::PartialScan;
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

/// The node config that frames events the way `spec` wants them.
pub fn framing_config(spec: &InputSpec) -> Config {
    let mut cfg = Config::default();
    cfg.frame.mode = spec.mode;
    cfg.frame.representation = spec.representation;
    cfg.frame.size = [spec.size as u32, spec.size as u32];
    cfg.scan.frames = spec.frames;
    cfg.scan.partial = PartialScan::Drop;
    cfg
}

/// Reads one sample: its first scan as network input, and its ground truth.
pub fn load_sample(ds: &Dataset, e: &Entry, spec: &InputSpec) -> anyhow::Result<Sample> {
    let rec = ds.recording(e)?;
    let cfg = framing_config(spec);
    let (w, h) = rec.sensor;
    let (scans, _) = crate::pipeline::scans_offline(&cfg, events_to_packets(&rec.events, w, h));
    let scan = scans.first().ok_or_else(|| anyhow::anyhow!("{}: no complete {}-frame scan", ds.sample_dir(e).display(), spec.frames))?;
    let input = scan_input(scan, spec).map_err(|e: ModelError| anyhow::anyhow!(e))?;
    Ok(Sample { entry: e.clone(), input, target: rec.ground_truth.expect("recording() checks it") })
}

/// Loads `split` (at most `limit` samples) on `workers` threads, in split order; `tick` is called
/// once per sample. Unreadable samples are returned as errors naming them, never skipped silently.
pub fn load_split(
    ds: &Dataset,
    split: Split,
    spec: &InputSpec,
    limit: Option<usize>,
    workers: usize,
    tick: &(dyn Fn() + Sync),
) -> (Vec<Sample>, Vec<String>) {
    let entries: Vec<&Entry> = ds.split(split).take(limit.unwrap_or(usize::MAX)).collect();
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<anyhow::Result<Sample>>>> = entries.iter().map(|_| Mutex::new(None)).collect();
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
            Err(e) => errors.push(format!("{e:#}")),
        }
    }
    (samples, errors)
}
