//! The contact solver of one grasp: the hand model fitted to the tracked keypoints by IK, then
//! the object's translation offset and a hand pose correction optimised so the fingerpads that
//! should touch the object do, without deep penetration. Stage `align` runs it at each grasp,
//! stage `propagate` repairs penetrating frames with it, and SNS-Grasp refines samples with it.
//!
//! Which fingerpads to attract is chosen from the data, not all five blindly: a translation-only
//! pre-alignment with robust (Geman–McClure) weights on every fingerpad moves the object to
//! where the hand closes around it; the fingerpads then within `select_distance_m` are
//! attracted (at least `min_attracted`, the nearest ones, when they lie within
//! `max_contact_distance_m`). A hand with no fingerpad within `max_contact_distance_m` is not
//! aligned: reported, not forced. The full solve ([`solve`]) starts from a few deterministic
//! offsets and keeps the lowest cost.

pub mod check;
pub mod solve;
mod tracked;

pub use tracked::{grasp_targets, hold_frames, targets};

use crate::hand::{HandModel, HandPose};
use crate::metrics::{BOUND_MARGIN_M, HandObjectMetrics, MetricsConfig, Solid, hand_object, nearest, query_band, query_band_bound};
use hoiprior_schemas::NUM_KEYPOINTS;
use hoiprior_schemas::align::GraspMetrics;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use solve::{Problem, offset_of, pose_of};
use std::collections::BTreeMap;

/// Errors of the contact solver.
#[derive(Debug, thiserror::Error)]
pub enum ContactError {
    #[error("align config: {0}")]
    Config(String),
    /// The object's metrics could not be computed (`uid` is filled in by the caller).
    #[error("object {uid}: {reason}")]
    Object { uid: String, reason: String },
}

