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

fn is_diagonal(a: &DMatrix<f64>) -> bool {
    a.is_square() && (0..a.nrows()).all(|r| (0..a.ncols()).all(|c| r == c || a[(r, c)] == 0.0))
}

/// The cost terms of one frame, evaluated at a parameter vector.
struct Terms<'a> {
    /// Reused keypoint-Jacobian buffer.
    jac: std::cell::RefCell<DMatrix<f64>>,
    /// Diagonal of the prior's `A` when it is diagonal (checked once per fit).
    prior_diag: Option<Vec<f64>>,
    model: &'a dyn HandModel,
    t: &'a IkTargets,
    previous: Option<&'a [Vector3<f64>; NUM_KEYPOINTS]>,
    cfg: &'a IkConfig,
}

impl Terms<'_> {
    /// Full articulation and its limit violations (index, signed excess).
    fn violations(&self, art: &[f64]) -> Vec<(usize, f64)> {
        let (limits, basis) = self.model.limits();
        let owned;
        let full: &[f64] = match basis {
            Some(b) => {
                owned = (&b.mean + &b.basis * DVector::from_column_slice(art)).iter().copied().collect::<Vec<f64>>();
                &owned
            }
            None => art,
        };
        full.iter()
            .zip(limits)
            .enumerate()
            .filter_map(|(i, (v, [lo, hi]))| {
                if v > hi {
                    Some((i, v - hi))
                } else if v < lo {
                    Some((i, v - lo))
                } else {
                    None
                }
            })
            .collect()
    }

    /// Prior residual `A · art − b` (unweighted); a diagonal `A` (the open hand, UmeTrack) is
    /// applied element-wise.
    fn prior_residual(&self, art: &[f64]) -> DVector<f64> {
        let (a, b, _) = self.model.prior_system();
        if let Some(d) = &self.prior_diag {
            DVector::from_fn(b.len(), |i, _| d[i] * art[i] - b[i])
        } else {
            a * DVector::from_column_slice(art) - b
        }
    }

    /// Robust cost at `x` (and the keypoints there).
    fn cost(&self, x: &DVector<f64>) -> (f64, [Vector3<f64>; NUM_KEYPOINTS]) {
        let pose = HandPose::from_slice(x.as_slice());
        let k = self.model.keypoints(&pose);
        (self.cost_at(&k, &pose.articulation), k)
    }

    fn cost_at(&self, k: &[Vector3<f64>; NUM_KEYPOINTS], art: &[f64]) -> f64 {
        let mut c = 0.0;
        for i in 0..NUM_KEYPOINTS {
            if let Some(target) = self.t.keypoints[i]
                && self.t.confidence[i] > 0.0
            {
                let d2 = (k[i] - target).norm_squared();
                c += self.t.confidence[i]
                    * match self.cfg.robust_scale {
                        Some(s) => s * s * (1.0 + d2 / (s * s)).ln(),
                        None => d2,
                    };
            }
            if let Some(prev) = self.previous {
                c += self.cfg.smooth_weight.powi(2) * (k[i] - prev[i]).norm_squared();
            }
        }
        c += self.prior_residual(art).norm_squared() * self.cfg.prior_weight.powi(2);
        for (_, e) in self.violations(art) {
            c += (self.cfg.limit_weight * e).powi(2);
        }
        c
    }

    /// Gauss–Newton normal equations `H δ = −g` at `x` (IRLS weights for the robust loss).
    fn normal_equations(&self, x: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>, [Vector3<f64>; NUM_KEYPOINTS]) {
        let n = x.len();
        let pose = HandPose::from_slice(x.as_slice());
        let mut jk = self.jac.borrow_mut();
        let k = match self.cfg.jacobian {
            JacobianMode::Analytic => self.model.keypoints_jacobian_into(&pose, &mut jk),
            JacobianMode::Numeric => {
                let (k, j) = numeric_jacobian(self.model, x);
                jk.copy_from(&j);
                k
            }
            JacobianMode::NumericFullForward => {
                let (k, j) = numeric_jacobian_full_forward(self.model, x);
                jk.copy_from(&j);
                k
            }
        };
        // Data and temporal terms share the keypoint Jacobian rows: H = Σ α_i J_iᵀ J_i,
        // g = Σ J_iᵀ β_i. Each keypoint depends on the 6 global parameters and its own chain
        // only, so accumulate over its nonzero columns (≈ 10× fewer flops than a dense JᵀJ).
        let mut h = DMatrix::zeros(n, n);
        let mut g = DVector::zeros(n);
        let structure = self.model.keypoint_columns();
        let mut vals: Vec<[f64; 3]> = Vec::with_capacity(n);
        for i in 0..NUM_KEYPOINTS {
            let mut alpha = 0.0;
            let mut beta = Vector3::zeros();
            if let Some(target) = self.t.keypoints[i]
                && self.t.confidence[i] > 0.0
            {
                let d = k[i] - target;
                let w = match self.cfg.robust_scale {
                    Some(s) => 1.0 / (1.0 + d.norm_squared() / (s * s)),
                    None => 1.0,
                };
                alpha += self.t.confidence[i] * w;
                beta += d * (self.t.confidence[i] * w);
            }
            if let Some(prev) = self.previous {
                let s2 = self.cfg.smooth_weight.powi(2);
                alpha += s2;
                beta += (k[i] - prev[i]) * s2;
            }
            if alpha <= 0.0 {
                continue;
            }
            // Gather this keypoint's nonzero Jacobian columns (column-major storage: the 3 rows
            // of a column are contiguous), then accumulate the upper triangle.
            let r0 = 3 * i;
            let rows = jk.nrows();
            let data = jk.as_slice();
            let cols = &structure[i];
            vals.clear();
            for &c in cols {
                let v = &data[c * rows + r0..c * rows + r0 + 3];
                vals.push([v[0], v[1], v[2]]);
            }
            // Lower triangle of the column-major H: entry (cb, ca) with cb ≥ ca at ca·n + cb.
            let hs = h.as_mut_slice();
            for (ia, &ca) in cols.iter().enumerate() {
                let va = vals[ia];
                g[ca] += va[0] * beta.x + va[1] * beta.y + va[2] * beta.z;
                let (ax, ay, az) = (alpha * va[0], alpha * va[1], alpha * va[2]);
                let base = ca * n;
                for (ib, &cb) in cols.iter().enumerate().skip(ia) {
                    let vb = vals[ib];
                    hs[base + cb] += ax * vb[0] + ay * vb[1] + az * vb[2];
                }
            }
        }
        h.fill_upper_triangle_with_lower_triangle();
        // Prior: constant Jacobian A (scaled), AᵀA cached by the model.
        let (a, _, ata) = self.model.prior_system();
        let pw2 = self.cfg.prior_weight.powi(2);
        let rp = self.prior_residual(&pose.articulation);
        let na = n - 6;
        if let Some(d) = &self.prior_diag {
            for i in 0..na {
                h[(6 + i, 6 + i)] += d[i] * d[i] * pw2;
                g[6 + i] += d[i] * rp[i] * pw2;
            }
        } else {
            let mut hv = h.view_mut((6, 6), (na, na));
            hv += ata * pw2;
            let mut gv = g.rows_mut(6, na);
            gv += a.tr_mul(&rp) * pw2;
        }
        // Limits: hinge residuals on the full articulation.
        let lw2 = self.cfg.limit_weight.powi(2);
        let (_, basis) = self.model.limits();
        for (i, e) in self.violations(&pose.articulation) {
            match basis {
                Some(bm) => {
                    let row = bm.basis.row(i).transpose();
                    let mut hv = h.view_mut((6, 6), (na, na));
                    hv += &row * row.transpose() * lw2;
                    let mut gv = g.rows_mut(6, na);
                    gv += row * (lw2 * e);
                }
                None => {
                    h[(6 + i, 6 + i)] += lw2;
                    g[6 + i] += lw2 * e;
                }
            }
        }
        (h, g, k)
    }
}

