//! PNG figures in the spirit of the paper's Figs 3–15, drawn with plotters' bitmap
//! backend and the DejaVu Sans font embedded by the `dejavu` crate (no system fonts).

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, anyhow};
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::metrics::{BETA_NAMES, Metrics, Sample};
use common::angle::wrap_pi;

pub(crate) const FONT: &str = "sans-serif";
const DESIRED: RGBColor = RGBColor(220, 40, 40);
const ACTUAL: RGBColor = RGBColor(30, 90, 200);
pub(crate) const PALETTE: [RGBColor; 4] = [
    RGBColor(30, 90, 200),
    RGBColor(220, 40, 40),
    RGBColor(40, 160, 60),
    RGBColor(230, 150, 0),
];

pub(crate) fn register_font() -> anyhow::Result<()> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| anyhow!("the embedded DejaVu Sans font could not be parsed"));
    });
    result
}

/// One line on a panel.
pub(crate) struct Series {
    pub(crate) label: String,
    pub(crate) color: RGBColor,
    pub(crate) points: Vec<(f64, f64)>,
}

/// One chart of a figure.
pub(crate) struct Panel {
    pub(crate) title: String,
    pub(crate) x_desc: &'static str,
    pub(crate) y_desc: String,
    pub(crate) series: Vec<Series>,
}

pub(crate) fn series(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Series {
    Series {
        label: label.into(),
        color,
        points,
    }
}

pub(crate) fn time_panel(
    title: impl Into<String>,
    y_desc: impl Into<String>,
    series: Vec<Series>,
) -> Panel {
    Panel {
        title: title.into(),
        x_desc: "t [s]",
        y_desc: y_desc.into(),
        series,
    }
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = (hi - lo).max(1e-6 * (1.0 + hi.abs()));
    let pad = 0.05 * span;
    if hi - lo < 1e-9 {
        return (lo - span, hi + span);
    }
    (lo - pad, hi + pad)
}

/// Tick label with as many decimals as the axis span needs, and no "-0".
fn tick_label(v: f64, span: f64) -> String {
    let step = (span / 10.0).abs().max(1e-12);
    let decimals = (-step.log10().floor()).clamp(0.0, 9.0) as usize;
    let text = format!("{v:.decimals$}");
    if text
        .trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        text.trim_start_matches('-').to_owned()
    } else {
        text
    }
}