/// Solver settings. Lengths in metres. Residual weights are relative: contact and keypoint
/// residuals are metres, prior residuals are standard deviations, limits radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Contact threshold and voxel pitch of the reported metrics.
    pub metrics: MetricsConfig,
    /// Weight of the fingerpad attraction (signed distance of the pad's closest vertex).
    pub contact_weight: f64,
    /// Weight of the penetration hinge on every hand vertex.
    pub penetration_weight: f64,
    /// Weight of the keypoints' closeness to the IK fit.
    pub keypoint_weight: f64,
    /// Weight of the model's pose prior.
    pub prior_weight: f64,
    /// Weight of the joint-limit hinges.
    pub limit_weight: f64,
    /// Weight of the offset's own prior (keeps an unconstrained direction at 0).
    pub offset_weight: f64,
    /// Also correct the wrist rotation and translation (else articulation only).
    pub correct_wrist: bool,
    /// After the pre-alignment, fingerpads within this of the surface are attracted.
    pub select_distance_m: f64,
    /// Attract at least this many fingerpads (the nearest) when they are close enough.
    pub min_attracted: usize,
    /// No fingerpad within this after the pre-alignment: no contact is possible.
    pub max_contact_distance_m: f64,
    /// Robust scale of the pre-alignment's fingerpad weights.
    pub robust_scale_m: f64,
    /// Reweighting rounds of the translation-only pre-alignment.
    pub prealign_rounds: usize,
    /// Hand vertices farther than this from the object at the start are left out of the
    /// penetration term (they cannot reach it).
    pub candidate_distance_m: f64,
    /// The penetration term and the fingerpads use at most this many hand vertices (an even
    /// subsample of a dense mesh: the open hand has 10 842; MANO's 778 are all kept). The
    /// reported metrics always use every vertex.
    pub max_solver_vertices: usize,
    /// Levenberg–Marquardt iterations per start, and the stopping tolerance (relative cost
    /// decrease).
    pub max_iterations: usize,
    pub tolerance: f64,
    /// Deterministic starts (pre-aligned offset, zero offset, halfway).
    pub restarts: usize,
    /// With the episode's own object poses: a frame is aligned when a confident fingertip of a
    /// hand is within this of an object's surface.
    pub contact_frame_distance_m: f64,
    /// Step of the coarse offset search before the pre-alignment (0: none), and its levels
    /// (a 3 × 3 × 3 grid, then one at half the step around the winner).
    pub coarse_step_m: f64,
    pub coarse_levels: usize,
    /// In that search each penetrating vertex costs its depth over this (a touching
    /// fingerpad scores 1).
    pub grip_penetration_scale_m: f64,
    /// In that search an offset of this length from the given pose costs one touching
    /// fingerpad (quadratic; 0: free): the search only moves the object where the grip gains
    /// from it, not along directions the contacts leave open.
    pub coarse_prior_m: f64,
    /// The IK targets of a grasp average its frame with the tracked frames of the next
    /// `hold_window_s` seconds (0: the grasp frame alone). The grasp holds its shape while the
    /// hand starts to carry the object, so each later frame is registered rigidly onto the
    /// grasp frame (Kabsch on the keypoints both track) before it is averaged: independent
    /// tracking noise shrinks by √(frames), the hand's own motion does not enter.
    pub hold_window_s: f64,
    /// A frame of that window whose keypoints do not fit the grasp's rigidly within this RMS
    /// (the grasp changed: fingers closing further or opening, a glitch) is left out.
    pub hold_max_rms_m: f64,
    /// An attracted fingerpad touches when its closest vertex lies within this of the surface
    /// (outside): the contact term pulls only from beyond it (and from inside, where the
    /// penetration term pushes too). 0: pulled onto the surface itself.
    pub contact_band_m: f64,
    /// A grasp that already holds as given is polished, not searched: when at least
    /// `min_attracted` fingerpads are in contact (the metrics' threshold) at the given offset
    /// and the hand penetrates the object by at most this, the coarse search and the
    /// pre-alignment are skipped, the fingerpads are chosen as after a pre-alignment (those
    /// within `select_distance_m`, at least `min_attracted`) and the full solve starts from the
    /// given offset. Their long-range pulls would otherwise slide the object
    /// along a direction its contacts leave open, towards a pad that does not touch. Negative:
    /// always search.
    pub polish_max_penetration_m: f64,
    /// The squeeze band of the pressing pads (m, depth inside the rigid object): a real grasp
    /// presses the skin in by a few millimetres, so a rigid hand mesh of it sits
    /// `squeeze_min_m`–`squeeze_max_m` inside where it presses. An attracted fingerpad's deepest
    /// vertex is pulled into that band (from outside and from deeper), and the penetration term
    /// spares the attracted pads' vertices down to `squeeze_max_m` (every other vertex is pushed
    /// out from 0). A grasp with no penetration has no normal force and falls in every rigid
    /// simulator (`docs/decisions/0026-align-squeeze-and-opposition.md`). Both 0: no squeeze, the
    /// pads are pulled into `[0, contact_band_m]` outside instead.
    pub squeeze_min_m: f64,
    pub squeeze_max_m: f64,
    /// Weight of the opposition term: in a precision grasp (the thumb and at least one other
    /// finger attracted, the palm not), the thumb's contact normal against the mean of the
    /// opposing fingers' (`n_thumb + mean n_finger`, 0 when they push straight against each
    /// other) beyond `opposition_tolerance_rad` of misalignment. It moves the hand only, never
    /// the object offset. 0: off.
    pub opposition_weight: f64,
    /// Misalignment of the opposing normals (rad, the angle between the thumb's normal and the
    /// fingers' mean normal reversed) the opposition term leaves free.
    pub opposition_tolerance_rad: f64,
    /// The grasp checks stage `align` reports before and after alignment (ε, both
    /// simulation protocols); they do not change the solve.
    pub check: check::CheckConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            metrics: MetricsConfig::default(),
            contact_weight: 3.0,
            penetration_weight: 3.0,
            keypoint_weight: 0.5,
            prior_weight: 1e-3,
            limit_weight: 0.05,
            offset_weight: 0.01,
            correct_wrist: true,
            select_distance_m: 0.01,
            min_attracted: 2,
            max_contact_distance_m: 0.03,
            robust_scale_m: 0.01,
            prealign_rounds: 2,
            candidate_distance_m: 0.05,
            max_solver_vertices: 1000,
            max_iterations: 30,
            tolerance: 1e-4,
            restarts: 1,
            contact_frame_distance_m: 0.01,
            coarse_step_m: 0.015,
            coarse_levels: 2,
            grip_penetration_scale_m: 0.03,
            coarse_prior_m: 0.0,
            hold_window_s: 0.2,
            hold_max_rms_m: 0.012,
            contact_band_m: 0.002,
            polish_max_penetration_m: 0.002,
            squeeze_min_m: 0.001,
            squeeze_max_m: 0.003,
            opposition_weight: 0.03,
            opposition_tolerance_rad: 0.35,
            check: check::CheckConfig::default(),
        }
    }
}

