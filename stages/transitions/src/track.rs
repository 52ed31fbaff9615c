//! Per-hand signals from tracked keypoints: palm centre, finger aperture, palm orientation,
//! with low-confidence joints dropped, glitches rejected, short gaps bridged, long gaps split.

use hoiprior_schemas::{HandFrame, NUM_KEYPOINTS};
use nalgebra::{Matrix3, Vector3};

/// Palm points: wrist and the four finger MCPs.
pub const PALM: [usize; 5] = [0, 5, 9, 13, 17];
/// Fingertips: thumb, index, middle, ring, little.
pub const TIPS: [usize; 5] = [4, 8, 12, 16, 20];

/// A keypoint that is present, finite and confident enough.
#[inline]
fn point(f: &HandFrame, i: usize, min_conf: f32) -> Option<Vector3<f64>> {
    let p = f.keypoints.get(i).copied().flatten()?;
    let c = f.confidence.get(i).copied().unwrap_or(1.0);
    // NaN confidence counts as unknown (kept); a stated low confidence drops the joint.
    if c < min_conf || !(p[0].is_finite() && p[1].is_finite() && p[2].is_finite()) {
        return None;
    }
    Some(Vector3::new(p[0], p[1], p[2]))
}

/// The raw per-frame signals of one hand (before smoothing).
#[derive(Debug, Clone, Default)]
pub struct Signals {
    /// Palm centre (mean of the palm points in use), metres; `ok[f]` says whether it is known.
    pub centre: Vec<Vector3<f64>>,
    pub ok: Vec<bool>,
    /// Mean fingertip distance to the palm centre over the hand size (dimensionless); NaN
    /// where unknown.
    pub aperture: Vec<f64>,
    /// Finger curl per digit (thumb, index, middle, ring, little): mean bend angle (degrees)
    /// of the digit's three joints along its chain (wrist → MCP → PIP → DIP → tip; the
    /// thumb's wrist → CMC → MCP → IP → tip); grows as the fingers close, whatever the grasp;
    /// NaN where unknown.
    pub curl: [Vec<f64>; 5],
    /// Hand size: median wrist → middle-MCP distance (m).
    pub hand_size: f64,
    /// Which keypoints make up the centre.
    pub palm_points: Vec<usize>,
}

/// Extract the signals. `palm_candidates` lists the keypoints that may form the centre; those
/// present in fewer than half the tracked frames are left out, so one keypoint a source never
/// tracks does not drop every frame, and the centre never jumps between point subsets.
pub fn extract(frames: &[HandFrame], palm_candidates: &[usize], min_conf: f32) -> Signals {
    let n = frames.len();
    let mut present = [0usize; NUM_KEYPOINTS];
    let mut tracked = 0usize;
    for f in frames {
        let mut any = false;
        for &i in palm_candidates {
            if point(f, i, min_conf).is_some() {
                present[i] += 1;
                any = true;
            }
        }
        tracked += usize::from(any);
    }
    let palm_points: Vec<usize> = palm_candidates.iter().copied().filter(|&i| tracked > 0 && 2 * present[i] >= tracked).collect();
    let mut centre = vec![Vector3::zeros(); n];
    let mut ok = vec![false; n];
    let mut aperture = vec![f64::NAN; n];
    let mut curl: [Vec<f64>; 5] = std::array::from_fn(|_| vec![f64::NAN; n]);
    let mut sizes = Vec::with_capacity(n);
    for (k, f) in frames.iter().enumerate() {
        if palm_points.is_empty() {
            break;
        }
        let mut c = Vector3::zeros();
        let mut all = true;
        for &i in &palm_points {
            match point(f, i, min_conf) {
                Some(p) => c += p,
                None => {
                    all = false;
                    break;
                }
            }
        }
        if !all {
            continue;
        }
        c /= palm_points.len() as f64;
        centre[k] = c;
        ok[k] = true;
        if let (Some(w), Some(m)) = (point(f, 0, min_conf), point(f, 9, min_conf)) {
            sizes.push((m - w).norm());
        }
        let (mut sum, mut cnt) = (0.0, 0usize);
        for &i in &TIPS {
            if let Some(p) = point(f, i, min_conf) {
                sum += (p - c).norm();
                cnt += 1;
            }
        }
        if cnt >= 3 {
            aperture[k] = sum / cnt as f64;
        }
        for (d, v) in finger_curl(f, min_conf).into_iter().enumerate() {
            curl[d][k] = v;
        }
    }
    let hand_size = median(&mut sizes).unwrap_or(0.09).max(0.02);
    for a in &mut aperture {
        *a /= hand_size;
    }
    Signals { centre, ok, aperture, curl, hand_size, palm_points }
}

