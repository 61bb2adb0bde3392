//! Figures of a `sim-link sweep`: MAE ξ and AME ξ against each swept knob, and a stability map
//! (crash fraction as colour, crashes/N and worst AME ξ written in each cell) over the first two
//! numeric knobs. Same backend and embedded font as [`super::plots`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::anyhow;
use plotters::prelude::*;

use super::plots::{FONT, PALETTE, register_font};
use crate::cli::sweep::{PointSummary, Sweep};

/// (knob value, median MAE ξ [mm], worst AME ξ [mm]) of one grid point.
type KnobPoint = (f64, f64, f64);
/// Which of a [`KnobPoint`]'s figures a panel plots.
type YOf = fn(&KnobPoint) -> f64;

/// The numeric values of axis `i` of every point, or `None` if one does not parse.
fn numeric(rows: &[PointSummary], i: usize) -> Option<Vec<f64>> {
    rows.iter()
        .map(|r| r.knobs.get(i).and_then(|(_, v)| v.parse::<f64>().ok()))
        .collect()
}

/// A file name from a key: `link.latency_s` → `link_latency_s`.
fn slug(key: &str) -> String {
    key.chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

/// Writes the figures into `dir`; returns the files written. Axes whose values are not all
/// numbers get no figure.
pub fn write_figures(
    dir: &Path,
    sweep: &Sweep,
    rows: &[PointSummary],
) -> anyhow::Result<Vec<PathBuf>> {
    register_font()?;
    let mut written = Vec::new();
    let numeric_axes: Vec<usize> = (0..sweep.axes.len())
        .filter(|&i| numeric(rows, i).is_some() && sweep.axes[i].values.len() > 1)
        .collect();
    for &i in &numeric_axes {
        let path = dir.join(format!("sweep_{}.png", slug(&sweep.axes[i].key)));
        knob_figure(&path, sweep, rows, i)?;
        written.push(path);
    }
    if let [a, b, ..] = numeric_axes[..] {
        let path = dir.join(format!(
            "stability_{}_{}.png",
            slug(&sweep.axes[a].key),
            slug(&sweep.axes[b].key)
        ));
        stability_map(&path, sweep, rows, a, b)?;
        written.push(path);
    }
    Ok(written)
}

/// MAE ξ (median over seeds) and AME ξ (worst) against axis `i`, one line per combination of
/// the other coordinates (scenario, profile, other knobs).
fn knob_figure(path: &Path, sweep: &Sweep, rows: &[PointSummary], i: usize) -> anyhow::Result<()> {
    let err = |e: String| anyhow!("cannot draw {}: {e}", path.display());
    let key = &sweep.axes[i].key;
    let xs = numeric(rows, i).unwrap_or_default();
    // Series: the other coordinates, in first-seen order.
    let mut series: BTreeMap<String, Vec<KnobPoint>> = BTreeMap::new();
    let mut order = Vec::new();
    for (r, x) in rows.iter().zip(&xs) {
        let mut label = format!("{} {}", r.scenario, r.profile);
        for (j, (k, v)) in r.knobs.iter().enumerate() {
            if j != i {
                label += &format!(" {k}={v}");
            }
        }
        if !series.contains_key(&label) {
            order.push(label.clone());
        }
        series.entry(label).or_default().push((
            *x,
            r.mae_xi_median_m * 1e3,
            r.ame_xi_worst_m * 1e3,
        ));
    }
    let root = BitMapBackend::new(path, (1400, 650)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(
            &format!(
                "MAE and AME of xi against {key} ({} seeds per point)",
                sweep.seeds.len()
            ),
            (FONT, 24),
        )
        .map_err(|e| err(e.to_string()))?;
    let areas = root.split_evenly((1, 2));
    let panels: [(&str, YOf); 2] = [
        ("MAE xi, median over seeds [mm]", |p| p.1),
        ("AME xi, worst over seeds [mm]", |p| p.2),
    ];
    let (x0, x1) = padded(xs.iter().copied());
    for (area, (title, y_of)) in areas.iter().zip(panels) {
        let (y0, y1) = padded(series.values().flatten().map(y_of));
        let mut chart = ChartBuilder::on(area)
            .caption(title, (FONT, 17))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(key.as_str())
            .y_desc(title)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (n, label) in order.iter().enumerate() {
            let color = PALETTE[n % PALETTE.len()];
            let mut pts: Vec<(f64, f64)> = series[label].iter().map(|p| (p.0, y_of(p))).collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let finite: Vec<(f64, f64)> = pts.into_iter().filter(|p| p.1.is_finite()).collect();
            chart
                .draw_series(LineSeries::new(
                    finite.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?
                .label(label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
            chart
                .draw_series(finite.iter().map(|&p| Circle::new(p, 4, color.filled())))
                .map_err(|e| err(e.to_string()))?;
        }
        if order.len() <= 8 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .label_font((FONT, 12))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// A cell per (value of axis a, value of axis b), pooled over everything else: colour from green
/// (no crash) to red (all crashed), text crashes/N and the worst AME ξ.
fn stability_map(
    path: &Path,
    sweep: &Sweep,
    rows: &[PointSummary],
    a: usize,
    b: usize,
) -> anyhow::Result<()> {
    let err = |e: String| anyhow!("cannot draw {}: {e}", path.display());
    let (ka, kb) = (&sweep.axes[a], &sweep.axes[b]);
    let (na, nb) = (ka.values.len(), kb.values.len());
    // (crashes, flights, worst AME) per cell.
    let mut cells = vec![(0usize, 0usize, 0.0f64); na * nb];
    for r in rows {
        let ia = ka.values.iter().position(|v| *v == r.knobs[a].1);
        let ib = kb.values.iter().position(|v| *v == r.knobs[b].1);
        if let (Some(ia), Some(ib)) = (ia, ib) {
            let c = &mut cells[ia * nb + ib];
            c.0 += r.crashes;
            c.1 += r.n;
            c.2 = if r.ame_xi_worst_m.is_nan() {
                f64::NAN
            } else {
                c.2.max(r.ame_xi_worst_m)
            };
        }
    }
    let size = (
        (200 + 140 * na as u32).max(700),
        (160 + 90 * nb as u32).max(500),
    );
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(
            &format!(
                "Stability map: crashes/N and worst AME xi [mm] ({} seeds per point)",
                sweep.seeds.len()
            ),
            (FONT, 20),
        )
        .map_err(|e| err(e.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        // A range a..b of integers has b − a + 1 segments: 0..n−1 has one per value.
        .build_cartesian_2d(
            (0..na.saturating_sub(1)).into_segmented(),
            (0..nb.saturating_sub(1)).into_segmented(),
        )
        .map_err(|e| err(e.to_string()))?;
    let label = |values: &[String], v: &SegmentValue<usize>| match v {
        SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
            values.get(*i).cloned().unwrap_or_default()
        }
        SegmentValue::Last => String::new(),
    };
    let (va, vb) = (ka.values.clone(), kb.values.clone());
    let fa = move |v: &SegmentValue<usize>| label(&va, v);
    let fb = move |v: &SegmentValue<usize>| label(&vb, v);
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(ka.key.as_str())
        .y_desc(kb.key.as_str())
        .x_label_formatter(&fa)
        .y_label_formatter(&fb)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for ia in 0..na {
        for ib in 0..nb {
            let (crashes, n, ame) = cells[ia * nb + ib];
            let frac = if n > 0 {
                crashes as f64 / n as f64
            } else {
                0.0
            };
            let color = RGBColor(
                (60.0 + 180.0 * frac) as u8,
                (180.0 - 130.0 * frac) as u8,
                70,
            );
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [
                        (SegmentValue::Exact(ia), SegmentValue::Exact(ib)),
                        (SegmentValue::Exact(ia + 1), SegmentValue::Exact(ib + 1)),
                    ],
                    color.mix(0.85).filled(),
                )))
                .map_err(|e| err(e.to_string()))?;
            let text = format!("{crashes}/{n}  {:.0} mm", ame * 1e3);
            chart
                .draw_series(std::iter::once(Text::new(
                    text,
                    (SegmentValue::CenterOf(ia), SegmentValue::CenterOf(ib)),
                    (FONT, 15).into_font().color(&BLACK),
                )))
                .map_err(|e| err(e.to_string()))?;
        }
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// Range of the finite values with 5 % padding (a unit range around a single value).
fn padded(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let d = 0.5 * (1.0 + hi.abs());
        return (lo - d, hi + d);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}