impl Config {
    pub fn validate(&self) -> Result<(), ContactError> {
        let pos = |name: &str, v: f64| {
            if v > 0.0 && v.is_finite() { Ok(()) } else { Err(ContactError::Config(format!("{name} must be positive, got {v}"))) }
        };
        pos("metrics.contact_threshold_m", self.metrics.contact_threshold_m)?;
        pos("metrics.voxel_pitch_m", self.metrics.voxel_pitch_m)?;
        pos("contact_weight", self.contact_weight)?;
        pos("penetration_weight", self.penetration_weight)?;
        pos("select_distance_m", self.select_distance_m)?;
        pos("max_contact_distance_m", self.max_contact_distance_m)?;
        pos("robust_scale_m", self.robust_scale_m)?;
        pos("candidate_distance_m", self.candidate_distance_m)?;
        pos("contact_frame_distance_m", self.contact_frame_distance_m)?;
        pos("grip_penetration_scale_m", self.grip_penetration_scale_m)?;
        pos("hold_max_rms_m", self.hold_max_rms_m)?;
        if !(self.contact_band_m >= 0.0 && self.contact_band_m < self.metrics.contact_threshold_m) {
            return Err(ContactError::Config(format!(
                "contact_band_m must be zero or positive and below metrics.contact_threshold_m ({}), got {}",
                self.metrics.contact_threshold_m, self.contact_band_m
            )));
        }
        if !self.polish_max_penetration_m.is_finite() {
            return Err(ContactError::Config(format!("polish_max_penetration_m must be finite, got {}", self.polish_max_penetration_m)));
        }
        if !(self.squeeze_min_m >= 0.0 && self.squeeze_min_m <= self.squeeze_max_m && self.squeeze_max_m < self.metrics.contact_threshold_m)
        {
            return Err(ContactError::Config(format!(
                "squeeze_min_m ({}) and squeeze_max_m ({}) must satisfy 0 ≤ min ≤ max < metrics.contact_threshold_m ({})",
                self.squeeze_min_m, self.squeeze_max_m, self.metrics.contact_threshold_m
            )));
        }
        if !(self.opposition_tolerance_rad >= 0.0 && self.opposition_tolerance_rad <= std::f64::consts::PI) {
            return Err(ContactError::Config(format!("opposition_tolerance_rad must be in [0, π], got {}", self.opposition_tolerance_rad)));
        }
        for (name, v) in [
            ("opposition_weight", self.opposition_weight),
            ("coarse_prior_m", self.coarse_prior_m),
            ("hold_window_s", self.hold_window_s),
            ("coarse_step_m", self.coarse_step_m),
            ("keypoint_weight", self.keypoint_weight),
            ("prior_weight", self.prior_weight),
            ("limit_weight", self.limit_weight),
            ("offset_weight", self.offset_weight),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(ContactError::Config(format!("{name} must be zero or positive, got {v}")));
            }
        }
        self.check.quality.validate().map_err(|e| ContactError::Config(format!("check.quality: {e}")))?;
        if self.max_iterations == 0 || self.restarts == 0 {
            return Err(ContactError::Config("max_iterations and restarts must be at least 1".into()));
        }
        Ok(())
    }
}

/// Parse a JSON config (unknown fields are refused).
pub fn config_from_json(text: &str) -> Result<Config, ContactError> {
    let cfg: Config = serde_json::from_str(text).map_err(|e| ContactError::Config(e.to_string()))?;
    cfg.validate()?;
    Ok(cfg)
}

/// One aligned grasp with the poses as nalgebra values.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GraspResult {
    pub ik_pose: HandPose,
    pub pose: HandPose,
    pub offset: Vector3<f64>,
    pub before: HandObjectMetrics,
    pub after: HandObjectMetrics,
    pub attracted: Vec<String>,
    pub iterations: usize,
    pub restart: usize,
    pub converged: bool,
    pub cost_before: f64,
    pub cost_after: f64,
    pub contact_residual_m: f64,
    pub keypoint_change_m: f64,
    pub aligned: bool,
    /// Tracked frames averaged into the IK targets ([`grasp_targets`]; 1 where the caller gave
    /// the IK pose).
    pub ik_frames: usize,
    /// The grasp held as given and was polished without the offset search.
    pub polished: bool,
    /// Time spent choosing fingerpads and solving (s), without the before/after metrics.
    pub solve_seconds: f64,
    /// Where that time went.
    pub timing: SolveTiming,
    /// Whether the grasp holds before and after alignment ([`check::check_grasp`]; filled in
    /// by stage `align` when [`Config::check`] asks).
    #[serde(default)]
    pub check_before: Option<hoiprior_schemas::align::GraspCheck>,
    #[serde(default)]
    pub check_after: Option<hoiprior_schemas::align::GraspCheck>,
}

