//! `evox bench --soak MINUTES`: the node for that long on the recordings beside `--input`, in a
//! loop at recorded speed, a table row every minute and the summary at the end
//! ([`crate::bench::soak`] runs it). A benchmark, not a test: it only reports.

use super::CommandError;
use crate::bench::soak::{MinuteRow, SOAK_SPLIT_SCANS, SoakRequest, recordings_beside};
use crate::cli::BenchArgs;
use crate::model::Model;
use std::io::Write;

pub fn soak(a: &BenchArgs, minutes: f64) -> Result<(), CommandError> {
    let inputs = recordings_beside(&a.input)?;
    let model = Model::load(&a.model, a.backend).map_err(|e| CommandError::Usage(e.to_string()))?;
    let stop = super::stop_on_signals()?;
    let names: Vec<String> = inputs.iter().map(|p| p.display().to_string()).collect();
    println!(
        "evox bench --soak {minutes} min: {} in a loop at recorded speed, sinks mcap (a new file every {SOAK_SPLIT_SCANS} scans) + ros2 + shm, `evox listen --from shm` and `--from ros2` in other processes, allocator {}\n",
        names.join(", "),
        crate::memory::ALLOCATOR_NAME
    );
    println!("{}", MinuteRow::HEADER);
    let req = SoakRequest { model, inputs, minutes, model_threads: crate::config::model_worker_threads(a.model_threads) };
    let summary = crate::bench::soak::soak(req, &stop, &|row| {
        println!("{row}");
        let _ = std::io::stdout().flush();
    })?;
    println!();
    print!("{summary}");
    if !summary.report.clean() {
        eprintln!("{}", summary.report);
        return Err(CommandError::Unclean(summary.report.first_problem()));
    }
    Ok(())
}
