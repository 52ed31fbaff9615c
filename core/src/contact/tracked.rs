//! The IK targets of a grasp from the tracked frames: one frame's keypoints, and the grasp
//! frame averaged with the frames the hand holds still after it.

use super::Config;
use crate::hand::ik::IkTargets;
use hoiprior_schemas::{Episode, HandFrame, NUM_KEYPOINTS, Side};
use nalgebra::Vector3;

/// IK targets of one tracked frame.
pub fn targets(frame: &HandFrame) -> IkTargets {
    let mut t = IkTargets { keypoints: [None; NUM_KEYPOINTS], confidence: [0.0; NUM_KEYPOINTS] };
    for i in 0..NUM_KEYPOINTS {
        t.keypoints[i] = frame.keypoints.get(i).copied().flatten().map(Vector3::from);
        t.confidence[i] = frame.confidence.get(i).copied().unwrap_or(0.0) as f64;
    }
    t
}

/// The tracked frames [`grasp_targets`] reads for a grasp of `hand` at `frame`: the frame and
/// those within `cfg.hold_window_s` after it.
pub fn hold_frames(cfg: &Config, frames: &[HandFrame], frame: usize) -> std::ops::Range<usize> {
    let Some(t0) = frames.get(frame).map(|h| h.timestamp_ns) else { return frame..frame };
    let window_ns = (cfg.hold_window_s * 1e9).round() as i64;
    let end = frame + 1 + frames[frame + 1..].iter().take_while(|h| h.timestamp_ns - t0 <= window_ns).count();
    frame..end
}

/// The IK targets of a grasp of `hand` at `frame`, and how many tracked frames went into them.
///
/// The grasp frame's keypoints are averaged with those of the frames of [`hold_frames`]
/// ([`Config::hold_window_s`]): each frame is registered rigidly (confidence-weighted Kabsch
/// on the keypoints both track, at least 6) onto the grasp frame, then onto the first round's
/// average; a frame whose registration leaves an RMS above [`Config::hold_max_rms_m`] is left
/// out, and so is one with fewer than 6 shared keypoints. The average stays where the grasp
/// frame puts the hand. A keypoint missing at the grasp frame is filled from the later frames
/// that track it. `None`: the frame is past the episode.
pub fn grasp_targets(cfg: &Config, episode: &Episode, hand: Side, frame: usize) -> Option<(IkTargets, usize)> {
    let frames = episode.hand(hand);
    let base = targets(frames.get(frame)?);
    if base.valid() < 6 {
        return Some((base, 1));
    }
    let window: Vec<IkTargets> = hold_frames(cfg, frames, frame).map(|f| targets(&frames[f])).collect();
    if window.len() == 1 {
        return Some((base, 1));
    }
    let mut reference = base.clone();
    let mut used = 1;
    for _round in 0..2 {
        let mut sum = [Vector3::zeros(); NUM_KEYPOINTS];
        let (mut weight, mut count) = ([0.0; NUM_KEYPOINTS], [0usize; NUM_KEYPOINTS]);
        used = 0;
        for t in &window {
            let shared: Vec<usize> = (0..NUM_KEYPOINTS).filter(|&i| t.tracks(i) && reference.tracks(i)).collect();
            if shared.len() < 6 {
                continue;
            }
            let src: Vec<Vector3<f64>> = shared.iter().filter_map(|&i| t.keypoints[i]).collect();
            let dst: Vec<Vector3<f64>> = shared.iter().filter_map(|&i| reference.keypoints[i]).collect();
            let w: Vec<f64> = shared.iter().map(|&i| t.confidence[i].min(reference.confidence[i])).collect();
            let Some(iso) = crate::frames::rigid_fit(&src, &dst, Some(&w)) else { continue };
            let residual = src
                .iter()
                .zip(&dst)
                .zip(&w)
                .map(|((s, d), w)| w * (iso * nalgebra::Point3::from(*s) - nalgebra::Point3::from(*d)).norm_squared())
                .sum::<f64>();
            if (residual / w.iter().sum::<f64>()).sqrt() > cfg.hold_max_rms_m {
                continue;
            }
            used += 1;
            for i in (0..NUM_KEYPOINTS).filter(|&i| t.tracks(i)) {
                let p = iso * nalgebra::Point3::from(t.keypoints[i].unwrap_or_default());
                sum[i] += p.coords * t.confidence[i];
                weight[i] += t.confidence[i];
                count[i] += 1;
            }
        }
        if used == 0 {
            return Some((base, 1));
        }
        for i in 0..NUM_KEYPOINTS {
            if weight[i] > 0.0 {
                reference.keypoints[i] = Some(sum[i] / weight[i]);
                // The mean confidence of the frames averaged.
                reference.confidence[i] = weight[i] / count[i] as f64;
            }
        }
    }
    Some((reference, used))
}
