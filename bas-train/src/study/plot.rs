//! Plots: an episode's trajectory, and learning curves like the thesis's figures 6.2–6.4.
//! Both as SVG and PNG. Text needs a TrueType font: the first of a few common system fonts
//! (DejaVu Sans, Liberation Sans) is used; without one the plots are drawn without text.
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

const FONTS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Register a system font for plot text once; false if none was found.
pub fn font_available() -> bool {
    static FONT: OnceLock<bool> = OnceLock::new();
    *FONT.get_or_init(|| {
        for path in FONTS {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

fn e<E: std::fmt::Display>(x: E) -> anyhow::Error {
    anyhow!("plot: {x}")
}

/// Plot two series sharing a time axis, one panel each (an episode's angle and force),
/// to `path` (SVG) and the same name with `.png`.
pub fn episode(
    path: &Path,
    title: &str,
    dt: f64,
    top: (&str, &[f64]),
    bottom: (&str, &[f64]),
) -> Result<()> {
    draw_episode(
        SVGBackend::new(path, (900, 600)).into_drawing_area(),
        title,
        dt,
        top,
        bottom,
    )?;
    let png = path.with_extension("png");
    draw_episode(
        BitMapBackend::new(&png, (900, 600)).into_drawing_area(),
        title,
        dt,
        top,
        bottom,
    )
}

fn draw_episode<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    dt: f64,
    top: (&str, &[f64]),
    bottom: (&str, &[f64]),
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let text = font_available();
    root.fill(&WHITE).map_err(e)?;
    let root = if text {
        root.titled(title, ("sans-serif", 22)).map_err(e)?
    } else {
        root
    };
    let panels = root.split_evenly((2, 1));
    for (area, (label, ys), colour) in [(&panels[0], top, &BLUE), (&panels[1], bottom, &RED)] {
        let n = ys.len().max(2);
        let (lo, hi) = ys
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &y| {
                (l.min(y), h.max(y))
            });
        let pad = ((hi - lo) * 0.1).max(1e-3);
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(if text { 35 } else { 0 })
            .y_label_area_size(if text { 60 } else { 0 })
            .build_cartesian_2d(0.0..(n as f64 * dt), (lo - pad)..(hi + pad))
            .map_err(e)?;
        if text {
            chart
                .configure_mesh()
                .x_desc("time [s]")
                .y_desc(label)
                .draw()
                .map_err(e)?;
        }
        chart
            .draw_series(LineSeries::new(
                ys.iter().enumerate().map(|(i, &y)| (i as f64 * dt, y)),
                colour,
            ))
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// One learning curve: (training episodes, mean, 95 % half-width) per point.
pub struct Curve {
    /// Legend label.
    pub label: String,
    /// Points.
    pub points: Vec<(f64, f64, f64)>,
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(0, 150, 0),
    RGBColor(0, 0, 220),
    RGBColor(220, 0, 0),
    RGBColor(0, 0, 0),
    RGBColor(200, 120, 0),
    RGBColor(140, 0, 160),
];

/// Learning curves with 95 % intervals and a horizontal reference line, SVG and PNG.
pub fn learning_curves(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
    reference: Option<(&str, f64)>,
) -> Result<()> {
    let xs = curves.iter().flat_map(|c| c.points.iter().map(|p| p.0));
    let (x_lo, x_hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
        (l.min(x), h.max(x))
    });
    let ys = curves
        .iter()
        .flat_map(|c| c.points.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2]))
        .chain(reference.map(|r| r.1))
        .filter(|y| y.is_finite());
    let (y_lo, y_hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), y| {
        (l.min(y), h.max(y))
    });
    if !x_lo.is_finite() || !y_lo.is_finite() {
        return Err(anyhow!("plot: nothing to draw"));
    }
    let pad = ((y_hi - y_lo) * 0.05).max(1e-6);
    let frame = Frame {
        title,
        x_label,
        y_label,
        x: (x_lo, x_hi * 1.02),
        y: (y_lo - pad, y_hi + pad),
    };
    draw_curves(
        SVGBackend::new(path, (1000, 650)).into_drawing_area(),
        &frame,
        curves,
        reference,
    )?;
    let png = path.with_extension("png");
    draw_curves(
        BitMapBackend::new(&png, (1000, 650)).into_drawing_area(),
        &frame,
        curves,
        reference,
    )
}

struct Frame<'a> {
    title: &'a str,
    x_label: &'a str,
    y_label: &'a str,
    x: (f64, f64),
    y: (f64, f64),
}

fn draw_curves<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    frame: &Frame<'_>,
    curves: &[Curve],
    reference: Option<(&str, f64)>,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let text = font_available();
    let (x_lo, x_hi) = frame.x;
    root.fill(&WHITE).map_err(e)?;
    let mut b = ChartBuilder::on(&root);
    b.margin(15);
    if text {
        b.caption(frame.title, ("sans-serif", 22))
            .x_label_area_size(45)
            .y_label_area_size(75);
    }
    let mut chart = b
        .build_cartesian_2d(x_lo..x_hi, frame.y.0..frame.y.1)
        .map_err(e)?;
    if text {
        chart
            .configure_mesh()
            .x_desc(frame.x_label)
            .y_desc(frame.y_label)
            .draw()
            .map_err(e)?;
    }
    for (i, c) in curves.iter().enumerate() {
        let col = COLOURS[i % COLOURS.len()];
        let series = chart
            .draw_series(LineSeries::new(
                c.points.iter().map(|p| (p.0, p.1)),
                col.stroke_width(2),
            ))
            .map_err(e)?;
        if text {
            series.label(c.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
            });
        }
        chart
            .draw_series(
                c.points.iter().map(|p| {
                    ErrorBar::new_vertical(p.0, p.1 - p.2, p.1, p.1 + p.2, col.filled(), 6)
                }),
            )
            .map_err(e)?;
    }
    if let Some((label, y)) = reference {
        let grey = RGBColor(120, 120, 120);
        let s = chart
            .draw_series(DashedLineSeries::new(
                vec![(x_lo, y), (x_hi, y)],
                8,
                5,
                grey.stroke_width(2),
            ))
            .map_err(e)?;
        if text {
            s.label(label.to_string()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(2))
            });
        }
    }
    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}
