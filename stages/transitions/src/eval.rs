//! Scoring detections against ground truth (`hoi eval transitions`): a detection is correct
//! within `tolerance` frames of a true transition or inside its grasp dwell; each truth matches
//! at most one detection; the rest are false positives, classified by what they fell on.

use serde::Serialize;
use std::collections::BTreeMap;

/// One hand's ground truth (frames, 0-based).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HandTruth {
    pub transitions: Vec<usize>,
    /// `[touch, transition]` per transition, where known.
    pub dwells: Vec<[usize; 2]>,
    /// Release frames (fingers start opening).
    pub releases: Vec<usize>,
    /// Mid-air pauses `[start, end]`.
    pub pauses: Vec<[usize; 2]>,
    /// Glitch frames.
    pub glitches: Vec<usize>,
}

/// Detection counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    pub true_positives: usize,
    pub false_positives: usize,
    pub false_negatives: usize,
}

impl Counts {
    pub fn add(&mut self, o: &Counts) {
        self.true_positives += o.true_positives;
        self.false_positives += o.false_positives;
        self.false_negatives += o.false_negatives;
    }
    pub fn precision(&self) -> f64 {
        let d = self.true_positives + self.false_positives;
        if d == 0 { 1.0 } else { self.true_positives as f64 / d as f64 }
    }
    pub fn recall(&self) -> f64 {
        let d = self.true_positives + self.false_negatives;
        if d == 0 { 1.0 } else { self.true_positives as f64 / d as f64 }
    }
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 { 0.0 } else { 2.0 * p * r / (p + r) }
    }
}

/// What a false positive fell on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FalsePositive {
    /// Within 1 s of a release.
    Release,
    /// Within 0.5 s of a mid-air pause.
    Pause,
    /// Within 0.5 s of a glitch.
    Glitch,
    /// Near a true transition but outside the tolerance (a second detection of one grasp, or
    /// one too far off).
    Displaced,
    Other,
}

impl FalsePositive {
    /// The name used in reports (`release`, `pause`, `glitch`, `displaced`, `other`).
    pub fn as_str(self) -> &'static str {
        match self {
            FalsePositive::Release => "release",
            FalsePositive::Pause => "pause",
            FalsePositive::Glitch => "glitch",
            FalsePositive::Displaced => "displaced",
            FalsePositive::Other => "other",
        }
    }
}

/// Result of matching one hand.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HandMatch {
    pub counts: Counts,
    /// Signed frame offsets (detected − true) of the matches.
    pub offsets: Vec<i64>,
    pub false_positives: Vec<(usize, FalsePositive)>,
    pub missed: Vec<usize>,
}

/// Match detections to truth. `fps` sizes the windows used to classify false positives.
pub fn match_hand(detected: &[usize], truth: &HandTruth, tolerance: usize, fps: f64) -> HandMatch {
    let mut used = vec![false; detected.len()];
    let mut m = HandMatch::default();
    for (i, &t) in truth.transitions.iter().enumerate() {
        let dwell = truth.dwells.get(i).copied();
        let best = detected
            .iter()
            .enumerate()
            .filter(|(j, d)| !used[*j] && (d.abs_diff(t) <= tolerance || dwell.is_some_and(|[a, b]| (a..=b).contains(*d))))
            .min_by_key(|(_, d)| d.abs_diff(t));
        match best {
            Some((j, &d)) => {
                used[j] = true;
                m.counts.true_positives += 1;
                m.offsets.push(d as i64 - t as i64);
            }
            None => {
                m.counts.false_negatives += 1;
                m.missed.push(t);
            }
        }
    }
    let near = |d: usize, f: usize, s: f64| (d.abs_diff(f) as f64) <= s * fps;
    for (j, &d) in detected.iter().enumerate() {
        if used[j] {
            continue;
        }
        m.counts.false_positives += 1;
        let kind = if truth.releases.iter().any(|&r| near(d, r, 1.0)) {
            FalsePositive::Release
        } else if truth.pauses.iter().any(|&[a, b]| near(d, a, 0.5) || near(d, b, 0.5) || (a..=b).contains(&d)) {
            FalsePositive::Pause
        } else if truth.glitches.iter().any(|&g| near(d, g, 0.5)) {
            FalsePositive::Glitch
        } else if truth.transitions.iter().any(|&t| near(d, t, 1.0)) {
            FalsePositive::Displaced
        } else {
            FalsePositive::Other
        };
        m.false_positives.push((d, kind));
    }
    m
}

/// Totals over many episodes.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Summary {
    pub episodes: usize,
    #[serde(flatten)]
    pub counts: Counts,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    /// Mean absolute frame offset of the matches.
    pub mean_abs_offset_frames: f64,
    pub false_positives_by_kind: BTreeMap<String, usize>,
    /// Sum of the absolute offsets (the mean is derived from it).
    #[serde(skip)]
    abs_offset_sum: f64,
}

impl Summary {
    /// Accumulate one hand's match.
    pub fn add(&mut self, m: &HandMatch) {
        self.counts.add(&m.counts);
        self.abs_offset_sum += m.offsets.iter().map(|o| o.unsigned_abs() as f64).sum::<f64>();
        let k = self.counts.true_positives;
        self.mean_abs_offset_frames = if k > 0 { self.abs_offset_sum / k as f64 } else { 0.0 };
        for (_, kind) in &m.false_positives {
            *self.false_positives_by_kind.entry(kind.as_str().to_string()).or_default() += 1;
        }
        self.precision = self.counts.precision();
        self.recall = self.counts.recall();
        self.f1 = self.counts.f1();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matching_counts_dwell_and_tolerance_and_classifies_false_positives() {
        let truth = HandTruth {
            transitions: vec![50, 200],
            dwells: vec![[40, 50], [195, 200]],
            releases: vec![110],
            pauses: vec![[300, 310]],
            glitches: vec![400],
        };
        // 42: inside the first dwell; 206: 6 frames off the second (outside tolerance 5 and dwell).
        let m = match_hand(&[42, 115, 206, 305, 402, 600], &truth, 5, 30.0);
        assert_eq!(m.counts, Counts { true_positives: 1, false_positives: 5, false_negatives: 1 });
        assert_eq!(m.offsets, vec![-8]);
        let kinds: Vec<_> = m.false_positives.iter().map(|(_, k)| *k).collect();
        assert_eq!(
            kinds,
            vec![FalsePositive::Release, FalsePositive::Displaced, FalsePositive::Pause, FalsePositive::Glitch, FalsePositive::Other]
        );
        // One truth matches one detection: a second detection in the dwell is a false positive.
        let m = match_hand(&[45, 49], &truth, 5, 30.0);
        assert_eq!(m.counts.true_positives, 1);
        assert_eq!(m.counts.false_positives, 1);
        assert!((m.counts.precision() - 0.5).abs() < 1e-12 && (m.counts.recall() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn false_positive_names_are_their_serde_names() {
        use FalsePositive::*;
        for k in [Release, Pause, Glitch, Displaced, Other] {
            assert_eq!(serde_json::to_value(k).unwrap(), k.as_str());
        }
    }

    #[test]
    fn empty_sets_score_perfectly() {
        let m = match_hand(&[], &HandTruth::default(), 5, 30.0);
        assert_eq!(m.counts.f1(), 1.0);
    }
}
