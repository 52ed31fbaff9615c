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

/// The per-frame palm track of one hand (before smoothing).
#[derive(Debug, Clone, Default)]
pub struct Signals {
    /// Palm centre (mean of the palm points in use), metres; `ok[f]` says whether it is known
    /// (measured or bridged).
    pub centre: Vec<Vector3<f64>>,
    pub ok: Vec<bool>,
    /// Known from the frame's own keypoints (not bridged, not a rejected glitch).
    pub measured: Vec<bool>,
    /// Hand size: median wrist → middle-MCP distance (m).
    pub hand_size: f64,
}

/// At most this many frames are sampled to choose the palm points and the hand size.
const SAMPLE: usize = 1024;

/// Extract the palm track. `palm_candidates` lists the keypoints that may form the centre;
/// those present in fewer than half the tracked frames (sampled) are left out, so one
/// keypoint a source never tracks does not drop every frame, and the centre never jumps
/// between point subsets.
pub fn extract(frames: &[HandFrame], palm_candidates: &[usize], min_conf: f32) -> Signals {
    let n = frames.len();
    let stride = n.div_ceil(SAMPLE).max(1);
    let mut present = [0usize; NUM_KEYPOINTS];
    let mut tracked = 0usize;
    let mut sizes = Vec::with_capacity(SAMPLE);
    for f in frames.iter().step_by(stride) {
        let mut any = false;
        for &i in palm_candidates {
            if point(f, i, min_conf).is_some() {
                present[i] += 1;
                any = true;
            }
        }
        tracked += usize::from(any);
        if let (Some(w), Some(m)) = (point(f, 0, min_conf), point(f, 9, min_conf)) {
            sizes.push((m - w).norm());
        }
    }
    let palm_points: Vec<usize> = palm_candidates.iter().copied().filter(|&i| tracked > 0 && 2 * present[i] >= tracked).collect();
    let mut centre = vec![Vector3::zeros(); n];
    let mut ok = vec![false; n];
    if !palm_points.is_empty() {
        let inv = 1.0 / palm_points.len() as f64;
        'frames: for (k, f) in frames.iter().enumerate() {
            let mut c = Vector3::zeros();
            for &i in &palm_points {
                match point(f, i, min_conf) {
                    Some(p) => c += p,
                    None => continue 'frames,
                }
            }
            centre[k] = c * inv;
            ok[k] = true;
        }
    }
    let hand_size = median(&mut sizes).unwrap_or(0.09).max(0.02);
    Signals { centre, measured: ok.clone(), ok, hand_size }
}

/// Hand shape at one frame: `[aperture, curl thumb, index, middle, ring, little]`. Aperture:
/// mean fingertip distance to `centre` over the hand size (at least 3 tips, else NaN).
pub fn shape(f: &HandFrame, centre: &Vector3<f64>, hand_size: f64, min_conf: f32) -> [f64; 6] {
    let p: [Option<Vector3<f64>>; NUM_KEYPOINTS] = std::array::from_fn(|i| point(f, i, min_conf));
    let (mut sum, mut cnt) = (0.0, 0usize);
    for &i in &TIPS {
        if let Some(q) = p[i] {
            sum += (q - centre).norm();
            cnt += 1;
        }
    }
    let c = curl_of(&p);
    [if cnt >= 3 { sum / cnt as f64 / hand_size } else { f64::NAN }, c[0], c[1], c[2], c[3], c[4]]
}

/// `acos` to within 7e-5 rad (Abramowitz & Stegun 4.4.45). Hand-written because it runs 15
/// times per frame in the hot loop and libm's `acos` was half of the stage's time; curl is
/// reported to 0.1°, far coarser than the error.
#[inline]
fn acos_fast(x: f64) -> f64 {
    let x = x.clamp(-1.0, 1.0);
    let a = x.abs();
    let r = (1.0 - a).sqrt() * (1.570_728_8 + a * (-0.212_114_4 + a * (0.074_261_0 - a * 0.018_729_3)));
    if x >= 0.0 { r } else { std::f64::consts::PI - r }
}

