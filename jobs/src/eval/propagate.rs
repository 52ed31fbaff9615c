//! `hoi eval propagate`: the true grasp aligned, propagated and scored through the episode.

use super::{Result, bail, truth_pairs};
use crate::pipeline::{Settings, propagate_truth};
use hoiprior_datasets::load_episode;
use hoiprior_propagate::eval::Score;
use serde::Serialize;
use std::path::Path;
/// `hoi eval propagate DIR`.
#[derive(Debug, Clone, Serialize)]
pub struct PropagateEval {
    pub episodes: usize,
    /// Means over episodes of the per-episode figures.
    pub object_error_mean_mm: f64,
    pub object_error_max_mm: f64,
    pub rotation_error_mean_deg: f64,
    pub rotation_error_max_deg: f64,
    pub motion_error_max_mm: f64,
    pub transition_error_mm: f64,
    /// Worst episode's figures.
    pub worst_motion_error_mm: f64,
    pub worst_rotation_error_deg: f64,
    pub worst_approach_penetration_cm: f64,
    /// The true hand's own deepest approach penetration, worst episode (the reference).
    pub worst_true_approach_penetration_cm: f64,
    /// Episodes whose approach stays within 0.3 cm, and whose true contacts are all in contact
    /// at the transition.
    pub approach_within_3mm: usize,
    pub contacts_kept: usize,
    pub release_within_3_frames: usize,
    pub rows: Vec<(String, Score)>,
    pub errors: Vec<String>,
}

pub fn eval(dir: &Path, s: &Settings) -> Result<PropagateEval> {
    let pairs = truth_pairs(dir)?;
    if pairs.is_empty() {
        bail!("{}: no episodes with ground truth (make some with `hoi synth`)", dir.display());
    }
    let (mut rows, mut errors) = (Vec::new(), Vec::new());
    for (ep_path, truth_path) in &pairs {
        let r = (|| -> Result<(String, Score)> {
            let t = super::read_truth(truth_path)?;
            let loaded = load_episode(ep_path)?;
            let (score, _) = propagate_truth(ep_path, &loaded, &t, s)?;
            Ok((t.id, score))
        })();
        match r {
            Ok(r) => rows.push(r),
            Err(e) => errors.push(format!("{e:#}")),
        }
    }
    let n = rows.len().max(1) as f64;
    let mean = |f: &dyn Fn(&Score) -> f64| rows.iter().map(|(_, s)| f(s)).sum::<f64>() / n;
    let worst = |f: &dyn Fn(&Score) -> f64| rows.iter().map(|(_, s)| f(s)).fold(0.0, f64::max);
    Ok(PropagateEval {
        episodes: rows.len(),
        object_error_mean_mm: mean(&|s| s.object_error_mean_mm),
        object_error_max_mm: mean(&|s| s.object_error_max_mm),
        rotation_error_mean_deg: mean(&|s| s.rotation_error_mean_deg),
        rotation_error_max_deg: mean(&|s| s.rotation_error_max_deg),
        motion_error_max_mm: mean(&|s| s.motion_error_max_mm),
        transition_error_mm: mean(&|s| s.transition_error_mm),
        worst_motion_error_mm: worst(&|s| s.motion_error_max_mm),
        worst_rotation_error_deg: worst(&|s| s.rotation_error_max_deg),
        worst_approach_penetration_cm: worst(&|s| s.max_approach_penetration_cm),
        worst_true_approach_penetration_cm: worst(&|s| s.true_approach_penetration_cm),
        approach_within_3mm: rows.iter().filter(|(_, s)| s.max_approach_penetration_cm <= 0.3).count(),
        contacts_kept: rows.iter().filter(|(_, s)| s.true_contacts.iter().all(|c| s.contacts_at_transition.contains(c))).count(),
        release_within_3_frames: rows.iter().filter(|(_, s)| s.release_error_frames.abs() <= 3).count(),
        rows,
        errors,
    })
}
