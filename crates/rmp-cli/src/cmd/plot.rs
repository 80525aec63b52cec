//! `rmp plot LOG -o FILE.png|svg`: the thesis' figures of a run in one image — the X–Y path
//! with its reference, the control actions (v_c, ω_c), the pose (or, for trackers, the pose
//! against the reference) over time, and the pitch.
//!
//! Text is laid out with a bundled DejaVu Sans (`assets/DejaVuSans.ttf`, through plotters'
//! `ab_glyph` backend), so plots render the same on a machine without fontconfig or fonts.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use rmp_log::export::{CycleRow, CycleTable, cycle_table};
use rmp_log::output::{AtomicOutput, check_output_target};
use rmp_log::summary::LogSummary;
use rmp_log::{LogData, LogError, read_run};

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
const FONT_FAMILY: &str = "sans-serif";
/// The font family the bundled font is registered as (for other commands' plots).
pub(crate) const PLOT_FONT: &str = FONT_FAMILY;

/// Arguments of `rmp plot`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The MCAP log (a split run's: any part, or the run's name; all parts are read).
    pub log: PathBuf,
    /// Output image; the extension picks the format (`.png` or `.svg`).
    #[arg(short, long, value_name = "FILE.png|FILE.svg")]
    pub output: PathBuf,
    /// Image width in pixels (400..=8000).
    #[arg(long, default_value_t = 1600, value_parser = clap::value_parser!(u32).range(400..=8000))]
    pub width: u32,
    /// Image height in pixels (300..=8000).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(300..=8000))]
    pub height: u32,
}

/// Why a plot could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The log could not be read.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The output extension is neither `.png` nor `.svg`.
    #[error("{path}: unknown image format (use .png or .svg)", path = .path.display())]
    Format {
        /// The output path.
        path: PathBuf,
    },
    /// The log has no cycles to plot.
    #[error("{path}: no cycles with a pose or command to plot", path = .path.display())]
    Empty {
        /// The log.
        path: PathBuf,
    },
    /// Drawing or writing the image failed.
    #[error("{path}: drawing failed: {message}", path = .path.display())]
    Draw {
        /// The output path.
        path: PathBuf,
        /// The backend's message.
        message: String,
    },
    /// The bundled font did not load (a corrupted build).
    #[error("bundled font assets/DejaVuSans.ttf did not load")]
    Font,
}

/// Image formats `rmp plot` writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    /// PNG (bitmap).
    Png,
    /// SVG (vector).
    Svg,
}

impl ImageFormat {
    /// The format of `path` from its extension.
    pub fn of(path: &Path) -> Option<Self> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("png") => Some(Self::Png),
            Some("svg") => Some(Self::Svg),
            _ => None,
        }
    }
}

fn register_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT).is_ok()
            && plotters::style::register_font(FONT_FAMILY, FontStyle::Bold, FONT).is_ok()
    });
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// Registers the bundled font (once) for any plot of this binary.
pub(crate) fn register_plot_font() -> Result<(), PlotError> {
    register_font()
}

/// Runs `rmp plot`.
pub fn run(args: Args) -> Result<ExitCode, PlotError> {
    let data = read_run(&args.log)?;
    super::log::warn_damage(&data, "plotting what was readable");
    // Checked before the work; the image goes to a temporary file renamed over the output
    // only when complete (a full disk leaves no empty or partial image).
    check_output_target(&args.output)?;
    let format = ImageFormat::of(&args.output).ok_or_else(|| PlotError::Format {
        path: args.output.clone(),
    })?;
    let out = AtomicOutput::create(&args.output, "plot")?;
    render_as(&data, out.temp_path(), format, (args.width, args.height))?;
    out.commit()?;
    eprintln!("wrote {}", args.output.display());
    Ok(ExitCode::SUCCESS)
}

/// Renders the figures of `data` into `output` (`.png` or `.svg`) of `size` pixels.
pub fn render(data: &LogData, output: &Path, size: (u32, u32)) -> Result<(), PlotError> {
    let format = ImageFormat::of(output).ok_or_else(|| PlotError::Format {
        path: output.to_path_buf(),
    })?;
    render_as(data, output, format, size)
}

