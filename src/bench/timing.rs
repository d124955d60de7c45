//! Latencies as the benchmarks take them: a sink wrapper that times each grid from the moment its
//! scan was complete, and quantiles of the samples.

use crate::payload::{EventFrame, Reconstruction, Scan};
use crate::publish::{Sink, SinkError};
use std::sync::{Arc, Mutex};

/// A sink that times scan complete -> handed to the sink it wraps, in ms.
pub struct TimedSink {
    pub inner: Box<dyn Sink>,
    pub latencies: Arc<Mutex<Vec<f64>>>,
}

impl Sink for TimedSink {
    fn voxels(&mut self, r: &Reconstruction) -> Result<(), SinkError> {
        self.inner.voxels(r)?;
        self.latencies.lock().expect("latencies").push(r.scan_complete.elapsed().as_secs_f64() * 1e3);
        Ok(())
    }
    fn frame(&mut self, f: &EventFrame) -> Result<(), SinkError> {
        self.inner.frame(f)
    }
    fn wants_frames(&self) -> bool {
        self.inner.wants_frames()
    }
    fn scan(&mut self, s: &Scan) -> Result<(), SinkError> {
        self.inner.scan(s)
    }
    fn dropped(&self) -> u64 {
        self.inner.dropped()
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        self.inner.finish()
    }
}

/// The q-quantile of sorted values (NaN for none).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// The samples, sorted.
pub fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

#[cfg(test)]
mod tests {
    #[test]
    fn percentiles_are_the_nearest_rank() {
        let v = super::sorted((1..=101).rev().map(f64::from).collect());
        assert_eq!((super::percentile(&v, 0.0), super::percentile(&v, 0.5), super::percentile(&v, 0.99), super::percentile(&v, 1.0)), (1.0, 51.0, 100.0, 101.0));
        assert!(super::percentile(&[], 0.5).is_nan());
    }
}
