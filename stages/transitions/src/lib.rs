//! # hoiprior-transitions — stage `transitions`
//!
//! Finds, per hand, the frames where a stable grasp is established and manipulation begins.
//!
//! * Input: an episode's hand tracks ([`Input`]: timestamps and per-hand [`HandFrame`]s, any
//!   frame rate) and a [`Config`] whose durations are in seconds.
//! * Output: per hand, [`Transition`]s (frame, timestamp, score in [0, 1] and the features that
//!   decided it), the rejected candidates with their reason, track statistics, optionally the
//!   per-frame speed and aperture series ([`Output`]); warnings go to the [`Reporter`].
//! * Does not: read files, fit hand models, or look at images or object meshes (that is
//!   `lift`); object poses, where given, are used only as motion evidence.
//!
//! Two modes ([`TransitionMode`]):
//! * `paper` — FlowHOI's heuristic: the wrist track is Gaussian-smoothed; candidates are local
//!   speed minima within a 1 s window; a candidate is a transition when the wrist's direction
//!   of motion changes across it by at least `min_direction_change_deg`, or (the supplement's
//!   addition) its orientation by at least `min_orientation_change_deg`.
//! * `default` — the same candidates on the palm centre (wrist and MCPs, less noisy), on a track
//!   cleaned first (low-confidence joints dropped, glitches rejected against a running median,
//!   gaps up to `bridge_max_s` bridged and longer ones split and reported), each scored by the
//!   weakest of five pieces of evidence: the stop is slow, the motion turns, the fingers close
//!   across it (finger curl from the keypoints grows by more than `min_curl_deg` and more
//!   than the track's own finger noise allows; a release opens them, a mid-air hesitation
//!   leaves them as they were), the hand approached, and it carries something away
//!   afterwards. The frame reported is the end of the stop, where manipulation starts.
//!   Where the episode has object poses ([`Input::objects`], `object_evidence`), they are
//!   evidence too ([`objects`]): a hand carries an object when the object moves with its palm.
//!   A candidate after which the hand carries nothing, though objects are tracked, is rejected
//!   (`no_object_carried`); a carry that no candidate explains (a hand that takes an object
//!   over while moving, in a hand-over, or whose fingers barely close on a flat object) is a
//!   transition at the frame the carry starts. Without object poses nothing changes.

pub mod eval;
pub mod objects;
pub mod plot;
pub mod track;

use hoiprior_core::stage::{Reporter, RunKey, Scope, Stage, Warn};
use hoiprior_schemas::stage::{Severity, StageWarning};
use hoiprior_schemas::transitions::{RejectedCandidate, TrackStats, Transition, TransitionFeatures, TransitionsReport};
use hoiprior_schemas::{Episode, HandFrame, SCHEMA_VERSION, Side};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub use hoiprior_schemas::transitions::TransitionMode;

/// Stage name (warnings, run keys).
pub const NAME: &str = "transitions";
/// Stage version: bump when results change for the same config and input.
pub const VERSION: &str = "1.1.0";

const WARN: Warn = Warn { stage: NAME };

/// Per-frame curl noise (degrees) above which the hand shape is sampled at every frame.
const NOISY_CURL_DEG: f64 = 5.0;

