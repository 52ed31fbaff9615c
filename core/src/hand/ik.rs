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
use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};

/// How Jacobians are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JacobianMode {
    Analytic,
    /// Central finite differences (2 forward passes per parameter).
    Numeric,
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
            tolerance: 1e-10,
            robust_scale: Some(0.02),
            prior_weight: 2e-4,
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
    fn valid(&self) -> usize {
        self.keypoints.iter().zip(&self.confidence).filter(|(k, c)| k.is_some() && **c > 0.0).count()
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
    let ca = a.iter().sum::<Vector3<f64>>() / a.len() as f64;
    let cb = b.iter().sum::<Vector3<f64>>() / b.len() as f64;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p - ca) * (q - cb).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    UnitQuaternion::from_matrix(&(vt.transpose() * d * u.transpose()))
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

fn numeric_jacobian(model: &dyn HandModel, x: &DVector<f64>) -> ([Vector3<f64>; NUM_KEYPOINTS], DMatrix<f64>) {
    let k0 = model.keypoints(&HandPose::from_slice(x.as_slice()));
    let mut j = DMatrix::zeros(3 * NUM_KEYPOINTS, x.len());
    let h = 1e-6;
    for c in 0..x.len() {
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[c] += h;
        xm[c] -= h;
        let kp = model.keypoints(&HandPose::from_slice(xp.as_slice()));
        let km = model.keypoints(&HandPose::from_slice(xm.as_slice()));
        for k in 0..NUM_KEYPOINTS {
            let d = (kp[k] - km[k]) / (2.0 * h);
            for a in 0..3 {
                j[(3 * k + a, c)] = d[a];
            }
        }
    }
    (k0, j)
}