/// The parts of [`GraspResult::solve_seconds`] (s): the problem's set-up (posing the hand,
/// choosing the penetration candidates), the coarse offset search, the translation-only
/// pre-alignment with the fingerpad choice, and the full solve.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct SolveTiming {
    pub setup: f64,
    pub search: f64,
    pub prealign: f64,
    pub solve: f64,
}

fn geman_mcclure(d: f64, s: f64) -> f64 {
    let u = d / s;
    1.0 / (1.0 + u * u)
}

/// Per fingerpad, the signed distance of its closest vertex to the object moved by `t`;
/// `positions` gives the posed vertices of ids.
fn pad_distances(
    pads: &BTreeMap<String, Vec<u32>>,
    positions: impl Fn(&[u32]) -> Vec<Vector3<f64>>,
    object: &Solid,
    t: &Vector3<f64>,
) -> Vec<(String, Vec<u32>, f64)> {
    pads.iter()
        .map(|(name, ids)| {
            let moved: Vec<Vector3<f64>> = positions(ids).iter().map(|v| v - t).collect();
            let d = nearest(object, &moved).map_or(f64::INFINITY, |(_, h)| h.distance);
            (name.clone(), ids.clone(), d)
        })
        .collect()
}

/// The coarse search's step per level (the grid, then one at half the step), while positive.
fn search_steps(cfg: &Config) -> impl Iterator<Item = f64> {
    [cfg.coarse_step_m, 0.5 * cfg.coarse_step_m].into_iter().take(cfg.coarse_levels).take_while(|&s| s > 0.0)
}

/// The 26 offsets of a 3 × 3 × 3 grid of `step` around `center` (not the centre), in a fixed
/// order: ties go to the first.
fn grid_offsets(center: Vector3<f64>, step: f64) -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(26);
    for i in -1..=1 {
        for j in -1..=1 {
            for k in -1..=1 {
                if (i, j, k) != (0, 0, 0) {
                    out.push(center + Vector3::new(i as f64, j as f64, k as f64) * step);
                }
            }
        }
    }
    out
}

/// The search's quadratic prior on the offset from the given pose (`coarse_prior_m`; 0: none).
fn offset_prior(cfg: &Config, t: &Vector3<f64>, t0: &Vector3<f64>) -> f64 {
    if cfg.coarse_prior_m > 0.0 { -((t - t0).norm() / cfg.coarse_prior_m).powi(2) } else { 0.0 }
}

/// The coarse offset search: how well the hand, fixed at its IK pose, grips the object moved
/// by `t` (the grip score: the fingerpads' Geman–McClure weights, 1 touching, → 0 far, minus a
/// penetration penalty: every penetrating solver vertex costs its depth in units of
/// `grip_penetration_scale_m`), over a 3 × 3 × 3 grid (±`coarse_step_m` around the start),
/// refined by a second grid at half the step around the winner.
///
/// Scores are exact, but most of their queries are skipped (the search's cost was 54 scores ×
/// ~300 distance queries). Each point keeps a lower bound on its signed distance at the last
/// offset it was queried at; the signed distance is 1-Lipschitz, so at an offset `Δ` away the
/// bound less `|Δ|` still holds. A vertex it proves outside cannot penetrate, one it proves
/// beyond the fingerpad band or no nearer than its pad's best so far cannot change the pad's
/// distance: those queries are not made. A score that falls to the best so far stops (the
/// penalties only lower it). The winner is the one the plain search picks. Public for the align
/// stage's test that checks exactly that.
#[derive(Debug)]
pub struct GripSearch<'a, 'b> {
    cfg: &'a Config,
    problem: &'a Problem<'b>,
    t0: Vector3<f64>,
    /// Per fingerpad, its vertices; then the penetration vertices (every 4th solver vertex:
    /// the score ranks offsets, it does not need every vertex).
    pub pads: Vec<Vec<u32>>,
    pub penetration: Vec<u32>,
    /// Per point (pads' vertices first, in order, then the penetration vertices): the offset
    /// of its last query, a lower bound on its signed distance there and an upper bound on the
    /// distance's magnitude (infinite when only a lower bound is known).
    known: Vec<(Vector3<f64>, f64, f64)>,
    /// Queries made and skipped (for the tests).
    pub queries: usize,
    pub skipped: usize,
}

