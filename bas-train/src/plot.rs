//! SVG plots of an episode (angle and force over time).
use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::prelude::*;

/// Plot two series sharing a time axis, one panel each, to an SVG file.
pub fn episode_svg(
    path: &Path,
    title: &str,
    dt: f64,
    top: (&str, &[f64]),
    bottom: (&str, &[f64]),
) -> Result<()> {
    let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| anyhow!("{e}"))?;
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
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..(n as f64 * dt), (lo - pad)..(hi + pad))
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("time [s]")
            .y_desc(label)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .draw_series(LineSeries::new(
                ys.iter().enumerate().map(|(i, &y)| (i as f64 * dt, y)),
                colour,
            ))
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}
