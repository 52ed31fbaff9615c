//! A generic articulated skeleton with linear blend skinning and analytic Jacobians.
//!
//! Every hand model (open default, MANO, UmeTrack) is built on this one engine, so forward
//! kinematics and the Jacobians are written once.
//!
//! Model: joints in topological order (parent index < child index), joint 0 the root (fixed).
//! Each joint rotates about its rest pivot `c_j` (model frame); its accumulated transform is
//! `M_j(x) = A_j (x − c_j) + P_j` with `A_j = A_parent R_j` and `P_j = M_parent(c_j)`. A joint is
//! `Fixed`, a `Ball` (3 parameters: axis-angle in the model frame, as MANO) or a `Hinge` about a
//! fixed axis (1 parameter, as UmeTrack). The world pose adds a global rotation about the root
//! pivot and the root's world position: `p = R_g (M(x) − c_0) + t`.
//!
//! Jacobians (checked against finite differences in tests): for a skinned point
//! `y = Σ w_j M_j(x)`, `∂p/∂t = I`, `∂p/∂r_g = −[R_g (y − c_0)]× J_l(r_g)`, and for joint `k`
//! with `u_k = Σ_{j ∈ subtree(k)} w_j (M_j(x) − P_k)`: ball `−R_g [u_k]× A_parent(k) J_l(r_k)`,
//! hinge `R_g ((A_parent(k) a_k) × u_k)`, where `J_l` is the left Jacobian of SO(3).

use nalgebra::{DMatrix, Matrix3, Rotation3, Unit, Vector3};

/// Degrees of freedom of a joint.
#[derive(Debug, Clone, PartialEq)]
pub enum Dof {
    /// No parameters (the root; end effectors).
    Fixed,
    /// 3 parameters: rotation vector (axis-angle) in the model frame.
    Ball,
    /// 1 parameter: angle (radians) about a fixed axis in the model frame.
    Hinge(Unit<Vector3<f64>>),
}

impl Dof {
    /// Number of parameters.
    pub fn len(&self) -> usize {
        match self {
            Dof::Fixed => 0,
            Dof::Ball => 3,
            Dof::Hinge(_) => 1,
        }
    }
    /// Whether the joint has no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    pub parent: Option<usize>,
    /// Rest pivot in the model frame (metres).
    pub pivot: Vector3<f64>,
    pub dof: Dof,
}

/// A point carried by the skeleton: rest position and skinning weights over joints.
#[derive(Debug, Clone, PartialEq)]
pub struct SkinnedPoint {
    pub rest: Vector3<f64>,
    pub weights: Vec<(usize, f64)>,
}

impl SkinnedPoint {
    /// A point rigidly attached to one joint.
    pub fn rigid(rest: Vector3<f64>, joint: usize) -> Self {
        SkinnedPoint { rest, weights: vec![(joint, 1.0)] }
    }
}

/// A kinematic tree.
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    pub joints: Vec<Joint>,
    offsets: Vec<usize>,
    num_params: usize,
    /// `ancestors[j]`: `j` and its ancestors that have parameters, nearest first.
    ancestors: Vec<Vec<usize>>,
}

/// The skew matrix `[v]×`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Left Jacobian of SO(3) at rotation vector `r`: `d(exp(r) y)/dr = −[exp(r) y]× J_l(r)`.
pub fn left_jacobian(r: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = r.norm_squared();
    let k = skew(r);
    if t2 < 1e-12 {
        return Matrix3::identity() + 0.5 * k + k * k / 6.0;
    }
    let t = t2.sqrt();
    Matrix3::identity() + ((1.0 - t.cos()) / t2) * k + ((t - t.sin()) / (t2 * t)) * k * k
}

/// Rotation from a rotation vector.
pub fn exp_so3(r: &Vector3<f64>) -> Rotation3<f64> {
    Rotation3::new(*r)
}

/// The skeleton posed by one parameter vector (model frame, before the global transform).
#[derive(Debug, Clone)]
pub struct Posed {
    /// Accumulated rotation `A_j`.
    pub rot: Vec<Rotation3<f64>>,
    /// Posed pivot `P_j`.
    pub pivot: Vec<Vector3<f64>>,
    /// Local rotation `R_j`.
    pub local: Vec<Rotation3<f64>>,
    /// `J_l(r_j)` for ball joints (identity otherwise).
    pub jl: Vec<Matrix3<f64>>,
    /// Global rotation, its left Jacobian, the world root position and the root pivot.
    pub r_global: Rotation3<f64>,
    pub jl_global: Matrix3<f64>,
    pub t: Vector3<f64>,
    pub c0: Vector3<f64>,
}