/// Renders the figures of `data` into `output` in `format`, whatever its extension.
fn render_as(
    data: &LogData,
    output: &Path,
    format: ImageFormat,
    size: (u32, u32),
) -> Result<(), PlotError> {
    register_font()?;
    let table = cycle_table(data);
    if table.rows.is_empty() {
        return Err(PlotError::Empty {
            path: data.path.clone(),
        });
    }
    let title = title_of(data);
    let size = (size.0.clamp(400, 8000), size.1.clamp(300, 8000));
    let draw_err = |e: String| PlotError::Draw {
        path: output.to_path_buf(),
        message: e,
    };
    match format {
        ImageFormat::Png => {
            let root = BitMapBackend::new(output, size).into_drawing_area();
            draw_all(&root, &table, &title).map_err(draw_err)?;
            root.present().map_err(|e| draw_err(e.to_string()))
        }
        ImageFormat::Svg => {
            let root = SVGBackend::new(output, size).into_drawing_area();
            draw_all(&root, &table, &title).map_err(draw_err)?;
            root.present().map_err(|e| draw_err(e.to_string()))
        }
    }
}

fn title_of(data: &LogData) -> String {
    let s = LogSummary::of(data);
    let name = data
        .path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut t = format!(
        "{} — {} — {:.1} s",
        s.controller.as_deref().unwrap_or("run"),
        name,
        s.duration_s
    );
    if let Some(tr) = s.tracking {
        t.push_str(&format!(
            " — tracking RMS {:.3} m ({})",
            tr.rms_m,
            tr.second_half_text()
        ));
    }
    if s.faults > 0 {
        t.push_str(&format!(" — {} faults", s.faults));
    }
    t
}

// Okabe–Ito colour-blind-safe palette.
const BLUE: RGBColor = RGBColor(0, 114, 178);
const ORANGE: RGBColor = RGBColor(230, 159, 0);
const GREEN: RGBColor = RGBColor(0, 158, 115);
const VERMILION: RGBColor = RGBColor(213, 94, 0);
const PURPLE: RGBColor = RGBColor(204, 121, 167);
const GREY: RGBColor = RGBColor(90, 90, 90);

/// One line of a panel.
struct Line {
    label: &'static str,
    points: Vec<(f64, f64)>,
    color: RGBColor,
    dashed: bool,
    width: u32,
}

impl Line {
    fn wide(mut self) -> Self {
        self.width = 4;
        self
    }
}

/// Wraps an angle to (−π, π].
fn wrap_angle(a: f64) -> f64 {
    let r = a.rem_euclid(std::f64::consts::TAU);
    if r > std::f64::consts::PI {
        r - std::f64::consts::TAU
    } else {
        r
    }
}

/// Removes the 2π jumps of a heading series, so it plots as one continuous curve.
fn unwrap_angles(points: impl Iterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    let mut prev: Option<f64> = None;
    points
        .map(|(t, a)| {
            if !a.is_finite() {
                return (t, a);
            }
            let u = match prev {
                Some(p) => p + wrap_angle(a - p),
                None => a,
            };
            prev = Some(u);
            (t, u)
        })
        .collect()
}

fn line(
    rows: &[CycleRow],
    label: &'static str,
    color: RGBColor,
    dashed: bool,
    x: fn(&CycleRow) -> f64,
    y: fn(&CycleRow) -> f64,
) -> Line {
    Line {
        label,
        points: rows.iter().map(|r| (x(r), y(r))).collect(),
        color,
        dashed,
        width: 2,
    }
}

/// Splits a polyline at its non-finite points.
fn segments(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
            cur.push((x, y));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// `[min, max]` of the finite values, padded by 5 %, never empty.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 1e-12 {
        0.05 * span
    } else {
        0.5 * lo.abs().max(1e-3)
    };
    (lo - pad, hi + pad)
}

