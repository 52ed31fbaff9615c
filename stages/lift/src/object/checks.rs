//! Checks of one lift that only warn: how much of the object the hand hides at the transition,
//! and whether the depth agrees in scale with the tracked fingertips.

use super::Grasp;
use crate::WARN;
use crate::geometry::{self, pt};
use crate::provider::ObservedView;
use hoiprior_schemas::stage::{Severity, StageWarning};
use nalgebra::Vector3;

/// Hand occlusion at the transition: of the object points seen in any fused frame, the
/// fraction that the last frame (the transition) sees hidden behind something that is not
/// the object (the hand). Warns above `max_hand_occlusion`.
pub(super) fn hand_occlusion(g: &Grasp<'_>, observed: &[ObservedView], points: &[Vector3<f64>], warnings: &mut Vec<StageWarning>) -> f64 {
    let (cfg, k, side, frame) = (g.cfg, g.k, g.side, g.frame);
    let hand_occlusion = {
        let last = observed.last().expect("at least one view");
        let inv = last.world_from_camera.inverse();
        let (mut hidden, mut seen) = (0usize, 0usize);
        for p in points.iter().step_by((points.len() / 5000).max(1)) {
            let c = (inv * pt(p)).coords;
            let Some((u, v)) = k.project(&c).and_then(|(u, v)| k.pixel(u, v)) else { continue };
            let i = v * k.width + u;
            let d = last.depth.data[i] as f64;
            if last.mask[i] == 1 {
                seen += 1;
            } else if d > 0.0 && d < c.z - 0.02 {
                hidden += 1;
            }
        }
        hidden as f64 / (hidden + seen).max(1) as f64
    };
    if hand_occlusion > cfg.max_hand_occlusion {
        warnings.push(WARN.make(
            Severity::Warning,
            "hand_occludes_object",
            format!("the hand hides {:.0} % of the object at the transition; earlier frames carry the shape", 100.0 * hand_occlusion),
            Some(side),
            Some(frame),
        ));
    }
    hand_occlusion
}

/// Scale check against the fingertip anchors: where the hand has not arrived yet, the pixel
/// of a fingertip shows the object surface the fingertip will touch. The lower quartile of
/// the fingertip-to-depth ratios; warns when it is off 1 by more than `max_anchor_scale_error`.
pub(super) fn anchor_scale(g: &Grasp<'_>, observed: &[ObservedView], warnings: &mut Vec<StageWarning>) -> Option<f64> {
    let (cfg, k, side, frame) = (g.cfg, g.k, g.side, g.frame);
    let mut ratios = Vec::new();
    for v in observed {
        let bones = g.bones_at(v.frame);
        let inv = v.world_from_camera.inverse();
        for t in &g.tips {
            if geometry::distance_to_segments(t, &bones) < 0.06 {
                continue;
            }
            let c = (inv * pt(t)).coords;
            if let Some((u, vv)) = k.project(&c).and_then(|(u, vv)| k.pixel(u, vv)) {
                let d = v.depth.at(u, vv) as f64;
                if d > 0.0 && (d - c.z).abs() < 0.1 {
                    ratios.push(c.z / d);
                }
            }
        }
    }
    // Lower quartile: a fingertip on the far side of the object (a top or wrap grasp) sees the
    // object's near surface in its pixel and reads high; a wrong depth scale moves them all.
    ratios.sort_by(f64::total_cmp);
    let anchor_scale = (!ratios.is_empty()).then(|| ratios[ratios.len() / 4]);
    if let Some(s) = anchor_scale
        && (s - 1.0).abs() > cfg.max_anchor_scale_error
    {
        warnings.push(WARN.make(
            Severity::Warning,
            "depth_scale_mismatch",
            format!("depth and the tracked fingertips disagree in scale by {:.1} %", 100.0 * (s - 1.0)),
            Some(side),
            Some(frame),
        ));
    }
    anchor_scale
}
