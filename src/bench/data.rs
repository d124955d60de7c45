//! `evox bench --data N`: what a training sample costs to make, as network inputs only
//! ([`DataFormat::Inputs`]) and as a recording that training reads back, on this machine.

use super::BenchError;
use crate::dataset::generate::{DataFormat, DatasetRequest, InputMaker, generate_dataset};
use crate::sim::{Appearance, SimConfig};
use std::path::Path;
use std::time::Instant;

/// Both ways of making the same objects (the training ranges, seed 1).
pub struct DataFigures {
    pub objects: usize,
    pub threads: usize,
    /// Simulated and written as inputs, seconds.
    pub inputs_s: f64,
    pub inputs_bytes: u64,
    /// Simulated and written as recordings, then read back into inputs, seconds.
    pub recordings_s: f64,
    pub read_back_s: f64,
    pub recordings_bytes: u64,
}

/// Makes `objects` objects (rounded up to whole categories) both ways in a temporary folder;
/// `read_back` turns a dataset root of recordings into training inputs, as training would.
pub fn measure_data(objects: usize, threads: usize, make: &InputMaker, read_back: &dyn Fn(&Path) -> Result<(), String>) -> Result<DataFigures, BenchError> {
    let dir = tempfile::tempdir().map_err(|source| BenchError::Io { what: "a temporary folder".into(), source })?;
    let (base, appearance) = (SimConfig::default(), Appearance::default());
    let per_category = objects.div_ceil(crate::sim::Category::ALL.len()).max(1);
    let run = |format: DataFormat, out: &Path| {
        let req = DatasetRequest { out, seed: 1, per_category, composites: 0, split: None, format, base: &base, appearance: Some(&appearance), threads, inputs: Some(make), resume: false };
        let started = Instant::now();
        let summary = generate_dataset(&req, &|| {}).map_err(|e| BenchError::Failed(e.to_string()))?;
        Ok::<_, BenchError>((summary.objects, started.elapsed().as_secs_f64(), bytes_under(out)))
    };
    let (n, inputs_s, inputs_bytes) = run(DataFormat::Inputs, &dir.path().join("inputs"))?;
    let recordings = dir.path().join("recordings");
    let (_, recordings_s, recordings_bytes) = run(DataFormat::Mcap, &recordings)?;
    let started = Instant::now();
    read_back(&recordings).map_err(BenchError::Failed)?;
    Ok(DataFigures { objects: n, threads, inputs_s, inputs_bytes, recordings_s, read_back_s: started.elapsed().as_secs_f64(), recordings_bytes })
}

/// Bytes of the files under `dir`.
fn bytes_under(dir: &Path) -> u64 {
    std::fs::read_dir(dir).into_iter().flatten().flatten().map(|e| match e.file_type() {
        Ok(t) if t.is_dir() => bytes_under(&e.path()),
        _ => e.metadata().map_or(0, |m| m.len()),
    }).sum()
}

impl std::fmt::Display for DataFigures {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        let n = self.objects as f64;
        let recorded = self.recordings_s + self.read_back_s;
        writeln!(f, "Training data: {} objects of the training ranges (seed 1), {} threads\n", self.objects, self.threads)?;
        writeln!(f, "| way | objects/s | bytes/sample |")?;
        writeln!(f, "|---|---:|---:|")?;
        writeln!(f, "| inputs only (`--format inputs`) | {:.2} | {:.0} |", n / self.inputs_s, self.inputs_bytes as f64 / n)?;
        writeln!(f, "| recordings, read back into inputs | {:.2} ({:.1} s + {:.1} s) | {:.0} |", n / recorded, self.recordings_s, self.read_back_s, self.recordings_bytes as f64 / n)
    }
}