impl<'a, 'b> GripSearch<'a, 'b> {
    /// A search from `t0` over `problem`'s fingerpads and penetration candidates.
    pub fn new(cfg: &'a Config, problem: &'a Problem<'b>, t0: Vector3<f64>) -> Self {
        let pads: Vec<Vec<u32>> = problem.pads.values().cloned().collect();
        let penetration: Vec<u32> = problem.candidates.iter().copied().step_by(4).collect();
        let n = pads.iter().map(Vec::len).sum::<usize>() + penetration.len();
        GripSearch { cfg, problem, t0, pads, penetration, known: vec![(t0, f64::NEG_INFINITY, f64::INFINITY); n], queries: 0, skipped: 0 }
    }

    /// Point `k` (vertex `v`) at offset `t`: `Ok` with its signed distance, or `Err` with a
    /// lower bound of it when that bound decides `decided` (no query made) or the query finds
    /// the point outside and beyond `band`. A point whose distance was known exactly before
    /// is queried with the search radius bounded by that distance plus the move (it cannot
    /// be farther): the same closest point, found sooner.
    fn point(&mut self, k: usize, v: u32, t: &Vector3<f64>, band: f64, decided: impl Fn(f64) -> bool) -> Result<f64, f64> {
        let (at, lo, hi) = self.known[k];
        let step = (t - at).norm();
        let bound = lo - step - BOUND_MARGIN_M;
        if decided(bound) {
            self.skipped += 1;
            return Err(bound);
        }
        self.queries += 1;
        let p = self.problem.ik_vertices[v as usize] - t;
        let reach = hi + step + BOUND_MARGIN_M;
        if reach.is_finite()
            && let Some(h) = self.problem.object.query_within(&p, reach)
            && (h.distance < 0.0 || h.distance <= band)
        {
            self.known[k] = (*t, h.distance, h.distance.abs());
            return Ok(h.distance);
        }
        match query_band_bound(self.problem.object, &p, band) {
            Ok(h) => {
                self.known[k] = (*t, h.distance, h.distance.abs());
                Ok(h.distance)
            }
            Err(lb) => {
                self.known[k] = (*t, lb, f64::INFINITY);
                Err(lb)
            }
        }
    }

    /// The grip score's prior and fingerpad part at `t` (an upper bound of the score: the
    /// penetration part is never positive).
    pub fn pad_part(&mut self, t: &Vector3<f64>) -> f64 {
        let cfg = self.cfg;
        let far = 2.0 * cfg.max_contact_distance_m;
        let mut score = offset_prior(cfg, t, &self.t0);
        let mut base = 0;
        for p in 0..self.pads.len() {
            let n = self.pads[p].len();
            if n == 0 {
                score += geman_mcclure(f64::INFINITY, cfg.robust_scale_m);
                continue;
            }
            // The seed: the vertex the bounds predict nearest, queried in full (band `far`).
            let predicted = |k: usize| self.known[k].1 - (t - self.known[k].0).norm();
            let c = (0..n).min_by(|&a, &b| predicted(base + a).total_cmp(&predicted(base + b)).then(a.cmp(&b))).expect("n > 0");
            let vc = self.pads[p][c];
            let pc = self.problem.ik_vertices[vc as usize] - t;
            // A vertex beyond the band reads `far`, so the pad's distance is at most `far`.
            let (dc, mut d) = match self.point(base + c, vc, t, far, |_| false) {
                Ok(dist) => (dist, dist.min(far)),
                Err(lb) => (lb, far),
            };
            for j in 0..n {
                if j == c {
                    continue;
                }
                let v = self.pads[p][j];
                let pj = self.problem.ik_vertices[v as usize] - t;
                // Bounds from the seed (`r` away) and from the vertex's own last query.
                let r = (pj - pc).norm();
                let (at, lo, _) = self.known[base + j];
                let lb = (dc - r).max(lo - (t - at).norm()) - BOUND_MARGIN_M;
                if lb >= d {
                    self.skipped += 1;
                    continue;
                }
                // Only a vertex nearer than `d` (or inside deeper than it can be, `−lb`)
                // changes the pad's distance: the search radius is bounded by both. No surface
                // within it: the vertex is outside and farther than `d`.
                let radius = d.max(0.0).max(-lb) + BOUND_MARGIN_M;
                self.queries += 1;
                match self.problem.object.query_within(&pj, radius) {
                    Some(h) => {
                        self.known[base + j] = (*t, h.distance, h.distance.abs());
                        d = d.min(h.distance);
                    }
                    None => self.known[base + j] = (*t, radius - BOUND_MARGIN_M, f64::INFINITY),
                }
            }
            base += n;
            score += geman_mcclure(d, cfg.robust_scale_m);
        }
        score
    }

