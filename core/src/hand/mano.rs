//! MANO, read from a user-supplied `.npz` converted from the official `MANO_RIGHT.pkl` /
//! `MANO_LEFT.pkl` by `python -m hoiprior.mano` (no chumpy needed). MANO's licence forbids
//! shipping it: nothing here contains MANO data.
//!
//! Layout read: `v_template` 778×3, `f` 1538×3, `shapedirs` 778×3×10, `posedirs` 778×3×135,
//! `J_regressor` 16×778 (dense), `weights` 778×16, `kintree_table` 2×16, `hands_components`
//! 45×45, `hands_mean` 45 (float32 or float64; any vertex/shape count is accepted when the
//! arrays agree, so small synthetic files work in tests).
//!
//! MANO's joint order is wrist, index (1–3), middle (4–6), little (7–9), ring (10–12), thumb
//! (13–15); fingertips are the vertices 745 (thumb), 317 (index), 444 (middle), 556 (ring),
//! 673 (little). Our 21 keypoints are built from them by name. Translation convention: our pose's
//! `translation` is the wrist's world position, i.e. MANO's `transl + J_0(β)`.
//!
//! Options: PCA with any number of components (`pca_components`), `flat_hand_mean` (if false,
//! `hands_mean` is added to every pose, as in the MANO reference code), and the known left-hand
//! shape-space bug (`shapedirs[:, 0, :]` of `MANO_LEFT` has the wrong sign: [`ManoData::fix_left_shapedirs`],
//! detected against the right model with [`ManoData::left_shapedirs_need_fix`]).
//! Pose prior: Gaussian around the mean pose with σ = 0.6 rad per component; limits: ±π/2 per
//! axis-angle component (MANO ships neither).

use super::skeleton::{Dof, Joint, Skeleton, SkinnedPoint};
use super::{ArticulationBasis, KeypointDef, PoseBlend, PosePrior, SkinnedHand};
use crate::CoreError;
use hoiprior_schemas::Side;
use nalgebra::{DMatrix, DVector, Vector3};
use std::collections::BTreeMap;
use std::io::{Read, Seek};

/// MANO joint names in MANO order.
pub const MANO_JOINTS: [&str; 16] = [
    "wrist", "index1", "index2", "index3", "middle1", "middle2", "middle3", "little1", "little2", "little3", "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
];
/// Fingertip vertex ids (thumb, index, middle, ring, little) of the 778-vertex MANO mesh.
pub const MANO_TIPS: [u32; 5] = [745, 317, 444, 556, 673];

/// The raw arrays of a MANO model.
#[derive(Debug, Clone, PartialEq)]
pub struct ManoData {
    pub v_template: Vec<Vector3<f64>>,
    pub faces: Vec<[u32; 3]>,
    /// `V × 3 × S` flattened row-major.
    pub shapedirs: Vec<f64>,
    pub num_shape: usize,
    /// `V × 3 × 9·(J−1)` flattened row-major.
    pub posedirs: Vec<f64>,
    /// `J × V` row-major.
    pub j_regressor: Vec<f64>,
    /// `V × J` row-major.
    pub weights: Vec<f64>,
    pub parents: Vec<Option<usize>>,
    /// `45 × 45` row-major (rows are components).
    pub hands_components: Vec<f64>,
    pub hands_mean: Vec<f64>,
    /// Fingertip vertex ids used for keypoints (MANO's by default).
    pub tips: [u32; 5],
}

fn bad(field: &str, reason: impl Into<String>) -> CoreError {
    CoreError::HandModel { field: field.to_string(), reason: reason.into() }
}

