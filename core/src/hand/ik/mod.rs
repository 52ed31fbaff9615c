//! Inverse kinematics: fit a [`HandModel`] to 21 tracked keypoints.
//!
//! Levenberg–Marquardt on analytic Jacobians (nalgebra Cholesky on the 51×51 normal
//! equations: small dense systems are where nalgebra is fastest, see DESIGN.md §10). Cost per
//! frame: confidence-weighted keypoint residuals under a Cauchy robust loss (IRLS), the model's
//! pose prior and joint-limit hinges, and for sequences a temporal term pulling the keypoints
//! toward the previous frame's fit. The global rotation is initialized by a Kabsch fit of the
//! model's palm keypoints to the targets, so any wrist orientation is recovered (the classic
//! failure of IK that starts from the identity). Sequences are warm-started frame to frame and
//! pre-filtered with a temporal Hampel test (median over a window in seconds) that drops
//! glitching keypoints before the fit. [`JacobianMode::Numeric`] (central differences) is the
//! baseline of public MANO IK code, kept for the benchmark.

use super::{HandModel, HandPose};
use hoiprior_schemas::NUM_KEYPOINTS;
use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};

mod glitch;
mod solve;
mod terms;
#[cfg(test)]
mod tests;

pub use glitch::reject_glitches;
use solve::{articulation_blocks, solve_damped};
use terms::{Terms, is_diagonal};

/// How Jacobians are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JacobianMode {
    Analytic,
    /// Central finite differences (2 forward passes per parameter) of the keypoints alone: our
    /// strongest numeric baseline.
    Numeric,
    /// Central finite differences where every forward pass poses the whole model (mesh and
    /// keypoints), as public MANO IK code does (keypoints regressed from the posed mesh).
    NumericFullForward,
}

/// IK settings. Lengths in metres, times in seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct IkConfig {
    pub max_iterations: usize,
    /// Stop when the relative cost decrease falls below this.
    pub tolerance: f64,
    /// Cauchy scale of the keypoint loss (m); `None`: plain least squares.
    pub robust_scale: Option<f64>,
    /// Weight of the pose-prior residuals (in σ units) against keypoint residuals (m).
    pub prior_weight: f64,
    /// Weight of the joint-limit hinge residuals (rad).
    pub limit_weight: f64,
    /// Weight of the temporal term (keypoints toward the previous frame's fit) in sequences.
    pub smooth_weight: f64,
    /// Hampel window half-width (s) and threshold (m) for glitch rejection in sequences.
    pub outlier_half_window_s: f64,
    pub outlier_threshold: f64,
    /// Longest dropout (s) bridged from the previous fit in sequences.
    pub max_bridge_s: f64,
    pub jacobian: JacobianMode,
}

impl Default for IkConfig {
    fn default() -> Self {
        IkConfig {
            max_iterations: 50,
            tolerance: 1e-4,
            robust_scale: Some(0.02),
            prior_weight: 1e-3,
            limit_weight: 0.05,
            smooth_weight: 0.15,
            outlier_half_window_s: 0.15,
            outlier_threshold: 0.02,
            max_bridge_s: 0.5,
            jacobian: JacobianMode::Analytic,
        }
    }
}

/// One frame's targets: 21 optional keypoints (m) and confidences.
#[derive(Debug, Clone, PartialEq)]
pub struct IkTargets {
    pub keypoints: [Option<Vector3<f64>>; NUM_KEYPOINTS],
    pub confidence: [f64; NUM_KEYPOINTS],
}

impl IkTargets {
    /// Targets from fully observed keypoints with confidence 1.
    pub fn full(k: &[Vector3<f64>; NUM_KEYPOINTS]) -> Self {
        IkTargets { keypoints: k.map(Some), confidence: [1.0; NUM_KEYPOINTS] }
    }
    /// Whether keypoint `i` is tracked: present, with a positive confidence.
    pub fn tracks(&self, i: usize) -> bool {
        self.keypoints[i].is_some() && self.confidence[i] > 0.0
    }
    /// How many keypoints are tracked.
    pub fn valid(&self) -> usize {
        (0..NUM_KEYPOINTS).filter(|&i| self.tracks(i)).count()
    }
}

/// Result of one fit.
#[derive(Debug, Clone, PartialEq)]
pub struct IkResult {
    pub pose: HandPose,
    pub iterations: usize,
    pub cost: f64,
    /// Mean distance (m) between fitted and target keypoints over the targets used.
    pub mean_error: f64,
    pub converged: bool,
    /// Keypoints that constrained the fit (0: bridged from the previous frame by the prior and
    /// the temporal term only).
    pub observed: usize,
}