/// Block structure of the articulation part of `H`: parameters coupled (directly or through
/// other articulation parameters) end up in one block. For the MANO-tree and UmeTrack models
/// with a diagonal prior these are the five digit chains; with a PCA basis it is one block.
fn articulation_blocks(h: &DMatrix<f64>) -> Vec<Vec<usize>> {
    let n = h.nrows();
    let m = n - 6;
    let mut parent: Vec<usize> = (0..m).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for i in 0..m {
        for j in i + 1..m {
            if h[(6 + i, 6 + j)] != 0.0 {
                let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                if a != b {
                    parent[a] = b;
                }
            }
        }
    }
    let mut blocks: std::collections::BTreeMap<usize, Vec<usize>> = std::collections::BTreeMap::new();
    for i in 0..m {
        let r = find(&mut parent, i);
        blocks.entry(r).or_default().push(6 + i);
    }
    blocks.into_values().collect()
}

/// Solve the damped normal equations `(H + λ diag(H)) δ = −g` exploiting the arrow structure
/// (6 global parameters coupled to independent articulation blocks): Cholesky per block and a
/// 6×6 Schur complement, instead of one dense factorization. Falls back to dense Cholesky when
/// there is a single block.
fn solve_damped(h: &DMatrix<f64>, g: &DVector<f64>, lambda: f64, blocks: &[Vec<usize>]) -> Option<DVector<f64>> {
    let n = h.nrows();
    let damp = |i: usize| h[(i, i)] + lambda * h[(i, i)].max(1e-9) + 1e-12;
    if blocks.len() <= 1 || blocks.iter().any(|b| b.len() > 64) {
        let mut a = h.clone();
        for d in 0..n {
            a[(d, d)] = damp(d);
        }
        return a.cholesky().map(|c| c.solve(&(-g)));
    }
    // Small dense kernels on flat row-major buffers: the blocks are 4–9 wide, where nalgebra's
    // dynamic-size allocations would cost more than the arithmetic.
    let mut s = [0.0f64; 36];
    for r in 0..6 {
        for c in 0..6 {
            s[r * 6 + c] = h[(r, c)];
        }
        s[r * 6 + r] = damp(r);
    }
    let mut rhs_g = [0.0f64; 6];
    for i in 0..6 {
        rhs_g[i] = -g[i];
    }
    // Per block with D = L Lᵀ: W = L⁻¹ C_bᵀ (k×6) and z = L⁻¹ g_b give
    // C_b D⁻¹ C_bᵀ = Wᵀ W and C_b D⁻¹ g_b = Wᵀ z (forward substitutions only).
    // One scratch buffer holds every block's L, W and z: no per-block allocation.
    let total: usize = blocks.iter().map(|b| b.len() * (b.len() + 7)).sum();
    let mut scratch = vec![0.0f64; total];
    let mut off = 0;
    for b in blocks {
        let k = b.len();
        let (l, rest) = scratch[off..off + k * (k + 7)].split_at_mut(k * k);
        let (w, z) = rest.split_at_mut(6 * k);
        off += k * (k + 7);
        for i in 0..k {
            for j in 0..=i {
                l[i * k + j] = if i == j { damp(b[i]) } else { h[(b[i], b[j])] };
            }
        }
        if !chol_in_place(l, k) {
            return None;
        }
        for i in 0..k {
            for c in 0..6 {
                w[i * 6 + c] = h[(b[i], c)];
            }
            z[i] = g[b[i]];
        }
        for i in 0..k {
            let d = l[i * k + i];
            for p in 0..i {
                let lip = l[i * k + p];
                for c in 0..6 {
                    w[i * 6 + c] -= lip * w[p * 6 + c];
                }
                z[i] -= lip * z[p];
            }
            for c in 0..6 {
                w[i * 6 + c] /= d;
            }
            z[i] /= d;
        }
        for i in 0..k {
            let wi = &w[i * 6..i * 6 + 6];
            for r in 0..6 {
                for c in 0..6 {
                    s[r * 6 + c] -= wi[r] * wi[c];
                }
                rhs_g[r] += wi[r] * z[i];
            }
        }
    }
    if !chol_in_place(&mut s, 6) {
        return None;
    }
    chol_solve(&s, 6, &mut rhs_g);
    let mut out = DVector::zeros(n);
    for i in 0..6 {
        out[i] = rhs_g[i];
    }
    let mut off = 0;
    let mut v = [0.0f64; 64];
    for b in blocks {
        // δ_b = −L⁻ᵀ (z + W δ_g)
        let k = b.len();
        let (l, rest) = scratch[off..off + k * (k + 7)].split_at(k * k);
        let (w, z) = rest.split_at(6 * k);
        off += k * (k + 7);
        let v = &mut v[..k];
        for i in 0..k {
            v[i] = z[i] + (0..6).map(|c| w[i * 6 + c] * rhs_g[c]).sum::<f64>();
        }
        for i in (0..k).rev() {
            let mut x = v[i];
            for p in i + 1..k {
                x -= l[p * k + i] * v[p];
            }
            v[i] = x / l[i * k + i];
        }
        for (i, &col) in b.iter().enumerate() {
            out[col] = -v[i];
        }
    }
    Some(out)
}