pub(crate) fn draw_figure(
    path: &Path,
    title: &str,
    grid: (usize, usize),
    size: (u32, u32),
    panels: &[Panel],
) -> anyhow::Result<()> {
    let err = |e: String| anyhow!("cannot draw {}: {e}", path.display());
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(title, (FONT, 26))
        .map_err(|e| err(e.to_string()))?;
    let areas = root.split_evenly(grid);
    for (area, panel) in areas.iter().zip(panels) {
        let (x0, x1) = range(
            panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.0)),
        );
        let (y0, y1) = range(
            panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.1)),
        );
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, (FONT, 17))
            .margin(10)
            .x_label_area_size(38)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(e.to_string()))?;
        let (x_span, y_span) = (x1 - x0, y1 - y0);
        let x_fmt = move |v: &f64| tick_label(*v, x_span);
        let y_fmt = move |v: &f64| tick_label(*v, y_span);
        chart
            .configure_mesh()
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .x_desc(panel.x_desc)
            .y_desc(&panel.y_desc)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for s in &panel.series {
            let color = s.color;
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?
                .label(s.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        if panel.series.len() > 1 || !panel.series.iter().all(|s| s.label.is_empty()) {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font((FONT, 13))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

fn pts(samples: &[Sample], f: impl Fn(&Sample) -> f64) -> Vec<(f64, f64)> {
    samples.iter().map(|s| (s.t, f(s))).collect()
}

fn mae_ame(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
    for v in values {
        sum += v.abs();
        max = max.max(v.abs());
        n += 1;
    }
    (sum / n.max(1) as f64, max)
}

fn error_panel(
    samples: &[Sample],
    name: &str,
    unit: &str,
    scale: f64,
    f: impl Fn(&Sample) -> f64,
) -> Panel {
    let (mae, ame) = mae_ame(samples.iter().map(&f));
    time_panel(
        format!(
            "e_{name}   MAE {:.3} {unit}   AME {:.3} {unit}",
            mae * scale,
            ame * scale
        ),
        format!("e_{name} [{unit}]"),
        vec![series("", ACTUAL, pts(samples, |s| f(s) * scale))],
    )
}

/// Draws every figure into `dir`; returns the files written.
pub fn write_figures(
    dir: &Path,
    samples: &[Sample],
    metrics: &Metrics,
) -> anyhow::Result<Vec<PathBuf>> {
    register_font()?;
    let tag = format!(
        "{} / {} / seed {}",
        metrics.scenario, metrics.profile, metrics.seed
    );
    let mut written = Vec::new();
    let mut emit =
        |name: &str, title: String, grid, size, panels: Vec<Panel>| -> anyhow::Result<()> {
            let path = dir.join(name);
            draw_figure(&path, &title, grid, size, &panels)
                .with_context(|| format!("figure {name}"))?;
            written.push(path);
            Ok(())
        };

    // Fig. 3 / 9: trajectory in the NED frame, as two projections.
    let xy = |f: fn(&Sample) -> (f64, f64)| samples.iter().map(f).collect::<Vec<_>>();
    emit(
        "trajectory.png",
        format!("Desired and flown trajectory, NED frame ({tag})"),
        (1, 2),
        (1400, 700),
        vec![
            Panel {
                title: "top view: y (east) vs x (north)".into(),
                x_desc: "x [m]",
                y_desc: "y [m]".into(),
                series: vec![
                    series("desired", DESIRED, xy(|s| (s.pos_d[0], s.pos_d[1]))),
                    series("flown", ACTUAL, xy(|s| (s.pos[0], s.pos[1]))),
                ],
            },
            Panel {
                title: "side view: height -z vs x".into(),
                x_desc: "x [m]",
                y_desc: "-z (up) [m]".into(),
                series: vec![
                    series("desired", DESIRED, xy(|s| (s.pos_d[0], -s.pos_d[2]))),
                    series("flown", ACTUAL, xy(|s| (s.pos[0], -s.pos[2]))),
                ],
            },
        ],
    )?;

    // Fig. 4 / 10: states against their references.
    let state_panel = |name: &str, unit: &str, d: fn(&Sample) -> f64, a: fn(&Sample) -> f64| {
        time_panel(
            format!("{name}: desired and flown"),
            format!("{name} [{unit}]"),
            vec![
                series("desired", DESIRED, pts(samples, d)),
                series("flown", ACTUAL, pts(samples, a)),
            ],
        )
    };
    emit(
        "states.png",
        format!("x, y, z, psi desired vs flown ({tag})"),
        (2, 2),
        (1400, 900),
        vec![
            state_panel("x", "m", |s| s.pos_d[0], |s| s.pos[0]),
            state_panel("y", "m", |s| s.pos_d[1], |s| s.pos[1]),
            state_panel("z (NED, down +)", "m", |s| s.pos_d[2], |s| s.pos[2]),
            state_panel("psi", "rad", |s| s.psi_d, |s| s.psi),
        ],
    )?;

    // Fig. 5 / 11: tracking errors with MAE and AME.
    emit(
        "errors.png",
        format!("Tracking errors ({tag})"),
        (2, 2),
        (1400, 900),
        vec![
            error_panel(samples, "x", "mm", 1e3, |s| s.pos_d[0] - s.pos[0]),
            error_panel(samples, "y", "mm", 1e3, |s| s.pos_d[1] - s.pos[1]),
            error_panel(samples, "z", "mm", 1e3, |s| s.pos_d[2] - s.pos[2]),
            error_panel(samples, "psi", "mrad", 1e3, |s| wrap_pi(s.psi_d - s.psi)),
        ],
    )?;

    // Fig. 6 / 12: θ and φ, desired vs flown, and their errors.
    emit(
        "angles.png",
        format!("theta, phi desired vs flown and errors ({tag})"),
        (2, 2),
        (1400, 900),
        vec![
            state_panel("theta", "rad", |s| s.theta_d, |s| s.theta),
            state_panel("phi", "rad", |s| s.phi_d, |s| s.phi),
            error_panel(samples, "theta", "mrad", 1e3, |s| s.theta_d - s.theta),
            error_panel(samples, "phi", "mrad", 1e3, |s| s.phi_d - s.phi),
        ],
    )?;

    // Fig. 7 / 13: PWM duties.
    let p = metrics.pwm_pct;
    emit(
        "pwm.png",
        format!("PWM duties ({tag})"),
        (1, 1),
        (1400, 700),
        vec![time_panel(
            format!(
                "airborne: min {:.1} %   mean {:.1} %   max {:.1} %",
                p.min, p.mean, p.max
            ),
            "duty [%]",
            (0..4)
                .map(|i| {
                    series(
                        format!("PWM{}", i + 1),
                        PALETTE[i],
                        pts(samples, move |s| s.pwm_pct[i]),
                    )
                })
                .collect(),
        )],
    )?;

    // Fig. 14 / 15: δ vs β and β − δ, for the channels that carry something.
    let active: Vec<usize> = (0..6)
        .filter(|&i| {
            samples
                .iter()
                .any(|s| s.beta[i] != 0.0 || s.delta_in_beta_order()[i] != 0.0)
        })
        .collect();
    if !active.is_empty() {
        let unit = |i: usize| if i == 1 || i >= 4 { "rad/s²" } else { "m/s²" };
        let est = |i: usize| match i {
            0 | 1 => "beta1",
            2 | 3 => "beta2",
            _ => "beta3",
        };
        let cols = if active.len() > 2 { 2 } else { active.len() };
        let rows = active.len().div_ceil(cols);
        let size = (1400, 450 * rows as u32);
        let vs = active
            .iter()
            .map(|&i| {
                time_panel(
                    format!("delta_{0} and {1}_{0}", BETA_NAMES[i], est(i)),
                    format!("[{}]", unit(i)),
                    vec![
                        series(
                            "delta",
                            DESIRED,
                            pts(samples, move |s| s.delta_in_beta_order()[i]),
                        ),
                        series("beta", ACTUAL, pts(samples, move |s| s.beta[i])),
                    ],
                )
            })
            .collect();
        emit(
            "beta.png",
            format!("Perturbations and extended states ({tag})"),
            (rows, cols),
            size,
            vs,
        )?;
        let errs = active
            .iter()
            .map(|&i| {
                let (mae, ame) = mae_ame(
                    samples
                        .iter()
                        .map(|s| s.beta[i] - s.delta_in_beta_order()[i]),
                );
                time_panel(
                    format!(
                        "{}_{} - delta   MAE {mae:.3}   AME {ame:.3} {}",
                        est(i),
                        BETA_NAMES[i],
                        unit(i)
                    ),
                    format!("[{}]", unit(i)),
                    vec![series(
                        "",
                        ACTUAL,
                        pts(samples, move |s| s.beta[i] - s.delta_in_beta_order()[i]),
                    )],
                )
            })
            .collect();
        emit(
            "beta_error.png",
            format!("Perturbation estimation errors ({tag})"),
            (rows, cols),
            size,
            errs,
        )?;
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::disturbance::Delta;
    use crate::metrics::{LinkCounts, MetricsAccumulator};

    #[test]
    fn tick_labels_have_no_negative_zero_and_enough_decimals() {
        assert_eq!(tick_label(-0.0, 1.0), "0.0");
        assert_eq!(tick_label(-0.00001, 1.0), "0.0");
        assert_eq!(tick_label(0.26, 1.0), "0.3");
        assert_eq!(tick_label(0.0125, 0.05), "0.013");
        assert_eq!(tick_label(40.0, 100.0), "40");
    }

    #[test]
    fn figures_are_written_as_png_files() {
        let samples: Vec<Sample> = (0..2000)
            .map(|k| {
                let t = k as f64 * 0.01;
                Sample {
                    t,
                    pos_d: [t.sin(), t.cos(), -0.5],
                    pos: [t.sin() + 0.01, t.cos(), -0.49],
                    pwm_pct: [50.0 + t.sin(), 50.0, 49.0, 51.0],
                    delta: Delta {
                        z: 0.5,
                        ..Delta::default()
                    },
                    beta: [0.5 - (-t).exp(), 0.0, 0.0, 0.0, 0.0, 0.0],
                    ..Sample::default()
                }
            })
            .collect();
        let mut acc = MetricsAccumulator::new([true, false, false, false, false, false]);
        samples.iter().for_each(|s| acc.observe_sample(s));
        let m = acc.finish("unit", "ideal", 1, 20.0, 0.0, LinkCounts::default());
        let dir = std::env::temp_dir().join(format!("sim-link-plots-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let files = write_figures(&dir, &samples, &m).expect("figures drawn");
        assert_eq!(files.len(), 7);
        for f in &files {
            let bytes = std::fs::read(f).expect("written");
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", f.display());
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
