use super::CommandError;
use crate::cli::FramesArgs;
use crate::config::Config;
use crate::frame::Representation;
use crate::publish::{Sink, SinkError};
use crate::payload::Scan;
use crate::scan::PartialScan;
use crate::recording::McapSource;
use anyhow::Context;
use std::sync::{Arc, Mutex};
use std::sync::atomic::AtomicBool;

/// Keeps the one scan it is asked for.
struct CaptureScan {
    want: u64,
    got: Arc<Mutex<Option<Scan>>>,
}

impl Sink for CaptureScan {
    fn scan(&mut self, s: &Scan) -> Result<(), SinkError> {
        if s.seq == self.want {
            *self.got.lock().expect("no panics while held") = Some(s.clone());
        }
        Ok(())
    }
    fn finish(&mut self) -> Result<(), SinkError> {
        Ok(())
    }
}

pub fn frames(a: FramesArgs) -> Result<(), CommandError> {
    let mut cfg = Config::default();
    cfg.source.inputs = vec![a.input.clone()];
    cfg.frame.mode = a.mode;
    cfg.frame.representation = if a.plain { Representation::Plain } else { Representation::Sobel };
    cfg.frame.size = a.size;
    cfg.frame.window_us = a.window_us;
    cfg.scan.frames = a.frames;
    cfg.scan.partial = PartialScan::Drop;
    cfg.validate()?;
    if !a.input.exists() {
        return Err(CommandError::Usage(format!("input {} does not exist", a.input.display())));
    }
    let got = Arc::new(Mutex::new(None));
    let source = McapSource::new(cfg.source.inputs.clone(), a.topic.clone(), 0.0);
    let sink = CaptureScan { want: a.scan, got: got.clone() };
    let report = crate::pipeline::run(&cfg, Box::new(source), None, sink, &AtomicBool::new(false), &|| {});
    for e in &report.source.input_errors {
        tracing::warn!("{e}");
    }
    let scan = got.lock().expect("pipeline finished").take().ok_or_else(|| {
        anyhow::anyhow!("{}: scan {} not found: the recording has {} complete scans of {} frames", a.input.display(), a.scan, report.scans, a.frames)
    })?;
    let shape: Vec<usize> = if scan.channels == 1 {
        vec![scan.frames, scan.height, scan.width]
    } else {
        vec![scan.frames, scan.channels, scan.height, scan.width]
    };
    let arr = ndarray::ArrayD::from_shape_vec(shape.clone(), scan.data.clone()).context("scan shape")?;
    ndarray_npy::write_npy(&a.out, &arr).with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!("{}: scan {} -> {} {:?} float32, {} events", a.input.display(), a.scan, a.out.display(), shape, scan.events);
    if let Some(dir) = &a.png {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(format!("scan{:04}_{:?}{}.png", a.scan, a.mode, if a.plain { "_plain" } else { "_sobel" }).to_lowercase());
        crate::viz::contact_sheet(&scan).save(&path).with_context(|| format!("writing {}", path.display()))?;
        eprintln!("contact sheet -> {}", path.display());
    }
    Ok(())
}
