//! Flight report: `samples.csv` and PNG figures like the paper's Figs 3–15; the figures of a
//! sweep in [`sweep_plots`].

pub mod csv;
#[cfg(feature = "foxglove")]
pub mod mcap;
pub mod plan_plots;
pub mod plots;
pub mod sweep_plots;

use std::path::Path;

use anyhow::Context;

use crate::metrics::{Metrics, Sample};

/// Writes `samples.csv`, `metrics.json` and every figure into `dir` (created if missing).
/// Returns the paths written.
pub fn write_all(
    dir: &Path,
    samples: &[Sample],
    metrics: &Metrics,
) -> anyhow::Result<Vec<std::path::PathBuf>> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output directory {}", dir.display()))?;
    let mut written = Vec::new();
    let csv_path = dir.join("samples.csv");
    csv::write(&csv_path, samples)?;
    written.push(csv_path);
    let json_path = dir.join("metrics.json");
    let json = serde_json::to_string_pretty(metrics).context("cannot serialise metrics")?;
    std::fs::write(&json_path, json + "\n")
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    written.push(json_path);
    written.extend(plots::write_figures(dir, samples, metrics)?);
    Ok(written)
}