impl Posed {
    /// `M_j(x)` in the model frame.
    #[inline]
    pub fn model_point(&self, skel: &Skeleton, j: usize, x: &Vector3<f64>) -> Vector3<f64> {
        self.rot[j] * (x - skel.joints[j].pivot) + self.pivot[j]
    }
    /// Model frame → world.
    #[inline]
    pub fn to_world(&self, y: &Vector3<f64>) -> Vector3<f64> {
        self.r_global * (y - self.c0) + self.t
    }
}

impl Skeleton {
    /// Build and check a skeleton (parents before children, joint 0 the only root).
    pub fn new(joints: Vec<Joint>) -> Result<Self, String> {
        if joints.is_empty() || joints[0].parent.is_some() {
            return Err("joint 0 must be the root".into());
        }
        let mut offsets = Vec::with_capacity(joints.len());
        let mut n = 0;
        let mut ancestors = Vec::with_capacity(joints.len());
        for (i, j) in joints.iter().enumerate() {
            if i > 0 {
                match j.parent {
                    Some(p) if p < i => {}
                    _ => return Err(format!("joint {i} ({}) must have a parent listed before it", j.name)),
                }
            }
            offsets.push(n);
            n += j.dof.len();
            let mut chain = Vec::new();
            let mut k = Some(i);
            while let Some(c) = k {
                if !joints[c].dof.is_empty() {
                    chain.push(c);
                }
                k = joints[c].parent;
            }
            ancestors.push(chain);
        }
        Ok(Skeleton { joints, offsets, num_params: n, ancestors })
    }

    /// Number of articulation parameters.
    pub fn num_params(&self) -> usize {
        self.num_params
    }

