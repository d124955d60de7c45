use super::{CommandError, progress_bar};
use crate::cli::EvalArgs;
use crate::dataset::{Dataset, Split};
use crate::model::eval::{EvalReport, EvalRequest, evaluate};
use crate::model::metrics::SweepPoint;
use crate::model::{Manifest, Model};
use anyhow::Context;
use std::path::Path;

pub fn eval(a: EvalArgs) -> Result<(), CommandError> {
    let split = Split::parse(&a.split).ok_or_else(|| CommandError::Usage(format!("--split {}: expected train, val or test", a.split)))?;
    let model = Model::load(&a.model, a.backend).map_err(|e| CommandError::Usage(e.to_string()))?;
    let data = Dataset::open(&a.data).map_err(anyhow::Error::from)?;
    let pb = progress_bar(None, "samples");
    let tick = || pb.inc(1);
    let req = EvalRequest { data: &data, split, workers: a.workers, limit: a.limit, batch: 4, tick: &tick };
    let report = evaluate(&model, &req)?;
    pb.finish_and_clear();
    print!("{}", report.markdown());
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
    let curve = if r.thresholds.is_empty() { &r.split_thresholds } else { &r.thresholds };
    threshold_plot(curve).save(&png).with_context(|| format!("writing {}", png.display()))
}

/// mIoU (blue) and F-Score (orange) against the threshold, with p* of each marked.
pub fn threshold_plot(points: &[SweepPoint]) -> image::RgbImage {
    let (w, h, m) = (480u32, 300u32, 30u32);
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let (t0, t1) = (0.15f32, 0.50f32);
    let px = |t: f32| m + ((t - t0) / (t1 - t0) * (w - 2 * m) as f32) as u32;
    let py = |v: f64| h - m - (v.clamp(0.0, 1.0) * f64::from(h - 2 * m)) as u32;
    for x in m..=w - m {
        img.put_pixel(x, h - m, image::Rgb([0, 0, 0]));
        for k in 1..=4 {
            img.put_pixel(x, py(f64::from(k) * 0.25), image::Rgb([225, 225, 225]));
        }
    }
    for y in m..=h - m {
        img.put_pixel(m, y, image::Rgb([0, 0, 0]));
    }
    for (key, colour) in [(0usize, [31u8, 119, 180]), (1, [255, 127, 14])] {
        let v = |p: &SweepPoint| if key == 0 { p.miou } else { p.fscore };
        for pair in points.windows(2) {
            let (x0, y0, x1, y1) = (px(pair[0].threshold) as i64, py(v(&pair[0])) as i64, px(pair[1].threshold) as i64, py(v(&pair[1])) as i64);
            let n = (x1 - x0).abs().max((y1 - y0).abs()).max(1);
            for i in 0..=n {
                let (x, y) = (x0 + (x1 - x0) * i / n, y0 + (y1 - y0) * i / n);
                for d in 0..2 {
                    img.put_pixel(x as u32, (y + d) as u32, image::Rgb(colour));
                }
            }
        }
        if let Some(best) = points.iter().max_by(|a, b| v(a).total_cmp(&v(b))) {
            for y in py(v(best))..h - m {
                img.put_pixel(px(best.threshold), y, image::Rgb(colour));
            }
        }
    }
    img
}
