use super::{CommandError, progress_bar};
use crate::cli::RenderArgs;
use crate::dataset::{Dataset, events_to_packets, read_recording};
use crate::training::data::{Sample, SplitLoad};
use crate::model::metrics::Confusion;
use crate::model::{Model, scan_input};
use crate::viz::comparison;
use anyhow::Context;

pub fn render(a: RenderArgs) -> Result<(), CommandError> {
    let model = Model::load(&a.model, a.backend).map_err(|e| CommandError::Usage(e.to_string()))?;
    let spec = model.manifest.model.input.clone();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let samples: Vec<(String, Vec<f32>, Vec<u8>)> = if a.input.is_dir() {
        let split = a.split;
        let ds = Dataset::open(&a.input).map_err(anyhow::Error::from)?;
        // One sample per category first, then more, up to --count.
        let mut ds_one = ds.clone();
        let mut seen = std::collections::BTreeSet::new();
        let (mut first, mut rest): (Vec<_>, Vec<_>) = ds.split(split).cloned().partition(|e| seen.insert(e.synset.clone()));
        first.append(&mut rest);
        first.truncate(a.count);
        ds_one.entries = first;
        let pb = progress_bar(Some(ds_one.entries.len() as u64), "loading");
        let (loaded, errors): (Vec<Sample>, _) = SplitLoad { ds: &ds_one, split, spec: &spec, limit: None, workers: 2 }.uncached(&|| pb.inc(1));
        pb.finish_and_clear();
        for e in errors {
            tracing::warn!("{e}");
        }
        loaded.into_iter().map(|s| (format!("{}_{}", s.category(), s.entry.model_id), s.input, s.target)).collect()
    } else {
        let rec = read_recording(&a.input).map_err(anyhow::Error::from)?;
        let truth = rec.ground_truth.clone().ok_or_else(|| CommandError::Usage(format!("{}: no ground truth to compare with", a.input.display())))?;
        let (scans, _) = crate::framing::scans_offline(&spec.framing(), events_to_packets(&rec.events, rec.sensor.0, rec.sensor.1), a.count);
        let stem = a.input.file_stem().map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
        scans.iter().take(a.count).map(|s| Ok((format!("{stem}_scan{}", s.seq), scan_input(s, &spec)?, truth.clone()))).collect::<Result<_, crate::model::ModelError>>().map_err(anyhow::Error::from)?
    };
    let p = model.manifest.threshold.miou;
    let pb = progress_bar(Some(samples.len() as u64), "rendering");
    for (name, input, truth) in &samples {
        pb.inc(1);
        let prob = model.probabilities(input);
        let pred: Vec<u8> = prob.iter().map(|&v| u8::from(v >= p)).collect();
        let path = a.out.join(format!("{name}.png"));
        comparison(&pred, truth).save(&path).with_context(|| format!("writing {}", path.display()))?;
        let c = Confusion::of(&prob, truth, p);
        pb.println(format!("{}: IoU {:.3}, F-Score {:.3} at p*={p:.2}", path.display(), c.iou(), c.fscore()));
    }
    pb.finish_and_clear();
    Ok(())
}
