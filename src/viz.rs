//! Pictures people would rather look at than numbers: the threshold sweep as a plot (plotters,
//! DejaVu Sans embedded so it draws the same text on every machine).

use crate::model::metrics::SweepPoint;
use plotters::prelude::*;
use std::sync::Once;

/// Why a picture could not be drawn.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VizError {
    #[error("drawing the plot: {0}")]
    Draw(String),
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