/// Detector settings. Durations are seconds, so 30 Hz and 60 Hz tracks behave the same.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// `default` (scored, cleaned tracks) or `paper` (FlowHOI's heuristic).
    pub mode: TransitionMode,
    /// Gaussian smoothing of the wrist track, standard deviation (s).
    pub smoothing_sigma_s: f64,
    /// Candidates are speed minima over a window this long, centred on the frame (s).
    pub local_window_s: f64,
    /// Motion before and after a stop is compared over this long (s).
    pub motion_window_s: f64,
    /// Below this much motion before or after (m) the direction is undefined (no change).
    pub min_motion_m: f64,
    /// Direction change that makes a candidate (degrees).
    pub min_direction_change_deg: f64,
    /// Orientation change that makes a candidate on its own (degrees).
    pub min_orientation_change_deg: f64,
    /// A stop is where the smoothed speed is below this (m/s), or 1.5 × the minimum.
    pub stationary_speed_mps: f64,
    /// `default`: a grasp stop is slower than this (m/s).
    pub max_speed_mps: f64,
    /// Joints below this confidence are treated as missing.
    pub min_confidence: f32,
    /// `default`: a palm centre farther than this from the local median is a glitch (m).
    pub glitch_jump_m: f64,
    /// `default`: glitches up to this long are rejected (s); the median window is ± this.
    pub glitch_max_s: f64,
    /// Gaps up to this long are bridged by interpolation (s); longer ones split the track.
    pub bridge_max_s: f64,
    /// `default`: the hand before the stop is the median over this long (s).
    pub aperture_window_s: f64,
    /// `default`: the held hand is the median within this long after the stop (s).
    pub hold_window_s: f64,
    /// `default`: the finger curl must grow by at least this across the stop (degrees)...
    pub min_curl_deg: f64,
    /// ...and by at least this many standard deviations of the curl change expected from the
    /// track's own finger noise (estimated per hand), so noisy tracks need a clearer closure.
    pub curl_noise_factor: f64,
    /// `default`: the carry-away is measured over this long after the stop (s).
    pub carry_window_s: f64,
    /// `default`: the wrist must move at least this far after the stop (m).
    pub min_carry_m: f64,
    /// `default`: the wrist must have moved at least this fast before the stop (m/s).
    pub min_approach_speed_mps: f64,
    /// `default`: report candidates scoring at least this.
    pub min_score: f64,
    /// `default`: use the episode's object poses, where it has them, as evidence (a hand
    /// carries an object when the object moves with its palm). Off: hand tracks only.
    pub object_evidence: bool,
    /// `default`, objects: a carry is judged over windows this long (s).
    pub object_window_s: f64,
    /// `default`, objects: the object moves at least this far over a window to be carried (m).
    pub min_object_motion_m: f64,
    /// `default`, objects: the object's position in the palm frame changes by at most this
    /// over a window (m)...
    pub max_object_slip_m: f64,
    /// ...or by at most this fraction of the object's own motion, whichever is looser.
    pub max_object_slip_ratio: f64,
    /// `default`, objects: the object's origin is at most this far from the palm centre (m).
    pub object_reach_m: f64,
    /// `default`, objects: carried windows less than this apart are one carry (s).
    pub object_join_s: f64,
    /// `default`, objects: a carry lasts at least this long beyond its first window (s).
    pub object_min_carry_s: f64,
    /// Keep the per-frame speed and aperture series in the output (for plots).
    pub keep_series: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            mode: TransitionMode::Default,
            smoothing_sigma_s: 0.06,
            local_window_s: 1.0,
            motion_window_s: 0.35,
            min_motion_m: 0.01,
            min_direction_change_deg: 45.0,
            min_orientation_change_deg: 20.0,
            stationary_speed_mps: 0.05,
            max_speed_mps: 0.15,
            min_confidence: 0.3,
            glitch_jump_m: 0.03,
            glitch_max_s: 0.15,
            bridge_max_s: 0.5,
            aperture_window_s: 0.4,
            hold_window_s: 0.3,
            min_curl_deg: 10.0,
            curl_noise_factor: 2.5,
            carry_window_s: 0.8,
            min_carry_m: 0.03,
            min_approach_speed_mps: 0.08,
            min_score: 0.5,
            object_evidence: true,
            object_window_s: 0.2,
            min_object_motion_m: 0.02,
            max_object_slip_m: 0.01,
            max_object_slip_ratio: 0.1,
            object_reach_m: 0.3,
            object_join_s: 0.3,
            object_min_carry_s: 0.2,
            keep_series: false,
        }
    }
}

impl Config {
    /// The paper's heuristic with the other settings at their defaults.
    pub fn paper() -> Self {
        Config { mode: TransitionMode::Paper, ..Config::default() }
    }

