//! Hand models behind one interface ([`HandModel`]), all built on the generic [`skeleton`]
//! engine ([`SkinnedHand`]):
//!
//! * [`open`]: our open default hand, generated in code (no third-party licence);
//! * [`mano`]: MANO from a user-supplied, converted `.npz` (see `python -m hoiprior.mano`);
//! * [`umetrack`]: the UmeTrack hand (JSON) used by HOT3D.
//!
//! A pose is a global rotation vector (about the root/wrist pivot), the wrist's world position
//! and the model's articulation vector (axis-angle per ball joint, angle per hinge, or PCA
//! coefficients). Everything is in metres and radians, our world frame. [`ik`] fits a model to
//! 21 tracked keypoints.

pub mod ik;
pub mod mano;
pub mod open;
pub mod skeleton;
pub mod umetrack;

use hoiprior_schemas::{NUM_KEYPOINTS, Side};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use skeleton::{Posed, Skeleton, SkinnedPoint, skew};
use std::collections::BTreeMap;

/// Names of the fingerpad vertex sets every model provides (contact anchors).
pub const FINGERPADS: [&str; 6] = ["thumb", "index", "middle", "ring", "little", "palm"];

/// A hand pose.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HandPose {
    /// Global rotation vector (axis-angle, radians) about the wrist pivot.
    pub global: Vector3<f64>,
    /// World position of the wrist (root joint), metres.
    pub translation: Vector3<f64>,
    /// Articulation in the model's parameter space ([`HandModel::num_articulation`] values).
    pub articulation: Vec<f64>,
}

impl HandPose {
    /// The flat parameter vector `[global (3), translation (3), articulation]`.
    pub fn to_vec(&self) -> DVector<f64> {
        let mut v = DVector::zeros(6 + self.articulation.len());
        v.fixed_rows_mut::<3>(0).copy_from(&self.global);
        v.fixed_rows_mut::<3>(3).copy_from(&self.translation);
        for (i, a) in self.articulation.iter().enumerate() {
            v[6 + i] = *a;
        }
        v
    }
    /// Inverse of [`HandPose::to_vec`].
    pub fn from_slice(x: &[f64]) -> Self {
        HandPose { global: Vector3::new(x[0], x[1], x[2]), translation: Vector3::new(x[3], x[4], x[5]), articulation: x[6..].to_vec() }
    }
    /// `T_world_from_wrist` (for models whose root frame is the wrist frame).
    pub fn world_from_wrist(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.translation), UnitQuaternion::from_scaled_axis(self.global))
    }
}

/// A Gaussian pose prior on the full articulation: residual `L (θ − μ)`.
#[derive(Debug, Clone, PartialEq)]
pub struct PosePrior {
    pub mean: DVector<f64>,
    /// Square root of the precision (`Lᵀ L = Σ⁻¹`).
    pub sqrt_precision: DMatrix<f64>,
}

impl PosePrior {
    /// Independent Gaussians with standard deviations `sigma` around `mean`.
    pub fn diagonal(mean: DVector<f64>, sigma: &[f64]) -> Self {
        let n = mean.len();
        PosePrior { mean, sqrt_precision: DMatrix::from_fn(n, n, |r, c| if r == c { 1.0 / sigma[r].max(1e-6) } else { 0.0 }) }
    }
}

/// A linear articulation space: `θ_full = mean + basis · c` (MANO PCA).
#[derive(Debug, Clone, PartialEq)]
pub struct ArticulationBasis {
    pub mean: DVector<f64>,
    /// `n_full × n_coefficients`.
    pub basis: DMatrix<f64>,
}

/// A keypoint source on a MANO-order skeleton: a joint (MANO index) or a fingertip (digit:
/// 0 thumb, 1 index, 2 middle, 3 ring, 4 little).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ManoTreeSource {
    Joint(usize),
    Tip(usize),
}

/// Our 21 keypoints on the MANO kinematic tree (joints wrist, index 1–3, middle 4–6, little
/// 7–9, ring 10–12, thumb 13–15), by name, never by position.
pub const OURS_FROM_MANO_TREE: [ManoTreeSource; NUM_KEYPOINTS] = {
    use ManoTreeSource::{Joint as J, Tip as T};
    [J(0), J(13), J(14), J(15), T(0), J(1), J(2), J(3), T(1), J(4), J(5), J(6), T(2), J(10), J(11), J(12), T(3), J(7), J(8), J(9), T(4)]
};

