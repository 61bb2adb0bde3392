//! `plan.png`: a waypoint plan before flight (`sim-link plan`): the path over the straight legs, the
//! four flat outputs, speed and acceleration against their limits, θd/φd against the law's limit.

use std::path::Path;

use ground::plan::Plan;
use ground::plan::allocate::thrust_tilt;
use plotters::style::RGBColor;

use super::plots::{PALETTE, Panel, draw_figure, register_font, series, time_panel};

const PLAN: RGBColor = RGBColor(220, 40, 40);
const LEGS: RGBColor = RGBColor(150, 150, 150);
const LIMIT: RGBColor = RGBColor(0, 0, 0);

/// Draws `plan` (sampled every `step` seconds) into `path`, with the law's tilt limit
/// `tilt_limit_rad` \[rad\] on the angle panel.
pub fn write_plan_figure(
    path: &Path,
    name: &str,
    plan: &Plan,
    tilt_limit_rad: f64,
) -> anyhow::Result<()> {
    register_font()?;
    let end = plan.end_time();
    let n = 2000;
    let ts: Vec<f64> = (0..=n).map(|i| end * f64::from(i) / f64::from(n)).collect();
    let samples: Vec<_> = ts.iter().map(|t| (*t, plan.sample(*t))).collect();
    let at = |f: &dyn Fn(&ground::trajectory::RefSample) -> f64| -> Vec<(f64, f64)> {
        samples.iter().map(|(t, s)| (*t, f(s))).collect()
    };
    let w = plan.waypoints();
    let l = plan.limits();
    let flat = |v: f64| vec![(0.0, v), (end, v)];
    let g = ground::gains::PAPER_GRAVITY;
    let panels = vec![
        Panel {
            title: "top view: y (east) vs x (north)".into(),
            x_desc: "x [m]",
            y_desc: "y [m]".into(),
            series: vec![
                series(
                    "straight legs",
                    LEGS,
                    w.iter().map(|p| (p.pos[0], p.pos[1])).collect(),
                ),
                series(
                    "plan",
                    PLAN,
                    samples.iter().map(|(_, s)| (s.x[0], s.y[0])).collect(),
                ),
            ],
        },
        time_panel(
            "x, y, -z (up) [m] and psi [rad]",
            "m, rad",
            vec![
                series("x", PALETTE[0], at(&|s| s.x[0])),
                series("y", PALETTE[1], at(&|s| s.y[0])),
                series("-z", PALETTE[2], at(&|s| -s.z[0])),
                series("psi", PALETTE[3], at(&|s| s.psi[0])),
            ],
        ),
        time_panel(
            "speed and acceleration (lines: the plan's limits)",
            "m/s, m/s²",
            vec![
                series(
                    "|v| [m/s]",
                    PALETTE[0],
                    at(&|s| (s.x[1].powi(2) + s.y[1].powi(2) + s.z[1].powi(2)).sqrt()),
                ),
                series(
                    "|a| [m/s²]",
                    PALETTE[1],
                    at(&|s| (s.x[2].powi(2) + s.y[2].powi(2) + s.z[2].powi(2)).sqrt()),
                ),
                series("max speed", PALETTE[0], flat(l.max_speed_mps)),
                series("max accel", PALETTE[1], flat(l.max_accel_mps2)),
            ],
        ),
        time_panel(
            format!(
                "thrust tilt (plan limit {:.0}°, law limit ±{:.0}°)",
                l.max_tilt_deg,
                tilt_limit_rad.to_degrees()
            ),
            "deg",
            vec![
                series(
                    "tilt",
                    PALETTE[0],
                    at(&|s| thrust_tilt([s.x[2], s.y[2], s.z[2]], g).to_degrees()),
                ),
                series("plan limit", PALETTE[2], flat(l.max_tilt_deg)),
                series("law limit", LIMIT, flat(tilt_limit_rad.to_degrees())),
            ],
        ),
    ];
    draw_figure(
        path,
        &format!("Waypoint plan {name}: {} legs, {end:.1} s", plan.segments()),
        (2, 2),
        (1400, 900),
        &panels,
    )
}
