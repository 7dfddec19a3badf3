//! PNG line plots (plotters, bitmap backend). Text is drawn with a font
//! embedded in the binary (Ubuntu Light from `epaint_default_fonts`,
//! registered with plotters' `ab_glyph` backend), so plots need no system
//! fonts or fontconfig.

use std::path::Path;
use std::sync::Once;

use anyhow::{Result, anyhow};
use plotters::prelude::*;

use super::atomic_with;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
    });
}

/// Line colours: distinct on white, in order.
const COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(0, 0, 0),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(23, 190, 207),
];

/// A tick label: 3 significant digits, and 0 for values that are zero up
/// to rounding (`|v|` below 1e-9 of the axis span).
fn tick(v: f64, span: f64) -> String {
    if v.abs() <= 1e-9 * span.abs() {
        "0".into()
    } else if (1e-2..1e4).contains(&v.abs()) {
        format!("{v:.4}")
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    } else {
        format!("{v:.2e}")
    }
}

/// One curve.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points `(x, y)`.
    pub points: Vec<(f64, f64)>,
    /// Draw markers only, no line.
    pub markers_only: bool,
    /// Draw a marker at each point as well as the line.
    pub markers: bool,
    /// Draw dashed (a reference curve, or one drawn over another).
    pub dashed: bool,
    /// A name written beside each point (empty: none).
    pub point_names: Vec<String>,
}

impl Series {
    /// A solid line.
    pub fn line(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            points,
            ..Self::default()
        }
    }
    /// A dashed line.
    pub fn dashed(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self {
            dashed: true,
            ..Self::line(label, points)
        }
    }
}

/// A plot's texts.
#[derive(Debug, Clone)]
pub struct Labels<'a> {
    /// Title.
    pub title: &'a str,
    /// x axis (with unit).
    pub x: &'a str,
    /// y axis (with unit).
    pub y: &'a str,
}

/// What a plot shows besides its curves: shaded x intervals (contact) and
/// marked x positions (events).
#[derive(Debug, Clone, Default)]
pub struct Annotations {
    /// Shaded `(x0, x1)` intervals and their legend text.
    pub spans: Vec<(f64, f64)>,
    /// The legend text of the shaded intervals.
    pub span_label: String,
    /// Vertical lines at `x` with a short text.
    pub marks: Vec<(f64, String)>,
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-300 + 1e-9 * hi.abs().max(lo.abs()) {
        let pad = if hi == 0.0 { 1.0 } else { 0.1 * hi.abs() };
        return (lo - pad, hi + pad);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Width of the legend column right of the data (pixels).
const LEGEND_W: u32 = 170;

/// Draws `series` into a 960 x 560 PNG at `path` (written atomically), the
/// legend in a column right of the data.
pub fn line_plot(path: &Path, labels: &Labels<'_>, series: &[Series]) -> Result<()> {
    plot(path, labels, series, &Annotations::default())
}

/// [`line_plot`] with shaded intervals and marked events.
pub fn plot(
    path: &Path,
    labels: &Labels<'_>,
    series: &[Series],
    notes: &Annotations,
) -> Result<()> {
    register_font();
    let (x0, x1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let (y0, y1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let (x_span, y_span) = (x1 - x0, y1 - y0);
    atomic_with(path, |tmp| {
        let root = BitMapBackend::new(tmp, (960, 560)).into_drawing_area();
        let e = |e: &dyn std::fmt::Display| anyhow!("plotting failed: {e}");
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let root = root
            .titled(labels.title, ("sans-serif", 22))
            .map_err(|x| e(&x))?;
        let (area, legend) = root.split_horizontally(960 - LEGEND_W);
        let mut chart = ChartBuilder::on(&area)
            .margin(14)
            .x_label_area_size(48)
            .y_label_area_size(86)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc(labels.x)
            .y_desc(labels.y)
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .x_label_formatter(&|v| tick(*v, x_span))
            .y_label_formatter(&|v| tick(*v, y_span))
            .draw()
            .map_err(|x| e(&x))?;
        let shade = RGBColor(255, 200, 120).mix(0.35);
        draw_notes(&mut chart, notes, (y0, y1), shade)?;
        draw_lines(&mut chart, series, (x_span, y_span))?;
        draw_legend(&legend, series, notes, shade)?;
        root.present().map_err(|x| e(&x))?;
        Ok(())
    })
}

/// The chart of [`plot`]: f64 data coordinates on a bitmap.
type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn plot_err(e: &dyn std::fmt::Display) -> anyhow::Error {
    anyhow!("plotting failed: {e}")
}

/// The shaded spans and the labelled vertical marks, over `y0..y1`.
fn draw_notes(
    chart: &mut Chart,
    notes: &Annotations,
    (y0, y1): (f64, f64),
    shade: RGBAColor,
) -> Result<()> {
    let e = plot_err;
    let y_span = y1 - y0;
    chart
        .draw_series(
            notes
                .spans
                .iter()
                .map(|&(a, b)| Rectangle::new([(a, y0), (b, y1)], shade.filled())),
        )
        .map_err(|x| e(&x))?;
    for (x, text) in &notes.marks {
        let grey = RGBColor(120, 120, 120);
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(*x, y0), (*x, y1)],
                grey.stroke_width(1),
            )))
            .map_err(|x| e(&x))?;
        chart
            .draw_series(std::iter::once(Text::new(
                text.clone(),
                (*x, y1 - 0.04 * y_span),
                ("sans-serif", 13).into_font().color(&grey),
            )))
            .map_err(|x| e(&x))?;
    }
    Ok(())
}

