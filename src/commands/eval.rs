use super::{CommandError, progress_bar};
use crate::cli::EvalArgs;
use crate::dataset::Dataset;
use crate::training::eval::{EvalReport, EvalRequest, evaluate};
use crate::model::{Manifest, Model};
use anyhow::Context;
use std::path::Path;

pub fn eval(a: EvalArgs) -> Result<(), CommandError> {
    let split = a.split;
    let model = Model::load(&a.model, a.backend).map_err(|e| CommandError::Usage(e.to_string()))?;
    let data = Dataset::open(&a.data).map_err(anyhow::Error::from)?;
    let pb = progress_bar(None, "samples");
    let tick = || pb.inc(1);
    let req = EvalRequest { data: &data, split, workers: a.workers, limit: a.limit, batch: 4, mirror: a.mirror, looks: a.looks.into(), tick: &tick };
    let report = evaluate(&model, &req)?;
    pb.finish_and_clear();
    super::print_stdout(&report.markdown())?;
    eprintln!(
        "{} on {} {} samples: mIoU {:.4} at p*={:.2}, F-Score {:.4} at p*={:.2} (p* from {})",
        report.model, report.samples, report.split, report.miou, report.threshold, report.fscore, report.threshold_fscore, report.threshold_source
    );
    if let Some(path) = &a.report {
        write_report(&report, path)?;
        eprintln!("report: {} (+ .md, .png)", path.display());
    }
    if a.store_threshold {
        let mut m = Manifest::load(&a.model).map_err(|e| CommandError::Usage(e.to_string()))?;
        m.threshold.miou = report.threshold;
        m.threshold.fscore = report.threshold_fscore;
        m.threshold.chosen_on = format!("{} split of {}", if report.threshold_source == "val" { "val" } else { &report.split }, a.data.display());
        m.save(&a.model).map_err(|e| anyhow::anyhow!(e))?;
        eprintln!("stored p* = {:.2} in {}", report.threshold, a.model.join(crate::model::MANIFEST).display());
    }
    Ok(())
}

fn write_report(r: &EvalReport, path: &Path) -> anyhow::Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(r)?).with_context(|| format!("writing {}", path.display()))?;
    let md = path.with_extension("md");
    std::fs::write(&md, r.markdown()).with_context(|| format!("writing {}", md.display()))?;
    let png = path.with_extension("png");
    let (curve, title) = if r.thresholds.is_empty() { (&r.split_thresholds, format!("{} split (p* from the model)", r.split)) } else { (&r.thresholds, "val split (chooses p*)".to_string()) };
    crate::viz::threshold_plot(curve, (r.threshold, r.threshold_fscore), &title)?.save(&png).with_context(|| format!("writing {}", png.display()))
}