/// Keypoint chains of the five digits, from the wrist.
const CHAINS: [[usize; 5]; 5] = [[0, 1, 2, 3, 4], [0, 5, 6, 7, 8], [0, 9, 10, 11, 12], [0, 13, 14, 15, 16], [0, 17, 18, 19, 20]];

/// Per digit, the mean bend angle (degrees) of its three joints; NaN for a digit with a
/// missing keypoint.
pub fn finger_curl(f: &HandFrame, min_conf: f32) -> [f64; 5] {
    CHAINS.map(|c| {
        let p: [Option<Vector3<f64>>; 5] = c.map(|i| point(f, i, min_conf));
        let mut sum = 0.0;
        for j in 1..4 {
            let (Some(a), Some(b), Some(d)) = (p[j - 1], p[j], p[j + 1]) else { return f64::NAN };
            let (u, v) = (b - a, d - b);
            let nn = u.norm() * v.norm();
            if nn <= 0.0 {
                return f64::NAN;
            }
            sum += (u.dot(&v) / nn).clamp(-1.0, 1.0).acos();
        }
        (sum / 3.0).to_degrees()
    })
}

/// Mean over the digits with a known curl (NaN if none).
pub fn mean_curl(curl: &[Vec<f64>; 5], f: usize) -> f64 {
    let (mut s, mut c) = (0.0, 0);
    for d in curl {
        if d[f].is_finite() {
            s += d[f];
            c += 1;
        }
    }
    if c == 0 { f64::NAN } else { s / c as f64 }
}

/// Palm orientation at one frame from the wrist, index MCP, middle MCP and little MCP
/// (columns: wrist → middle MCP, palm normal, their cross product); `None` if any is missing.
pub fn palm_rotation(f: &HandFrame, min_conf: f32) -> Option<Matrix3<f64>> {
    let w = point(f, 0, min_conf)?;
    let i = point(f, 5, min_conf)?;
    let m = point(f, 9, min_conf)?;
    let l = point(f, 17, min_conf)?;
    let x = (m - w).try_normalize(1e-9)?;
    let z = (i - w).cross(&(l - w));
    let z = (z - x * x.dot(&z)).try_normalize(1e-9)?;
    let y = z.cross(&x);
    Some(Matrix3::from_columns(&[x, y, z]))
}

