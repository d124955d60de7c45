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
