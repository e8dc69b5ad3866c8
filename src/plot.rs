//! PNG charts for benchmark and accuracy reports, drawn with plotters into a pixel buffer and
//! encoded with the `image` crate (written atomically, like every output of strahl).
//!
//! Labels need a TrueType font: the file `STRAHL_FONT` names, else the first of a few common
//! system fonts, is loaded at run time (Debian: `fonts-dejavu-core`). Without one, charts are
//! refused with a clear error and the caller carries on without them (the GPU machine has no
//! fonts: `ci/device-run.sh` points `STRAHL_FONT` at one carried along in `.fonts/`).

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::render::image::write_png_rgb8;

const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

fn font_ready() -> Result<()> {
    static READY: OnceLock<bool> = OnceLock::new();
    let chosen = std::env::var("STRAHL_FONT").ok();
    let ok = *READY.get_or_init(|| {
        chosen.iter().map(String::as_str).chain(FONT_PATHS).any(|p| {
            std::fs::read(p).ok().is_some_and(|bytes| {
                // plotters keeps the font for the life of the program.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
            })
        })
    });
    let looked: Vec<&str> = chosen.iter().map(String::as_str).chain(FONT_PATHS).collect();
    if ok { Ok(()) } else { Err(Error::Invalid(format!("no font for chart labels (looked for {}; STRAHL_FONT names another)", looked.join(", ")))) }
}

fn plot_error(e: impl std::fmt::Display) -> Error {
    Error::Invalid(format!("drawing a chart: {e}"))
}

const W: u32 = 1280;
const H: u32 = 720;

fn save(buffer: Vec<u8>, path: &Path) -> Result<()> {
    write_png_rgb8(path, W, H, buffer)
}

/// Series colours (the Tableau 10 palette, then black and maroon): distinct for up to twelve
/// series (the accuracy plot draws ten knobs, a sweep of the seed scenes and two models ten
/// scenes); beyond twelve they repeat.
const COLORS: [RGBColor; 12] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(0, 0, 0),
    RGBColor(128, 0, 0),
];

/// Grouped bars: one group per category, one bar per series, on a log10 y axis when `log_y`.
pub fn grouped_bars(path: &Path, title: &str, y_label: &str, categories: &[String], series: &[(String, Vec<f64>)], log_y: bool) -> Result<()> {
    font_ready()?;
    let mut buffer = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let values = series.iter().flat_map(|s| s.1.iter().copied()).filter(|v| v.is_finite() && *v > 0.0);
        let (lo, hi) = values.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let (lo, hi) = if hi > 0.0 { (lo, hi) } else { (0.1, 1.0) };
        let y = |v: f64| if log_y { v.max(lo).log10() } else { v };
        let (y0, y1) = if log_y { ((lo / 2.0).log10(), (hi * 2.0).log10()) } else { (0.0, hi * 1.1) };
        let n = categories.len().max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 28))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(90)
            .build_cartesian_2d(0.0..n, y0..y1)
            .map_err(plot_error)?;
        let cats = categories.to_vec();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(categories.len() * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - i as f64 - 0.5).abs() < 0.01 && i < cats.len() { cats[i].clone() } else { String::new() }
            })
            .y_desc(if log_y { format!("{y_label} (log10)") } else { y_label.to_string() })
            .y_label_formatter(&|v| if log_y { format!("{:.3}", 10f64.powf(*v)) } else { format!("{v:.3}") })
            .label_style(("sans-serif", 16))
            .draw()
            .map_err(plot_error)?;
        let k = series.len().max(1) as f64;
        for (si, (name, vals)) in series.iter().enumerate() {
            let color = COLORS[si % COLORS.len()];
            chart
                .draw_series(vals.iter().enumerate().filter(|(_, v)| v.is_finite() && **v > 0.0).map(|(ci, v)| {
                    let x0 = ci as f64 + 0.1 + 0.8 * si as f64 / k;
                    Rectangle::new([(x0, y0), (x0 + 0.8 / k, y(*v))], color.filled())
                }))
                .map_err(plot_error)?
                .label(name.as_str())
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 12, y + 6)], color.filled()));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.9)).border_style(BLACK).label_font(("sans-serif", 16)).draw().map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    save(buffer, path)
}

/// Lines with markers, optionally on log10 axes (for sweeps and error-versus-time plots).
pub fn lines(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[(String, Vec<(f64, f64)>)], log_x: bool, log_y: bool) -> Result<()> {
    font_ready()?;
    let mut buffer = vec![255u8; (W * H * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let tx = |v: f64| if log_x { v.max(1e-30).log10() } else { v };
        let ty = |v: f64| if log_y { v.max(1e-30).log10() } else { v };
        let pts: Vec<(f64, f64)> = series.iter().flat_map(|s| s.1.iter().copied()).filter(|(x, y)| x.is_finite() && y.is_finite()).map(|(x, y)| (tx(x), ty(y))).collect();
        let (mut x0, mut x1, mut y0, mut y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY), |a, p| (a.0.min(p.0), a.1.max(p.0), a.2.min(p.1), a.3.max(p.1)));
        if !(x0 < x1) {
            (x0, x1) = (x0.min(0.0) - 1.0, x1.max(0.0) + 1.0);
        }
        if !(y0 < y1) {
            (y0, y1) = (y0.min(0.0) - 1.0, y1.max(0.0) + 1.0);
        }
        let (dx, dy) = (0.05 * (x1 - x0), 0.05 * (y1 - y0));
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 28))
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(90)
            .build_cartesian_2d((x0 - dx)..(x1 + dx), (y0 - dy)..(y1 + dy))
            .map_err(plot_error)?;
        let fx = move |v: &f64| if log_x { format!("{:.3}", 10f64.powf(*v)) } else { format!("{v:.3}") };
        let fy = move |v: &f64| if log_y { format!("{:.3}", 10f64.powf(*v)) } else { format!("{v:.3}") };
        chart
            .configure_mesh()
            .x_desc(if log_x { format!("{x_label} (log10)") } else { x_label.to_string() })
            .y_desc(if log_y { format!("{y_label} (log10)") } else { y_label.to_string() })
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .label_style(("sans-serif", 16))
            .draw()
            .map_err(plot_error)?;
        for (si, (name, points)) in series.iter().enumerate() {
            let color = COLORS[si % COLORS.len()];
            let p: Vec<(f64, f64)> = points.iter().filter(|(x, y)| x.is_finite() && y.is_finite()).map(|&(x, y)| (tx(x), ty(y))).collect();
            chart.draw_series(LineSeries::new(p.clone(), color.stroke_width(2))).map_err(plot_error)?.label(name.as_str()).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2)));
            chart.draw_series(p.into_iter().map(|q| Circle::new(q, 4, color.filled()))).map_err(plot_error)?;
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.9)).border_style(BLACK).label_font(("sans-serif", 16)).draw().map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    save(buffer, path)
}