    /// The grip score at `t` from its `pad_part`, or `None` when it cannot exceed `beat`. The
    /// penetration vertices are taken deepest-first by their bounds, so a losing offset stops
    /// after few queries; once the bounds prove the rest outside, they are skipped.
    pub fn with_penetration(&mut self, t: &Vector3<f64>, pad_part: f64, beat: f64) -> Option<f64> {
        let k0: usize = self.pads.iter().map(Vec::len).sum();
        let mut order: Vec<(f64, usize)> = (0..self.penetration.len())
            .map(|j| {
                let (at, lo, _) = self.known[k0 + j];
                (lo - (t - at).norm(), j)
            })
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut score = pad_part;
        for (n, &(_, j)) in order.iter().enumerate() {
            let v = self.penetration[j];
            match self.point(k0 + j, v, t, 0.0, |lb| lb > 0.0) {
                Ok(dist) if dist < 0.0 => {
                    score += 4.0 * dist / self.cfg.grip_penetration_scale_m;
                    if score <= beat {
                        return None;
                    }
                }
                Ok(_) => {}
                Err(lb) if lb > 0.0 && n + 1 < order.len() && order[n + 1].0 - BOUND_MARGIN_M > 0.0 => {
                    // Sorted by bound: every later vertex is proven outside too.
                    self.skipped += order.len() - n - 1;
                    break;
                }
                Err(_) => {}
            }
        }
        Some(score)
    }

    /// The best offset of the two grids. Per grid the fingerpad parts (upper bounds of the
    /// scores) come first; an offset whose bound cannot beat the best so far is not scored.
    pub fn run(&mut self) -> Vector3<f64> {
        let t0 = self.t0;
        let part = self.pad_part(&t0);
        let mut best = (self.with_penetration(&t0, part, f64::NEG_INFINITY).expect("no bound to beat"), t0);
        let mut center = t0;
        for step in search_steps(self.cfg) {
            let offsets = grid_offsets(center, step);
            // In the plain search's order, so that ties (flat faces give them) go the same way.
            let parts: Vec<f64> = offsets.iter().map(|t| self.pad_part(t)).collect();
            for (n, part) in parts.into_iter().enumerate() {
                if part <= best.0 + 1e-9 {
                    continue;
                }
                if let Some(s) = self.with_penetration(&offsets[n], part, best.0 + 1e-9)
                    && s > best.0 + 1e-9
                {
                    best = (s, offsets[n]);
                }
            }
            center = best.1;
        }
        best.1
    }
}

/// The coarse offset search (see [`GripSearch`]): the offset the hand, fixed at the IK pose,
/// grips best.
pub fn coarse_offset(cfg: &Config, problem: &Problem<'_>, t0: Vector3<f64>) -> Vector3<f64> {
    GripSearch::new(cfg, problem, t0).run()
}

/// The grip score as defined, every query made.
fn reference_score(cfg: &Config, problem: &Problem<'_>, t: &Vector3<f64>, t0: &Vector3<f64>) -> f64 {
    let far = 2.0 * cfg.max_contact_distance_m;
    let mut score = offset_prior(cfg, t, t0);
    for ids in problem.pads.values() {
        let d = ids
            .iter()
            .map(|&i| query_band(problem.object, &(problem.ik_vertices[i as usize] - t), far).map_or(far, |h| h.distance))
            .fold(f64::INFINITY, f64::min);
        score += geman_mcclure(d, cfg.robust_scale_m);
    }
    for &i in problem.candidates.iter().step_by(4) {
        if let Some(h) = query_band(problem.object, &(problem.ik_vertices[i as usize] - t), 0.0)
            && h.distance < 0.0
        {
            score += 4.0 * h.distance / cfg.grip_penetration_scale_m;
        }
    }
    score
}