/// Fit one frame from `init`. `previous` (keypoints of the previous frame's fit) adds the
/// temporal term.
pub fn fit_frame(
    model: &dyn HandModel,
    t: &IkTargets,
    init: &HandPose,
    previous: Option<&[Vector3<f64>; NUM_KEYPOINTS]>,
    cfg: &IkConfig,
) -> IkResult {
    let n = 6 + model.num_articulation();
    let mut x = init.to_vec();
    let eval = |x: &DVector<f64>, want_j: bool| -> (DVector<f64>, Option<DMatrix<f64>>, [Vector3<f64>; NUM_KEYPOINTS]) {
        let pose = HandPose::from_slice(x.as_slice());
        let (k, jk) = if want_j {
            match cfg.jacobian {
                JacobianMode::Analytic => {
                    let (k, j) = model.keypoints_jacobian(&pose);
                    (k, Some(j))
                }
                JacobianMode::Numeric => {
                    let (k, j) = numeric_jacobian(model, x);
                    (k, Some(j))
                }
            }
        } else {
            (model.keypoints(&pose), None)
        };
        let (ra, ja) = model.articulation_residuals(&pose.articulation, cfg.prior_weight, cfg.limit_weight);
        let nt = 3 * NUM_KEYPOINTS;
        let ns = if previous.is_some() { nt } else { 0 };
        let m = nt + ns + ra.len();
        let mut r = DVector::zeros(m);
        let mut jac = want_j.then(|| DMatrix::zeros(m, n));
        for i in 0..NUM_KEYPOINTS {
            let Some(target) = t.keypoints[i] else { continue };
            let c = t.confidence[i];
            if c <= 0.0 {
                continue;
            }
            let d = k[i] - target;
            // IRLS weight of the Cauchy loss at the current residual.
            let w = match cfg.robust_scale {
                Some(s) => 1.0 / (1.0 + d.norm_squared() / (s * s)),
                None => 1.0,
            };
            let sw = (c * w).sqrt();
            for a in 0..3 {
                r[3 * i + a] = sw * d[a];
            }
            if let (Some(j), Some(jk)) = (jac.as_mut(), &jk) {
                let block = jk.rows(3 * i, 3) * sw;
                j.rows_mut(3 * i, 3).copy_from(&block);
            }
        }
        if let Some(prev) = previous {
            for i in 0..NUM_KEYPOINTS {
                let d = (k[i] - prev[i]) * cfg.smooth_weight;
                for a in 0..3 {
                    r[nt + 3 * i + a] = d[a];
                }
                if let (Some(j), Some(jk)) = (jac.as_mut(), &jk) {
                    let block = jk.rows(3 * i, 3) * cfg.smooth_weight;
                    j.rows_mut(nt + 3 * i, 3).copy_from(&block);
                }
            }
        }
        let off = nt + ns;
        r.rows_mut(off, ra.len()).copy_from(&ra);
        if let Some(j) = jac.as_mut() {
            j.view_mut((off, 6), (ra.len(), n - 6)).copy_from(&ja);
        }
        (r, jac, k)
    };
    let (mut r, mut jac, mut k) = eval(&x, true);
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < cfg.max_iterations {
        iterations += 1;
        let j = jac.as_ref().expect("jacobian");
        let jtj = j.transpose() * j;
        let g = j.transpose() * &r;
        let mut accepted = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for d in 0..n {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-9) + 1e-12;
            }
            let Some(ch) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = ch.solve(&(-&g));
            let xn = &x + &step;
            let (rn, _, _) = eval(&xn, false);
            let cn = rn.norm_squared();
            if cn < cost {
                let rel = (cost - cn) / cost.max(1e-30);
                x = xn;
                lambda = (lambda / 3.0).max(1e-9);
                let (r2, j2, k2) = eval(&x, true);
                r = r2;
                jac = j2;
                k = k2;
                cost = r.norm_squared();
                accepted = true;
                if rel < cfg.tolerance || step.norm() < 1e-10 {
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

/// Drop keypoints that jump away from their temporal median (Hampel test over
/// `±half_window` frames, symmetric, clipped at the sequence ends): returns the confidences to
/// use. A glitch needs fewer than `half_window + 1` consecutive frames to be caught.
pub fn reject_glitches(frames: &[IkTargets], half_window: usize, threshold: f64) -> Vec<[f64; NUM_KEYPOINTS]> {
    let mut out: Vec<[f64; NUM_KEYPOINTS]> = frames.iter().map(|f| f.confidence).collect();
    for k in 0..NUM_KEYPOINTS {
        for t in 0..frames.len() {
            let Some(p) = frames[t].keypoints[k] else { continue };
            // Symmetric window (clipped at the ends), so a keypoint moving steadily is its own
            // median; the first and last frame are not tested.
            let h = half_window.min(t).min(frames.len() - 1 - t);
            if h == 0 {
                continue;
            }
            // Robust local line (Theil–Sen: median slope over all pairs of the window, then the
            // median detrended position): a steadily moving keypoint is not an outlier, and a
            // glitch shorter than about a quarter of the window does not move the line.
            let mut med = Vector3::zeros();
            for a in 0..3 {
                let pts: Vec<(f64, f64)> =
                    (t - h..=t + h).filter_map(|u| frames[u].keypoints[k].map(|q| (u as f64 - t as f64, q[a]))).collect();
                let mut vel: Vec<f64> = Vec::with_capacity(pts.len() * pts.len() / 2);
                for i in 0..pts.len() {
                    for j in i + 1..pts.len() {
                        vel.push((pts[j].1 - pts[i].1) / (pts[j].0 - pts[i].0));
                    }
                }
                if vel.is_empty() {
                    med[a] = p[a];
                    continue;
                }
                vel.sort_by(f64::total_cmp);
                let v = vel[vel.len() / 2];
                let mut e: Vec<f64> = pts.iter().map(|(dt, q)| q - v * dt).collect();
                e.sort_by(f64::total_cmp);
                med[a] = e[e.len() / 2];
            }
            if (p - med).norm() > threshold {
                out[t][k] = 0.0;
            }
        }
    }
    out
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
                    let r = fit_frame(model, &empty, pose, Some(&k), cfg);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::open::open_hand;
    use hoiprior_schemas::Side;

    fn truth_pose(i: usize) -> HandPose {
        let s = i as f64 * 0.05;
        let art: Vec<f64> = (0..45)
            .map(|k| if k % 3 == 1 && k < 36 { 0.3 + 0.5 * (s + k as f64).sin().abs() } else { 0.05 * (s * 2.0 + k as f64).cos() })
            .collect();
        HandPose {
            global: Vector3::new(1.2 + 0.1 * s, -2.0, 0.7),
            translation: Vector3::new(0.3 + 0.01 * i as f64, -0.1, 0.9),
            articulation: art,
        }
    }

    #[test]
    fn recovers_noise_free_keypoints_from_any_orientation() {
        let h = open_hand(Side::Right);
        for g in [Vector3::new(0.0, 0.0, 0.0), Vector3::new(2.5, 0.3, -1.0), Vector3::new(-1.0, 2.9, 0.2)] {
            let mut pose = truth_pose(3);
            pose.global = g;
            let k = h.keypoints(&pose);
            let r = fit(&h, &IkTargets::full(&k), &IkConfig::default());
            assert!(r.mean_error < 1e-3, "global {g:?}: mean error {} m", r.mean_error);
        }
    }

    #[test]
    fn noisy_keypoints_fit_within_3mm() {
        let h = open_hand(Side::Left);
        let truth = truth_pose(5);
        let k = h.keypoints(&truth);
        let mut s = 12345u64;
        let mut noise = || {
            // Box–Muller from a small LCG: deterministic 2 mm Gaussian noise.
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
            let u1 = ((s >> 11) as f64 / (1u64 << 53) as f64).max(1e-12);
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
            let u2 = (s >> 11) as f64 / (1u64 << 53) as f64;
            0.002 * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
        };
        let noisy = k.map(|p| p + Vector3::new(noise(), noise(), noise()));
        let r = fit(&h, &IkTargets::full(&noisy), &IkConfig::default());
        let fitted = h.keypoints(&r.pose);
        let err = fitted.iter().zip(&k).map(|(a, b)| (a - b).norm()).sum::<f64>() / 21.0;
        assert!(err < 0.003, "error to truth {err}");
    }

    #[test]
    fn sequence_survives_a_three_frame_glitch() {
        let h = open_hand(Side::Right);
        let truths: Vec<HandPose> = (0..40).map(truth_pose).collect();
        let mut frames: Vec<IkTargets> = truths.iter().map(|p| IkTargets::full(&h.keypoints(p))).collect();
        for f in frames.iter_mut().skip(20).take(3) {
            for k in f.keypoints.iter_mut().flatten() {
                *k += Vector3::new(0.05, 0.0, 0.0);
            }
        }
        let fits = fit_sequence(&h, &frames, 30.0, &IkConfig::default());
        for (i, (f, t)) in fits.iter().zip(&truths).enumerate() {
            let fitted = h.keypoints(&f.as_ref().unwrap().pose);
            let truth = h.keypoints(t);
            let err = fitted.iter().zip(&truth).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
            assert!(err < 0.01, "frame {i}: max error {err}");
        }
    }

    #[test]
    fn numeric_baseline_reaches_the_same_error() {
        let h = open_hand(Side::Right);
        let k = h.keypoints(&truth_pose(2));
        let a = fit(&h, &IkTargets::full(&k), &IkConfig::default());
        let n = fit(&h, &IkTargets::full(&k), &IkConfig { jacobian: JacobianMode::Numeric, ..Default::default() });
        assert!(a.mean_error < 1e-3 && n.mean_error < 1e-3);
    }
}
