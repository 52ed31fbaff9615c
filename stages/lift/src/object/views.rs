//! The frames of one lift: the window before the transition with a camera pose, and the views
//! fused from it (evenly spaced; with estimated depth, those where the hands are still away from
//! the grasp point when enough are).

use super::Grasp;
use crate::{LiftError, geometry};
use hoiprior_core::frames::iso_from_pose;
use nalgebra::Isometry3;

/// The frames of the window (`window_s` before the transition, up to it) that have a camera
/// pose, with that pose.
pub(super) fn window(g: &Grasp<'_>) -> Result<Vec<(usize, Isometry3<f64>)>, LiftError> {
    let (cfg, ep, frame) = (g.cfg, g.ep, g.frame);
    let episode_err = LiftError::Object;
    let fps = if ep.meta.fps > 0.0 { ep.meta.fps } else { 30.0 };
    let first = frame.saturating_sub((cfg.window_s * fps).round() as usize);
    let window: Vec<(usize, Isometry3<f64>)> = (first..=frame).filter_map(|f| ep.camera_poses[f].map(|p| (f, iso_from_pose(&p)))).collect();
    if window.is_empty() {
        return Err(episode_err(format!("no camera pose in frames {first}..={frame}")));
    }
    Ok(window)
}

/// The views to fuse: at most `views` frames of the window, evenly spaced, ending at the
/// transition.
pub(super) fn fused_views(g: &Grasp<'_>, window: &[(usize, Isometry3<f64>)], estimated: bool) -> Vec<(usize, Isometry3<f64>)> {
    let (cfg, center) = (g.cfg, g.center);
    // Estimated depth is unreliable on the moving hand, whose pixels can land near the object:
    // fuse only frames where the hand is still away from where it will grasp (when enough are).
    let mut fusable = window.to_vec();
    if cfg.min_hand_distance_m > 0.0 && estimated {
        let away: Vec<(usize, Isometry3<f64>)> = window
            .iter()
            .copied()
            .filter(|(f, _)| geometry::distance_to_segments(&center, &g.bones_at(*f)) >= cfg.min_hand_distance_m)
            .collect();
        if away.len() >= 3 {
            fusable = away;
        }
    }
    if fusable.len() <= cfg.views {
        fusable.clone()
    } else {
        let mut v: Vec<(usize, Isometry3<f64>)> =
            (0..cfg.views).map(|i| fusable[(i * (fusable.len() - 1)) / (cfg.views - 1).max(1)]).collect();
        v.dedup_by_key(|x| x.0);
        v
    }
}
