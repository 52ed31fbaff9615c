//! The cost terms of one IK frame (keypoint data under the robust loss, temporal term, pose
//! prior, joint-limit hinges): their cost and their Gauss–Newton normal equations.

use super::{IkConfig, IkTargets, JacobianMode, numeric_jacobian, numeric_jacobian_full_forward};
use crate::hand::{HandModel, HandPose};
use hoiprior_schemas::NUM_KEYPOINTS;
use nalgebra::{DMatrix, DVector, Vector3};

pub(super) fn is_diagonal(a: &DMatrix<f64>) -> bool {
    a.is_square() && (0..a.nrows()).all(|r| (0..a.ncols()).all(|c| r == c || a[(r, c)] == 0.0))
}

/// The cost terms of one frame, evaluated at a parameter vector.
pub(super) struct Terms<'a> {
    /// Reused keypoint-Jacobian buffer.
    pub(super) jac: std::cell::RefCell<DMatrix<f64>>,
    /// Diagonal of the prior's `A` when it is diagonal (checked once per fit).
    pub(super) prior_diag: Option<Vec<f64>>,
    pub(super) model: &'a dyn HandModel,
    pub(super) t: &'a IkTargets,
    pub(super) previous: Option<&'a [Vector3<f64>; NUM_KEYPOINTS]>,
    pub(super) cfg: &'a IkConfig,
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
    pub(super) fn cost(&self, x: &DVector<f64>) -> (f64, [Vector3<f64>; NUM_KEYPOINTS]) {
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
    pub(super) fn normal_equations(&self, x: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>, [Vector3<f64>; NUM_KEYPOINTS]) {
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