/// The coarse offset search as defined, every query made: the reference [`coarse_offset`]
/// must match (unit test) and the benchmark times it against. Returns the best score and its
/// offset.
pub fn coarse_offset_reference(cfg: &Config, problem: &Problem<'_>, t0: Vector3<f64>) -> (f64, Vector3<f64>) {
    let mut best = (reference_score(cfg, problem, &t0, &t0), t0);
    let mut center = t0;
    for step in search_steps(cfg) {
        for t in grid_offsets(center, step) {
            let s = reference_score(cfg, problem, &t, &t0);
            if s > best.0 + 1e-9 {
                best = (s, t);
            }
        }
        center = best.1;
    }
    best
}

/// Align one grasp: `ik_pose` is the IK fit of `model` at the grasp, `object` the object as
/// given. `fixed_offset`: an offset already decided (the other hand on the same object).
pub fn align_grasp(
    cfg: &Config,
    model: &dyn HandModel,
    ik_pose: &HandPose,
    object: &Solid,
    fixed_offset: Option<Vector3<f64>>,
) -> Result<GraspResult, ContactError> {
    let faces = model.faces();
    let pads = model.fingerpads();
    let metrics = |pose: &HandPose, t: &Vector3<f64>| -> Result<HandObjectMetrics, ContactError> {
        let verts: Vec<Vector3<f64>> = model.vertices(pose).iter().map(|v| v - t).collect();
        hand_object(&verts, faces, pads, object, &cfg.metrics)
            .map_err(|e| ContactError::Object { uid: String::new(), reason: e.to_string() })
    };
    let started = std::time::Instant::now();
    let t0 = fixed_offset.unwrap_or_else(Vector3::zeros);
    let mut problem = Problem::new(cfg, model, ik_pose, object, fixed_offset);
    let ik_keypoints = problem.ik_keypoints;
    let pads_thin = problem.pads.clone();
    // The hand stays at the IK pose until the full solve: its vertices are computed once.
    let ik_vertices = problem.ik_vertices.clone();
    let at_ik = |ids: &[u32]| ids.iter().map(|&i| ik_vertices[i as usize]).collect::<Vec<_>>();
    let mut metric_seconds = 0.0;
    let tm = std::time::Instant::now();
    let before = metrics(ik_pose, &t0)?;
    metric_seconds += tm.elapsed().as_secs_f64();

    // Pre-alignment: a coarse search over offsets with the hand fixed (where do the most
    // fingerpads close around the object without going into it?), then translation only with
    // robust weights on every fingerpad (IRLS).
    let mut t = t0;
    let mut iterations = 0;
    let mut timing = SolveTiming { setup: started.elapsed().as_secs_f64() - metric_seconds, ..Default::default() };
    let phase = std::time::Instant::now();
    let holds = fixed_offset.is_none()
        && before.fingerpads_in_contact.len() >= cfg.min_attracted.max(1)
        && before.penetration_depth_m <= cfg.polish_max_penetration_m;
    if fixed_offset.is_none() && !holds {
        t = coarse_offset(cfg, &problem, t0);
        timing.search = phase.elapsed().as_secs_f64();
        for _ in 0..cfg.prealign_rounds {
            let d = pad_distances(&pads_thin, at_ik, object, &t);
            problem.attracted = d
                .into_iter()
                .filter(|(_, _, d)| d.abs() <= 2.0 * cfg.max_contact_distance_m)
                .map(|(n, ids, d)| (n, ids, geman_mcclure(d, cfg.robust_scale_m)))
                .collect();
            let s = problem.solve(problem.start(t));
            iterations += s.iterations;
            t = offset_of(&s.z);
        }
    }
    // Choose the fingerpads to attract.
    let mut dist = pad_distances(&pads_thin, at_ik, object, &t);
    dist.sort_by(|a, b| a.2.abs().total_cmp(&b.2.abs()).then(a.0.cmp(&b.0)));
    let mut chosen: Vec<(String, Vec<u32>, f64)> =
        dist.iter().filter(|(_, _, d)| d.abs() <= cfg.select_distance_m).map(|(n, ids, _)| (n.clone(), ids.clone(), 1.0)).collect();
    for (n, ids, d) in &dist {
        if chosen.len() >= cfg.min_attracted {
            break;
        }
        if d.abs() <= cfg.max_contact_distance_m && !chosen.iter().any(|c| &c.0 == n) {
            chosen.push((n.clone(), ids.clone(), 1.0));
        }
    }
    problem.translation_only = false;
    let cost_of = |p: &Problem<'_>, t: Vector3<f64>| p.cost(&p.start(t));
    if chosen.is_empty() {
        timing.prealign = phase.elapsed().as_secs_f64() - timing.search;
        problem.attracted = Vec::new();
        let cost = cost_of(&problem, t0);
        return Ok(GraspResult {
            ik_pose: ik_pose.clone(),
            pose: ik_pose.clone(),
            offset: t0,
            after: before.clone(),
            before,
            attracted: Vec::new(),
            iterations,
            restart: 0,
            converged: false,
            cost_before: cost,
            cost_after: cost,
            contact_residual_m: f64::NAN,
            keypoint_change_m: 0.0,
            aligned: false,
            ik_frames: 1,
            polished: holds,
            solve_seconds: started.elapsed().as_secs_f64() - metric_seconds,
            timing,
            check_before: None,
            check_after: None,
        });
    }
    chosen.sort_by(|a, b| a.0.cmp(&b.0));
    problem.attracted = chosen;
    let cost_before = cost_of(&problem, t0);

    // Full solve from deterministic starts; keep the lowest cost.
    timing.prealign = phase.elapsed().as_secs_f64() - timing.search;
    let starts: Vec<Vector3<f64>> = [t, t0, (t + t0) * 0.5].into_iter().take(cfg.restarts).collect();
    let mut best: Option<(usize, solve::Solved)> = None;
    for (i, s0) in starts.iter().enumerate() {
        let s = problem.solve(problem.start(*s0));
        iterations += s.iterations;
        if best.as_ref().is_none_or(|(_, b)| s.cost < b.cost) {
            best = Some((i, s));
        }
    }
    let (restart, s) = best.expect("at least one start");
    let pose = pose_of(&s.z);
    let offset = offset_of(&s.z);
    let solve_seconds = started.elapsed().as_secs_f64() - metric_seconds;
    timing.solve = phase.elapsed().as_secs_f64() - timing.search - timing.prealign;
    let after = metrics(&pose, &offset)?;
    let pd = pad_distances(&pads_thin, |ids| model.vertices_of(&pose, ids), object, &offset);
    let attracted: Vec<String> = problem.attracted.iter().map(|a| a.0.clone()).collect();
    let sq: Vec<f64> = pd.iter().filter(|p| attracted.contains(&p.0)).map(|p| p.2 * p.2).collect();
    let contact_residual_m = (sq.iter().sum::<f64>() / sq.len().max(1) as f64).sqrt();
    let kp = model.keypoints(&pose);
    let keypoint_change_m = kp.iter().zip(&ik_keypoints).map(|(a, b)| (a - b).norm()).sum::<f64>() / NUM_KEYPOINTS as f64;
    Ok(GraspResult {
        ik_pose: ik_pose.clone(),
        pose,
        offset,
        before,
        after,
        attracted,
        iterations,
        restart,
        converged: s.converged,
        cost_before,
        cost_after: s.cost,
        contact_residual_m,
        keypoint_change_m,
        aligned: true,
        ik_frames: 1,
        polished: holds,
        solve_seconds,
        timing,
        check_before: None,
        check_after: None,
    })
}

/// Metrics in the report's units (cm, cm³).
pub fn grasp_metrics(m: &HandObjectMetrics) -> GraspMetrics {
    GraspMetrics {
        penetration_depth_cm: 100.0 * m.penetration_depth_m,
        intersection_volume_cm3: 1e6 * m.intersection_volume_m3,
        contact_ratio: m.contact_ratio,
        fingerpads_in_contact: m.fingerpads_in_contact.clone(),
        fingerpad_distance_cm: m.fingerpad_distance_m.iter().map(|(k, v)| (k.clone(), 100.0 * v)).collect(),
    }
}