/// Build the 21 keypoint definitions of a MANO-tree model from its joints and tips.
pub fn mano_tree_keypoints(joint: impl Fn(usize) -> KeypointDef, tip: impl Fn(usize) -> KeypointDef) -> Vec<KeypointDef> {
    OURS_FROM_MANO_TREE
        .iter()
        .map(|s| match *s {
            ManoTreeSource::Joint(j) => joint(j),
            ManoTreeSource::Tip(d) => tip(d),
        })
        .collect()
}

/// How a keypoint is computed.
#[derive(Debug, Clone, PartialEq)]
pub enum KeypointDef {
    /// A skinned point (joint centres, landmarks).
    Point(SkinnedPoint),
    /// A mesh vertex (MANO fingertips).
    Vertex(u32),
}

/// MANO-style pose-dependent blend shapes: `x' = x + D · vec(R_j − I)` over joints `1..`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseBlend {
    /// `(3 V) × (9 (J − 1))`, rows `3v + axis`, columns `9 (j − 1) + 3 row + col` (row-major `R`).
    pub dirs: DMatrix<f64>,
}

impl PoseBlend {
    /// Offset of vertex `v` from joint `j`'s pose feature `m` (`R_j − I`, or its derivative):
    /// `D[3v .. 3v + 3, 9 (j − 1) ..] · vec(m)`.
    fn offset(&self, v: usize, j: usize, m: &Matrix3<f64>) -> Vector3<f64> {
        let c0 = 9 * (j - 1);
        Vector3::from_fn(|a, _| {
            let row = self.dirs.row(3 * v + a);
            let mut s = 0.0;
            for r in 0..3 {
                for c in 0..3 {
                    s += row[c0 + 3 * r + c] * m[(r, c)];
                }
            }
            s
        })
    }
}

/// The interface every hand model implements.
pub trait HandModel: Send + Sync + std::fmt::Debug {
    /// Model name (`open_default`, `mano`, `umetrack`).
    fn name(&self) -> &str;
    /// Which hand.
    fn side(&self) -> Side;
    /// Number of articulation parameters.
    fn num_articulation(&self) -> usize;
    /// The rest articulation (prior mean).
    fn rest_articulation(&self) -> Vec<f64>;
    /// 21 keypoints (our order) in the world.
    fn keypoints(&self, pose: &HandPose) -> [Vector3<f64>; NUM_KEYPOINTS];
    /// Keypoints and their Jacobian `63 × (6 + n)` (rows `3k + axis`).
    fn keypoints_jacobian(&self, pose: &HandPose) -> ([Vector3<f64>; NUM_KEYPOINTS], DMatrix<f64>);
    /// [`HandModel::keypoints_jacobian`] into a reused `63 × (6 + n)` buffer (solvers call it
    /// every iteration). Entries outside [`HandModel::keypoint_columns`] are left untouched.
    fn keypoints_jacobian_into(&self, pose: &HandPose, jac: &mut DMatrix<f64>) -> [Vector3<f64>; NUM_KEYPOINTS] {
        let (k, j) = self.keypoints_jacobian(pose);
        jac.copy_from(&j);
        k
    }
    /// Posed mesh vertices in the world.
    fn vertices(&self, pose: &HandPose) -> Vec<Vector3<f64>>;
    /// Posed vertices `ids` only (solvers that look at a subset every iteration).
    fn vertices_of(&self, pose: &HandPose, ids: &[u32]) -> Vec<Vector3<f64>> {
        let all = self.vertices(pose);
        ids.iter().map(|&i| all[i as usize]).collect()
    }
    /// Posed vertices `ids` and their Jacobian `3|ids| × (6 + n)`.
    fn vertices_jacobian(&self, pose: &HandPose, ids: &[u32]) -> (Vec<Vector3<f64>>, DMatrix<f64>);
    /// World frames of every skeleton joint (`T_world_from_joint`, rest orientation × pose).
    fn joint_frames(&self, pose: &HandPose) -> Vec<Isometry3<f64>>;
    /// Mesh triangles.
    fn faces(&self) -> &[[u32; 3]];
    /// Named fingerpad vertex sets ([`FINGERPADS`]).
    fn fingerpads(&self) -> &BTreeMap<String, Vec<u32>>;
    /// The pose prior as a linear residual in the model's parameters: `A · art − b` (so
    /// `Aᵀ A` is the prior's precision in parameter space). Constant per model.
    /// Also returns `Aᵀ A`, cached.
    fn prior_system(&self) -> (&DMatrix<f64>, &DVector<f64>, &DMatrix<f64>);
    /// Joint limits per *full* articulation parameter, and the map from the model's parameters
    /// to the full articulation (`None`: identity).
    fn limits(&self) -> (&[[f64; 2]], Option<&ArticulationBasis>);
    /// Per keypoint, the columns of [`HandModel::keypoints_jacobian`] that can be nonzero
    /// (structure, not values): the 6 global columns and the parameters of its chain.
    fn keypoint_columns(&self) -> &[Vec<usize>];
}

