//! The open default hand: a skinned, watertight hand on the MANO kinematic tree, generated in
//! code from the small parametric description below (no third-party data or licence).
//!
//! * Kinematics: MANO's 16 joints in MANO order — wrist (root), index, middle, little, ring
//!   (MCP, PIP, DIP each), thumb (CMC, MCP, IP) — 15 ball joints (45 axis-angle parameters),
//!   plus 5 fingertips rigidly attached to the last joint of each digit.
//! * Frame (right hand): wrist pivot at the origin, fingers along +x, palm facing −z, thumb toward
//!   +y. The left hand is the mirror image (y ↦ −y).
//! * Dimensions (adult): wrist→MCP 7.8–9.0 cm, phalanges of [`FINGERS`]; wrist→middle tip 18.6 cm.
//! * Surface: the zero level set of a smooth union of tapered capsules (phalanges), a rounded box
//!   (palm) and the thumb's capsules, meshed by marching tetrahedra on a 4 mm grid: closed and
//!   2-manifold by construction (checked in tests).
//! * Skinning: per vertex, inverse-distance weights over the three nearest bones.
//! * Joint limits per axis (x: twist, y: flexion, z: abduction for the fingers); the pose prior is
//!   a diagonal Gaussian around a relaxed, slightly flexed pose.
//!
//! How it differs from MANO: no shape space (one adult size), no pose-dependent blend shapes, a
//! denser generated mesh (not MANO's 778 vertices / 1538 faces), hand-set limits and prior rather
//! than ones learned from scans.

use super::skeleton::{Dof, Joint, Skeleton, SkinnedPoint};
use super::{KeypointDef, PosePrior, SkinnedHand};
use crate::sdf::{segment_distance as seg_dist, smooth_min as smin};
use hoiprior_schemas::Side;
use nalgebra::{DVector, Vector3};
use std::collections::BTreeMap;

/// One finger's parametric description (right hand, metres).
#[derive(Debug, Clone, Copy)]
pub struct FingerSpec {
    pub name: &'static str,
    /// MCP position relative to the wrist pivot.
    pub mcp: [f64; 3],
    /// Proximal, middle, distal phalanx lengths (the distal one to the tip of the pad).
    pub lengths: [f64; 3],
    /// Capsule radii of the three phalanges.
    pub radii: [f64; 3],
}

/// Index, middle, little, ring (MANO order).
pub const FINGERS: [FingerSpec; 4] = [
    FingerSpec { name: "index", mcp: [0.088, 0.026, 0.0], lengths: [0.044, 0.026, 0.022], radii: [0.0095, 0.0085, 0.0078] },
    FingerSpec { name: "middle", mcp: [0.090, 0.005, 0.0], lengths: [0.046, 0.028, 0.022], radii: [0.0098, 0.0088, 0.008] },
    FingerSpec { name: "little", mcp: [0.078, -0.034, 0.0], lengths: [0.034, 0.020, 0.020], radii: [0.0082, 0.0074, 0.0068] },
    FingerSpec { name: "ring", mcp: [0.086, -0.015, 0.0], lengths: [0.043, 0.028, 0.022], radii: [0.0092, 0.0084, 0.0076] },
];

/// Thumb: CMC position, the unit direction of the thumb at rest, segment lengths (CMC→MCP,
/// MCP→IP, IP→tip) and radii.
pub const THUMB_CMC: [f64; 3] = [0.022, 0.020, -0.008];
pub const THUMB_DIR: [f64; 3] = [0.62, 0.74, -0.26];
pub const THUMB_LENGTHS: [f64; 3] = [0.046, 0.032, 0.028];
pub const THUMB_RADII: [f64; 3] = [0.0125, 0.0105, 0.0092];

/// Palm: rounded box centre, half extents and rounding radius.
const PALM_CENTER: [f64; 3] = [0.045, -0.002, 0.0];
const PALM_HALF: [f64; 3] = [0.047, 0.036, 0.0105];
const PALM_ROUND: f64 = 0.008;
/// Smooth-union blend radius and meshing grid pitch.
const BLEND: f64 = 0.006;
/// Marching-tetrahedra grid pitch (metres).
pub const GRID_PITCH: f64 = 0.004;

#[derive(Clone, Copy)]
struct Bone {
    joint: usize,
    a: Vector3<f64>,
    b: Vector3<f64>,
    r: f64,
}

fn rounded_box(p: &Vector3<f64>) -> f64 {
    crate::sdf::rounded_box(p, &Vector3::from(PALM_CENTER), &Vector3::from(PALM_HALF), PALM_ROUND)
}

