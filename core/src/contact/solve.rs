//! The alignment solver for one grasp: Levenberg–Marquardt over the object's translation offset
//! and a correction of the hand pose, on analytic Jacobians.
//!
//! Unknowns `z = [t (3), global (3), wrist translation (3), articulation (n)]`: the object is
//! moved by `t`, the hand pose starts at the IK fit. Residuals (each weighted, see
//! [`crate::Config`]):
//! * contact: for each attracted fingerpad, the signed distance of its deepest vertex to the
//!   moved object (`sd(v − t)`), pulled into the squeeze band `[−squeeze_max_m, −squeeze_min_m]`
//!   from either side (no residual inside it; `[0, contact_band_m]` with the squeeze off);
//! * penetration: `min(sd(v − t), 0)` for every hand vertex, `min(sd + squeeze_max_m, 0)` for
//!   the attracted pads' vertices (they may press in that far);
//! * opposition (precision grasps): the thumb's contact normal plus the opposing fingers' mean
//!   normal, beyond a tolerance; its Jacobian carries the normals' change along the surface
//!   (central differences of the distance gradient), hand columns only;
//! * closeness to the IK fit: the 21 keypoints against the fit's keypoints;
//! * the model's pose prior and joint-limit hinges;
//! * a weak prior on the offset itself.
//!
//! The gradient of the signed distance is the unit vector from the closest surface point
//! (outward), so a residual row is `gᵀ [−I | ∂v/∂pose]`. Normal equations are accumulated
//! row by row (the problem is ~50 unknowns); the damping is Marquardt's (diagonal scaled).

use super::Config;
use crate::hand::{HandModel, HandPose};
use crate::metrics::{BOUND_MARGIN_M, RecentBounds, Solid, nearest, query_band_bound};
use hoiprior_schemas::NUM_KEYPOINTS;
use nalgebra::{DMatrix, DVector, Vector3};
use std::cell::RefCell;
use std::collections::BTreeMap;

/// Step (m) of the central differences of the object's normal in the opposition term.
pub const OPPOSITION_STEP_M: f64 = 0.004;

/// The problem for one grasp.
pub struct Problem<'a> {
    pub cfg: &'a Config,
    pub model: &'a dyn HandModel,
    pub ik_pose: HandPose,
    pub ik_keypoints: [Vector3<f64>; NUM_KEYPOINTS],
    pub object: &'a Solid,
    /// Fingerpads pulled to the surface: name, vertex ids, weight (1 normally; robust weights
    /// in the pre-alignment).
    pub attracted: Vec<(String, Vec<u32>, f64)>,
    /// Optimise only the offset (the pre-alignment).
    pub translation_only: bool,
    /// Keep the offset as started (a second hand on an object whose offset the first fixed).
    pub fix_offset: bool,
    /// Hand vertices considered for penetration (those that can reach the object).
    pub candidates: Vec<u32>,
    /// The vertices of the IK pose (the hand does not move in the pre-alignment).
    pub ik_vertices: Vec<Vector3<f64>>,
    /// The model's fingerpads, thinned like the candidates.
    pub pads: BTreeMap<String, Vec<u32>>,
    /// Per candidate, where it was last queried (object offset applied) and a lower bound on
    /// its signed distance there: the signed distance is 1-Lipschitz, so a candidate that has
    /// moved less than that bound since is still outside and is not queried again. Solver
    /// steps are millimetres, so most of the hand is decided this way after the first
    /// evaluation. Exact: the penetrating vertices are the ones a query of each would find.
    known: RefCell<Vec<(Vector3<f64>, f64)>>,
}

impl std::fmt::Debug for Problem<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Problem").field("attracted", &self.attracted.len()).field("candidates", &self.candidates.len()).finish()
    }
}

/// Result of one solve.
#[derive(Debug, Clone)]
pub struct Solved {
    pub z: DVector<f64>,
    pub cost: f64,
    pub iterations: usize,
    pub converged: bool,
}

pub fn pose_of(z: &DVector<f64>) -> HandPose {
    HandPose::from_slice(&z.as_slice()[3..])
}