fn curl_of(p: &[Option<Vector3<f64>>; NUM_KEYPOINTS]) -> [f64; 5] {
    CHAINS.map(|c| {
        let mut sum = 0.0;
        for j in 1..4 {
            let (Some(a), Some(b), Some(d)) = (p[c[j - 1]], p[c[j]], p[c[j + 1]]) else { return f64::NAN };
            let (u, v) = (b - a, d - b);
            let nn = (u.norm_squared() * v.norm_squared()).sqrt();
            if nn <= 0.0 {
                return f64::NAN;
            }
            sum += acos_fast(u.dot(&v) / nn);
        }
        (sum / 3.0).to_degrees()
    })
}

/// Lazily computed, memoized hand shapes of measured frames (NaN elsewhere): candidates only
/// look at a few frames around each stop, so most frames of a long track are never shaped.
#[derive(Debug)]
pub struct Shapes<'a> {
    frames: &'a [HandFrame],
    signals: &'a Signals,
    min_conf: f32,
    cache: Vec<Option<[f64; 6]>>,
}

impl<'a> Shapes<'a> {
    pub fn new(frames: &'a [HandFrame], signals: &'a Signals, min_conf: f32) -> Self {
        Shapes { frames, signals, min_conf, cache: vec![None; frames.len()] }
    }

    pub fn get(&mut self, f: usize) -> [f64; 6] {
        if let Some(v) = self.cache[f] {
            return v;
        }
        let v = if self.signals.measured[f] {
            shape(&self.frames[f], &self.signals.centre[f], self.signals.hand_size, self.min_conf)
        } else {
            [f64::NAN; 6]
        };
        self.cache[f] = Some(v);
        v
    }

    /// Per-frame noise of a digit's curl (degrees), from the median absolute change between
    /// measured frames `step` apart over up to 96 frames spread along the track (robust: real
    /// finger motion is a minority of the pairs). NaN when fewer than 20 pairs exist.
    pub fn curl_noise(&mut self, step: usize) -> f64 {
        let n = self.frames.len();
        let step = step.max(1);
        let measured = &self.signals.measured;
        let is_pair = |f: &usize| measured[*f] && measured[*f + step];
        // Count the pairs, then walk them again keeping every `stride`-th: at most 96 kept,
        // never a list of all of them.
        let count = (0..n.saturating_sub(step)).filter(is_pair).count();
        if count < 20 {
            return f64::NAN;
        }
        let stride = count.div_ceil(96).max(1);
        let picked: Vec<usize> = (0..n.saturating_sub(step)).filter(is_pair).step_by(stride).collect();
        let mut diffs = Vec::with_capacity(5 * picked.len());
        for f in picked {
            let (a, b) = (self.get(f), self.get(f + step));
            diffs.extend((1..6).map(|d| (b[d] - a[d]).abs()).filter(|v| v.is_finite()));
        }
        median(&mut diffs).map_or(f64::NAN, |m| 1.4826 * m / std::f64::consts::SQRT_2)
    }

    /// Per channel, the median over every `step`-th frame of `[lo, hi]` (NaN samples
    /// skipped). A grasp closes over a few tenths of a second, so sampling at ~15 Hz keeps
    /// the change (10 Hz did not: medians of 4 samples let noise through) at half the cost
    /// of every frame at 30 Hz.
    pub fn median_over(&mut self, lo: usize, hi: usize, step: usize) -> [f64; 6] {
        let rows: Vec<[f64; 6]> = (lo..=hi).step_by(step.max(1)).map(|f| self.get(f)).collect();
        let mut buf: Vec<f64> = Vec::with_capacity(rows.len());
        std::array::from_fn(|c| {
            buf.clear();
            buf.extend(rows.iter().map(|r| r[c]).filter(|x| x.is_finite()));
            median(&mut buf).unwrap_or(f64::NAN)
        })
    }
}

/// Keypoint chains of the five digits, from the wrist.
const CHAINS: [[usize; 5]; 5] = [[0, 1, 2, 3, 4], [0, 5, 6, 7, 8], [0, 9, 10, 11, 12], [0, 13, 14, 15, 16], [0, 17, 18, 19, 20]];