    /// Articulation parameter indices that move a point skinned to `joints` (its joints and
    /// their ancestors), sorted.
    pub fn params_moving(&self, joints: impl IntoIterator<Item = usize>) -> Vec<usize> {
        let mut out: Vec<usize> = Vec::new();
        for j in joints {
            for &k in &self.ancestors[j] {
                let o = self.offsets[k];
                out.extend(o..o + self.joints[k].dof.len());
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Offset of joint `j`'s parameters in the articulation vector.
    pub fn param_offset(&self, j: usize) -> usize {
        self.offsets[j]
    }

    /// Pose the skeleton: `global` rotation vector, root world position `t`, articulation.
    /// Ready for [`Skeleton::point_jacobian`].
    pub fn pose(&self, global: &Vector3<f64>, t: &Vector3<f64>, art: &[f64]) -> Posed {
        self.pose_with(global, t, art, true)
    }

    /// Pose for positions only: skips the left Jacobians (`Posed::jl` stays identity), which
    /// cost as much as the rotations themselves. Not for [`Skeleton::point_jacobian`].
    pub fn pose_fk(&self, global: &Vector3<f64>, t: &Vector3<f64>, art: &[f64]) -> Posed {
        self.pose_with(global, t, art, false)
    }

    fn pose_with(&self, global: &Vector3<f64>, t: &Vector3<f64>, art: &[f64], jacobians: bool) -> Posed {
        assert_eq!(art.len(), self.num_params, "articulation length");
        let n = self.joints.len();
        let mut rot = Vec::with_capacity(n);
        let mut pivot = Vec::with_capacity(n);
        let mut local = Vec::with_capacity(n);
        let mut jl = Vec::with_capacity(n);
        for (i, j) in self.joints.iter().enumerate() {
            let o = self.offsets[i];
            let (r, l) = match &j.dof {
                Dof::Fixed => (Rotation3::identity(), Matrix3::identity()),
                Dof::Ball => {
                    let v = Vector3::new(art[o], art[o + 1], art[o + 2]);
                    (exp_so3(&v), if jacobians { left_jacobian(&v) } else { Matrix3::identity() })
                }
                Dof::Hinge(a) => (Rotation3::from_axis_angle(a, art[o]), Matrix3::identity()),
            };
            match j.parent {
                None => {
                    rot.push(r);
                    pivot.push(j.pivot);
                }
                Some(p) => {
                    let a: Rotation3<f64> = rot[p] * r;
                    let pp = rot[p] * (j.pivot - self.joints[p].pivot) + pivot[p];
                    rot.push(a);
                    pivot.push(pp);
                }
            }
            local.push(r);
            jl.push(l);
        }
        let jl_global = if jacobians { left_jacobian(global) } else { Matrix3::identity() };
        Posed { rot, pivot, local, jl, r_global: exp_so3(global), jl_global, t: *t, c0: self.joints[0].pivot }
    }

    /// World position of a skinned point.
    pub fn point(&self, posed: &Posed, p: &SkinnedPoint) -> Vector3<f64> {
        let mut y = Vector3::zeros();
        for &(j, w) in &p.weights {
            y += w * posed.model_point(self, j, &p.rest);
        }
        posed.to_world(&y)
    }

    /// World position of `p` and its Jacobian written into `jac` rows `row..row+3`, columns
    /// `[r_g (3), t (3), articulation]` starting at `col0`.
    pub fn point_jacobian(&self, posed: &Posed, p: &SkinnedPoint, jac: &mut DMatrix<f64>, row: usize, col0: usize) -> Vector3<f64> {
        let mut y = Vector3::zeros();
        // u_k accumulators for the (few) parameterized ancestors touched by this point.
        let mut us: [(usize, Vector3<f64>); 16] = [(usize::MAX, Vector3::zeros()); 16];
        let mut nu = 0;
        for &(j, w) in &p.weights {
            let mj = posed.model_point(self, j, &p.rest);
            y += w * mj;
            for &k in &self.ancestors[j] {
                let d = w * (mj - posed.pivot[k]);
                match us[..nu].iter().position(|(kk, _)| *kk == k) {
                    Some(i) => us[i].1 += d,
                    None => {
                        assert!(nu < us.len(), "more than 16 parameterized ancestors");
                        us[nu] = (k, d);
                        nu += 1;
                    }
                }
            }
        }
        let world = posed.to_world(&y);
        let g = posed.r_global.matrix();
        let dg = -skew(&(g * (y - posed.c0))) * posed.jl_global;
        jac.fixed_view_mut::<3, 3>(row, col0).copy_from(&dg);
        jac.fixed_view_mut::<3, 3>(row, col0 + 3).copy_from(&Matrix3::identity());
        for &(k, u) in &us[..nu] {
            let col = col0 + 6 + self.offsets[k];
            let a_parent = match self.joints[k].parent {
                Some(p) => *posed.rot[p].matrix(),
                None => Matrix3::identity(),
            };
            match &self.joints[k].dof {
                Dof::Ball => {
                    let b = -(g * skew(&u)) * a_parent * posed.jl[k];
                    jac.fixed_view_mut::<3, 3>(row, col).copy_from(&b);
                }
                Dof::Hinge(a) => {
                    let b = g * (a_parent * a.into_inner()).cross(&u);
                    jac.fixed_view_mut::<3, 1>(row, col).copy_from(&b);
                }
                Dof::Fixed => {}
            }
        }
        world
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> Skeleton {
        Skeleton::new(vec![
            Joint { name: "root".into(), parent: None, pivot: Vector3::new(0.01, 0.0, 0.0), dof: Dof::Fixed },
            Joint { name: "a".into(), parent: Some(0), pivot: Vector3::new(0.05, 0.01, 0.0), dof: Dof::Ball },
            Joint { name: "b".into(), parent: Some(1), pivot: Vector3::new(0.09, 0.0, 0.01), dof: Dof::Hinge(Vector3::y_axis()) },
            Joint { name: "c".into(), parent: Some(2), pivot: Vector3::new(0.12, 0.0, 0.0), dof: Dof::Ball },
        ])
        .unwrap()
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let s = chain();
        let pts = [
            SkinnedPoint::rigid(Vector3::new(0.14, 0.01, -0.005), 3),
            SkinnedPoint { rest: Vector3::new(0.1, 0.02, 0.0), weights: vec![(1, 0.3), (2, 0.5), (3, 0.2)] },
        ];
        let x = [0.3, -0.2, 0.5, 0.1, 0.2, 0.3, 0.4, -0.3, 0.2, 0.6, 0.1, -0.4, 0.2];
        let eval = |x: &[f64]| {
            let posed = s.pose(&Vector3::new(x[0], x[1], x[2]), &Vector3::new(x[3], x[4], x[5]), &x[6..]);
            pts.iter().map(|p| s.point(&posed, p)).collect::<Vec<_>>()
        };
        let posed = s.pose(&Vector3::new(x[0], x[1], x[2]), &Vector3::new(x[3], x[4], x[5]), &x[6..]);
        let mut jac = DMatrix::zeros(6, 13);
        for (i, p) in pts.iter().enumerate() {
            let w = s.point_jacobian(&posed, p, &mut jac, 3 * i, 0);
            assert!((w - s.point(&posed, p)).norm() < 1e-12);
        }
        let h = 1e-6;
        for c in 0..13 {
            let mut xp = x;
            let mut xm = x;
            xp[c] += h;
            xm[c] -= h;
            let (fp, fm) = (eval(&xp), eval(&xm));
            for i in 0..2 {
                let num = (fp[i] - fm[i]) / (2.0 * h);
                for r in 0..3 {
                    assert!((num[r] - jac[(3 * i + r, c)]).abs() < 1e-7, "col {c} pt {i} row {r}: {} vs {}", num[r], jac[(3 * i + r, c)]);
                }
            }
        }
    }

    #[test]
    fn rejects_bad_topology() {
        let j = |p: Option<usize>| Joint { name: "x".into(), parent: p, pivot: Vector3::zeros(), dof: Dof::Ball };
        assert!(Skeleton::new(vec![j(Some(0))]).is_err());
        assert!(Skeleton::new(vec![j(None), j(Some(2)), j(Some(0))]).is_err());
    }
}