/// A skinned hand on the generic skeleton: what every shipped model is.
#[derive(Debug, Clone)]
pub struct SkinnedHand {
    pub name: String,
    pub side: Side,
    pub skeleton: Skeleton,
    pub keypoints: Vec<KeypointDef>,
    /// Rest-pose mesh (model frame) and per-vertex skinning weights.
    pub rest_vertices: Vec<Vector3<f64>>,
    pub vertex_weights: Vec<Vec<(usize, f64)>>,
    pub faces: Vec<[u32; 3]>,
    /// Limits per full articulation parameter (`[lo, hi]`, radians).
    pub limits: Vec<[f64; 2]>,
    pub prior: PosePrior,
    pub fingerpads: BTreeMap<String, Vec<u32>>,
    pub pose_blend: Option<PoseBlend>,
    pub basis: Option<ArticulationBasis>,
    /// Cached `(A, b)` of [`HandModel::prior_system`].
    pub prior_cache: std::sync::OnceLock<(DMatrix<f64>, DVector<f64>, DMatrix<f64>)>,
    /// Cached [`HandModel::keypoint_columns`].
    pub columns_cache: std::sync::OnceLock<Vec<Vec<usize>>>,
}

impl SkinnedHand {
    /// Drop cached derived data; call after editing the model's fields.
    pub fn invalidate_caches(&mut self) {
        self.prior_cache = Default::default();
        self.columns_cache = Default::default();
    }

    /// Full articulation (through the basis when there is one).
    pub fn full_articulation(&self, art: &[f64]) -> Vec<f64> {
        match &self.basis {
            Some(b) => (&b.mean + &b.basis * DVector::from_column_slice(art)).iter().copied().collect(),
            None => art.to_vec(),
        }
    }

    /// The posed skeleton; `jacobians` prepares it for Jacobian evaluation.
    fn posed(&self, pose: &HandPose, jacobians: bool) -> Posed {
        let full = self.full_articulation(&pose.articulation);
        if jacobians {
            self.skeleton.pose(&pose.global, &pose.translation, &full)
        } else {
            self.skeleton.pose_fk(&pose.global, &pose.translation, &full)
        }
    }

    /// Rest vertex `v` with pose blend shapes applied.
    fn blended_rest(&self, posed: &Posed, v: usize) -> Vector3<f64> {
        let mut x = self.rest_vertices[v];
        if let Some(pb) = &self.pose_blend {
            for j in 1..self.skeleton.joints.len() {
                x += pb.offset(v, j, &(posed.local[j].matrix() - Matrix3::identity()));
            }
        }
        x
    }

    fn vertex_point(&self, posed: &Posed, v: usize) -> SkinnedPoint {
        SkinnedPoint { rest: self.blended_rest(posed, v), weights: self.vertex_weights[v].clone() }
    }

    /// Jacobian columns from the pose blend shapes of vertex `v` (added to `jac` rows `row..`).
    fn blend_jacobian(&self, posed: &Posed, v: usize, jac: &mut DMatrix<f64>, row: usize) {
        let Some(pb) = &self.pose_blend else { return };
        // dp = R_g Σ_j w_j A_j dx'.
        let mut lin = Matrix3::zeros();
        for &(j, w) in &self.vertex_weights[v] {
            lin += w * posed.rot[j].matrix();
        }
        let lin = posed.r_global.matrix() * lin;
        for (k, joint) in self.skeleton.joints.iter().enumerate().skip(1) {
            if joint.dof != skeleton::Dof::Ball {
                continue;
            }
            let r = posed.local[k].matrix();
            for i in 0..3 {
                // ∂R/∂r_i = [J_l e_i]× R.
                let d = skew(&posed.jl[k].column(i).into_owned()) * r;
                let dx = pb.offset(v, k, &d);
                let col = 6 + self.skeleton.param_offset(k) + i;
                let add = lin * dx;
                for a in 0..3 {
                    jac[(row + a, col)] += add[a];
                }
            }
        }
    }

