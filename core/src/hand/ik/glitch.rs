//! Glitch rejection of keypoint sequences before the fit: a temporal Hampel test against the
//! robust local (Theil–Sen) trajectory.

use super::IkTargets;
use hoiprior_schemas::NUM_KEYPOINTS;
use nalgebra::Vector3;

/// Drop keypoints that jump away from their robust local trajectory (Hampel-style test over
/// `±half_window` frames, symmetric, clipped at the sequence ends): a keypoint is dropped when it
/// lies farther than `threshold` plus the window's median step from the Theil–Sen line. Returns
/// the confidences to use. A glitch needs fewer than `half_window + 1` consecutive frames to be
/// caught.
pub fn reject_glitches(frames: &[IkTargets], half_window: usize, threshold: f64) -> Vec<[f64; NUM_KEYPOINTS]> {
    let mut out: Vec<[f64; NUM_KEYPOINTS]> = frames.iter().map(|f| f.confidence).collect();
    // Reused buffers; medians by selection (O(n)), not sorting.
    let mut pts: Vec<(f64, f64)> = Vec::with_capacity(2 * half_window + 1);
    let mut slopes: Vec<f64> = Vec::with_capacity((2 * half_window + 1) * half_window);
    let mut resid: Vec<f64> = Vec::with_capacity(2 * half_window + 1);
    let median = |v: &mut Vec<f64>| -> f64 {
        let m = v.len() / 2;
        *v.select_nth_unstable_by(m, f64::total_cmp).1
    };
    let mut step = vec![0.0f64; frames.len()];
    for k in 0..NUM_KEYPOINTS {
        // Frame-to-frame step lengths (missing neighbours count as large): a window whose steps
        // all stay below half the threshold cannot hold a point that far off any local line
        // (a glitch of any length ≤ the half window has its onset or its end inside), so the
        // Theil–Sen test is skipped there.
        for t in 1..frames.len() {
            step[t] = match (frames[t].keypoints[k], frames[t - 1].keypoints[k]) {
                (Some(a), Some(b)) => (a - b).norm(),
                _ => f64::INFINITY,
            };
        }
        for t in 0..frames.len() {
            let Some(p) = frames[t].keypoints[k] else { continue };
            // Symmetric window (clipped at the ends); the first and last frame are not tested.
            let h = half_window.min(t).min(frames.len() - 1 - t);
            if h == 0 {
                continue;
            }
            if step[t - h + 1..=t + h].iter().all(|&d| d < 0.5 * threshold) {
                continue;
            }
            // Robust local line (Theil–Sen: median slope over all pairs of the window, then the
            // median detrended position): a steadily moving keypoint is not an outlier, and a
            // glitch shorter than about a quarter of the window does not move the line.
            let mut expected = Vector3::zeros();
            for a in 0..3 {
                pts.clear();
                pts.extend((t - h..=t + h).filter_map(|u| frames[u].keypoints[k].map(|q| (u as f64 - t as f64, q[a]))));
                slopes.clear();
                for i in 0..pts.len() {
                    for j in i + 1..pts.len() {
                        slopes.push((pts[j].1 - pts[i].1) / (pts[j].0 - pts[i].0));
                    }
                }
                if slopes.is_empty() {
                    expected[a] = p[a];
                    continue;
                }
                let v = median(&mut slopes);
                resid.clear();
                resid.extend(pts.iter().map(|(dt, q)| q - v * dt));
                expected[a] = median(&mut resid);
            }
            // Fast, curved motion (a finger closing in 0.2 s) strays from any line by about a
            // step: allow the window's median step on top of the threshold.
            resid.clear();
            resid.extend(step[t - h + 1..=t + h].iter().copied().filter(|d| d.is_finite()));
            let typical = if resid.is_empty() { 0.0 } else { median(&mut resid) };
            if (p - expected).norm() > threshold + typical {
                out[t][k] = 0.0;
            }
        }
    }
    out
}