    /// Check every field; the error names the field.
    pub fn validate(&self) -> Result<(), Error> {
        let positive = [
            ("smoothing_sigma_s", self.smoothing_sigma_s),
            ("local_window_s", self.local_window_s),
            ("motion_window_s", self.motion_window_s),
            ("glitch_max_s", self.glitch_max_s),
            ("aperture_window_s", self.aperture_window_s),
            ("hold_window_s", self.hold_window_s),
            ("carry_window_s", self.carry_window_s),
            ("stationary_speed_mps", self.stationary_speed_mps),
            ("max_speed_mps", self.max_speed_mps),
            ("glitch_jump_m", self.glitch_jump_m),
            ("object_window_s", self.object_window_s),
            ("object_reach_m", self.object_reach_m),
        ];
        let non_negative = [
            ("bridge_max_s", self.bridge_max_s),
            ("min_motion_m", self.min_motion_m),
            ("min_direction_change_deg", self.min_direction_change_deg),
            ("min_orientation_change_deg", self.min_orientation_change_deg),
            ("min_carry_m", self.min_carry_m),
            ("min_approach_speed_mps", self.min_approach_speed_mps),
            ("min_curl_deg", self.min_curl_deg),
            ("curl_noise_factor", self.curl_noise_factor),
            ("min_object_motion_m", self.min_object_motion_m),
            ("max_object_slip_m", self.max_object_slip_m),
            ("max_object_slip_ratio", self.max_object_slip_ratio),
            ("object_join_s", self.object_join_s),
            ("object_min_carry_s", self.object_min_carry_s),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Config { field, reason: format!("must be a positive number, got {v}") });
            }
        }
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config { field, reason: format!("must be a non-negative number, got {v}") });
            }
        }
        if !(0.0..=1.0).contains(&self.min_score) {
            return Err(Error::Config { field: "min_score", reason: format!("must be in [0, 1], got {}", self.min_score) });
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err(Error::Config { field: "min_confidence", reason: format!("must be in [0, 1], got {}", self.min_confidence) });
        }
        Ok(())
    }
}

/// Errors of the stage.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("transitions config: `{field}` {reason}")]
    Config { field: &'static str, reason: String },
    #[error("transitions input: {0}")]
    Input(String),
}

/// The hand tracks of one episode, and its object poses where it has them.
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    pub timestamps_ns: &'a [i64],
    /// Frame rate to use when the timestamps do not give one (fewer than two frames).
    pub fps_hint: f64,
    pub left: &'a [HandFrame],
    pub right: &'a [HandFrame],
    /// Object poses by uid, one per frame (`None` where untracked); `None` for a source without
    /// object poses. Evidence in `default` mode when `object_evidence` is on.
    pub objects: Option<&'a objects::ObjectTracks>,
}

impl<'a> Input<'a> {
    /// Hand tracks and object poses (when it has any) of an episode.
    pub fn from_episode(ep: &'a Episode) -> Self {
        let objects = (!ep.object_poses.is_empty()).then_some(&ep.object_poses);
        Input { timestamps_ns: &ep.timestamps_ns, fps_hint: ep.meta.fps, left: &ep.left, right: &ep.right, objects }
    }

    /// The same hand tracks without object poses (the hands-only detector).
    pub fn hands_only(self) -> Self {
        Input { objects: None, ..self }
    }

    fn hand(&self, side: Side) -> &'a [HandFrame] {
        match side {
            Side::Left => self.left,
            Side::Right => self.right,
        }
    }

    /// SHA-256 of the timestamps, every keypoint and confidence, and the object poses (the
    /// input part of the run key). Not computed by [`run`]: callers that cache results call it once.
    pub fn digest(&self) -> String {
        let mut k = RunKey::new("input", "", &());
        let ts: Vec<f64> = self.timestamps_ns.iter().map(|&t| t as f64).collect();
        k.f64s(&ts);
        for side in Side::BOTH {
            let mut v = Vec::with_capacity(self.hand(side).len() * 84);
            for f in self.hand(side) {
                for (p, c) in f.keypoints.iter().zip(&f.confidence) {
                    v.extend(p.unwrap_or([f64::NAN; 3]));
                    v.push(*c as f64);
                }
            }
            k.f64s(&v);
        }
        for (uid, track) in self.objects.into_iter().flatten() {
            k.bytes(uid.as_bytes());
            let v: Vec<f64> = track
                .iter()
                .flat_map(|p| match p {
                    Some(p) => {
                        let ([x, y, z], [qw, qx, qy, qz]) = (p.translation, p.rotation_wxyz);
                        [x, y, z, qw, qx, qy, qz]
                    }
                    None => [f64::NAN; 7],
                })
                .collect();
            k.f64s(&v);
        }
        k.finish()
    }
}