    /// World positions of the vertices `ids` (forward kinematics only).
    pub fn vertex_positions(&self, pose: &HandPose, ids: &[u32]) -> Vec<Vector3<f64>> {
        let posed = self.posed(pose, false);
        ids.iter().map(|&v| self.skeleton.point(&posed, &self.vertex_point(&posed, v as usize))).collect()
    }

    /// Vertices whose largest skinning weight is on one of `joints`.
    pub fn vertices_of_joints(&self, joints: &[usize]) -> Vec<u32> {
        (0..self.rest_vertices.len() as u32)
            .filter(|&v| {
                let w = &self.vertex_weights[v as usize];
                w.iter().max_by(|a, b| a.1.total_cmp(&b.1)).is_some_and(|(j, _)| joints.contains(j))
            })
            .collect()
    }

    /// Position of vertex `v` and its full-space Jacobian rows `row..row + 3` (skinning plus pose
    /// blend shapes). The rows' structural columns must be zero on entry (blend shapes add).
    fn write_vertex_jacobian(&self, posed: &Posed, v: usize, jac: &mut DMatrix<f64>, row: usize) -> Vector3<f64> {
        let sp = self.vertex_point(posed, v);
        let w = self.skeleton.point_jacobian(posed, &sp, jac, row, 0);
        self.blend_jacobian(posed, v, jac, row);
        w
    }

    /// The 21 keypoints and their full-space Jacobian written into `jac` (structural columns
    /// zero on entry).
    fn write_keypoint_jacobian(&self, posed: &Posed, jac: &mut DMatrix<f64>) -> [Vector3<f64>; NUM_KEYPOINTS] {
        let mut out = [Vector3::zeros(); NUM_KEYPOINTS];
        for (i, k) in self.keypoints.iter().enumerate() {
            out[i] = match k {
                KeypointDef::Point(p) => self.skeleton.point_jacobian(posed, p, jac, 3 * i, 0),
                KeypointDef::Vertex(v) => self.write_vertex_jacobian(posed, *v as usize, jac, 3 * i),
            };
        }
        out
    }

    /// Map a full-space Jacobian (`rows × (6 + n_full)`) into the model's parameter space.
    fn reduce(&self, jac: DMatrix<f64>) -> DMatrix<f64> {
        match &self.basis {
            None => jac,
            Some(b) => {
                let n = b.basis.ncols();
                let mut out = DMatrix::zeros(jac.nrows(), 6 + n);
                out.columns_mut(0, 6).copy_from(&jac.columns(0, 6));
                let art = jac.columns(6, jac.ncols() - 6) * &b.basis;
                out.columns_mut(6, n).copy_from(&art);
                out
            }
        }
    }
}

impl HandModel for SkinnedHand {
    fn name(&self) -> &str {
        &self.name
    }

    fn side(&self) -> Side {
        self.side
    }

    fn num_articulation(&self) -> usize {
        match &self.basis {
            Some(b) => b.basis.ncols(),
            None => self.skeleton.num_params(),
        }
    }

    fn rest_articulation(&self) -> Vec<f64> {
        match &self.basis {
            Some(b) => vec![0.0; b.basis.ncols()],
            None => self.prior.mean.iter().copied().collect(),
        }
    }

    fn keypoints(&self, pose: &HandPose) -> [Vector3<f64>; NUM_KEYPOINTS] {
        let posed = self.posed(pose, false);
        let mut out = [Vector3::zeros(); NUM_KEYPOINTS];
        for (o, k) in out.iter_mut().zip(&self.keypoints) {
            *o = match k {
                KeypointDef::Point(p) => self.skeleton.point(&posed, p),
                KeypointDef::Vertex(v) => self.skeleton.point(&posed, &self.vertex_point(&posed, *v as usize)),
            };
        }
        out
    }

