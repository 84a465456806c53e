//! Line plots with interquartile bands (plotters, bitmap, embedded font), saved as PNG.

use std::path::Path;

use plotters::prelude::*;
use softpose_core::RgbaImage;

use crate::{Error, Result};

static FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // Only fails on a malformed font, and the font is ours.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One line: points (x, lower quartile, median, upper quartile).
pub struct Band {
    /// Legend label.
    pub name: String,
    /// (x, lower quartile, median, upper quartile): filled between the quartiles, a line through
    /// the medians.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// One chart of a figure; its y axis starts at 0 or below.
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// Label of the x axis, unit included.
    pub x_label: String,
    /// Label of the y axis, unit included.
    pub y_label: String,
    /// The lines, coloured in turn from four colours.
    pub bands: Vec<Band>,
}

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// Panels in a grid of `cols` columns, each `cell` pixels, written as one PNG.
pub fn save_panels(path: &Path, panels: &[Panel], cols: usize, cell: (u32, u32)) -> Result<()> {
    register_font();
    let rows = panels.len().div_ceil(cols.max(1));
    let (w, h) = (cell.0 * cols as u32, cell.1 * rows as u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let areas = root.split_evenly((rows, cols));
        for (panel, area) in panels.iter().zip(areas) {
            draw_panel(&area, panel)?;
        }
        root.present().map_err(plot_err)?;
    }
    let mut rgba = Vec::with_capacity((w * h * 4) as usize);
    for px in buf.chunks_exact(3) {
        rgba.extend_from_slice(&[px[0], px[1], px[2], 255]);
    }
    RgbaImage::new(w, h, rgba)?.save_png(path)?;
    Ok(())
}

fn plot_err<E: std::fmt::Debug>(e: E) -> Error {
    Error::Plot(format!("plotting failed: {e:?}"))
}

fn draw_panel(area: &DrawingArea<BitMapBackend, plotters::coord::Shift>, p: &Panel) -> Result<()> {
    let xs = p.bands.iter().flat_map(|b| b.points.iter().map(|q| q.0));
    let ys = p
        .bands
        .iter()
        .flat_map(|b| b.points.iter().flat_map(|q| [q.1, q.3]));
    let (x0, x1) = xs
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let (y0, y1) = ys
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !(x0.is_finite() && y0.is_finite()) {
        return Ok(());
    }
    let (x1, y1) = (
        if x1 > x0 { x1 } else { x0 + 1.0 },
        if y1 > y0 { y1 } else { y0 + 1.0 },
    );
    let y0 = y0.min(0.0);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, y0..y1 * 1.05)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc(p.x_label.as_str())
        .y_desc(p.y_label.as_str())
        .label_style(("sans-serif", 13))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(plot_err)?;
    for (i, b) in p.bands.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let mut poly: Vec<(f64, f64)> = b.points.iter().map(|q| (q.0, q.3)).collect();
        poly.extend(b.points.iter().rev().map(|q| (q.0, q.1)));
        chart
            .draw_series(std::iter::once(Polygon::new(
                poly,
                color.mix(0.18).filled(),
            )))
            .map_err(plot_err)?;
        chart
            .draw_series(LineSeries::new(
                b.points.iter().map(|q| (q.0, q.2)),
                color.stroke_width(2),
            ))
            .map_err(plot_err)?
            .label(b.name.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(plot_err)?;
    Ok(())
}