pub fn offset_of(z: &DVector<f64>) -> Vector3<f64> {
    Vector3::new(z[0], z[1], z[2])
}

/// What an evaluation of the cost forms besides the cost itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Want {
    Cost,
    /// The gradient `g = Jᵀr` (first-order baselines).
    Gradient,
    /// The gradient and `H = JᵀJ` (Levenberg–Marquardt).
    Normal,
}

/// Accumulates the cost `½ rᵀr` row by row, and as [`Want`]s the gradient and `H`.
struct Normal {
    h: DMatrix<f64>,
    g: DVector<f64>,
    cost: f64,
    want: Want,
}

impl Normal {
    fn new(n: usize, want: Want) -> Self {
        Normal {
            h: if want == Want::Normal { DMatrix::zeros(n, n) } else { DMatrix::zeros(0, 0) },
            g: if want == Want::Cost { DVector::zeros(0) } else { DVector::zeros(n) },
            cost: 0.0,
            want,
        }
    }
    /// One residual `r` with sparse row `(col, value)`.
    fn row(&mut self, r: f64, cols: &[(usize, f64)]) {
        self.cost += 0.5 * r * r;
        if self.want == Want::Cost {
            return;
        }
        for &(i, a) in cols {
            self.g[i] += a * r;
        }
        if self.want == Want::Normal {
            for &(i, a) in cols {
                for &(j, b) in cols {
                    self.h[(i, j)] += a * b;
                }
            }
        }
    }
}

/// Every `stride`-th vertex within `band` of `object` moved by `t` (inside at any depth
/// counts): the vertices `query_band` finds. Exact, with fewer queries: the signed distance is
/// 1-Lipschitz, so a vertex `r` from the last one queried, whose signed distance was `d`, lies
/// within `d + r` and beyond `d − r`; a vertex those bounds decide is not queried. Neighbouring
/// indices are mostly neighbouring vertices, so most of a finger far from the object or on it
/// is decided by its first queried vertex ([`RecentBounds`]).
pub fn near_vertices(object: &Solid, verts: &[Vector3<f64>], stride: usize, t: Vector3<f64>, band: f64) -> Vec<u32> {
    let mut recent = RecentBounds::default();
    let mut out = Vec::new();
    for i in (0..verts.len()).step_by(stride.max(1)) {
        let p = verts[i] - t;
        let (lo, hi) = recent.bounds(&p);
        if hi <= band - BOUND_MARGIN_M {
            out.push(i as u32);
            continue;
        }
        if lo > band + BOUND_MARGIN_M {
            continue;
        }
        match query_band_bound(object, &p, band) {
            Ok(h) => {
                out.push(i as u32);
                recent.record(p, h.distance, h.distance);
            }
            Err(lo) => recent.record(p, lo, f64::INFINITY),
        }
    }
    out
}

impl<'a> Problem<'a> {
    /// The problem at `ik_pose` against `object` with nothing attracted yet: penetration
    /// candidates are an even subsample (at most `max_solver_vertices`) of the vertices within
    /// `candidate_distance_m` of the object; the fingerpads are thinned alike.
    pub fn new(
        cfg: &'a Config,
        model: &'a dyn HandModel,
        ik_pose: &HandPose,
        object: &'a Solid,
        fixed_offset: Option<Vector3<f64>>,
    ) -> Self {
        let t0 = fixed_offset.unwrap_or_else(Vector3::zeros);
        let verts0 = model.vertices(ik_pose);
        let stride = verts0.len().div_ceil(cfg.max_solver_vertices.max(1)).max(1);
        let candidates = near_vertices(object, &verts0, stride, t0, cfg.candidate_distance_m);
        let pads = model
            .fingerpads()
            .iter()
            .map(|(n, ids)| {
                let s = stride.min(ids.len().div_ceil(8).max(1));
                (n.clone(), ids.iter().copied().step_by(s).collect())
            })
            .collect();
        Problem {
            cfg,
            model,
            ik_pose: ik_pose.clone(),
            ik_keypoints: model.keypoints(ik_pose),
            object,
            attracted: Vec::new(),
            translation_only: true,
            fix_offset: fixed_offset.is_some(),
            known: RefCell::new(vec![(Vector3::zeros(), f64::NEG_INFINITY); candidates.len()]),
            candidates,
            ik_vertices: verts0,
            pads,
        }
    }