    fn keypoints_jacobian_into(&self, pose: &HandPose, jac: &mut DMatrix<f64>) -> [Vector3<f64>; NUM_KEYPOINTS] {
        if self.basis.is_some() {
            let (k, j) = self.keypoints_jacobian(pose);
            jac.copy_from(&j);
            return k;
        }
        let posed = self.posed(pose, true);
        // Clear this keypoint's structural columns, then write them (blend shapes accumulate).
        let structure = self.keypoint_columns();
        for (i, cols) in structure.iter().enumerate() {
            for &c in cols {
                for a in 0..3 {
                    jac[(3 * i + a, c)] = 0.0;
                }
            }
        }
        self.write_keypoint_jacobian(&posed, jac)
    }

    fn keypoints_jacobian(&self, pose: &HandPose) -> ([Vector3<f64>; NUM_KEYPOINTS], DMatrix<f64>) {
        let posed = self.posed(pose, true);
        let mut jac = DMatrix::zeros(3 * NUM_KEYPOINTS, 6 + self.skeleton.num_params());
        let out = self.write_keypoint_jacobian(&posed, &mut jac);
        (out, self.reduce(jac))
    }

    fn vertices(&self, pose: &HandPose) -> Vec<Vector3<f64>> {
        let posed = self.posed(pose, false);
        (0..self.rest_vertices.len()).map(|v| self.skeleton.point(&posed, &self.vertex_point(&posed, v))).collect()
    }

    fn vertices_of(&self, pose: &HandPose, ids: &[u32]) -> Vec<Vector3<f64>> {
        self.vertex_positions(pose, ids)
    }

    fn vertices_jacobian(&self, pose: &HandPose, ids: &[u32]) -> (Vec<Vector3<f64>>, DMatrix<f64>) {
        let posed = self.posed(pose, true);
        let mut jac = DMatrix::zeros(3 * ids.len(), 6 + self.skeleton.num_params());
        let mut out = Vec::with_capacity(ids.len());
        for (i, &v) in ids.iter().enumerate() {
            out.push(self.write_vertex_jacobian(&posed, v as usize, &mut jac, 3 * i));
        }
        (out, self.reduce(jac))
    }

    fn joint_frames(&self, pose: &HandPose) -> Vec<Isometry3<f64>> {
        let posed = self.posed(pose, false);
        (0..self.skeleton.joints.len())
            .map(|j| {
                let r = posed.r_global * posed.rot[j];
                let p = posed.to_world(&posed.pivot[j]);
                Isometry3::from_parts(Translation3::from(p), UnitQuaternion::from_rotation_matrix(&r))
            })
            .collect()
    }

    fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    fn fingerpads(&self) -> &BTreeMap<String, Vec<u32>> {
        &self.fingerpads
    }

    fn prior_system(&self) -> (&DMatrix<f64>, &DVector<f64>, &DMatrix<f64>) {
        let (a, b, ata) = self.prior_cache.get_or_init(|| {
            let l = &self.prior.sqrt_precision;
            let (a, b) = match &self.basis {
                // L (m + B c − μ) = (L B) c − L (μ − m)
                Some(basis) => (l * &basis.basis, l * (&self.prior.mean - &basis.mean)),
                None => (l.clone(), l * &self.prior.mean),
            };
            let ata = a.transpose() * &a;
            (a, b, ata)
        });
        (a, b, ata)
    }

    fn limits(&self) -> (&[[f64; 2]], Option<&ArticulationBasis>) {
        (&self.limits, self.basis.as_ref())
    }

    fn keypoint_columns(&self) -> &[Vec<usize>] {
        self.columns_cache.get_or_init(|| {
            let n = self.num_articulation();
            self.keypoints
                .iter()
                .map(|k| {
                    let mut cols: Vec<usize> = (0..6).collect();
                    if self.basis.is_some() {
                        // A basis mixes every articulation parameter into every joint.
                        cols.extend(6..6 + n);
                    } else {
                        let joints: Vec<usize> = match k {
                            KeypointDef::Point(p) => p.weights.iter().map(|(j, _)| *j).collect(),
                            KeypointDef::Vertex(v) => {
                                // Pose blend shapes couple a vertex to every ball joint.
                                if self.pose_blend.is_some() {
                                    (0..self.skeleton.joints.len()).collect()
                                } else {
                                    self.vertex_weights[*v as usize].iter().map(|(j, _)| *j).collect()
                                }
                            }
                        };
                        cols.extend(self.skeleton.params_moving(joints).into_iter().map(|c| c + 6));
                    }
                    cols
                })
                .collect()
        })
    }
}