fn has_data(l: &Line) -> bool {
    l.points.iter().any(|(x, y)| x.is_finite() && y.is_finite())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    x_desc: &str,
    y_desc: &str,
    lines: &[Line],
    x_range: Option<(f64, f64)>,
    y_range: Option<(f64, f64)>,
) -> Result<(), String> {
    let lines: Vec<&Line> = lines.iter().filter(|l| has_data(l)).collect();
    let xr =
        x_range.unwrap_or_else(|| range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.0))));
    let yr =
        y_range.unwrap_or_else(|| range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.1))));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT_FAMILY, 18))
        .margin(8)
        .x_label_area_size(34)
        .y_label_area_size(62)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FONT_FAMILY, 13))
        .axis_desc_style((FONT_FAMILY, 14))
        .light_line_style(RGBColor(235, 235, 235))
        .x_labels(8)
        .y_labels(6)
        .draw()
        .map_err(|e| e.to_string())?;
    if lines.is_empty() {
        let style = TextStyle::from((FONT_FAMILY, 16)).color(&GREY);
        let (w, h) = area.dim_in_pixel();
        area.draw_text("not in this log", &style, (w as i32 / 2 - 50, h as i32 / 2))
            .map_err(|e| e.to_string())?;
        return Ok(());
    }
    for l in &lines {
        let color = l.color;
        let style = ShapeStyle::from(&color).stroke_width(l.width);
        let mut first = true;
        for seg in segments(&l.points) {
            let anno = if l.dashed {
                chart.draw_series(DashedLineSeries::new(seg, 8, 5, style))
            } else {
                chart.draw_series(LineSeries::new(seg, style))
            }
            .map_err(|e| e.to_string())?;
            if first {
                first = false;
                anno.label(l.label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(2))
                });
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT_FAMILY, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

/// Ranges for an X–Y plot of `area` so one metre is as long on both axes.
fn equal_aspect(lines: &[Line], area_px: (u32, u32)) -> ((f64, f64), (f64, f64)) {
    let xs = range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)));
    let ys = range(lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)));
    // Plot area without the label areas and margins.
    let w = f64::from(area_px.0.saturating_sub(62 + 16).max(50));
    let h = f64::from(area_px.1.saturating_sub(34 + 16 + 30).max(50));
    let scale = ((xs.1 - xs.0) / w).max((ys.1 - ys.0) / h);
    let cx = 0.5 * (xs.0 + xs.1);
    let cy = 0.5 * (ys.0 + ys.1);
    (
        (cx - 0.5 * scale * w, cx + 0.5 * scale * w),
        (cy - 0.5 * scale * h, cy + 0.5 * scale * h),
    )
}

