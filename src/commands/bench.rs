//! `evox bench`: the model's speed and memory on this machine, and the hop from the node's sinks
//! to a subscriber in another process, as tables ([`crate::bench`] measures).

use super::CommandError;
use crate::bench::cameras::{CamerasRequest, measure_cameras};
use crate::bench::{BenchRequest, measure};
use crate::cli::BenchArgs;

pub fn bench(a: BenchArgs) -> Result<(), CommandError> {
    if let Some(minutes) = a.soak {
        return super::soak::soak(&a, minutes);
    }
    if let Some(objects) = a.data {
        return data(objects);
    }
    let model_threads = crate::config::model_worker_threads(a.model_threads);
    if let Some(cameras) = a.cameras {
        let req = CamerasRequest { model: a.model, backend: a.backend, input: a.input, cameras, scans: a.scans, model_threads };
        return super::print_stdout(&measure_cameras(&req)?);
    }
    let req = BenchRequest {
        model: a.model,
        backend: a.backend,
        input: a.input,
        scans: a.scans,
        model_threads,
        transport_grids: a.transport_grids,
    };
    super::print_stdout(&measure(&req)?)
}

/// `--data N`: the rig model's inputs, as `evox simulate --format inputs` makes them by default.
fn data(objects: usize) -> Result<(), CommandError> {
    use crate::training::{TrainConfig, data::SplitLoad, data::stored_inputs};
    let specs = TrainConfig::rig_inputs().input_specs().map_err(|e| CommandError::Usage(e.to_string()))?;
    let make = |events: &[crate::codec::Event], sensor, revolution_ns| stored_inputs(&specs, events, sensor, revolution_ns);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let read_back = |root: &std::path::Path| {
        let ds = crate::dataset::Dataset::open(root).map_err(|e| e.to_string())?;
        for split in [crate::dataset::Split::Train, crate::dataset::Split::Val, crate::dataset::Split::Test] {
            for spec in &specs {
                let (_, errors) = SplitLoad { ds: &ds, split, spec, limit: None, workers: threads }.uncached(&|| {});
                if let Some(e) = errors.first() {
                    return Err(e.clone());
                }
            }
        }
        Ok(())
    };
    super::print_stdout(&crate::bench::data::measure_data(objects, threads, &make, &read_back)?)
}
