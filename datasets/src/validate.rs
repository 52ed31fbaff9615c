//! Checks shared by every adapter: timestamps, finite values, units.

use crate::error::{DatasetError, Result};
use hoiprior_schemas::Episode;
use std::path::Path;

/// Timestamps must be strictly increasing and non-negative (MCAP log times are unsigned).
pub fn check_timestamps(path: &Path, field: &str, ts: &[i64]) -> Result<()> {
    if let Some(i) = ts.iter().position(|&t| t < 0) {
        return Err(DatasetError::invalid(path, field, format!("negative timestamp {} at index {i}", ts[i])));
    }
    if let Some(i) = ts.windows(2).position(|w| w[1] <= w[0]) {
        return Err(DatasetError::invalid(
            path,
            field,
            format!("timestamps not strictly increasing at index {}: {} then {}", i + 1, ts[i], ts[i + 1]),
        ));
    }
    Ok(())
}

/// Every value finite, else an error naming the first bad index.
pub fn check_finite(path: &Path, field: &str, values: impl IntoIterator<Item = f64>) -> Result<()> {
    for (i, v) in values.into_iter().enumerate() {
        if !v.is_finite() {
            return Err(DatasetError::invalid(path, field, format!("non-finite value {v} at flat index {i}")));
        }
    }
    Ok(())
}

/// Largest plausible distance (m) of any tracked point from the scene's centre: a human-scale
/// scene fits in a 50 m box; millimetre data read as metres is off by ×1000.
pub const MAX_SCENE_EXTENT_M: f64 = 50.0;

/// Catch unit mix-ups: hands whose bones are centimetres long in "metres" are millimetres.
/// Uses the median wrist→middle-MCP distance (≈ 0.09 m for an adult hand).
pub fn check_units(path: &Path, field: &str, episode: &Episode) -> Result<()> {
    let mut d = Vec::new();
    let mut max_abs: f64 = 0.0;
    for f in episode.left.iter().chain(&episode.right) {
        if let (Some(w), Some(m)) = (f.keypoints[0], f.keypoints[9]) {
            d.push(((w[0] - m[0]).powi(2) + (w[1] - m[1]).powi(2) + (w[2] - m[2]).powi(2)).sqrt());
        }
        for p in f.keypoints.iter().flatten() {
            max_abs = p.iter().fold(max_abs, |a, c| a.max(c.abs()));
        }
    }
    if max_abs > MAX_SCENE_EXTENT_M * 1000.0 {
        return Err(DatasetError::invalid(path, field, format!("coordinate {max_abs:.1} is far outside a human-scale scene")));
    }
    if d.is_empty() {
        return Ok(());
    }
    d.sort_by(f64::total_cmp);
    let med = d[d.len() / 2];
    if med > 1.0 {
        return Err(DatasetError::invalid(
            path,
            field,
            format!("median wrist→middle-MCP distance is {med:.1} (expected ≈ 0.09 m): values look like millimetres, expected metres"),
        ));
    }
    if med < 0.01 {
        return Err(DatasetError::invalid(
            path,
            field,
            format!(
                "median wrist→middle-MCP distance is {med:.4} (expected ≈ 0.09 m): values look scaled down (km or dm?), expected metres"
            ),
        ));
    }
    Ok(())
}