fn draw_all<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    table: &CycleTable,
    title: &str,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (w, _) = root.dim_in_pixel();
    let root = root
        .titled(title, (FONT_FAMILY, 22))
        .map_err(|e| e.to_string())?;
    let (left, right) = root.split_horizontally(w * 45 / 100);
    let rows = &table.rows;
    let t = |r: &CycleRow| r.t_s;

    // X–Y path: the estimate drawn last, on top of the truth it usually coincides with.
    let mut path = Vec::new();
    if table.has_reference {
        path.push(line(
            rows,
            "reference",
            GREY,
            true,
            |r| r.x_ref_m,
            |r| r.y_ref_m,
        ));
    }
    if table.has_sim {
        path.push(
            line(
                rows,
                "true (sim)",
                ORANGE,
                false,
                |r| r.sim_x_m,
                |r| r.sim_y_m,
            )
            .wide(),
        );
    }
    path.push(line(rows, "estimate", BLUE, false, |r| r.x_m, |r| r.y_m));
    let (xr, yr) = equal_aspect(&path, left.dim_in_pixel());
    draw_panel(
        &left,
        "X–Y path",
        "x [m]",
        "y [m]",
        &path,
        Some(xr),
        Some(yr),
    )?;

    let panels = right.split_evenly((4, 1));
    let t_range = Some(range(rows.iter().map(|r| r.t_s)));
    draw_panel(
        &panels[0],
        "forward velocity command v_c",
        "t [s]",
        "v [m/s]",
        &[
            line(rows, "v_c sent", BLUE, false, t, |r| r.v_cmd_m_s),
            line(rows, "v measured", ORANGE, false, t, |r| r.v_m_s),
        ],
        t_range,
        None,
    )?;
    draw_panel(
        &panels[1],
        "turn-rate command ω_c",
        "t [s]",
        "ω [rad/s]",
        &[
            line(rows, "ω_c sent", BLUE, false, t, |r| r.omega_cmd_rad_s),
            line(rows, "ω measured", ORANGE, false, t, |r| r.omega_rad_s),
        ],
        t_range,
        None,
    )?;
    if table.has_reference {
        // A tracker: the thesis plots the error variables.
        let theta_err: Vec<(f64, f64)> = rows
            .iter()
            .map(|r| (r.t_s, wrap_angle(r.theta_rad - r.theta_ref_rad)))
            .collect();
        let errors = [
            line(rows, "x − x_ref [m]", BLUE, false, t, |r| {
                r.x_m - r.x_ref_m
            }),
            line(rows, "y − y_ref [m]", GREEN, false, t, |r| {
                r.y_m - r.y_ref_m
            }),
            Line {
                label: "θ − θ_ref [rad]",
                points: theta_err,
                color: VERMILION,
                dashed: false,
                width: 2,
            },
        ];
        draw_panel(
            &panels[2],
            "tracking error",
            "t [s]",
            "error [m, rad]",
            &errors,
            t_range,
            None,
        )?;
    } else {
        let heading = unwrap_angles(rows.iter().map(|r| (r.t_s, r.theta_rad)));
        let pose = [
            line(rows, "x [m]", BLUE, false, t, |r| r.x_m),
            line(rows, "y [m]", GREEN, false, t, |r| r.y_m),
            Line {
                label: "θ [rad]",
                points: heading,
                color: VERMILION,
                dashed: false,
                width: 2,
            },
        ];
        draw_panel(
            &panels[2],
            "pose",
            "t [s]",
            "x, y [m]; θ [rad]",
            &pose,
            t_range,
            None,
        )?;
    }
    let mut pitch = vec![line(rows, "pitch", PURPLE, false, t, |r| {
        r.pitch_rad.to_degrees()
    })];
    if table.has_sim {
        pitch.push(line(rows, "true pitch (sim)", ORANGE, true, t, |r| {
            r.sim_pitch_rad.to_degrees()
        }));
    }
    draw_panel(
        &panels[3], "pitch α", "t [s]", "α [deg]", &pitch, t_range, None,
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_split_at_nan() {
        let p = [(0.0, 1.0), (1.0, f64::NAN), (2.0, 2.0), (3.0, 3.0)];
        assert_eq!(
            segments(&p),
            vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]
        );
    }

    #[test]
    fn ranges_are_never_empty() {
        assert_eq!(range(std::iter::empty()), (-1.0, 1.0));
        let (lo, hi) = range([2.0, 2.0].into_iter());
        assert!(lo < 2.0 && hi > 2.0);
        let (lo, hi) = range([0.0, 10.0, f64::NAN].into_iter());
        assert!((lo + 0.5).abs() < 1e-12 && (hi - 10.5).abs() < 1e-12);
    }

    #[test]
    fn angles_unwrap_and_wrap() {
        let pi = std::f64::consts::PI;
        let u = unwrap_angles([(0.0, 3.0), (1.0, -3.0), (2.0, -2.5)].into_iter());
        assert!((u[1].1 - (2.0 * pi - 3.0)).abs() < 1e-12);
        assert!((u[2].1 - (2.0 * pi - 2.5)).abs() < 1e-12);
        assert!((wrap_angle(3.0 * pi) - pi).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
    }

    #[test]
    fn format_from_extension() {
        assert_eq!(ImageFormat::of(Path::new("a.PNG")), Some(ImageFormat::Png));
        assert_eq!(ImageFormat::of(Path::new("a.svg")), Some(ImageFormat::Svg));
        assert_eq!(ImageFormat::of(Path::new("a.jpg")), None);
    }

    #[test]
    fn bundled_font_loads() {
        assert!(register_font().is_ok());
    }
}
