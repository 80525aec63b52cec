//! The sweep's figures (SVG and PNG, with the bundled font of `rmp plot`): per controller a
//! heat map of the success rate over two grid axes, and the pitch envelopes of all
//! controllers (min..max of the true pitch over every case, per 50 ms).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::metrics::{ENVELOPE_BIN_S, Envelope};
use super::report::Heatmap;
use crate::cmd::plot::{PLOT_FONT, register_plot_font};

const SIZE: (u32, u32) = (900, 640);

// Okabe–Ito colour-blind-safe palette, as `rmp plot`.
const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 114, 178),
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
];

/// A file-name-safe form of a controller's name.
pub fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Writes `heatmap-<controller>.{svg,png}` and `pitch-envelope.{svg,png}` into `dir`;
/// returns the files written.
pub fn write_all(
    dir: &Path,
    heatmaps: &BTreeMap<String, Heatmap>,
    envelopes: &BTreeMap<String, Envelope>,
) -> Result<Vec<PathBuf>, String> {
    register_plot_font().map_err(|e| e.to_string())?;
    let mut files = Vec::new();
    for (c, h) in heatmaps {
        for ext in ["svg", "png"] {
            let p = dir.join(format!("heatmap-{}.{ext}", slug(c)));
            render(&p, |r| draw_heatmap(r, c, h), |r| draw_heatmap(r, c, h))?;
            files.push(p);
        }
    }
    if !envelopes.is_empty() {
        for ext in ["svg", "png"] {
            let p = dir.join(format!("pitch-envelope.{ext}"));
            render(
                &p,
                |r| draw_envelopes(r, envelopes),
                |r| draw_envelopes(r, envelopes),
            )?;
            files.push(p);
        }
    }
    Ok(files)
}

type DrawResult = Result<(), String>;

/// Draws one figure into `path` (`.png`: bitmap, else SVG): `svg` and `png` are the same
/// drawing for the two backends.
fn render(
    path: &Path,
    svg: impl Fn(&DrawingArea<SVGBackend, Shift>) -> DrawResult,
    png: impl Fn(&DrawingArea<BitMapBackend, Shift>) -> DrawResult,
) -> DrawResult {
    let at = |e: String| format!("{}: {e}", path.display());
    if path.extension().is_some_and(|e| e == "png") {
        let root = BitMapBackend::new(path, SIZE).into_drawing_area();
        png(&root).map_err(at)?;
        root.present().map_err(|e| at(e.to_string()))
    } else {
        let root = SVGBackend::new(path, SIZE).into_drawing_area();
        svg(&root).map_err(at)?;
        root.present().map_err(|e| at(e.to_string()))
    }
}

/// White (0) to blue (1).
fn shade(rate: f64) -> RGBColor {
    let r = rate.clamp(0.0, 1.0);
    let mix = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * r).round() as u8;
    RGBColor(mix(213, 0), mix(94, 114), mix(0, 178))
}

fn draw_heatmap<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    controller: &str,
    h: &Heatmap,
) -> DrawResult {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (nx, ny) = (h.x.len(), h.y.len());
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("{controller}: success rate (vermilion 0 → blue 1)"),
            (PLOT_FONT, 20),
        )
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(0f64..nx as f64, 0f64..ny as f64)
        .map_err(e)?;
    let xs = h.x.clone();
    let ys = h.y.clone();
    let lab = |v: &[f64], t: f64| {
        let i = t.floor() as usize;
        v.get(i).map_or(String::new(), |x| format!("{x}"))
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(h.x_axis.as_str())
        .y_desc(h.y_axis.as_str())
        .x_labels(nx.min(12))
        .y_labels(ny.min(12))
        .x_label_formatter(&|t| lab(&xs, *t))
        .y_label_formatter(&|t| lab(&ys, *t))
        .label_style((PLOT_FONT, 13))
        .axis_desc_style((PLOT_FONT, 15))
        .draw()
        .map_err(e)?;
    for (j, row) in h.cells.iter().enumerate() {
        for (i, [n, stood]) in row.iter().enumerate() {
            if *n == 0 {
                continue;
            }
            let rate = *stood as f64 / *n as f64;
            let (x, y) = (i as f64, j as f64);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x, y), (x + 1.0, y + 1.0)],
                    shade(rate).filled(),
                )))
                .map_err(e)?;
        }
    }
    Ok(())
}

fn draw_envelopes<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    envelopes: &BTreeMap<String, Envelope>,
) -> DrawResult {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let d = 180.0 / std::f64::consts::PI;
    let finite = |v: &[f64]| {
        v.iter()
            .copied()
            .filter(|x| x.is_finite())
            .collect::<Vec<_>>()
    };
    let lo = envelopes
        .values()
        .flat_map(|e| finite(&e.min))
        .fold(0.0f64, f64::min)
        * d;
    let hi = envelopes
        .values()
        .flat_map(|e| finite(&e.max))
        .fold(0.0f64, f64::max)
        * d;
    let pad = ((hi - lo) * 0.05).max(0.5);
    let t_end = envelopes
        .values()
        .map(|e| e.min.len() as f64 * ENVELOPE_BIN_S)
        .fold(ENVELOPE_BIN_S, f64::max);
    let mut chart = ChartBuilder::on(root)
        .caption(
            "Pitch envelope: min..max of the true pitch over every case",
            (PLOT_FONT, 20),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..t_end, (lo - pad)..(hi + pad))
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("t, s")
        .y_desc("pitch, °")
        .label_style((PLOT_FONT, 13))
        .axis_desc_style((PLOT_FONT, 15))
        .draw()
        .map_err(e)?;
    for (k, (c, env)) in envelopes.iter().enumerate() {
        let col = PALETTE[k % PALETTE.len()];
        let pts = |v: &[f64]| -> Vec<(f64, f64)> {
            v.iter()
                .enumerate()
                .filter(|(_, x)| x.is_finite())
                .map(|(i, x)| ((i as f64 + 0.5) * ENVELOPE_BIN_S, x * d))
                .collect()
        };
        let (mins, maxs) = (pts(&env.min), pts(&env.max));
        let mut band = maxs.clone();
        band.extend(mins.iter().rev());
        chart
            .draw_series(std::iter::once(Polygon::new(band, col.mix(0.18).filled())))
            .map_err(e)?;
        chart
            .draw_series(LineSeries::new(maxs, col.stroke_width(2)))
            .map_err(e)?
            .label(c.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(3)));
        chart
            .draw_series(LineSeries::new(mins, col.stroke_width(2)))
            .map_err(e)?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((PLOT_FONT, 14))
        .draw()
        .map_err(e)?;
    Ok(())
}