/// Joints, tips and bones of the right hand.
/// Fingertips: (joint carrying the tip, rest position).
type Tips = Vec<(usize, Vector3<f64>)>;

fn layout() -> (Vec<Joint>, Tips, Vec<Bone>) {
    let mut joints = vec![Joint { name: "wrist".into(), parent: None, pivot: Vector3::zeros(), dof: Dof::Fixed }];
    let mut tips = Vec::new();
    let mut bones = Vec::new();
    for f in FINGERS {
        let mut p = Vector3::from(f.mcp);
        bones.push(Bone { joint: 0, a: Vector3::new(0.01, f.mcp[1] * 0.5, 0.0), b: p, r: f.radii[0] * 1.05 });
        let mut parent = 0;
        for (k, seg) in ["mcp", "pip", "dip"].iter().enumerate() {
            joints.push(Joint { name: format!("{}_{seg}", f.name), parent: Some(parent), pivot: p, dof: Dof::Ball });
            let j = joints.len() - 1;
            let q = p + Vector3::x() * f.lengths[k];
            let end = if k == 2 { q - Vector3::x() * f.radii[2] } else { q };
            bones.push(Bone { joint: j, a: p, b: end, r: f.radii[k] });
            parent = j;
            p = q;
        }
        tips.push((parent, p));
    }
    let dir = Vector3::from(THUMB_DIR).normalize();
    let mut p = Vector3::from(THUMB_CMC);
    bones.push(Bone { joint: 0, a: Vector3::new(0.012, 0.004, -0.004), b: p, r: THUMB_RADII[0] });
    let mut parent = 0;
    for (k, seg) in ["cmc", "mcp", "ip"].iter().enumerate() {
        joints.push(Joint { name: format!("thumb_{seg}"), parent: Some(parent), pivot: p, dof: Dof::Ball });
        let j = joints.len() - 1;
        let q = p + dir * THUMB_LENGTHS[k];
        let end = if k == 2 { q - dir * THUMB_RADII[2] } else { q };
        bones.push(Bone { joint: j, a: p, b: end, r: THUMB_RADII[k] });
        parent = j;
        p = q;
    }
    tips.push((parent, p));
    (joints, tips, bones)
}

fn sdf(p: &Vector3<f64>, bones: &[Bone]) -> f64 {
    let mut d = rounded_box(p);
    for b in bones {
        let (dist, t) = seg_dist(p, &b.a, &b.b);
        // Slight taper toward the distal end of each phalanx.
        d = smin(d, dist - b.r * (1.0 - 0.08 * t), BLEND);
    }
    d
}

/// The open default hand for `side`, built once per process.
pub fn open_hand_cached(side: Side) -> &'static SkinnedHand {
    static LEFT: std::sync::OnceLock<SkinnedHand> = std::sync::OnceLock::new();
    static RIGHT: std::sync::OnceLock<SkinnedHand> = std::sync::OnceLock::new();
    match side {
        Side::Left => LEFT.get_or_init(|| open_hand(side)),
        Side::Right => RIGHT.get_or_init(|| open_hand(side)),
    }
}

