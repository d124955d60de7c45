//! Pictures people would rather look at than numbers: contact sheets of a scan's frames, voxel
//! grids (prediction against ground truth), and the threshold sweep as a plot (plotters, DejaVu
//! Sans embedded so it draws the same text on every machine).

use crate::dataset::generate::{Job, Simulated, prepare, run_job};
use crate::payload::GRID;
use crate::sim::{Appearance, SimConfig};
use crate::model::metrics::SweepPoint;
use crate::payload::Scan;
use plotters::prelude::*;
use std::sync::Once;

/// Why a picture could not be drawn.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VizError {
    #[error("drawing the plot: {0}")]
    Draw(String),
    #[error("{path}: {source}")]
    Write { path: std::path::PathBuf, source: image::ImageError },
    #[error("{path}: {source}")]
    Io { path: std::path::PathBuf, source: std::io::Error },
}

fn register_fonts() {
    static FONTS: Once = Once::new();
    FONTS.call_once(|| {
        // Registration only fails for a font that does not parse; this one is compiled in.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// mIoU and F-Score against the binarisation threshold (0.15 … 0.50), with the p* used for each
/// (`p_star`: by mIoU, by F-Score) marked by a dashed vertical line; axes, ticks, labels and a
/// legend. `title` names the split.
pub fn threshold_plot(points: &[SweepPoint], p_star: (f32, f32), title: &str) -> Result<image::RgbImage, VizError> {
    register_fonts();
    let (w, h) = (720u32, 450u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw(&root, points, p_star, title).map_err(|e| VizError::Draw(e.to_string()))?;
        root.present().map_err(|e| VizError::Draw(e.to_string()))?;
    }
    Ok(image::RgbImage::from_raw(w, h, buf).expect("buffer of w x h x 3"))
}

type DrawResult = Result<(), DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>>;

fn draw(root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>, points: &[SweepPoint], p_star: (f32, f32), title: &str) -> DrawResult {
    let blue = RGBColor(31, 119, 180);
    let orange = RGBColor(255, 127, 14);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(56)
        .build_cartesian_2d(0.15f32..0.50f32, 0f64..1f64)?;
    chart
        .configure_mesh()
        .x_desc("binarisation threshold p")
        .y_desc("score on the split")
        .x_labels(8)
        .y_labels(6)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .draw()?;
    for (name, colour, value, at) in [("mIoU", blue, (|p: &SweepPoint| p.miou) as fn(&SweepPoint) -> f64, p_star.0), ("F-Score", orange, |p: &SweepPoint| p.fscore, p_star.1)] {
        let used = points.iter().min_by(|a, b| (a.threshold - at).abs().total_cmp(&(b.threshold - at).abs()));
        chart
            .draw_series(LineSeries::new(points.iter().map(|p| (p.threshold, value(p))), colour.stroke_width(2)))?
            .label(match used {
                Some(u) => format!("{name} (at p* = {at:.2}: {:.3})", value(u)),
                None => name.to_string(),
            })
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        let dashes = (0..20).map(|k| k as f64 / 20.0).map(|y| PathElement::new(vec![(at, y), (at, y + 0.03)], colour.stroke_width(1)));
        chart.draw_series(dashes)?;
    }
    chart.configure_series_labels().position(SeriesLabelPosition::LowerRight).label_font(("sans-serif", 15)).background_style(WHITE.mix(0.85)).border_style(BLACK).draw()?;
    Ok(())
}

/// An oblique view of a voxel grid: each voxel `colour` gives a small square, nearer ones brighter.
pub fn voxel_image(n: usize, colour: impl Fn(usize) -> Option<[u8; 3]>) -> image::RgbImage {
    let s = 8usize;
    let size = (n * s + n * s / 2 + 8) as u32;
    let mut img = image::RgbImage::from_pixel(size, size, image::Rgb([30, 30, 30]));
    // Painter's order: far (large z) first; x right, y up, z towards the viewer and down-left.
    for z in (0..n).rev() {
        for y in 0..n {
            for x in 0..n {
                let Some(c) = colour((x * n + y) * n + z) else { continue };
                let shade = 0.45 + 0.55 * (1.0 - z as f64 / n as f64);
                let c = c.map(|v| (f64::from(v) * shade) as u8);
                let (px, py) = (4 + x * s + (n - 1 - z) * s / 2, 4 + (n - 1 - y) * s + z * s / 2);
                for dy in 0..s {
                    for dx in 0..s {
                        let v = if dx == 0 || dy == 0 { c.map(|v| v / 2) } else { c };
                        img.put_pixel((px + dx) as u32, (py + dy) as u32, image::Rgb(v));
                    }
                }
            }
        }
    }
    img
}

/// Prediction (true positives green, false positives red) beside the ground truth (grey).
pub fn comparison(pred: &[u8], truth: &[u8]) -> image::RgbImage {
    let left = voxel_image(GRID, |i| match (pred[i] != 0, truth[i] != 0) {
        (true, true) => Some([60, 200, 60]),
        (true, false) => Some([220, 50, 50]),
        _ => None,
    });
    let right = voxel_image(GRID, |i| (truth[i] != 0).then_some([200, 200, 200]));
    let mut img = image::RgbImage::new(left.width() * 2, left.height());
    image::imageops::replace(&mut img, &left, 0, 0);
    image::imageops::replace(&mut img, &right, i64::from(left.width()), 0);
    img
}

/// A grid of a scan's frames (10 per row): grey for one channel (-1..1 mapped to 0..1 for
/// `last`), red = ON / blue = OFF for two.
pub fn contact_sheet(scan: &Scan) -> image::RgbImage {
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
    img
}

/// Side of the preview's Sobel frames, pixels.
const PREVIEW_FRAME: usize = 128;

/// PNGs of a simulated sample in `dir`: the rendered first view, the Sobel Pos frames of its scan
/// (through the node's own framing), and the ground-truth voxels. Returns the files' common stem.
pub fn sample_preview(dir: &std::path::Path, job: &Job, base: &SimConfig, appearance: Option<&Appearance>) -> Result<String, VizError> {
    std::fs::create_dir_all(dir).map_err(|source| VizError::Io { path: dir.into(), source })?;
    let save = |img: &image::RgbImage, name: String| {
        let path = dir.join(name);
        img.save(&path).map_err(|source| VizError::Write { path, source })
    };
    let stem = format!("{}_{}", job.category.name(), job.model_id);
    let mut events = Vec::new();
    let Simulated { mesh, occupancy, orbit, cfg } = run_job(prepare(job, base, appearance), |e| events.extend_from_slice(e));
    let view = cfg.renderer().render(&mesh, &cfg.camera(&orbit, 0.0));
    let grey = image::RgbImage::from_fn(cfg.width, cfg.height, |x, y| image::Rgb([(view[(y * cfg.width + x) as usize] * 255.0) as u8; 3]));
    save(&grey, format!("{stem}_view.png"))?;
    // The paper's frames (Pos, Sobel, 100 per revolution), cut to the object as a model sees them.
    let framing = crate::framing::FramingConfig {
        window_ns: 5_000_000,
        mode: crate::frame::FrameMode::Pos,
        representation: crate::frame::Representation::Sobel,
        out_size: Some((PREVIEW_FRAME, PREVIEW_FRAME)),
        fit: crate::frame::Fit::Object,
        scan_frames: 100,
        partial: crate::scan::PartialScan::Drop,
        find_revolution: false,
    }
    .with_revolution(Some((cfg.revolution_s * 1e9) as u64));
    let (scans, _) = crate::framing::scans_offline(&framing, crate::dataset::events_to_packets(&events, cfg.width, cfg.height), 1);
    if let Some(scan) = scans.first() {
        save(&contact_sheet(scan), format!("{stem}_sobel_pos.png"))?;
    }
    save(&voxel_image(GRID, |i| (occupancy[i] != 0).then_some([200, 200, 200])), format!("{stem}_voxels.png"))?;
    Ok(stem)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plot_has_both_curves_and_text() {
        let points: Vec<SweepPoint> = crate::model::metrics::sweep_thresholds()
            .into_iter()
            .map(|t| SweepPoint { threshold: t, miou: f64::from(0.5 - (t - 0.3).abs()), fscore: f64::from(0.7 - (t - 0.25).abs()) })
            .collect();
        let img = threshold_plot(&points, (0.3, 0.25), "val split").unwrap();
        let count = |c: [u8; 3]| img.pixels().filter(|p| p.0 == c).count();
        assert!(count([31, 119, 180]) > 200 && count([255, 127, 14]) > 200, "both curves drawn");
        // Text (labels, ticks, legend) is anti-aliased grey and black pixels beyond the axes' lines.
        assert!(img.pixels().filter(|p| p.0[0] == p.0[1] && p.0[1] == p.0[2] && p.0[0] < 200).count() > 2000);
    }
}
