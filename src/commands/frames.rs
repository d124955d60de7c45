use super::CommandError;
use crate::cli::FramesArgs;
use crate::config::Config;
use crate::frame::Representation;
use crate::publish::{Sink, SinkError};
use crate::scan::{PartialScan, Scan};
use crate::source::McapSource;
use anyhow::Context;
use std::path::Path;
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

fn parse_size(s: &str) -> Result<[u32; 2], CommandError> {
    if s == "native" {
        return Ok([0, 0]);
    }
    let bad = || CommandError::Usage(format!("--size {s:?}: expected `native` or WxH, e.g. 256x256"));
    let (w, h) = s.split_once('x').ok_or_else(bad)?;
    Ok([w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?])
}

pub fn frames(a: FramesArgs) -> Result<(), CommandError> {
    let mut cfg = Config::default();
    cfg.source.inputs = vec![a.input.clone()];
    cfg.frame.mode = a.mode;
    cfg.frame.representation = if a.plain { Representation::Plain } else { Representation::Sobel };
    cfg.frame.size = parse_size(&a.size)?;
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
    let report = crate::pipeline::run(&cfg, Box::new(source), None, Box::new(sink), &AtomicBool::new(false), &|| {});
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
        contact_sheet(&scan, &path)?;
        eprintln!("contact sheet -> {}", path.display());
    }
    Ok(())
}

/// A grid of a scan's frames (10 per row) as PNG: grey for one channel (-1..1 mapped to 0..1 for
/// `last`), red = ON / blue = OFF for two.
pub fn contact_sheet(scan: &Scan, path: &Path) -> Result<(), CommandError> {
    let (w, h) = (scan.width, scan.height);
    let step = w.div_ceil(160).max(1);
    let (tw, th) = (w.div_ceil(step), h.div_ceil(step));
    let cols = 10.min(scan.frames);
    let rows = scan.frames.div_ceil(cols);
    let pad = 2;
    let mut img = image::RgbImage::from_pixel(((tw + pad) * cols) as u32, ((th + pad) * rows) as u32, image::Rgb([40, 40, 40]));
    let signed = scan.data.iter().any(|&v| v < 0.0);
    for t in 0..scan.frames {
        let f = scan.frame(t);
        let (ox, oy) = ((t % cols) * (tw + pad), (t / cols) * (th + pad));
        for ty in 0..th {
            for tx in 0..tw {
                // Max over the tile's block, so thin edges survive the downscale.
                let val = |c: usize| {
                    let mut m = 0.0f32;
                    for y in ty * step..((ty + 1) * step).min(h) {
                        for x in tx * step..((tx + 1) * step).min(w) {
                            let v = f[c * w * h + y * w + x];
                            if v.abs() > m.abs() || (!signed && v > m) {
                                m = v;
                            }
                        }
                    }
                    if signed { (m + 1.0) / 2.0 } else { m }
                };
                let px = if scan.channels == 2 {
                    let (on, off) = (val(0), val(1));
                    image::Rgb([(on * 255.0) as u8, 0, (off * 255.0) as u8])
                } else {
                    let g = (val(0).clamp(0.0, 1.0) * 255.0) as u8;
                    image::Rgb([g, g, g])
                };
                img.put_pixel((ox + tx) as u32, (oy + ty) as u32, px);
            }
        }
    }
    img.save(path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