/// The series: lines (solid or dashed), markers, point names.
fn draw_lines(chart: &mut Chart, series: &[Series], (x_span, y_span): (f64, f64)) -> Result<()> {
    let e = plot_err;
    for (i, s) in series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()].to_rgba();
        let style = ShapeStyle::from(color).stroke_width(2);
        if s.markers_only || s.markers {
            chart
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 5, style.filled())))
                .map_err(|x| e(&x))?;
        }
        if s.dashed {
            chart
                .draw_series(DashedLineSeries::new(s.points.iter().copied(), 8, 6, style))
                .map_err(|x| e(&x))?;
        } else if !s.markers_only {
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), style))
                .map_err(|x| e(&x))?;
        }
        for (p, name) in s.points.iter().zip(&s.point_names) {
            chart
                .draw_series(std::iter::once(Text::new(
                    name.clone(),
                    (p.0 + 0.01 * x_span, p.1 + 0.02 * y_span),
                    ("sans-serif", 13).into_font().color(&color),
                )))
                .map_err(|x| e(&x))?;
        }
    }
    Ok(())
}

/// The legend, right of the data, never over it.
fn draw_legend(
    legend: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    series: &[Series],
    notes: &Annotations,
    shade: RGBAColor,
) -> Result<()> {
    let e = plot_err;
    let mut y = 40;
    let mut entry = |draw: &dyn Fn(i32) -> Result<()>, text: &str| -> Result<()> {
        draw(y)?;
        legend
            .draw(&Text::new(
                text.to_string(),
                (34, y - 8),
                ("sans-serif", 15).into_font(),
            ))
            .map_err(|x| e(&x))?;
        y += 24;
        Ok(())
    };
    for (i, s) in series
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.label.is_empty())
    {
        let color = COLORS[i % COLORS.len()].to_rgba();
        let dashed = s.dashed;
        entry(
            &|y| {
                let pts = if dashed {
                    vec![(4, y), (12, y), (16, y), (24, y)]
                } else {
                    vec![(4, y), (28, y)]
                };
                for seg in pts.chunks(2) {
                    legend
                        .draw(&PathElement::new(seg.to_vec(), color.stroke_width(3)))
                        .map_err(|x| e(&x))?;
                }
                Ok(())
            },
            &s.label,
        )?;
    }
    if !notes.spans.is_empty() {
        entry(
            &|y| {
                legend
                    .draw(&Rectangle::new([(4, y - 7), (28, y + 7)], shade.filled()))
                    .map_err(|x| e(&x))?;
                Ok(())
            },
            &notes.span_label,
        )?;
    }
    Ok(())
}