/// In-place Cholesky of a symmetric positive definite k×k row-major matrix (lower triangle
/// holds L afterwards). False if not positive definite.
fn chol_in_place(a: &mut [f64], k: usize) -> bool {
    for j in 0..k {
        let mut d = a[j * k + j];
        for p in 0..j {
            d -= a[j * k + p] * a[j * k + p];
        }
        if d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j * k + j] = d;
        for i in j + 1..k {
            let mut v = a[i * k + j];
            for p in 0..j {
                v -= a[i * k + p] * a[j * k + p];
            }
            a[i * k + j] = v / d;
        }
    }
    true
}

/// Solve `L Lᵀ x = b` in place with the factor of [`chol_in_place`].
fn chol_solve(l: &[f64], k: usize, b: &mut [f64]) {
    for i in 0..k {
        let mut v = b[i];
        for p in 0..i {
            v -= l[i * k + p] * b[p];
        }
        b[i] = v / l[i * k + i];
    }
    for i in (0..k).rev() {
        let mut v = b[i];
        for p in i + 1..k {
            v -= l[p * k + i] * b[p];
        }
        b[i] = v / l[i * k + i];
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_solver_matches_dense() {
        // Arrow matrix: 6 global + two 3-blocks.
        let n = 12;
        let mut h = DMatrix::zeros(n, n);
        let mut rng = crate::rng::Lcg::new(3);
        let mut r = || rng.centered();
        let m = DMatrix::from_fn(n, n, |_, _| r());
        let full = &m * m.transpose() + DMatrix::identity(n, n);
        for i in 0..n {
            for j in 0..n {
                let bi = if i < 6 {
                    0
                } else if i < 9 {
                    1
                } else {
                    2
                };
                let bj = if j < 6 {
                    0
                } else if j < 9 {
                    1
                } else {
                    2
                };
                if bi == 0 || bj == 0 || bi == bj {
                    h[(i, j)] = full[(i, j)];
                }
            }
        }
        let g = DVector::from_fn(n, |_, _| r());
        let blocks = articulation_blocks(&h);
        assert_eq!(blocks.len(), 2);
        let a = solve_damped(&h, &g, 0.1, &blocks).unwrap();
        let b = solve_damped(&h, &g, 0.1, &[]).unwrap();
        assert!((a - b).norm() < 1e-10);
    }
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
        let mut rng = crate::rng::Lcg::new(12345);
        let mut noise = || rng.gauss(0.002);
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
    fn fast_finger_closure_is_not_a_glitch() {
        // All fingers curl from open to a fist (1.3 rad per joint) in 0.3 s (9 frames at 30 Hz,
        // smoothstep profile) while the hand moves at 0.6 m/s.
        let h = open_hand(Side::Right);
        let frames: Vec<IkTargets> = (0..30)
            .map(|i| {
                let u = ((i as f64 - 12.0) / 9.0).clamp(0.0, 1.0);
                let c = u * u * (3.0 - 2.0 * u);
                let art: Vec<f64> = (0..45).map(|k| if k % 3 == 1 { 1.3 * c } else { 0.0 }).collect();
                let pose = HandPose {
                    global: Vector3::new(0.0, 0.3, 0.0),
                    translation: Vector3::new(0.02 * i as f64, 0.0, 1.0),
                    articulation: art,
                };
                IkTargets::full(&h.keypoints(&pose))
            })
            .collect();
        let kept = reject_glitches(&frames, 5, 0.02);
        let dropped: usize = kept.iter().map(|c| c.iter().filter(|&&v| v == 0.0).count()).sum();
        assert_eq!(dropped, 0, "a fast but smooth closure must not be rejected");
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
