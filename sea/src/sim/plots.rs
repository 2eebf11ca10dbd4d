//! PNG line charts (plotters, bitmap backend, embedded DejaVu font).

use std::path::Path;
use std::sync::Once;

use plotters::coord::ranged1d::Ranged;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// One line of a chart: legend label, points, colour.
pub struct Series<'a> {
    /// Legend text.
    pub label: &'a str,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// Line colour.
    pub color: RGBColor,
}

/// Colours used consistently across all figures.
pub mod colors {
    use plotters::style::RGBColor;
    /// Reference.
    pub const REFERENCE: RGBColor = RGBColor(40, 40, 40);
    /// First measured series.
    pub const A: RGBColor = RGBColor(31, 119, 180);
    /// Second series.
    pub const B: RGBColor = RGBColor(214, 39, 40);
    /// Third series.
    pub const C: RGBColor = RGBColor(44, 160, 44);
}

fn register_fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is valid; a failure would only mean text-less charts.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Keep at most `n` points (uniform decimation), enough for a 1200-px chart.
pub fn decimate(points: Vec<(f64, f64)>, n: usize) -> Vec<(f64, f64)> {
    if points.len() <= n {
        return points;
    }
    let step = points.len().div_ceil(n);
    points.into_iter().step_by(step).collect()
}

/// Draw a line chart to `path` (PNG, 1200 x 500).
pub fn line_chart(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> anyhow::Result<()> {
    register_fonts();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for &(x, y) in s.points.iter().filter(|(x, y)| x.is_finite() && y.is_finite()) {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0.is_infinite() {
        (x0, y0, y1) = (0.0, 0.0, 0.0);
    }
    if x1 <= x0 || x1.is_infinite() {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        y0 -= 1.0;
        y1 += 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    let root = BitMapBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))?;
    chart.configure_mesh().x_desc(x_label).y_desc(y_label).label_style(("sans-serif", 14)).draw()?;
    draw_lines(&mut chart, series, |_| true, SeriesLabelPosition::UpperRight)?;
    root.present()?;
    Ok(())
}

/// Draw `series` as lines (the points `keep` accepts, finite ones only) with a legend at `position`.
fn draw_lines<'a, 'b, X, Y>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, Cartesian2d<X, Y>>,
    series: &[Series],
    keep: impl Fn(&(f64, f64)) -> bool,
    position: SeriesLabelPosition,
) -> anyhow::Result<()>
where
    'b: 'a,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    for s in series {
        let color = s.color;
        let points = s.points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite() && keep(p));
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))?
            .label(s.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(position)
        .draw()?;
    Ok(())
}

/// A Bode plot to `path` (PNG, 1200 x 800): magnitude (dB) over phase
/// (degrees), both against frequency on a log axis (Hz); one line per series
/// in each panel (`mag[i]` and `phase[i]` share label and colour).
pub fn bode_chart(path: &Path, title: &str, mag: &[Series], phase: &[Series]) -> anyhow::Result<()> {
    register_fonts();
    let finite = |s: &[Series]| -> Vec<(f64, f64)> {
        s.iter()
            .flat_map(|s| s.points.iter().copied())
            .filter(|(x, y)| x.is_finite() && y.is_finite() && *x > 0.0)
            .collect()
    };
    let bounds = |pts: &[(f64, f64)]| {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in pts {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (1.0, 10.0, -1.0, 1.0);
        }
        if x1 <= x0 {
            (x0, x1) = (x0 / 2.0, x1 * 2.0);
        }
        if y1 <= y0 {
            (y0, y1) = (y0 - 1.0, y1 + 1.0);
        }
        let pad = 0.05 * (y1 - y0);
        (x0, x1, y0 - pad, y1 + pad)
    };
    let root = BitMapBackend::new(path, (1200, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let (top, bottom) = root.split_vertically(390);
    for (area, series, y_label) in [(top, mag, "magnitude (dB)"), (bottom, phase, "phase (deg)")] {
        let (x0, x1, y0, y1) = bounds(&finite(series));
        let mut chart = ChartBuilder::on(&area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d((x0..x1).log_scale(), y0..y1)?;
        chart.configure_mesh().x_desc("frequency (Hz)").y_desc(y_label).label_style(("sans-serif", 14)).draw()?;
        draw_lines(&mut chart, series, |p| p.0 > 0.0, SeriesLabelPosition::LowerLeft)?;
    }
    root.present()?;
    Ok(())
}