/// Per-frame series of one hand (NaN where unknown).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Smoothed wrist speed (m/s).
    pub speed: Vec<f64>,
    /// Smoothed aperture (mean fingertip distance to the palm centre / hand size).
    pub aperture: Vec<f64>,
    /// Smoothed finger curl, mean over the digits (degrees).
    pub curl: Vec<f64>,
}

/// Result for one hand.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HandOutput {
    pub transitions: Vec<Transition>,
    pub rejected: Vec<RejectedCandidate>,
    pub stats: TrackStats,
    pub series: Option<Series>,
}

/// Result of [`run`].
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    pub mode: TransitionMode,
    pub fps: f64,
    pub hands: BTreeMap<Side, HandOutput>,
}

impl Output {
    /// Every transition, sorted by frame then hand.
    pub fn transitions(&self) -> Vec<Transition> {
        let mut v: Vec<Transition> = self.hands.values().flat_map(|h| h.transitions.iter().cloned()).collect();
        v.sort_by_key(|t| (t.frame, t.hand));
        v
    }

    /// The report `hoi transitions --json` prints.
    pub fn report(&self, episode: &str, warnings: Vec<StageWarning>, run_key: String) -> TransitionsReport {
        let mut rejected: Vec<RejectedCandidate> = self.hands.values().flat_map(|h| h.rejected.iter().cloned()).collect();
        rejected.sort_by_key(|r| (r.frame, r.hand));
        TransitionsReport {
            schema_version: SCHEMA_VERSION.into(),
            episode: episode.into(),
            mode: self.mode,
            fps: self.fps,
            transitions: self.transitions(),
            rejected,
            stats: self.hands.iter().map(|(s, h)| (*s, h.stats.clone())).collect(),
            warnings,
            run_key,
        }
    }
}

/// The run key of a result from the input digest ([`Input::digest`]), for callers that keep
/// the digest: stage, version, config and the digest.
pub fn run_key_of_digest(cfg: &Config, input_digest: &str) -> String {
    let mut k = RunKey::new(NAME, VERSION, cfg);
    k.bytes(input_digest.as_bytes());
    k.finish()
}

/// Frame rate from the mean timestamp step (steps beyond 1.5 × the upper-quartile step,
/// i.e. dropped frames, left out; integer-nanosecond rounding averages away), else the hint.
/// The upper quartile, not the median, so a source that interleaves near-duplicate frames
/// (HOT3D's Aria sample: pairs 90 µs apart every 33 ms) gets its mean rate. Also returns
/// whether the steps are that irregular (≥ 20 % shorter than a tenth of the quartile).
fn frame_rate(ts: &[i64], hint: f64) -> Option<(f64, bool)> {
    let step = |w: &[i64]| (w[1] - w[0]) as f64;
    // The quartile of (at most 1024 sampled) steps, then the mean of the regular ones.
    let stride = ts.len().div_ceil(1024).max(1);
    let mut sample: Vec<f64> = ts.windows(2).step_by(stride).map(step).filter(|d| *d > 0.0).collect();
    if sample.is_empty() {
        return (hint.is_finite() && hint > 0.0).then_some((hint, false));
    }
    let q = ((sample.len() * 3) / 4).min(sample.len() - 1);
    let (_, &mut p75, _) = sample.select_nth_unstable_by(q, f64::total_cmp);
    let (sum, count, tiny) = ts
        .windows(2)
        .map(step)
        .filter(|d| *d > 0.0 && *d <= 1.5 * p75)
        .fold((0.0, 0usize, 0usize), |(s, c, t), d| (s + d, c + 1, t + usize::from(d < 0.1 * p75)));
    Some((1e9 * count as f64 / sum, tiny * 5 >= count))
}

/// Stage `transitions`: the grasp-to-manipulation frames of both hands from the hand tracks.
#[derive(Debug, Clone, Copy, Default)]
pub struct Transitions;