/// Kabsch: rotation best mapping `a` (centred) onto `b` (centred).
fn kabsch(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> UnitQuaternion<f64> {
    crate::frames::rigid_fit(a, b, None).map(|t| t.rotation).unwrap_or_else(UnitQuaternion::identity)
}

/// A cold-start pose: prior-mean articulation, wrist at the wrist target, global rotation from
/// the palm keypoints (wrist, thumb CMC, the four MCPs) by Kabsch.
pub fn initial_pose(model: &dyn HandModel, t: &IkTargets) -> HandPose {
    let art = model.rest_articulation();
    let rest = HandPose { global: Vector3::zeros(), translation: Vector3::zeros(), articulation: art.clone() };
    let k = model.keypoints(&rest);
    let palm = [0usize, 1, 5, 9, 13, 17];
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for &i in &palm {
        if let Some(p) = t.keypoints[i].filter(|_| t.confidence[i] > 0.0) {
            a.push(k[i]);
            b.push(p);
        }
    }
    let (global, translation) = if a.len() >= 3 {
        let q = kabsch(&a, &b);
        let ca = a.iter().sum::<Vector3<f64>>() / a.len() as f64;
        let cb = b.iter().sum::<Vector3<f64>>() / b.len() as f64;
        // wrist = q (k0 − ca) + cb, with k0 the rest wrist (origin of the pose translation).
        (q.scaled_axis(), q * (k[0] - ca) + cb)
    } else {
        let c = t.keypoints.iter().flatten().sum::<Vector3<f64>>() / t.keypoints.iter().flatten().count().max(1) as f64;
        (Vector3::zeros(), t.keypoints[0].unwrap_or(c))
    };
    HandPose { global, translation, articulation: art }
}

/// Central differences of `forward` (parameter vector → 21 keypoints): 2 passes per parameter.
fn central_differences(
    x: &DVector<f64>,
    forward: impl Fn(&DVector<f64>) -> [Vector3<f64>; NUM_KEYPOINTS],
) -> ([Vector3<f64>; NUM_KEYPOINTS], DMatrix<f64>) {
    let k0 = forward(x);
    let mut j = DMatrix::zeros(3 * NUM_KEYPOINTS, x.len());
    let h = 1e-6;
    for c in 0..x.len() {
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[c] += h;
        xm[c] -= h;
        let (kp, km) = (forward(&xp), forward(&xm));
        for k in 0..NUM_KEYPOINTS {
            let d = (kp[k] - km[k]) / (2.0 * h);
            for a in 0..3 {
                j[(3 * k + a, c)] = d[a];
            }
        }
    }
    (k0, j)
}

/// [`numeric_jacobian`] with a full forward pass (posed mesh, then keypoints) per evaluation.
pub fn numeric_jacobian_full_forward(model: &dyn HandModel, x: &DVector<f64>) -> ([Vector3<f64>; NUM_KEYPOINTS], DMatrix<f64>) {
    central_differences(x, |x| {
        let pose = HandPose::from_slice(x.as_slice());
        std::hint::black_box(model.vertices(&pose));
        model.keypoints(&pose)
    })
}

/// Central-difference keypoint Jacobian (the numeric baseline; 2 forward passes per parameter).
pub fn numeric_jacobian(model: &dyn HandModel, x: &DVector<f64>) -> ([Vector3<f64>; NUM_KEYPOINTS], DMatrix<f64>) {
    central_differences(x, |x| model.keypoints(&HandPose::from_slice(x.as_slice())))
}

/// Fit one frame from `init`. `previous` (keypoints of the previous frame's fit, or their
/// prediction) adds the temporal term.
pub fn fit_frame(
    model: &dyn HandModel,
    t: &IkTargets,
    init: &HandPose,
    previous: Option<&[Vector3<f64>; NUM_KEYPOINTS]>,
    cfg: &IkConfig,
) -> IkResult {
    let (a, _, _) = model.prior_system();
    let prior_diag = is_diagonal(a).then(|| (0..a.nrows()).map(|i| a[(i, i)]).collect());
    let jac = std::cell::RefCell::new(DMatrix::zeros(3 * NUM_KEYPOINTS, 6 + model.num_articulation()));
    let terms = Terms { jac, prior_diag, model, t, previous, cfg };
    let mut x = init.to_vec();
    let (mut cost, mut k) = terms.cost(&x);
    let mut lambda = 1e-4;
    let mut iterations = 0;
    let mut converged = false;
    let mut blocks: Option<Vec<Vec<usize>>> = None;
    while iterations < cfg.max_iterations {
        iterations += 1;
        let (h, g, _) = terms.normal_equations(&x);
        let blocks = blocks.get_or_insert_with(|| articulation_blocks(&h));
        let mut accepted = false;
        for _ in 0..10 {
            let Some(step) = solve_damped(&h, &g, lambda, blocks) else {
                lambda *= 10.0;
                continue;
            };
            let xn = &x + &step;
            let (cn, kn) = terms.cost(&xn);
            if cn < cost {
                let rel = (cost - cn) / cost.max(1e-30);
                x = xn;
                k = kn;
                cost = cn;
                lambda = (lambda / 3.0).max(1e-9);
                accepted = true;
                if rel < cfg.tolerance || step.norm() < 1e-5 {
                    converged = true;
                }
                break;
            }
            lambda *= 4.0;
        }
        if !accepted {
            converged = true;
        }
        if converged {
            break;
        }
    }
    let mut err = 0.0;
    let mut cnt = 0;
    for i in 0..NUM_KEYPOINTS {
        if let Some(p) = t.keypoints[i].filter(|_| t.confidence[i] > 0.0) {
            err += (k[i] - p).norm();
            cnt += 1;
        }
    }
    IkResult {
        pose: HandPose::from_slice(x.as_slice()),
        iterations,
        cost,
        mean_error: if cnt > 0 { err / cnt as f64 } else { f64::NAN },
        converged,
        observed: cnt,
    }
}

/// Cold-start fit of one frame.
pub fn fit(model: &dyn HandModel, t: &IkTargets, cfg: &IkConfig) -> IkResult {
    fit_frame(model, t, &initial_pose(model, t), None, cfg)
}

/// Fit a sequence: glitch rejection, then warm start and the temporal term frame to frame
/// (both from the constant-velocity prediction of the last two fits).
/// A frame with fewer than 4 usable keypoints is bridged from the previous fit (prior and
/// temporal term only; `observed` says how many keypoints it had) when one exists, else `None`.
/// Only `max_bridge_s` seconds are bridged in a row: a longer dropout ends the track (`None`)
/// and the next observed frame starts cold.
pub fn fit_sequence(model: &dyn HandModel, frames: &[IkTargets], fps: f64, cfg: &IkConfig) -> Vec<Option<IkResult>> {
    let half = ((cfg.outlier_half_window_s * fps).round() as usize).max(1);
    let max_bridge = (cfg.max_bridge_s * fps).round() as usize;
    let conf = reject_glitches(frames, half, cfg.outlier_threshold);
    let mut out = Vec::with_capacity(frames.len());
    // The last two fits: the temporal term and the warm start use their constant-velocity
    // prediction, so a moving hand is not dragged back and a bridged frame keeps moving.
    let mut hist: Vec<DVector<f64>> = Vec::new();
    let mut bridged = 0usize;
    for (f, c) in frames.iter().zip(conf) {
        let t = IkTargets { keypoints: f.keypoints, confidence: c };
        let predicted = match hist.as_slice() {
            [] => None,
            [x] => Some(x.clone()),
            [.., a, b] => Some(b * 2.0 - a),
        }
        .map(|x| HandPose::from_slice(x.as_slice()));
        if t.valid() < 4 {
            bridged += 1;
            match &predicted {
                Some(pose) if bridged <= max_bridge => {
                    let empty = IkTargets { keypoints: [None; NUM_KEYPOINTS], confidence: [0.0; NUM_KEYPOINTS] };
                    let k = model.keypoints(pose);
                    // Without observations the prediction is the better prior: the pose prior
                    // would pull the fingers toward the mean pose frame after frame.
                    let bridge_cfg = IkConfig { prior_weight: cfg.prior_weight * 0.01, ..cfg.clone() };
                    let r = fit_frame(model, &empty, pose, Some(&k), &bridge_cfg);
                    hist.push(r.pose.to_vec());
                    if hist.len() > 2 {
                        hist.remove(0);
                    }
                    out.push(Some(r));
                }
                _ => {
                    hist.clear();
                    out.push(None);
                }
            }
            continue;
        }
        bridged = 0;
        let r = match &predicted {
            Some(pose) => {
                let k = model.keypoints(pose);
                fit_frame(model, &t, pose, Some(&k), cfg)
            }
            None => fit(model, &t, cfg),
        };
        hist.push(r.pose.to_vec());
        if hist.len() > 2 {
            hist.remove(0);
        }
        out.push(Some(r));
    }
    out
}

/// Dense results of [`fit_arrays`] (NaN rows where a frame could not be fitted).
#[derive(Debug, Clone, PartialEq)]
pub struct FitArrays {
    pub frames: usize,
    pub num_articulation: usize,
    /// N×3 global rotation vectors, N×3 wrist positions, N×n articulation.
    pub global: Vec<f64>,
    pub translation: Vec<f64>,
    pub articulation: Vec<f64>,
    /// N mean keypoint errors (m) and N observed-keypoint counts.
    pub mean_error: Vec<f64>,
    pub observed: Vec<u32>,
}

/// Fit flat arrays: `keypoints` N×21×3 (NaN = missing), `confidence` N×21 (or all ones).
/// `sequence`: warm-started with glitch rejection; otherwise every frame cold.
pub fn fit_arrays(
    model: &dyn HandModel,
    keypoints: &[f64],
    confidence: Option<&[f64]>,
    fps: f64,
    sequence: bool,
    cfg: &IkConfig,
) -> FitArrays {
    let n = keypoints.len() / (3 * NUM_KEYPOINTS);
    let frames: Vec<IkTargets> = (0..n)
        .map(|f| {
            let mut t = IkTargets { keypoints: [None; NUM_KEYPOINTS], confidence: [0.0; NUM_KEYPOINTS] };
            for k in 0..NUM_KEYPOINTS {
                let o = (f * NUM_KEYPOINTS + k) * 3;
                let p = Vector3::new(keypoints[o], keypoints[o + 1], keypoints[o + 2]);
                if p.iter().all(|v| v.is_finite()) {
                    t.keypoints[k] = Some(p);
                    t.confidence[k] = confidence.map_or(1.0, |c| c[f * NUM_KEYPOINTS + k].max(0.0));
                }
            }
            t
        })
        .collect();
    let fits: Vec<Option<IkResult>> = if sequence {
        fit_sequence(model, &frames, fps, cfg)
    } else {
        frames.iter().map(|t| (t.valid() >= 4).then(|| fit(model, t, cfg))).collect()
    };
    let na = model.num_articulation();
    let mut out = FitArrays {
        frames: n,
        num_articulation: na,
        global: Vec::with_capacity(3 * n),
        translation: Vec::with_capacity(3 * n),
        articulation: Vec::with_capacity(na * n),
        mean_error: Vec::with_capacity(n),
        observed: Vec::with_capacity(n),
    };
    for f in fits {
        match f {
            Some(r) => {
                out.global.extend(r.pose.global.iter());
                out.translation.extend(r.pose.translation.iter());
                out.articulation.extend(&r.pose.articulation);
                out.mean_error.push(r.mean_error);
                out.observed.push(r.observed as u32);
            }
            None => {
                out.global.extend([f64::NAN; 3]);
                out.translation.extend([f64::NAN; 3]);
                out.articulation.extend(std::iter::repeat_n(f64::NAN, na));
                out.mean_error.push(f64::NAN);
                out.observed.push(0);
            }
        }
    }
    out
}

/// Timing probe of the LM building blocks (µs per call), for the benchmark's breakdown.
#[doc(hidden)]
pub fn probe_costs(model: &dyn HandModel, t: &IkTargets, pose: &HandPose, reps: usize) -> [f64; 4] {
    let cfg = IkConfig::default();
    let (a, _, _) = model.prior_system();
    let prior_diag = is_diagonal(a).then(|| (0..a.nrows()).map(|i| a[(i, i)]).collect());
    let jac = std::cell::RefCell::new(DMatrix::zeros(3 * NUM_KEYPOINTS, 6 + model.num_articulation()));
    let terms = Terms { jac, prior_diag, model, t, previous: None, cfg: &cfg };
    let x = pose.to_vec();
    let time = |f: &mut dyn FnMut()| {
        let s = std::time::Instant::now();
        for _ in 0..reps {
            f();
        }
        s.elapsed().as_secs_f64() * 1e6 / reps as f64
    };
    let mut sink = 0.0;
    let jac = time(&mut || sink += model.keypoints_jacobian(pose).1[(0, 0)]);
    let ne = time(&mut || sink += terms.normal_equations(&x).0[(0, 0)]);
    let (h, g, _) = terms.normal_equations(&x);
    let blocks = articulation_blocks(&h);
    let solve = time(&mut || sink += solve_damped(&h, &g, 1e-3, &blocks).map_or(0.0, |v| v[0]));
    let cost = time(&mut || sink += terms.cost(&x).0);
    std::hint::black_box(sink);
    [jac, ne, solve, cost]
}