/// Fingerpads from geometry, for models that do not name them (MANO, UmeTrack): per digit,
/// rest vertices within 15 mm of the fingertip keypoint on the palm side of the last joint;
/// palm: within 3 cm of the palm centre (wrist and the four MCPs) on the palm side. The palm side
/// follows from anatomy: for a right hand `(little MCP − wrist) × (index MCP − wrist)` points to
/// the back of the hand.
pub fn geometric_fingerpads(hand: &SkinnedHand) -> BTreeMap<String, Vec<u32>> {
    let rest =
        HandPose { global: Vector3::zeros(), translation: hand.skeleton.joints[0].pivot, articulation: vec![0.0; hand.num_articulation()] };
    let mut basis_free = SkinnedHand { basis: None, pose_blend: None, ..hand.clone() };
    basis_free.invalidate_caches();
    let rest = HandPose { articulation: vec![0.0; basis_free.skeleton.num_params()], ..rest };
    let k = basis_free.keypoints(&rest);
    let mut n = (k[17] - k[0]).cross(&(k[5] - k[0])).normalize();
    if hand.side == Side::Right {
        n = -n;
    }
    let mut out = BTreeMap::new();
    for (name, tip, last) in [("thumb", 4, 3), ("index", 8, 7), ("middle", 12, 11), ("ring", 16, 15), ("little", 20, 19)] {
        let pad = (0..hand.rest_vertices.len() as u32)
            .filter(|&v| {
                let p = hand.rest_vertices[v as usize];
                (p - k[tip]).norm() < 0.015 && (p - k[last]).dot(&n) > 0.0
            })
            .collect();
        out.insert(name.to_string(), pad);
    }
    let c = [0usize, 5, 9, 13, 17].iter().map(|&i| k[i]).sum::<Vector3<f64>>() / 5.0;
    out.insert(
        "palm".into(),
        (0..hand.rest_vertices.len() as u32)
            .filter(|&v| {
                let p = hand.rest_vertices[v as usize];
                (p - c).norm() < 0.03 && (p - c).dot(&n) > 0.0
            })
            .collect(),
    );
    out
}

/// Which model to use, as written in configs and on the command line:
/// `open` (default), `mano:PATH[,pca=N][,flat=false]`, `umetrack:PATH.json`. A MANO `PATH` is an
/// `.npz` file or a folder holding `MANO_RIGHT.npz` and `MANO_LEFT.npz` (picked by side); for
/// the left hand the shapedirs bug is fixed automatically when `MANO_RIGHT.npz` is beside it.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelSpec {
    Open,
    Mano { path: std::path::PathBuf, pca: Option<usize>, flat_hand_mean: bool },
    Umetrack { path: std::path::PathBuf },
}

impl ModelSpec {
    /// Parse a spec string.
    pub fn parse(s: &str) -> Result<Self, crate::CoreError> {
        let bad = |r: String| crate::CoreError::HandModel { field: "model".into(), reason: r };
        if s == "open" || s.is_empty() {
            return Ok(ModelSpec::Open);
        }
        if let Some(rest) = s.strip_prefix("umetrack:") {
            return Ok(ModelSpec::Umetrack { path: rest.into() });
        }
        if let Some(rest) = s.strip_prefix("mano:") {
            let mut parts = rest.split(',');
            let path = parts.next().unwrap_or_default().into();
            let (mut pca, mut flat) = (None, true);
            for p in parts {
                match p.split_once('=') {
                    Some(("pca", n)) => pca = Some(n.parse().map_err(|_| bad(format!("pca={n} is not a number")))?),
                    Some(("flat", v)) => flat = v.parse().map_err(|_| bad(format!("flat={v} is not true/false")))?,
                    _ => return Err(bad(format!("unknown MANO option `{p}` (pca=N, flat=true|false)"))),
                }
            }
            return Ok(ModelSpec::Mano { path, pca, flat_hand_mean: flat });
        }
        Err(bad(format!("`{s}` is none of open, mano:PATH.npz, umetrack:PATH.json")))
    }