impl Stage for Transitions {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = VERSION;
    const SCOPE: Scope = Scope::Episode;
    type Config = Config;
    type Input<'a> = Input<'a>;
    type Output = Output;
    type Error = Error;

    fn run_key(config: &Config, input: &Input<'_>) -> String {
        run_key_of_digest(config, &input.digest())
    }

    fn run(config: &Config, input: &mut Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, Error> {
        detect(config, input, reporter)
    }
}

/// Detect the transitions of both hands.
fn detect(cfg: &Config, input: &Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, Error> {
    cfg.validate()?;
    let n = input.timestamps_ns.len();
    for side in Side::BOTH {
        let m = input.hand(side).len();
        if m != n && m != 0 {
            return Err(Error::Input(format!("{} hand has {m} frames but there are {n} timestamps", side.as_str())));
        }
    }
    let (fps, irregular) = frame_rate(input.timestamps_ns, input.fps_hint)
        .ok_or_else(|| Error::Input("no frame rate: fewer than two increasing timestamps and no fps in the episode meta".into()))?;
    if irregular {
        reporter.report(WARN.make(
            Severity::Warning,
            "irregular_timestamps",
            format!(
                "timestamps are irregular (at least a fifth of the frames follow the previous one by under a tenth of the usual step): durations use the mean rate, {fps:.1} fps"
            ),
            None,
            None,
        ));
    }
    if (n as f64) < cfg.local_window_s * fps {
        reporter.report(WARN.make(
            Severity::Warning,
            "short_episode",
            format!(
                "episode has {n} frames ({:.2} s), shorter than the {} s local window: windows are clipped",
                n as f64 / fps,
                cfg.local_window_s
            ),
            None,
            None,
        ));
    }
    let mut hands = BTreeMap::new();
    for side in Side::BOTH {
        let objects = input.objects.filter(|_| cfg.object_evidence);
        hands.insert(side, detect_hand(cfg, side, input.hand(side), objects, input.timestamps_ns, fps, reporter));
    }
    Ok(Output { mode: cfg.mode, fps, hands })
}

fn frames_of(seconds: f64, fps: f64) -> usize {
    (seconds * fps).round().max(1.0) as usize
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

fn detect_hand(
    cfg: &Config,
    side: Side,
    frames: &[HandFrame],
    objects: Option<&objects::ObjectTracks>,
    ts: &[i64],
    fps: f64,
    rep: &mut dyn Reporter,
) -> HandOutput {
    let n = frames.len();
    let paper = cfg.mode == TransitionMode::Paper;
    let palm: &[usize] = if paper { &[0] } else { &track::PALM };
    let mut s = track::extract(frames, palm, cfg.min_confidence);
    let mut stats = TrackStats { frames: n, tracked_frames: s.ok.iter().filter(|o| **o).count(), ..Default::default() };
    let mut out = HandOutput::default();
    if stats.tracked_frames == 0 {
        rep.report(WARN.make(Severity::Info, "hand_absent", format!("{} hand is never tracked", side.as_str()), Some(side), None));
        out.stats = stats;
        if cfg.keep_series {
            out.series = Some(Series { speed: vec![f64::NAN; n], aperture: vec![f64::NAN; n], curl: vec![f64::NAN; n] });
        }
        return out;
    }
    if !paper {
        let glitches = track::reject_glitches(&mut s, frames_of(cfg.glitch_max_s, fps), cfg.glitch_jump_m);
        stats.glitch_frames = glitches.len();
        if let Some(&first) = glitches.first() {
            rep.report(WARN.make(
                Severity::Info,
                "glitch_rejected",
                format!(
                    "{} hand: {} frame(s) jump more than {} cm off the local median and were dropped (first at frame {first})",
                    side.as_str(),
                    glitches.len(),
                    cfg.glitch_jump_m * 100.0
                ),
                Some(side),
                Some(first),
            ));
        }
    }
    let max_gap = (cfg.bridge_max_s * fps).floor() as usize;
    for g in track::bridge(&mut s, max_gap) {
        let len = g.end - g.start;
        if g.bridged {
            stats.bridged_frames += len;
        } else {
            stats.unbridged_frames += len;
            // Gaps at the ends are the hand out of view; inside, a transition may be lost.
            if g.start > 0 && g.end < n {
                rep.report(WARN.make(
                    Severity::Warning,
                    "gap_not_bridged",
                    format!(
                        "{} hand: no track for {:.2} s (frames {}..{}), longer than bridge_max_s = {} s: not interpolated, a transition inside would be missed",
                        side.as_str(),
                        len as f64 / fps,
                        g.start,
                        g.end - 1,
                        cfg.bridge_max_s
                    ),
                    Some(side),
                    Some(g.start),
                ));
            }
        }
    }

    let kernel = track::gaussian_kernel(cfg.smoothing_sigma_s * fps);
    let mut centre = vec![nalgebra::Vector3::zeros(); n];
    let mut speed = vec![f64::NAN; n];
    let segs = track::segments(&s.ok);
    let half = ((cfg.local_window_s * fps) / 2.0).round() as usize;
    let mut candidates = Vec::new();
    for &(lo, hi) in &segs {
        track::smooth_vec3(&s.centre, lo, hi, &kernel, &mut centre);
        if hi - lo < 2 {
            continue;
        }
        for f in lo..hi {
            let (a, b) = (f.saturating_sub(1).max(lo), (f + 1).min(hi - 1));
            speed[f] = (centre[b] - centre[a]).norm() * fps / (b - a) as f64;
        }
        candidates.extend(track::local_minima(&speed, lo, hi, half).into_iter().map(|f| (f, lo, hi)));
    }

    let mut shapes = track::Shapes::new(frames, &s, cfg.min_confidence);
    let shape_step = (fps / 15.0).round().max(1.0) as usize;
    // How noisy this track's finger curl is: the closure a grasp needs grows with it.
    let curl_noise = if paper { f64::NAN } else { shapes.curl_noise(shape_step) };
    stats.curl_noise_deg = curl_noise.is_finite().then_some(curl_noise);
    let smooth = Smoothed { centre: &centre, speed: &speed };
    let mut accepted: Vec<(Transition, usize, usize)> = Vec::new();
    let mut last_stop = None;
    for (f, lo, hi) in candidates {
        let ev = evaluate(cfg, frames, &smooth, &mut shapes, curl_noise, f, lo, hi, fps);
        // Several minima inside one stop are one candidate (the default mode reports the stop).
        if !paper && last_stop == Some((ev.stop_start, ev.stop_end)) {
            continue;
        }
        last_stop = Some((ev.stop_start, ev.stop_end));
        let (score, reason) = ev.decide(cfg);
        let frame = if paper { f } else { ev.stop_end };
        match reason {
            None => accepted.push((
                Transition { hand: side, frame, timestamp_ns: ts[frame], score, features: ev.features },
                ev.stop_start,
                ev.stop_end,
            )),
            Some(reason) => out.rejected.push(RejectedCandidate { hand: side, frame, score, reason: reason.into(), features: ev.features }),
        }
    }
    // One grasp, one transition: of accepted events closer than the local window, keep the best.
    if !paper {
        let mut kept: Vec<(Transition, usize, usize)> = Vec::new();
        for e in accepted {
            match kept.last_mut() {
                Some(last) if e.1 <= last.2 + half => {
                    if e.0.score > last.0.score {
                        *last = e;
                    }
                }
                _ => kept.push(e),
            }
        }
        accepted = kept;
        if let Some(objs) = objects {
            let cx = objects::Context { cfg, side, frames, ts, fps, smooth: &smooth, segs: &segs };
            objects::apply(&cx, objs, &mut shapes, curl_noise, &mut accepted, &mut out.rejected);
        }
    }
    out.transitions = accepted.into_iter().map(|e| e.0).collect();
    out.stats = stats;
    if cfg.keep_series {
        // The display series: every frame shaped, then smoothed like the wrist track.
        let rows: Vec<[f64; 6]> = (0..n).map(|f| shapes.get(f)).collect();
        let raw_ap: Vec<f64> = rows.iter().map(|r| r[0]).collect();
        let raw_curl: Vec<f64> = rows.iter().map(track::mean_curl).collect();
        let (mut aperture, mut curl) = (vec![f64::NAN; n], vec![f64::NAN; n]);
        for &(lo, hi) in &segs {
            track::smooth_scalar(&raw_ap, lo, hi, &kernel, &mut aperture);
            track::smooth_scalar(&raw_curl, lo, hi, &kernel, &mut curl);
        }
        out.series = Some(Series { speed, aperture, curl });
    }
    out
}

/// The smoothed palm track of one hand.
struct Smoothed<'a> {
    centre: &'a [nalgebra::Vector3<f64>],
    speed: &'a [f64],
}

/// Features of one candidate.
struct Evaluated {
    features: TransitionFeatures,
    stop_start: usize,
    stop_end: usize,
    /// The direction/orientation gate (both modes).
    turned: bool,
}

#[allow(clippy::too_many_arguments)]
fn evaluate(
    cfg: &Config,
    frames: &[HandFrame],
    s: &Smoothed<'_>,
    shapes: &mut track::Shapes<'_>,
    curl_noise: f64,
    f: usize,
    lo: usize,
    hi: usize,
    fps: f64,
) -> Evaluated {
    let speed = s.speed;
    let thr = cfg.stationary_speed_mps.max(1.5 * speed[f]);
    let (mut a, mut b) = (f, f);
    while a > lo && speed[a - 1] < thr {
        a -= 1;
    }
    while b + 1 < hi && speed[b + 1] < thr {
        b += 1;
    }
    let d = frames_of(cfg.motion_window_s, fps);
    let (a0, b1) = (a.saturating_sub(d).max(lo), (b + d).min(hi - 1));
    let before = s.centre[a] - s.centre[a0];
    let after = s.centre[b1] - s.centre[b];
    let direction_change_deg =
        if before.norm() >= cfg.min_motion_m && after.norm() >= cfg.min_motion_m { before.angle(&after).to_degrees() } else { 0.0 };
    // Palm orientation at the ends of the motion windows (the nearest frame that has one).
    let rot_near = |g: usize| {
        (0..=3)
            .flat_map(|k| [g.checked_sub(k), Some(g + k)])
            .flatten()
            .filter(|&h| h >= lo && h < hi)
            .find_map(|h| track::palm_rotation(&frames[h], cfg.min_confidence))
    };
    let orientation_change_deg = match (rot_near(a0), rot_near(b1)) {
        (Some(r0), Some(r1)) if a0 < b1 => track::rotation_angle(&r0, &r1).to_degrees(),
        _ => 0.0,
    };
    let lookback = frames_of(1.0, fps);
    let approach_speed_mps = speed[a.saturating_sub(lookback).max(lo)..=a].iter().copied().filter(|v| v.is_finite()).fold(0.0, f64::max);
    let carry_end = (b + frames_of(cfg.carry_window_s, fps)).min(hi - 1);
    let carry_m = (b..=carry_end).map(|g| (s.centre[g] - s.centre[b]).norm()).fold(0.0, f64::max);
    let turned = direction_change_deg >= cfg.min_direction_change_deg || orientation_change_deg >= cfg.min_orientation_change_deg;
    let mut ev = Evaluated {
        features: TransitionFeatures {
            speed_mps: speed[f],
            direction_change_deg,
            orientation_change_deg,
            aperture_change: None,
            curl_change_deg: None,
            curl_threshold_deg: None,
            approach_speed_mps,
            carry_m,
        },
        stop_start: a,
        stop_end: b,
        turned,
    };
    // The hand shape is the costly part (every keypoint of every frame in the windows): only
    // shape candidates the motion evidence has not already rejected.
    if cfg.mode == TransitionMode::Paper || ev.motion_score(cfg).0 < cfg.min_score {
        return ev;
    }
    // Closure: the finger curl held after the stop against the curl shortly before it (medians,
    // so jitter and one-frame finger glitches do not bias either side); the aperture
    // (fingertips to palm) the same way, for the record.
    let ap_lo = a.saturating_sub(frames_of(cfg.aperture_window_s, fps)).max(lo);
    let hold_end = (b + frames_of(cfg.hold_window_s, fps)).min(hi - 1);
    // Sampled at ~15 Hz; every frame on tracks whose finger curl is noisy (more samples per
    // median, a smaller noise of the change).
    let step = if curl_noise > NOISY_CURL_DEG { 1 } else { (fps / 15.0).round().max(1.0) as usize };
    let held = shapes.median_over(b, hold_end, step);
    let before = shapes.median_over(ap_lo, a, step);
    let aperture_change = (before[0] - held[0]) / before[0];
    // Per digit; the two digits that close most decide (a pinch closes two, a power grasp all).
    let mut digits: Vec<f64> = (1..6).map(|d| held[d] - before[d]).filter(|v| v.is_finite()).collect();
    digits.sort_by(|a, b| b.total_cmp(a));
    let curl = if digits.is_empty() { f64::NAN } else { digits.iter().take(2).sum::<f64>() / digits.len().min(2) as f64 };
    ev.features.aperture_change = aperture_change.is_finite().then_some(aperture_change);
    ev.features.curl_change_deg = curl.is_finite().then_some(curl);
    // The change of two medians of m samples has a standard deviation of about
    // 1.25 σ √(1/m₁ + 1/m₂); taking the two most-closing of five digits adds about one more.
    let (m1, m2) = ((a - ap_lo) / step + 1, (hold_end - b) / step + 1);
    let sigma_change = 1.2533 * curl_noise * (1.0 / m1 as f64 + 1.0 / m2 as f64).sqrt();
    let needed = if sigma_change.is_finite() { cfg.min_curl_deg.max(cfg.curl_noise_factor * sigma_change) } else { cfg.min_curl_deg };
    ev.features.curl_threshold_deg = Some(needed);
    ev
}

impl Evaluated {
    /// How clearly the motion turns across the stop: its direction or the palm's orientation.
    fn turn_score(&self, cfg: &Config) -> f64 {
        let x = &self.features;
        sigmoid((x.direction_change_deg - cfg.min_direction_change_deg) / 10.0)
            .max(sigmoid((x.orientation_change_deg - cfg.min_orientation_change_deg) / 5.0))
    }

    /// The weakest of the motion evidence (everything but the hand shape) and its name.
    fn motion_score(&self, cfg: &Config) -> (f64, &'static str) {
        let x = &self.features;
        [
            (self.turn_score(cfg), "no_direction_change"),
            (sigmoid((cfg.max_speed_mps - x.speed_mps) / 0.02), "too_fast"),
            (sigmoid((x.carry_m - cfg.min_carry_m) / 0.01), "no_carry"),
            (sigmoid((x.approach_speed_mps - cfg.min_approach_speed_mps) / 0.02), "no_approach"),
        ]
        .into_iter()
        .fold((1.0, ""), |acc, (v, w)| if v < acc.0 { (v, w) } else { acc })
    }

    /// Score in [0, 1] and, when rejected, why.
    fn decide(&self, cfg: &Config) -> (f64, Option<&'static str>) {
        let x = &self.features;
        if cfg.mode == TransitionMode::Paper {
            return (self.turn_score(cfg), if self.turned { None } else { Some("no_direction_change") });
        }
        let (mut score, mut why) = self.motion_score(cfg);
        if score >= cfg.min_score {
            // Unknown hand shape (no finger keypoints around the stop) counts as no closure.
            let curl = x.curl_change_deg.unwrap_or(0.0);
            let needed = x.curl_threshold_deg.unwrap_or(cfg.min_curl_deg);
            let closure = sigmoid((curl - needed) / 2.0);
            if closure < score {
                score = closure;
                why = if curl < 0.0 { "fingers_opening" } else { "fingers_open" };
            }
        }
        (score, if score >= cfg.min_score { None } else { Some(why) })
    }
}

/// Parse a config from JSON text (`hoiprior.detect_transitions(**config)`); unknown fields are
/// an error naming the field.
pub fn config_from_json(text: &str) -> Result<Config, Error> {
    let cfg: Config = serde_json::from_str(text).map_err(|e| Error::Config { field: "(config)", reason: format!("invalid: {e}") })?;
    cfg.validate()?;
    Ok(cfg)
}