    /// Attract the (thinned) fingerpads `names` with weight 1.
    pub fn attract(&mut self, names: &[String]) {
        self.attracted = names.iter().filter_map(|n| self.pads.get(n).map(|ids| (n.clone(), ids.clone(), 1.0))).collect();
    }

    pub fn num_unknowns(&self) -> usize {
        3 + 6 + self.model.num_articulation()
    }

    /// The start vector: offset `t`, the IK pose.
    pub fn start(&self, t: Vector3<f64>) -> DVector<f64> {
        let mut z = DVector::zeros(self.num_unknowns());
        z.fixed_rows_mut::<3>(0).copy_from(&t);
        z.rows_mut(3, self.num_unknowns() - 3).copy_from(&self.ik_pose.to_vec());
        z
    }

    /// Whether column `c` is optimised (the wrist may be frozen).
    fn free(&self, c: usize) -> bool {
        if c < 3 {
            !self.fix_offset
        } else if self.translation_only {
            false
        } else {
            self.cfg.correct_wrist || !(3..9).contains(&c)
        }
    }

    /// A row `w · gᵀ [−I | J_v]` of a vertex residual.
    fn vertex_row(&self, w: f64, grad: &Vector3<f64>, jv: &DMatrix<f64>, row: usize, cols: &mut Vec<(usize, f64)>) {
        cols.clear();
        if self.free(0) {
            for a in 0..3 {
                cols.push((a, -w * grad[a]));
            }
        }
        // `jv` is empty while the hand is fixed (pre-alignment): offset columns only.
        if jv.nrows() < row + 3 {
            return;
        }
        for c in 0..jv.ncols() {
            let v = grad.x * jv[(row, c)] + grad.y * jv[(row + 1, c)] + grad.z * jv[(row + 2, c)];
            if v != 0.0 && self.free(3 + c) {
                cols.push((3 + c, w * v));
            }
        }
    }

    /// The cost at `z`, with what `want` asks for: the residual rows in a fixed order (contact,
    /// penetration, offset prior; with the hand free also keypoints, pose prior, limits).
    fn evaluate(&self, z: &DVector<f64>, want: Want) -> Normal {
        let n = self.num_unknowns();
        let mut ne = Normal::new(n, want);
        // Residual rows carry their Jacobian columns unless only the cost is wanted.
        let with_jac = want != Want::Cost;
        let t = offset_of(z);
        let pose = pose_of(z);
        let mut cols = Vec::with_capacity(n + 3);
        // The hand only moves when its pose is free; its Jacobians are only needed then.
        let moving = !self.translation_only;
        let hand_jac = with_jac && moving;
        let pad_ids: Vec<u32> = self.attracted.iter().flat_map(|(_, ids, _)| ids.iter().copied()).collect();
        let (pv, cv): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = if moving {
            (self.model.vertices_of(&pose, &pad_ids), self.model.vertices_of(&pose, &self.candidates))
        } else {
            (
                pad_ids.iter().map(|&i| self.ik_vertices[i as usize]).collect(),
                self.candidates.iter().map(|&i| self.ik_vertices[i as usize]).collect(),
            )
        };
        let pj = if hand_jac { self.model.vertices_jacobian(&pose, &pad_ids).1 } else { DMatrix::zeros(0, 0) };
        let hits = self.contact_rows(&mut ne, &mut cols, &pv, &pj, &t, with_jac);
        if moving {
            self.opposition_rows(&mut ne, &mut cols, &hits, &pj, with_jac);
        }
        self.penetration_rows(&mut ne, &mut cols, &cv, &pose, &t, with_jac, hand_jac);
        // Weak prior on the offset.
        let cfg = self.cfg;
        for axis in 0..3 {
            cols.clear();
            if with_jac && self.free(axis) {
                cols.push((axis, cfg.offset_weight));
            }
            ne.row(cfg.offset_weight * t[axis], &cols);
        }
        if !moving {
            // Keypoints, prior and limits are constant while the hand is fixed.
            return ne;
        }
        self.keypoint_rows(&mut ne, &mut cols, &pose, with_jac);
        self.prior_and_limit_rows(&mut ne, &mut cols, &pose, with_jac);
        ne
    }