/// Build the open default hand for `side`.
pub fn open_hand(side: Side) -> SkinnedHand {
    let (joints, tips, bones) = layout();
    let (lo, hi) = (Vector3::new(-0.03, -0.06, -0.065), Vector3::new(0.205, 0.125, 0.035));
    let (verts, mut faces) = crate::mesh::marching_tetrahedra(|p| sdf(p, &bones), lo, hi, GRID_PITCH);

    // Skinning: inverse-distance weights (4th power) over the 3 nearest bones, by joint.
    let mut weights = Vec::with_capacity(verts.len());
    let mut nearest_bone = Vec::with_capacity(verts.len());
    for v in &verts {
        let mut d: Vec<(f64, usize)> = bones.iter().enumerate().map(|(i, b)| ((seg_dist(v, &b.a, &b.b).0 - b.r).max(1e-4), i)).collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        nearest_bone.push(d[0].1);
        let mut w: BTreeMap<usize, f64> = BTreeMap::new();
        for &(dist, bi) in d.iter().take(3) {
            *w.entry(bones[bi].joint).or_default() += 1.0 / dist.powi(4);
        }
        let s: f64 = w.values().sum();
        weights.push(w.into_iter().map(|(j, x)| (j, x / s)).collect::<Vec<_>>());
    }

    // Fingerpads: the palm-side half of each distal segment's outer 60 %, and the palm front.
    let mut pads: BTreeMap<String, Vec<u32>> = BTreeMap::new();
    let digit_of_joint = |j: usize| -> Option<&'static str> {
        match j {
            3 => Some("index"),
            6 => Some("middle"),
            9 => Some("little"),
            12 => Some("ring"),
            15 => Some("thumb"),
            _ => None,
        }
    };
    let thumb_pad_dir = Vector3::new(-0.2, -0.45, -0.87).normalize();
    for (vi, v) in verts.iter().enumerate() {
        let b = &bones[nearest_bone[vi]];
        if let Some(name) = digit_of_joint(b.joint) {
            let (_, t) = seg_dist(v, &b.a, &b.b);
            let axis = (b.b - b.a).normalize();
            let radial = (v - b.a) - axis * (v - b.a).dot(&axis);
            let pad_dir = if name == "thumb" { thumb_pad_dir } else { -Vector3::z() };
            if t > 0.35 && radial.normalize().dot(&pad_dir) > 0.5 {
                pads.entry(name.to_string()).or_default().push(vi as u32);
            }
        } else if b.joint == 0 && v.z < -PALM_HALF[2] * 0.8 && (0.02..0.08).contains(&v.x) && v.y.abs() < 0.03 {
            pads.entry("palm".to_string()).or_default().push(vi as u32);
        }
    }

    // Keypoints: our 21 in landmark order from the MANO-order joints.
    let kp = |j: usize| KeypointDef::Point(SkinnedPoint::rigid(joints[j].pivot, j));
    let tip = |d: usize| KeypointDef::Point(SkinnedPoint::rigid(tips[d].1, tips[d].0));
    // `tips` are in MANO digit order (index, middle, little, ring, thumb).
    let tip_of_digit = [4usize, 0, 1, 3, 2];
    let keypoints = super::mano_tree_keypoints(kp, |d| tip(tip_of_digit[d]));

    // Limits and prior (per joint, per axis x/y/z).
    let finger_limits =
        [[[-0.2, 0.2], [-0.35, 1.6], [-0.35, 0.35]], [[-0.1, 0.1], [-0.05, 1.9], [-0.1, 0.1]], [[-0.1, 0.1], [-0.1, 1.4], [-0.1, 0.1]]];
    let finger_mean = [[0.0, 0.2, 0.0], [0.0, 0.25, 0.0], [0.0, 0.15, 0.0]];
    let finger_sigma = [[0.1, 0.5, 0.15], [0.05, 0.55, 0.05], [0.05, 0.45, 0.05]];
    let thumb_limits =
        [[[-0.8, 0.8], [-0.9, 0.9], [-0.9, 0.9]], [[-0.4, 0.4], [-0.6, 0.9], [-0.4, 0.4]], [[-0.3, 0.3], [-0.5, 1.2], [-0.3, 0.3]]];
    let thumb_sigma = [[0.35, 0.35, 0.35], [0.2, 0.4, 0.2], [0.15, 0.45, 0.15]];
    let mut limits = Vec::with_capacity(45);
    let mut mean = Vec::with_capacity(45);
    let mut sigma = Vec::with_capacity(45);
    for j in 1..16 {
        let seg = (j - 1) % 3;
        let (l, m, s) = if j >= 13 {
            (thumb_limits[seg], [0.0; 3], thumb_sigma[seg])
        } else {
            (finger_limits[seg], finger_mean[seg], finger_sigma[seg])
        };
        for a in 0..3 {
            limits.push(l[a]);
            mean.push(m[a]);
            sigma.push(s[a]);
        }
    }

    let mut hand = SkinnedHand {
        name: "open_default".into(),
        side,
        skeleton: Skeleton::new(joints).expect("valid open-hand skeleton"),
        keypoints,
        rest_vertices: verts,
        vertex_weights: weights,
        faces: Vec::new(),
        limits,
        prior: PosePrior::diagonal(DVector::from_vec(mean), &sigma),
        fingerpads: pads,
        pose_blend: None,
        basis: None,
        prior_cache: Default::default(),
        columns_cache: Default::default(),
    };
    if side == Side::Left {
        mirror_y(&mut hand);
        for t in &mut faces {
            t.swap(1, 2);
        }
    }
    hand.faces = faces;
    hand
}