    /// Load the model for `side` (reads the file for MANO / UmeTrack).
    pub fn load(&self, side: Side) -> Result<SkinnedHand, crate::CoreError> {
        let read = |p: &std::path::Path| {
            std::fs::read(p)
                .map_err(|e| crate::CoreError::HandModel { field: p.display().to_string(), reason: format!("cannot read: {e}") })
        };
        let with_path = |p: &std::path::Path, e: crate::CoreError| match e {
            crate::CoreError::HandModel { field, reason } => {
                crate::CoreError::HandModel { field: format!("{}: {field}", p.display()), reason }
            }
            other => other,
        };
        match self {
            ModelSpec::Open => Ok(open::open_hand_cached(side).clone()),
            ModelSpec::Umetrack { path } => {
                let m = umetrack::UmeTrackHand::from_json(&read(path)?).map_err(|e| with_path(path, e))?;
                Ok(m.hand(side).clone())
            }
            ModelSpec::Mano { path, pca, flat_hand_mean } => {
                // A folder holds both sides as MANO_RIGHT.npz / MANO_LEFT.npz.
                let file = |s: Side| {
                    if path.is_dir() { path.join(if s == Side::Right { "MANO_RIGHT.npz" } else { "MANO_LEFT.npz" }) } else { path.clone() }
                };
                let path = &file(side);
                let mut data = mano::ManoData::from_npz(std::io::Cursor::new(read(path)?)).map_err(|e| with_path(path, e))?;
                // The left model's shapedirs sign bug, detected against the right model beside it.
                let right = path.with_file_name("MANO_RIGHT.npz");
                if side == Side::Left && right != *path && right.exists() {
                    let r = mano::ManoData::from_npz(std::io::Cursor::new(read(&right)?)).map_err(|e| with_path(&right, e))?;
                    if data.left_shapedirs_need_fix(&r) {
                        data.fix_left_shapedirs();
                    }
                }
                let opts = mano::ManoOptions { betas: vec![], pca_components: *pca, flat_hand_mean: *flat_hand_mean };
                mano::mano_hand(&data, side, &opts).map_err(|e| with_path(path, e))
            }
        }
    }
}

/// Finite-difference check helper shared by the model tests: max |analytic − numeric|.
#[cfg(test)]
pub(crate) fn max_jacobian_error(model: &dyn HandModel, pose: &HandPose, ids: &[u32]) -> (f64, f64) {
    let h = 1e-6;
    let (_, jk) = model.keypoints_jacobian(pose);
    let (_, jv) = model.vertices_jacobian(pose, ids);
    let x = pose.to_vec();
    let (mut ek, mut ev) = (0.0f64, 0.0f64);
    for c in 0..x.len() {
        let mut xp = x.clone();
        let mut xm = x.clone();
        xp[c] += h;
        xm[c] -= h;
        let (pp, pm) = (HandPose::from_slice(xp.as_slice()), HandPose::from_slice(xm.as_slice()));
        let (kp, km) = (model.keypoints(&pp), model.keypoints(&pm));
        for k in 0..NUM_KEYPOINTS {
            let num = (kp[k] - km[k]) / (2.0 * h);
            for a in 0..3 {
                ek = ek.max((num[a] - jk[(3 * k + a, c)]).abs());
            }
        }
        let (vp, vm) = (model.vertices(&pp), model.vertices(&pm));
        for (i, &v) in ids.iter().enumerate() {
            let num = (vp[v as usize] - vm[v as usize]) / (2.0 * h);
            for a in 0..3 {
                ev = ev.max((num[a] - jv[(3 * i + a, c)]).abs());
            }
        }
    }
    (ek, ev)
}

#[cfg(test)]
mod spec_tests {
    use super::*;

    #[test]
    fn model_specs_parse() {
        assert_eq!(ModelSpec::parse("open").unwrap(), ModelSpec::Open);
        assert_eq!(
            ModelSpec::parse("mano:/m/MANO_RIGHT.npz,pca=12,flat=false").unwrap(),
            ModelSpec::Mano { path: "/m/MANO_RIGHT.npz".into(), pca: Some(12), flat_hand_mean: false }
        );
        assert!(ModelSpec::parse("mano:/x.npz,pcs=3").is_err());
        assert!(ModelSpec::parse("smplx").is_err());
        let e = ModelSpec::parse("umetrack:/nope.json").unwrap().load(Side::Left).unwrap_err();
        assert!(e.to_string().contains("/nope.json"));
    }
}