/// Mean over the digits with a known curl (NaN if none).
pub fn mean_curl(shape: &[f64; 6]) -> f64 {
    let v: Vec<f64> = shape[1..].iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 }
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

/// Reject frames whose centre is more than `jump` metres off the median of the known centres
/// within ±`half` frames. A median of a monotone motion is the sample itself, so fast real
/// motion is never rejected; a glitch of up to `half` frames is a minority of the window and
/// is. Only frames near a large second difference (an abrupt jump, not a fast smooth motion)
/// are examined. Rejected frames are no longer known or measured. Returns them.
pub fn reject_glitches(s: &mut Signals, half: usize, jump: f64) -> Vec<usize> {
    let n = s.ok.len();
    let mut suspicious = vec![false; n];
    let limit2 = (jump / 2.0).powi(2);
    let (mut pa, mut pb): (Option<usize>, Option<usize>) = (None, None);
    for c in 0..n {
        if !s.ok[c] {
            continue;
        }
        let (Some(a), Some(b)) = (pa, pb) else {
            (pa, pb) = (pb, Some(c));
            continue;
        };
        (pa, pb) = (Some(b), Some(c));
        // Change of per-frame velocity (the second difference, gap-aware): small for any
        // smooth motion, about the jump at a glitch's start and end.
        let second = if c - a == 2 {
            s.centre[c] - 2.0 * s.centre[b] + s.centre[a]
        } else {
            (s.centre[c] - s.centre[b]) / (c - b) as f64 - (s.centre[b] - s.centre[a]) / (b - a) as f64
        };
        if second.norm_squared() > limit2 {
            // A glitch starts at `b` (its entry step) and lasts at most `half` frames.
            suspicious[b..=(b + half).min(n - 1)].fill(true);
        }
    }
    let mut rejected = Vec::new();
    let mut buf: Vec<f64> = Vec::with_capacity(2 * half + 1);
    let mut left: Vec<usize> = Vec::with_capacity(half);
    let mut right: Vec<usize> = Vec::with_capacity(half);
    for f in 0..n {
        if !suspicious[f] || !s.ok[f] {
            continue;
        }
        // A symmetric window of known samples (as many on each side), so a clipped window at
        // a track end or a gap does not shift the median of a fast motion; with fewer than
        // two known samples on a side the frame cannot be judged and is kept.
        left.clear();
        left.extend((f.saturating_sub(half)..f).rev().filter(|&g| s.ok[g]));
        right.clear();
        right.extend((f + 1..=(f + half).min(n - 1)).filter(|&g| s.ok[g]));
        let m = left.len().min(right.len());
        if m < 2 {
            continue;
        }
        let mut med = Vector3::zeros();
        for d in 0..3 {
            buf.clear();
            buf.extend(left[..m].iter().chain(&right[..m]).map(|&g| s.centre[g][d]));
            buf.push(s.centre[f][d]);
            med[d] = median(&mut buf).unwrap_or(s.centre[f][d]);
        }
        if (s.centre[f] - med).norm() > jump {
            rejected.push(f);
        }
    }
    for &f in &rejected {
        s.ok[f] = false;
        s.measured[f] = false;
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
    gaps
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

pub use hoiprior_core::frames::gaussian_kernel;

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
    fn fast_acos_is_within_its_stated_error() {
        for i in 0..=2000 {
            let x = -1.0 + i as f64 / 1000.0;
            assert!((acos_fast(x) - x.acos()).abs() < 7e-5, "x = {x}");
        }
    }

    #[test]
    fn gaps_are_bridged_only_when_short_and_bounded() {
        let n = 20;
        let mut s = Signals {
            centre: (0..n).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect(),
            ok: vec![true; n],
            measured: vec![true; n],
            hand_size: 0.09,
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
            measured: vec![true; n],
            hand_size: 0.09,
        };
        assert!(reject_glitches(&mut s.clone(), 4, 0.03).is_empty(), "monotone fast motion is not a glitch");
        for f in 30..33 {
            s.centre[f].y += 0.06;
        }
        assert_eq!(reject_glitches(&mut s, 4, 0.03), vec![30, 31, 32]);
    }
}
