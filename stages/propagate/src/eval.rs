//! Scoring a propagated sequence against ground truth (synthetic episodes): object pose error
//! through manipulation, penetration along the approach, contact at the transition.

use crate::Output;
use hoiprior_schemas::prior::Phase;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::Serialize;

/// Figures of one propagated grasp against its truth.
#[derive(Debug, Clone, Serialize)]
pub struct Score {
    /// Frames scored for the object pose: the true manipulation (transition to true release).
    pub scored_frames: usize,
    /// Object error at its bounding-box centre, mean and max over those frames (mm).
    pub object_error_mean_mm: f64,
    pub object_error_max_mm: f64,
    /// Object rotation error, mean and max (degrees).
    pub rotation_error_mean_deg: f64,
    pub rotation_error_max_deg: f64,
    /// Max error against the true motion applied to the aligned object at the transition (the
    /// motion alone; the transition error is align's), mm.
    pub motion_error_max_mm: f64,
    /// Error at the transition frame (mm): align's offset error.
    pub transition_error_mm: f64,
    /// Max object error after the true release (the object put down), mm.
    pub after_error_max_mm: f64,
    /// Release frame found minus the true one.
    pub release_error_frames: i64,
    /// Deepest approach penetration (cm).
    pub max_approach_penetration_cm: f64,
    /// The same for the true hand over the same frames (cm; set by the caller, which has the
    /// true hand poses; 0 until then).
    pub true_approach_penetration_cm: f64,
    /// Truly touching fingerpads in contact at the transition.
    pub true_contacts: Vec<String>,
    pub contacts_at_transition: Vec<String>,
}

/// Score `out` against the true `T_world_from_object` per frame, the true release frame and the
/// truly touching fingerpads; `centre` is the object's bounding-box centre in its own frame.
pub fn score(out: &Output, truth: &[Isometry3<f64>], true_release: usize, true_contacts: &[String], centre: Vector3<f64>) -> Score {
    let c = Point3::from(centre);
    let at = |a: &Isometry3<f64>, b: &Isometry3<f64>| ((a * c) - (b * c)).norm();
    let g = out.transition;
    let e0 = (out.frames[g].world_from_object * c) - (truth[g] * c);
    let (mut pos, mut rot, mut motion) = (Vec::new(), Vec::new(), Vec::new());
    let mut after = Vec::new();
    for f in g..out.frames.len().min(truth.len()) {
        if f >= true_release {
            after.push(at(&out.frames[f].world_from_object, &truth[f]));
            continue;
        }
        let p = &out.frames[f].world_from_object;
        pos.push(at(p, &truth[f]));
        rot.push(p.rotation.angle_to(&truth[f].rotation).to_degrees());
        // The true motion applied to the aligned object at the transition.
        let expected = truth[f] * truth[g].inverse() * out.frames[g].world_from_object;
        motion.push(at(p, &expected));
    }
    let mean = |v: &[f64]| if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let approach = out.frames[..g].iter().filter(|f| f.phase == Phase::Approach).map(|f| f.metrics.penetration_depth_m).fold(0.0, f64::max);
    Score {
        scored_frames: pos.len(),
        object_error_mean_mm: 1e3 * mean(&pos),
        object_error_max_mm: 1e3 * max(&pos),
        rotation_error_mean_deg: mean(&rot),
        rotation_error_max_deg: max(&rot),
        motion_error_max_mm: 1e3 * max(&motion),
        transition_error_mm: 1e3 * e0.norm(),
        after_error_max_mm: 1e3 * max(&after),
        release_error_frames: out.release as i64 - true_release as i64,
        max_approach_penetration_cm: 100.0 * approach,
        true_approach_penetration_cm: 0.0,
        true_contacts: true_contacts.to_vec(),
        contacts_at_transition: out.frames[g].metrics.fingerpads_in_contact.clone(),
    }
}