fn read_array<R: Read + Seek>(z: &mut npyz::npz::NpzArchive<R>, key: &str) -> Result<(Vec<u64>, Vec<f64>), CoreError> {
    let npy = z.by_name(key).map_err(|e| bad(key, e.to_string()))?.ok_or_else(|| bad(key, "missing"))?;
    let shape = npy.shape().to_vec();
    let dtype = npy.dtype();
    let npyz::DType::Plain(ts) = &dtype else { return Err(bad(key, "structured dtype")) };
    let v: Vec<f64> = match (ts.type_char(), ts.size_field()) {
        (npyz::TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(|e| bad(key, e.to_string()))?,
        (npyz::TypeChar::Float, 4) => npy.into_vec::<f32>().map_err(|e| bad(key, e.to_string()))?.into_iter().map(f64::from).collect(),
        (npyz::TypeChar::Int, 4) => npy.into_vec::<i32>().map_err(|e| bad(key, e.to_string()))?.into_iter().map(f64::from).collect(),
        (npyz::TypeChar::Int, 8) => npy.into_vec::<i64>().map_err(|e| bad(key, e.to_string()))?.into_iter().map(|x| x as f64).collect(),
        (npyz::TypeChar::Uint, 4) => npy.into_vec::<u32>().map_err(|e| bad(key, e.to_string()))?.into_iter().map(f64::from).collect(),
        (npyz::TypeChar::Uint, 8) => npy.into_vec::<u64>().map_err(|e| bad(key, e.to_string()))?.into_iter().map(|x| x as f64).collect(),
        _ => return Err(bad(key, format!("unsupported dtype {ts}"))),
    };
    if key != "kintree_table" && v.iter().any(|x| !x.is_finite()) {
        return Err(bad(key, "non-finite value"));
    }
    Ok((shape, v))
}

fn expect_shape(key: &str, got: &[u64], want: &[Option<u64>]) -> Result<(), CoreError> {
    let ok = got.len() == want.len() && got.iter().zip(want).all(|(g, w)| w.is_none_or(|w| *g == w));
    if ok {
        Ok(())
    } else {
        Err(bad(
            key,
            format!("shape {got:?}, expected {:?}", want.iter().map(|w| w.map_or("N".to_string(), |x| x.to_string())).collect::<Vec<_>>()),
        ))
    }
}

impl ManoData {
    /// Read the converted `.npz` from any reader.
    pub fn from_npz<R: Read + Seek>(reader: R) -> Result<Self, CoreError> {
        let mut z = npyz::npz::NpzArchive::new(reader).map_err(|e| bad("<npz>", e.to_string()))?;
        let (s, vt) = read_array(&mut z, "v_template")?;
        expect_shape("v_template", &s, &[None, Some(3)])?;
        let nv = s[0];
        let (s, f) = read_array(&mut z, "f")?;
        expect_shape("f", &s, &[None, Some(3)])?;
        let (s, shapedirs) = read_array(&mut z, "shapedirs")?;
        expect_shape("shapedirs", &s, &[Some(nv), Some(3), None])?;
        let num_shape = s[2] as usize;
        let (s, j_regressor) = read_array(&mut z, "J_regressor")?;
        expect_shape("J_regressor", &s, &[None, Some(nv)])?;
        let nj = s[0];
        if nj != 16 {
            return Err(bad("J_regressor", format!("{nj} joints, MANO has 16")));
        }
        let (s, posedirs) = read_array(&mut z, "posedirs")?;
        expect_shape("posedirs", &s, &[Some(nv), Some(3), Some(9 * (nj - 1))])?;
        let (s, weights) = read_array(&mut z, "weights")?;
        expect_shape("weights", &s, &[Some(nv), Some(nj)])?;
        let (s, kt) = read_array(&mut z, "kintree_table")?;
        expect_shape("kintree_table", &s, &[Some(2), Some(nj)])?;
        let (s, hands_components) = read_array(&mut z, "hands_components")?;
        expect_shape("hands_components", &s, &[Some(45), Some(45)])?;
        let (s, hands_mean) = read_array(&mut z, "hands_mean")?;
        expect_shape("hands_mean", &s, &[Some(45)])?;
        if let Some(i) = f.iter().find(|&&i| i < 0.0 || i >= nv as f64) {
            return Err(bad("f", format!("face index {i} outside 0..{nv}")));
        }
        let parents = (0..nj as usize)
            .map(|j| {
                let p = kt[j];
                if j == 0 || p < 0.0 || p >= nj as f64 { None } else { Some(p as usize) }
            })
            .collect::<Vec<_>>();
        if parents.iter().enumerate().skip(1).any(|(j, p)| p.is_none_or(|p| p >= j)) {
            return Err(bad("kintree_table", "every joint but the root needs a parent listed before it"));
        }
        let tips = if nv == 778 { MANO_TIPS } else { [0, 1, 2, 3, 4].map(|i: u32| (nv as u32 - 1).min(i)) };
        Ok(ManoData {
            v_template: vt.chunks_exact(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect(),
            faces: f.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect(),
            shapedirs,
            num_shape,
            posedirs,
            j_regressor,
            weights,
            parents,
            hands_components,
            hands_mean,
            tips,
        })
    }

    /// Whether this *left* model has MANO's sign bug in `shapedirs[:, 0, :]`: the left's x
    /// shape directions equal the right's instead of being their mirror.
    pub fn left_shapedirs_need_fix(&self, right: &ManoData) -> bool {
        let s = self.num_shape;
        let mut diff = 0.0;
        for v in 0..self.v_template.len().min(right.v_template.len()) {
            for k in 0..s {
                diff += (self.shapedirs[(v * 3) * s + k] - right.shapedirs[(v * 3) * s + k]).abs();
            }
        }
        diff < 1.0
    }

    /// Negate `shapedirs[:, 0, :]` (the fix for the left model).
    pub fn fix_left_shapedirs(&mut self) {
        let s = self.num_shape;
        for v in 0..self.v_template.len() {
            for k in 0..s {
                self.shapedirs[(v * 3) * s + k] *= -1.0;
            }
        }
    }
}

/// How to build a MANO hand.
#[derive(Debug, Clone, PartialEq)]
pub struct ManoOptions {
    /// Shape coefficients (≤ the model's count; missing ones are 0).
    pub betas: Vec<f64>,
    /// `Some(n)`: articulation is `n` PCA coefficients; `None`: 45 axis-angle values.
    pub pca_components: Option<usize>,
    /// If false, `hands_mean` is added to the articulation (MANO's default).
    pub flat_hand_mean: bool,
}

impl Default for ManoOptions {
    fn default() -> Self {
        ManoOptions { betas: vec![], pca_components: None, flat_hand_mean: true }
    }
}

/// Build a MANO [`SkinnedHand`] for `side` from its data.
pub fn mano_hand(data: &ManoData, side: Side, opts: &ManoOptions) -> Result<SkinnedHand, CoreError> {
    let nv = data.v_template.len();
    let s = data.num_shape;
    if opts.betas.len() > s {
        return Err(bad("betas", format!("{} values, the model has {s}", opts.betas.len())));
    }
    // v_shaped = v_template + shapedirs · β; J = J_regressor · v_shaped.
    let mut shaped = data.v_template.clone();
    for (v, p) in shaped.iter_mut().enumerate() {
        for a in 0..3 {
            for (k, b) in opts.betas.iter().enumerate() {
                p[a] += data.shapedirs[(v * 3 + a) * s + k] * b;
            }
        }
    }
    let nj = data.parents.len();
    let joints_pos: Vec<Vector3<f64>> =
        (0..nj).map(|j| (0..nv).fold(Vector3::zeros(), |acc, v| acc + shaped[v] * data.j_regressor[j * nv + v])).collect();
    let joints: Vec<Joint> = (0..nj)
        .map(|j| Joint {
            name: MANO_JOINTS.get(j).copied().unwrap_or("joint").to_string(),
            parent: data.parents[j],
            pivot: joints_pos[j],
            dof: if j == 0 { Dof::Fixed } else { Dof::Ball },
        })
        .collect();
    let skeleton = Skeleton::new(joints).map_err(|e| bad("kintree_table", e))?;
    let weights: Vec<Vec<(usize, f64)>> = (0..nv)
        .map(|v| {
            (0..nj)
                .filter_map(|j| {
                    let w = data.weights[v * nj + j];
                    (w != 0.0).then_some((j, w))
                })
                .collect()
        })
        .collect();
    let pose_blend = PoseBlend { dirs: DMatrix::from_row_slice(3 * nv, 9 * (nj - 1), &data.posedirs) };
    let kp = |j: usize| KeypointDef::Point(SkinnedPoint::rigid(joints_pos[j], j));
    let t = data.tips;
    let keypoints = super::mano_tree_keypoints(kp, |d| KeypointDef::Vertex(t[d]));
    let mean = if opts.flat_hand_mean { DVector::zeros(45) } else { DVector::from_column_slice(&data.hands_mean) };
    let basis = match (opts.pca_components, opts.flat_hand_mean) {
        (Some(n), _) => {
            if n == 0 || n > 45 {
                return Err(bad("pca_components", format!("{n} is not in 1..=45")));
            }
            // Rows of hands_components are the components: θ = mean + Σ c_i · row_i.
            Some(ArticulationBasis { mean: mean.clone(), basis: DMatrix::from_fn(45, n, |r, c| data.hands_components[c * 45 + r]) })
        }
        (None, false) => Some(ArticulationBasis { mean: mean.clone(), basis: DMatrix::identity(45, 45) }),
        (None, true) => None,
    };
    let mut hand = SkinnedHand {
        name: "mano".into(),
        side,
        skeleton,
        keypoints,
        rest_vertices: shaped,
        vertex_weights: weights,
        faces: data.faces.clone(),
        limits: vec![[-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2]; 45],
        prior: PosePrior::diagonal(mean, &[0.6; 45]),
        fingerpads: BTreeMap::new(),
        pose_blend: Some(pose_blend),
        basis,
        prior_cache: Default::default(),
        columns_cache: Default::default(),
    };
    hand.fingerpads = super::geometric_fingerpads(&hand);
    Ok(hand)
}

/// A small synthetic model with MANO's exact layout (778 vertices, 1538 faces, 16 joints, 10
/// shape and 135 pose directions), built on the open hand's geometry: for tests and examples
/// only, never a substitute for the real MANO.
pub fn synthetic_data(seed: u64) -> ManoData {
    let open = super::open::open_hand(Side::Right);
    let mut rng = crate::rng::Lcg::new(seed);
    let mut rand = move || rng.centered();
    let nv = 778;
    let step = open.rest_vertices.len() as f64 / nv as f64;
    let picks: Vec<usize> = (0..nv).map(|i| (i as f64 * step) as usize).collect();
    let v_template: Vec<Vector3<f64>> = picks.iter().map(|&i| open.rest_vertices[i]).collect();
    let nj = 16;
    let mut weights = vec![0.0; nv * nj];
    for (v, &i) in picks.iter().enumerate() {
        for &(j, w) in &open.vertex_weights[i] {
            weights[v * nj + j] = w;
        }
    }
    // J_regressor: each joint is the mean of the vertices nearest its pivot (rows sum to 1).
    let mut j_regressor = vec![0.0; nj * nv];
    for (j, joint) in open.skeleton.joints.iter().enumerate() {
        let mut d: Vec<(f64, usize)> = v_template.iter().enumerate().map(|(v, p)| ((p - joint.pivot).norm(), v)).collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(_, v) in d.iter().take(6) {
            j_regressor[j * nv + v] = 1.0 / 6.0;
        }
    }
    let faces = (0..1538u32).map(|i| [i % 778, (i * 7 + 1) % 778, (i * 13 + 2) % 778]).collect();
    let shapedirs = (0..nv * 3 * 10).map(|_| 0.002 * rand()).collect();
    let posedirs = (0..nv * 3 * 135).map(|_| 0.001 * rand()).collect();
    let hands_components = (0..45 * 45).map(|i| if i % 46 == 0 { 1.0 } else { 0.05 * rand() }).collect();
    let hands_mean = (0..45).map(|_| 0.1 * rand()).collect();
    let parents = open.skeleton.joints.iter().map(|j| j.parent).collect();
    ManoData {
        v_template,
        faces,
        shapedirs,
        num_shape: 10,
        posedirs,
        j_regressor,
        weights,
        parents,
        hands_components,
        hands_mean,
        tips: [40, 80, 120, 160, 200],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::{HandModel, HandPose, max_jacobian_error};

    /// Write `data` as an npz with exactly MANO's layout.
    fn write_npz(data: &ManoData) -> Vec<u8> {
        use npyz::WriterBuilder;
        let mut buf = std::io::Cursor::new(Vec::new());
        {
            let mut npz = npyz::npz::NpzWriter::new(&mut buf);
            let opts = zip::write::FileOptions::default();
            let mut put = |name: &str, shape: &[u64], v: &[f64]| {
                let mut w = npz.array::<f64>(name, opts).unwrap().default_dtype().shape(shape).begin_nd().unwrap();
                w.extend(v.iter().copied()).unwrap();
                w.finish().unwrap();
            };
            let nv = data.v_template.len() as u64;
            put("v_template", &[nv, 3], &data.v_template.iter().flat_map(|v| [v.x, v.y, v.z]).collect::<Vec<_>>());
            put("shapedirs", &[nv, 3, 10], &data.shapedirs);
            put("posedirs", &[nv, 3, 135], &data.posedirs);
            put("J_regressor", &[16, nv], &data.j_regressor);
            put("weights", &[nv, 16], &data.weights);
            put("hands_components", &[45, 45], &data.hands_components);
            put("hands_mean", &[45], &data.hands_mean);
            let mut kt: Vec<f64> = data.parents.iter().map(|p| p.map_or(-1.0, |p| p as f64)).collect();
            kt.extend((0..16).map(|i| i as f64));
            put("kintree_table", &[2, 16], &kt);
            let mut w = npz.array::<i32>("f", opts).unwrap().default_dtype().shape(&[data.faces.len() as u64, 3]).begin_nd().unwrap();
            w.extend(data.faces.iter().flat_map(|f| f.map(|i| i as i32))).unwrap();
            w.finish().unwrap();
        }
        buf.into_inner()
    }

    #[test]
    fn npz_round_trip_and_jacobians_with_pose_blendshapes() {
        let data = synthetic_data(3);
        let bytes = write_npz(&data);
        let mut back = ManoData::from_npz(std::io::Cursor::new(bytes)).unwrap();
        back.tips = data.tips;
        assert_eq!(back.v_template.len(), 778);
        assert_eq!(back.faces.len(), 1538);
        assert_eq!(back, data);
        let hand = mano_hand(&back, Side::Right, &ManoOptions { betas: vec![0.5, -0.3], ..Default::default() }).unwrap();
        assert_eq!(hand.num_articulation(), 45);
        let art: Vec<f64> = (0..45).map(|i| 0.2 * (((i * 5) % 9) as f64 - 4.0) / 4.0).collect();
        let pose = HandPose { global: Vector3::new(0.2, 0.4, -0.3), translation: Vector3::new(0.0, 0.1, 0.8), articulation: art };
        let ids: Vec<u32> = (0..778).step_by(37).collect();
        let (ek, ev) = max_jacobian_error(&hand, &pose, &ids);
        assert!(ek < 1e-7 && ev < 1e-7, "keypoints {ek}, vertices {ev}");
        // The reused-buffer Jacobian equals the fresh one, also after another pose was written.
        let mut buf = DMatrix::from_element(63, 51, 7.0);
        let other = HandPose { articulation: vec![0.3; 45], ..pose.clone() };
        hand.keypoints_jacobian_into(&other, &mut buf);
        hand.keypoints_jacobian_into(&pose, &mut buf);
        let (_, fresh) = hand.keypoints_jacobian(&pose);
        let structure = hand.keypoint_columns();
        for (i, cols) in structure.iter().enumerate() {
            for &c in cols {
                for a in 0..3 {
                    assert!((buf[(3 * i + a, c)] - fresh[(3 * i + a, c)]).abs() < 1e-12);
                }
            }
        }
        // Outside the structure the fresh Jacobian is zero.
        for i in 0..21 {
            for c in 0..51 {
                if !structure[i].contains(&c) {
                    assert_eq!(fresh[(3 * i, c)], 0.0);
                }
            }
        }
        // The wrist keypoint is at the translation (our convention: wrist position).
        assert!((hand.keypoints(&pose)[0] - pose.translation).norm() < 1e-12);
    }

    #[test]
    fn pca_and_hand_mean_options() {
        let data = synthetic_data(5);
        let full = mano_hand(&data, Side::Right, &ManoOptions::default()).unwrap();
        let pca = mano_hand(&data, Side::Right, &ManoOptions { pca_components: Some(6), ..Default::default() }).unwrap();
        assert_eq!(pca.num_articulation(), 6);
        let c = [0.3, -0.2, 0.1, 0.0, 0.4, -0.1];
        let theta = pca.full_articulation(&c);
        let p_full = HandPose { global: Vector3::zeros(), translation: Vector3::zeros(), articulation: theta };
        let p_pca = HandPose { articulation: c.to_vec(), ..p_full.clone() };
        let (a, b) = (full.keypoints(&p_full), pca.keypoints(&p_pca));
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).norm() < 1e-12));
        let (ek, ev) = max_jacobian_error(&pca, &p_pca, &[3, 100, 500]);
        assert!(ek < 1e-7 && ev < 1e-7);
        // Not flat: zero articulation means the mean pose.
        let mean = mano_hand(&data, Side::Right, &ManoOptions { flat_hand_mean: false, ..Default::default() }).unwrap();
        let zero = HandPose { articulation: vec![0.0; 45], ..p_full.clone() };
        let with_mean = HandPose { articulation: data.hands_mean.clone(), ..p_full };
        let (a, b) = (mean.keypoints(&zero), full.keypoints(&with_mean));
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).norm() < 1e-12));
        assert!(mano_hand(&data, Side::Right, &ManoOptions { pca_components: Some(46), ..Default::default() }).is_err());
    }

    #[test]
    fn folder_spec_picks_the_side_and_fixes_the_left_model() {
        let dir = std::env::temp_dir().join(format!("hoiprior-mano-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let right = synthetic_data(11);
        let mut left = right.clone();
        for v in &mut left.v_template {
            v.y = -v.y; // a different (mirrored) template, with the buggy unmirrored shapedirs
        }
        std::fs::write(dir.join("MANO_RIGHT.npz"), write_npz(&right)).unwrap();
        std::fs::write(dir.join("MANO_LEFT.npz"), write_npz(&left)).unwrap();
        let spec = crate::hand::ModelSpec::parse(&format!("mano:{}", dir.display())).unwrap();
        let (r, l) = (spec.load(Side::Right).unwrap(), spec.load(Side::Left).unwrap());
        assert!((r.rest_vertices[0].y + l.rest_vertices[0].y).abs() < 1e-12, "each side reads its own file");
        let mut fixed = ManoData::from_npz(std::io::Cursor::new(std::fs::read(dir.join("MANO_LEFT.npz")).unwrap())).unwrap();
        assert!(fixed.left_shapedirs_need_fix(&right));
        fixed.fix_left_shapedirs();
        assert!(!fixed.left_shapedirs_need_fix(&right));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn left_shapedirs_bug_is_detected_and_fixed() {
        let right = synthetic_data(7);
        let mut buggy_left = right.clone();
        assert!(buggy_left.left_shapedirs_need_fix(&right));
        buggy_left.fix_left_shapedirs();
        assert!(!buggy_left.left_shapedirs_need_fix(&right));
    }

    #[test]
    fn malformed_npz_is_an_error_naming_the_key() {
        let mut data = synthetic_data(1);
        data.posedirs.truncate(778 * 3 * 134);
        let bytes = {
            use npyz::WriterBuilder;
            let mut buf = std::io::Cursor::new(Vec::new());
            {
                let mut npz = npyz::npz::NpzWriter::new(&mut buf);
                let mut w = npz
                    .array::<f64>("v_template", zip::write::FileOptions::default())
                    .unwrap()
                    .default_dtype()
                    .shape(&[2, 3])
                    .begin_nd()
                    .unwrap();
                w.extend([0.0; 6]).unwrap();
                w.finish().unwrap();
            }
            buf.into_inner()
        };
        match ManoData::from_npz(std::io::Cursor::new(bytes)) {
            Err(CoreError::HandModel { field, .. }) => assert_eq!(field, "f"),
            other => panic!("{other:?}"),
        }
    }
}