    /// The band an attracted fingerpad's deepest vertex is pulled into (signed distance, m):
    /// the squeeze band inside, or `[0, contact_band_m]` outside with the squeeze off.
    pub fn contact_band(&self) -> (f64, f64) {
        let cfg = self.cfg;
        if cfg.squeeze_max_m > 0.0 { (-cfg.squeeze_max_m, -cfg.squeeze_min_m) } else { (0.0, cfg.contact_band_m) }
    }

    /// Contact: the deepest vertex of each attracted fingerpad (`pv`: their vertices, `pj`
    /// their Jacobian when the hand moves). Returns per attracted pad its name, the index of
    /// that vertex in `pv` and its hit.
    fn contact_rows<'s>(
        &'s self,
        ne: &mut Normal,
        cols: &mut Vec<(usize, f64)>,
        pv: &[Vector3<f64>],
        pj: &DMatrix<f64>,
        t: &Vector3<f64>,
        with_jac: bool,
    ) -> Vec<(&'s str, usize, crate::metrics::SdfHit)> {
        let cfg = self.cfg;
        let (lo, hi) = self.contact_band();
        let mut out = Vec::with_capacity(self.attracted.len());
        let mut k = 0;
        for (name, ids, weight) in &self.attracted {
            let moved: Vec<Vector3<f64>> = pv[k..k + ids.len()].iter().map(|p| p - t).collect();
            let hit = nearest(self.object, &moved).map(|(i, h)| (k + i, h));
            // Touching is a band: no pull inside it (with a zero-width band at 0, a pad exactly
            // on the surface keeps its row: its Jacobian still shapes the step).
            let pull = |d: f64| if d < lo { d - lo } else { (d - hi).max(0.0) };
            if let Some((i, h)) = &hit {
                if hi - lo == 0.0 && lo == 0.0 || pull(h.distance) != 0.0 {
                    let w = cfg.contact_weight * weight;
                    let r = w * pull(h.distance);
                    if with_jac {
                        self.vertex_row(w, &h.gradient, pj, 3 * i, cols);
                    } else {
                        cols.clear();
                    }
                    ne.row(r, cols);
                }
                out.push((name.as_str(), *i, *h));
            }
            k += ids.len();
        }
        out
    }

    /// The object's outward normal near `q` and its change along `q` (central differences of
    /// the distance gradient over `OPPOSITION_STEP_M`: a tessellated surface's normal is
    /// piecewise constant, the step spans a few triangles).
    fn normal_change(&self, q: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
        let h = OPPOSITION_STEP_M;
        let mut d = nalgebra::Matrix3::zeros();
        for k in 0..3 {
            let mut e = Vector3::zeros();
            e[k] = h;
            let a = self.object.query(&(q + e)).gradient;
            let b = self.object.query(&(q - e)).gradient;
            d.set_column(k, &((a - b) / (2.0 * h)));
        }
        d
    }

    /// Opposition of a precision grasp: `s = n_thumb + mean n_finger` over the attracted
    /// fingers (not the palm: a power grasp wraps, its thumb need not oppose the fingertips),
    /// with the residual `w (1 − s₀/|s|) s` where `|s| > s₀ = 2 sin(tolerance / 2)`.
    fn opposition_rows(
        &self,
        ne: &mut Normal,
        cols: &mut Vec<(usize, f64)>,
        hits: &[(&str, usize, crate::metrics::SdfHit)],
        pj: &DMatrix<f64>,
        with_jac: bool,
    ) {
        let cfg = self.cfg;
        if cfg.opposition_weight == 0.0 || hits.iter().any(|h| h.0 == "palm") {
            return;
        }
        let Some(thumb) = hits.iter().find(|h| h.0 == "thumb") else { return };
        let fingers: Vec<_> = hits.iter().filter(|h| h.0 != "thumb").collect();
        if fingers.is_empty() {
            return;
        }
        let s0 = 2.0 * (0.5 * cfg.opposition_tolerance_rad).sin();
        let mut s = thumb.2.gradient;
        let m = fingers.len() as f64;
        for f in &fingers {
            s += f.2.gradient / m;
        }
        let norm = s.norm();
        if norm <= s0 {
            return;
        }
        let scale = cfg.opposition_weight * (1.0 - s0 / norm);
        // Per contact: its weight in `s`, its vertex and the normal's change along it.
        let mut parts = Vec::with_capacity(1 + fingers.len());
        if with_jac && pj.nrows() > 0 {
            for (w, h) in std::iter::once((1.0, thumb)).chain(fingers.iter().map(|f| (1.0 / m, *f))) {
                let q = h.2.closest + h.2.gradient * h.2.distance;
                let d = self.normal_change(&q);
                parts.push((w, h.1, d));
            }
        }
        for axis in 0..3 {
            cols.clear();
            for (w, i, d) in &parts {
                for c in 0..pj.ncols() {
                    if !self.free(3 + c) {
                        continue;
                    }
                    let v: f64 = (0..3).map(|k| d[(axis, k)] * pj[(3 * i + k, c)]).sum();
                    if v != 0.0 {
                        cols.push((3 + c, scale * w * v));
                    }
                }
            }
            ne.row(scale * s[axis], cols);
        }
    }

    /// Penetration of every candidate vertex (`cv`), skipping those whose kept bound proves
    /// them outside.
    #[allow(clippy::too_many_arguments)]
    fn penetration_rows(
        &self,
        ne: &mut Normal,
        cols: &mut Vec<(usize, f64)>,
        cv: &[Vector3<f64>],
        pose: &HandPose,
        t: &Vector3<f64>,
        with_jac: bool,
        hand_jac: bool,
    ) {
        let cfg = self.cfg;
        let mut pen: Vec<(usize, crate::metrics::SdfHit)> = Vec::new();
        let mut known = self.known.borrow_mut();
        for (i, p) in cv.iter().enumerate() {
            let q = p - t;
            let (at, lo) = known[i];
            if lo - (q - at).norm() > BOUND_MARGIN_M {
                continue;
            }
            match query_band_bound(self.object, &q, 0.0) {
                Ok(h) => {
                    known[i] = (q, h.distance);
                    if h.distance < 0.0 {
                        pen.push((i, h));
                    }
                }
                Err(lo) => known[i] = (q, lo),
            }
        }
        drop(known);
        // The attracted pads' vertices may press in down to the squeeze band's floor.
        let squeezed: Vec<u32> = if cfg.squeeze_max_m > 0.0 && !pen.is_empty() {
            let pads = self.model.fingerpads();
            let mut v: Vec<u32> = self.attracted.iter().filter_map(|(n, _, _)| pads.get(n)).flatten().copied().collect();
            v.sort_unstable();
            v
        } else {
            Vec::new()
        };
        pen.retain_mut(|(i, h)| {
            let floor = if squeezed.binary_search(&self.candidates[*i]).is_ok() { -cfg.squeeze_max_m } else { 0.0 };
            h.distance -= floor;
            h.distance < 0.0
        });
        if !pen.is_empty() {
            let ids: Vec<u32> = pen.iter().map(|(i, _)| self.candidates[*i]).collect();
            let jv = if hand_jac { self.model.vertices_jacobian(pose, &ids).1 } else { DMatrix::zeros(0, 0) };
            for (row, (_, h)) in pen.iter().enumerate() {
                let r = cfg.penetration_weight * h.distance;
                if with_jac {
                    self.vertex_row(cfg.penetration_weight, &h.gradient, &jv, 3 * row, cols);
                } else {
                    cols.clear();
                }
                ne.row(r, cols);
            }
        }
    }

    /// Closeness to the IK fit: the 21 keypoints.
    fn keypoint_rows(&self, ne: &mut Normal, cols: &mut Vec<(usize, f64)>, pose: &HandPose, with_jac: bool) {
        let cfg = self.cfg;
        let (kp, kj) = if with_jac { self.model.keypoints_jacobian(pose) } else { (self.model.keypoints(pose), DMatrix::zeros(0, 0)) };
        for (j, (a, b)) in kp.iter().zip(&self.ik_keypoints).enumerate() {
            for axis in 0..3 {
                cols.clear();
                if with_jac {
                    for c in 0..kj.ncols() {
                        let v = kj[(3 * j + axis, c)];
                        if v != 0.0 && self.free(3 + c) {
                            cols.push((3 + c, cfg.keypoint_weight * v));
                        }
                    }
                }
                ne.row(cfg.keypoint_weight * (a[axis] - b[axis]), cols);
            }
        }
    }

    /// The pose prior `A · art − b`, then the joint limits on the full articulation.
    fn prior_and_limit_rows(&self, ne: &mut Normal, cols: &mut Vec<(usize, f64)>, pose: &HandPose, with_jac: bool) {
        let cfg = self.cfg;
        let na = self.model.num_articulation();
        let (a, b, _) = self.model.prior_system();
        let art = DVector::from_column_slice(&pose.articulation);
        let pr = a * &art - b;
        for i in 0..pr.len() {
            cols.clear();
            if with_jac {
                for c in 0..na {
                    let v = a[(i, c)];
                    if v != 0.0 && self.free(9 + c) {
                        cols.push((9 + c, cfg.prior_weight * v));
                    }
                }
            }
            ne.row(cfg.prior_weight * pr[i], cols);
        }
        let (limits, basis) = self.model.limits();
        let full: Vec<f64> = match basis {
            Some(bm) => (&bm.mean + &bm.basis * &art).iter().copied().collect(),
            None => pose.articulation.clone(),
        };
        for (i, (v, [lo, hi])) in full.iter().zip(limits).enumerate() {
            let e = if v > hi {
                v - hi
            } else if v < lo {
                v - lo
            } else {
                continue;
            };
            cols.clear();
            if with_jac && self.free(9) {
                match basis {
                    Some(bm) => {
                        for c in 0..na {
                            cols.push((9 + c, cfg.limit_weight * bm.basis[(i, c)]));
                        }
                    }
                    None => cols.push((9 + i, cfg.limit_weight)),
                }
            }
            ne.row(cfg.limit_weight * e, cols);
        }
    }

    /// The cost at `z`.
    pub fn cost(&self, z: &DVector<f64>) -> f64 {
        self.evaluate(z, Want::Cost).cost
    }

    /// Gradient `Jᵀ r` and cost at `z` (for first-order baselines: `JᵀJ` is not formed).
    pub fn gradient(&self, z: &DVector<f64>) -> (DVector<f64>, f64) {
        let ne = self.evaluate(z, Want::Gradient);
        (ne.g, ne.cost)
    }

    /// Levenberg–Marquardt from `z`.
    pub fn solve(&self, mut z: DVector<f64>) -> Solved {
        let n = self.num_unknowns();
        let mut lambda = 1e-3;
        let mut iterations = 0;
        let mut converged = false;
        let mut ne = self.evaluate(&z, Want::Normal);
        while iterations < self.cfg.max_iterations {
            iterations += 1;
            let mut improved = false;
            for _ in 0..8 {
                let mut a = ne.h.clone();
                for i in 0..n {
                    a[(i, i)] += lambda * ne.h[(i, i)].max(1e-9) + 1e-12;
                }
                let Some(dz) = a.cholesky().map(|c| c.solve(&(-&ne.g))) else {
                    lambda *= 10.0;
                    continue;
                };
                // The trial is evaluated with its normal equations: most steps are accepted,
                // and an accepted one needs them (one evaluation per step instead of two).
                let trial = &z + &dz;
                let next = self.evaluate(&trial, Want::Normal);
                let c = next.cost;
                if c < ne.cost {
                    let rel = (ne.cost - c) / ne.cost.max(1e-300);
                    z = trial;
                    lambda = (lambda * 0.3).max(1e-7);
                    ne = next;
                    improved = true;
                    if rel < self.cfg.tolerance || dz.norm() < 1e-7 {
                        converged = true;
                    }
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                converged = true;
                break;
            }
            if converged {
                break;
            }
        }
        Solved { cost: ne.cost, z, iterations, converged }
    }
}