/// Mirror a right hand into a left one (y ↦ −y). Rotation vectors transform as
/// `r ↦ (−r_x, r_y, −r_z)`, so x and z limits and means swap sign.
fn mirror_y(h: &mut SkinnedHand) {
    h.invalidate_caches();
    let m = |v: &mut Vector3<f64>| v.y = -v.y;
    for j in &mut h.skeleton.joints {
        m(&mut j.pivot);
    }
    h.skeleton = Skeleton::new(h.skeleton.joints.clone()).expect("mirrored skeleton");
    for v in &mut h.rest_vertices {
        m(v);
    }
    for k in &mut h.keypoints {
        if let KeypointDef::Point(p) = k {
            m(&mut p.rest);
        }
    }
    for (i, l) in h.limits.iter_mut().enumerate() {
        if i % 3 != 1 {
            *l = [-l[1], -l[0]];
        }
    }
    for i in 0..h.prior.mean.len() {
        if i % 3 != 1 {
            h.prior.mean[i] = -h.prior.mean[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::{HandModel, HandPose, max_jacobian_error};
    use crate::mesh::TriMesh;

    #[test]
    fn dimensions_and_watertight_surface() {
        let h = open_hand(Side::Right);
        let pose = HandPose { global: Vector3::zeros(), translation: Vector3::zeros(), articulation: vec![0.0; 45] };
        let k = h.keypoints(&pose);
        let len = (k[12] - k[0]).norm();
        assert!((0.18..0.19).contains(&len), "wrist → middle tip {len}");
        let mesh = TriMesh { vertices: h.rest_vertices.iter().map(|v| [v.x, v.y, v.z]).collect(), triangles: h.faces.clone() };
        assert!(mesh.is_watertight(), "open hand surface must be closed");
        assert!(h.rest_vertices.len() > 1000 && h.rest_vertices.len() < 20000, "{} vertices", h.rest_vertices.len());
        for name in crate::hand::FINGERPADS {
            assert!(h.fingerpads.get(name).is_some_and(|v| v.len() >= 5), "fingerpad {name}: {:?}", h.fingerpads.get(name).map(Vec::len));
        }
        // Fingerpads are near their fingertip.
        for (name, tip) in [("index", 8), ("middle", 12), ("ring", 16), ("little", 20), ("thumb", 4)] {
            let pad = &h.fingerpads[name];
            let c: Vector3<f64> = pad.iter().map(|&v| h.rest_vertices[v as usize]).sum::<Vector3<f64>>() / pad.len() as f64;
            assert!((c - k[tip]).norm() < 0.03, "{name} pad centre {} m from its tip", (c - k[tip]).norm());
        }
    }

    #[test]
    fn left_is_mirror_of_right() {
        let (r, l) = (open_hand(Side::Right), open_hand(Side::Left));
        let mut art = vec![0.0; 45];
        art[1] = 0.5; // index MCP flexion (y component: same sign on both sides)
        art[2] = 0.2; // abduction (z: mirrored)
        let mut art_l = art.clone();
        art_l[2] = -0.2;
        let pr = HandPose { global: Vector3::zeros(), translation: Vector3::zeros(), articulation: art };
        let pl = HandPose { articulation: art_l, ..pr.clone() };
        let (kr, kl) = (r.keypoints(&pr), l.keypoints(&pl));
        for i in 0..21 {
            assert!((kr[i].x - kl[i].x).abs() < 1e-12 && (kr[i].y + kl[i].y).abs() < 1e-12 && (kr[i].z - kl[i].z).abs() < 1e-12);
        }
        let mesh = TriMesh { vertices: l.rest_vertices.iter().map(|v| [v.x, v.y, v.z]).collect(), triangles: l.faces.clone() };
        assert!(mesh.is_watertight());
    }

    #[test]
    fn flexion_curls_toward_the_palm() {
        let h = open_hand(Side::Right);
        let mut art = vec![0.0; 45];
        for j in 0..3 {
            art[3 * j + 1] = 1.0;
        }
        let k = h.keypoints(&HandPose { global: Vector3::zeros(), translation: Vector3::zeros(), articulation: art });
        assert!(k[8].z < -0.03, "index tip should move to the palm side (−z), got {}", k[8].z);
    }

    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let h = open_hand(Side::Left);
        let art: Vec<f64> = (0..45).map(|i| 0.1 * ((i * 7 % 11) as f64 - 5.0) / 5.0).collect();
        let pose = HandPose { global: Vector3::new(0.3, -0.8, 1.2), translation: Vector3::new(0.1, -0.2, 0.9), articulation: art };
        let ids: Vec<u32> = (0..h.rest_vertices.len() as u32).step_by(97).collect();
        let (ek, ev) = max_jacobian_error(&h, &pose, &ids);
        assert!(ek < 1e-7 && ev < 1e-7, "keypoint {ek}, vertex {ev}");
    }
}