/// Rotation angle between two orientations (radians).
pub fn rotation_angle(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let r = a.transpose() * b;
    ((r.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

/// Median of a slice (reorders it); `None` when empty.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}

/// A finger-curl jump (degrees) off the local median that marks a finger glitch.
pub const CURL_JUMP_DEG: f64 = 20.0;

/// Reject frames whose centre is more than `jump` metres off the median of the known centres
/// within ±`half` frames (and apertures more than `aperture_jump`, or curls more than [`CURL_JUMP_DEG`], off theirs: the
/// fingers alone are then unknown). A median of a
/// monotone motion is the sample itself, so fast real motion is never rejected; a glitch of up
/// to `half` frames is a minority of the window and is. Only windows that contain a jump of
/// more than `jump / 2` between neighbours are examined. Returns the rejected frames.
pub fn reject_glitches(s: &mut Signals, half: usize, jump: f64, aperture_jump: f64) -> Vec<usize> {
    let n = s.ok.len();
    // Frames next to a large step between consecutive known samples.
    let mut suspicious = vec![false; n];
    let mut prev: Option<usize> = None;
    for f in 0..n {
        if !s.ok[f] {
            continue;
        }
        if let Some(p) = prev
            && ((s.centre[f] - s.centre[p]).norm() > jump / 2.0
                || (s.aperture[f] - s.aperture[p]).abs() > aperture_jump / 2.0
                || (mean_curl(&s.curl, f) - mean_curl(&s.curl, p)).abs() > CURL_JUMP_DEG / 2.0)
        {
            let lo = p.saturating_sub(half);
            let hi = (f + half).min(n - 1);
            suspicious[lo..=hi].fill(true);
        }
        prev = Some(f);
    }
    let mut rejected = Vec::new();
    let mut reject_aperture = Vec::new();
    let mut buf: Vec<f64> = Vec::with_capacity(2 * half + 1);
    for f in 0..n {
        if !suspicious[f] || !s.ok[f] {
            continue;
        }
        // A symmetric window of known samples (as many on each side), so a clipped window at
        // a track end or a gap does not shift the median of a fast motion; with fewer than
        // two known samples on a side the frame cannot be judged and is kept.
        let left: Vec<usize> = (f.saturating_sub(half)..f).rev().filter(|&g| s.ok[g]).collect();
        let right: Vec<usize> = (f + 1..=(f + half).min(n - 1)).filter(|&g| s.ok[g]).collect();
        let m = left.len().min(right.len());
        if m < 2 {
            continue;
        }
        let window: Vec<usize> = left[..m].iter().chain(&right[..m]).copied().chain(std::iter::once(f)).collect();
        let mut med = Vector3::zeros();
        for d in 0..3 {
            buf.clear();
            buf.extend(window.iter().map(|&g| s.centre[g][d]));
            med[d] = median(&mut buf).unwrap_or(s.centre[f][d]);
        }
        if (s.centre[f] - med).norm() > jump {
            rejected.push(f);
            continue;
        }
        let value = |c: usize, g: usize| if c == 0 { s.aperture[g] } else { mean_curl(&s.curl, g) };
        for (c, limit) in [(0, aperture_jump), (1, CURL_JUMP_DEG)] {
            let x = value(c, f);
            if x.is_finite() {
                buf.clear();
                buf.extend(window.iter().map(|&g| value(c, g)).filter(|v| v.is_finite()));
                if let Some(m) = median(&mut buf)
                    && (x - m).abs() > limit
                {
                    reject_aperture.push(f);
                    break;
                }
            }
        }
    }
    for &f in rejected.iter().chain(&reject_aperture) {
        s.ok[f] = s.ok[f] && !rejected.contains(&f);
        s.aperture[f] = f64::NAN;
        for d in &mut s.curl {
            d[f] = f64::NAN;
        }
    }
    rejected
}

/// A run of frames without a known centre.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Gap {
    pub start: usize,
    /// Exclusive.
    pub end: usize,
    pub bridged: bool,
}

/// Fill gaps of at most `max_len` frames between known frames by linear interpolation (centre
/// and aperture); longer gaps, and gaps at the ends, stay unknown. Returns every gap.
pub fn bridge(s: &mut Signals, max_len: usize) -> Vec<Gap> {
    let n = s.ok.len();
    let mut gaps = Vec::new();
    let mut f = 0;
    while f < n {
        if s.ok[f] {
            f += 1;
            continue;
        }
        let start = f;
        while f < n && !s.ok[f] {
            f += 1;
        }
        let end = f;
        let bridged = start > 0 && end < n && end - start <= max_len;
        if bridged {
            let (a, b) = (start - 1, end);
            for g in start..end {
                let t = (g - a) as f64 / (b - a) as f64;
                s.centre[g] = s.centre[a].lerp(&s.centre[b], t);
                s.ok[g] = true;
            }
        }
        gaps.push(Gap { start, end, bridged });
    }
    // Apertures: bridge short runs of unknown values inside known-centre stretches.
    bridge_scalar(&mut s.aperture, &s.ok, max_len);
    for channel in &mut s.curl {
        bridge_scalar(channel, &s.ok, max_len);
    }
    gaps
}

fn bridge_scalar(x: &mut [f64], ok: &[bool], max_len: usize) {
    let n = x.len();
    let mut f = 0;
    while f < n {
        if x[f].is_finite() || !ok[f] {
            f += 1;
            continue;
        }
        let start = f;
        while f < n && ok[f] && !x[f].is_finite() {
            f += 1;
        }
        if start > 0 && f < n && x[start - 1].is_finite() && x[f].is_finite() && f - start <= max_len {
            let (a, b) = (start - 1, f);
            for g in start..f {
                let t = (g - a) as f64 / (b - a) as f64;
                x[g] = x[a] + (x[b] - x[a]) * t;
            }
        }
    }
}

/// Maximal runs of known frames `[start, end)`.
pub fn segments(ok: &[bool]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut f = 0;
    while f < ok.len() {
        if !ok[f] {
            f += 1;
            continue;
        }
        let s = f;
        while f < ok.len() && ok[f] {
            f += 1;
        }
        out.push((s, f));
    }
    out
}

/// Gaussian kernel with standard deviation `sigma` frames (radius 3σ), normalized.
pub fn gaussian_kernel(sigma: f64) -> Vec<f64> {
    if sigma <= 0.0 {
        return vec![1.0];
    }
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f64> = (-r..=r).map(|i| (-(i as f64).powi(2) / (2.0 * sigma * sigma)).exp()).collect();
    let s: f64 = k.iter().sum();
    k.into_iter().map(|v| v / s).collect()
}

/// Convolve `x[lo..hi]` with `kernel`, renormalizing at the segment ends (no padding bias).
pub fn smooth_vec3(x: &[Vector3<f64>], lo: usize, hi: usize, kernel: &[f64], out: &mut [Vector3<f64>]) {
    let r = kernel.len() / 2;
    for f in lo..hi {
        let a = f.saturating_sub(r).max(lo);
        let b = (f + r + 1).min(hi);
        let (mut acc, mut w) = (Vector3::zeros(), 0.0);
        for g in a..b {
            let k = kernel[g + r - f];
            acc += x[g] * k;
            w += k;
        }
        out[f] = acc / w;
    }
}

/// The same for a scalar signal; NaN samples are skipped.
pub fn smooth_scalar(x: &[f64], lo: usize, hi: usize, kernel: &[f64], out: &mut [f64]) {
    let r = kernel.len() / 2;
    for f in lo..hi {
        let a = f.saturating_sub(r).max(lo);
        let b = (f + r + 1).min(hi);
        let (mut acc, mut w) = (0.0, 0.0);
        for g in a..b {
            if x[g].is_finite() {
                let k = kernel[g + r - f];
                acc += x[g] * k;
                w += k;
            }
        }
        out[f] = if w > 0.0 { acc / w } else { f64::NAN };
    }
}

/// Frames `f` in `[lo, hi)` whose value is the minimum of `v` over `[f - half, f + half]`
/// clipped to the segment (ties: the first), in O(n) with a monotone deque.
pub fn local_minima(v: &[f64], lo: usize, hi: usize, half: usize) -> Vec<usize> {
    use std::collections::VecDeque;
    let mut out = Vec::new();
    if hi <= lo {
        return out;
    }
    // Window minimum over [f - half, f + half]: slide the right edge ahead of f.
    let mut dq: VecDeque<usize> = VecDeque::new();
    let mut next = lo;
    for f in lo..hi {
        let right = (f + half).min(hi - 1);
        while next <= right {
            while dq.back().is_some_and(|&b| v[b] > v[next]) {
                dq.pop_back();
            }
            dq.push_back(next);
            next += 1;
        }
        let left = f.saturating_sub(half).max(lo);
        while dq.front().is_some_and(|&a| a < left) {
            dq.pop_front();
        }
        // The front is the first index holding the window minimum.
        if dq.front() == Some(&f) {
            out.push(f);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn local_minima_match_brute_force(v in proptest::collection::vec(0.0f64..10.0, 1..80), half in 0usize..12) {
            let n = v.len();
            let fast = local_minima(&v, 0, n, half);
            let brute: Vec<usize> = (0..n)
                .filter(|&f| {
                    let (a, b) = (f.saturating_sub(half), (f + half).min(n - 1));
                    (a..=b).all(|g| v[f] < v[g] || (v[f] == v[g] && f <= g))
                })
                .collect();
            prop_assert_eq!(fast, brute);
        }

        #[test]
        fn smoothing_keeps_constants_and_lines(c in -2.0f64..2.0, slope in -1.0f64..1.0, sigma in 0.5f64..4.0) {
            let n = 40;
            let x: Vec<f64> = (0..n).map(|i| c + slope * i as f64).collect();
            let mut out = vec![0.0; n];
            smooth_scalar(&x, 0, n, &gaussian_kernel(sigma), &mut out);
            // A symmetric kernel reproduces a line exactly away from the ends.
            let r = (3.0 * sigma).ceil() as usize;
            for i in r..n - r {
                prop_assert!((out[i] - x[i]).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn gaps_are_bridged_only_when_short_and_bounded() {
        let n = 20;
        let mut s = Signals {
            centre: (0..n).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect(),
            ok: vec![true; n],
            aperture: vec![1.0; n],
            curl: std::array::from_fn(|_| vec![30.0; n]),
            hand_size: 0.09,
            palm_points: PALM.to_vec(),
        };
        for f in [0, 5, 6, 10, 11, 12, 13, 14] {
            s.ok[f] = false;
        }
        let gaps = bridge(&mut s, 3);
        assert_eq!(
            gaps,
            vec![
                Gap { start: 0, end: 1, bridged: false },
                Gap { start: 5, end: 7, bridged: true },
                Gap { start: 10, end: 15, bridged: false }
            ]
        );
        assert!((s.centre[6].x - 6.0).abs() < 1e-12 && s.ok[6]);
        assert!(!s.ok[12] && !s.ok[0]);
    }

    #[test]
    fn glitches_are_rejected_but_fast_motion_is_kept() {
        let n = 60;
        // 1.5 m/s at 30 Hz: 5 cm per frame, more than the 3 cm glitch threshold.
        let mut s = Signals {
            centre: (0..n).map(|i| Vector3::new(0.05 * i as f64, 0.0, 0.0)).collect(),
            ok: vec![true; n],
            aperture: vec![1.0; n],
            curl: std::array::from_fn(|_| vec![30.0; n]),
            hand_size: 0.09,
            palm_points: PALM.to_vec(),
        };
        assert!(reject_glitches(&mut s.clone(), 4, 0.03, 0.3).is_empty(), "monotone fast motion is not a glitch");
        for f in 30..33 {
            s.centre[f].y += 0.06;
        }
        assert_eq!(reject_glitches(&mut s, 4, 0.03, 0.3), vec![30, 31, 32]);
    }
}
