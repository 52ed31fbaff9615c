//! Physical grasp synthesis for the open default hand on the synthetic objects: place the palm
//! facing a grasp region, then close each finger until its surface touches the object, using
//! real distance queries against the object's exact signed distance field (no "near enough"):
//! contact means the finger's closest vertex is within the contact tolerance of the surface and
//! no hand vertex is deeper than the penetration budget.
//!
//! Fingers flex all three joints together (MCP : PIP : DIP = 1 : 1.1 : 0.8 of the joint limits'
//! flexion) until first contact, then, if the fingerpad is not yet on the surface, only the two
//! distal joints; each stop is refined by bisection. The thumb curls about the axis that moves it
//! toward the palm normal. A power grasp closes all five digits; a pinch closes thumb and index
//! and leaves the others relaxed (they stop early if they meet the object).
//!
//! Known limit: the thumb only flexes toward the palm (no opposition sweep), so in a power grasp
//! round a 5–7 cm cylinder it braces with its side and its pad stays about a centimetre off.

use crate::objects::SizedObject;
use hoiprior_core::hand::{HandPose, SkinnedHand};
use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};

/// Grasp style.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraspStyle {
    /// All five digits wrap the object.
    Power,
    /// Thumb and index pinch; the other fingers stay relaxed.
    Pinch,
}

/// Where and how the palm approaches.
#[derive(Debug, Clone, PartialEq)]
pub struct Approach {
    /// A point of the grasp region (world), near which the palm touches.
    pub target: Vector3<f64>,
    /// Unit direction from the palm toward the object (world).
    pub palm_normal: Vector3<f64>,
    /// Unit direction the fingers point along before closing (world), ⊥ `palm_normal`.
    pub finger_dir: Vector3<f64>,
}

/// Contact of one digit.
#[derive(Debug, Clone, PartialEq)]
pub struct DigitContact {
    pub digit: &'static str,
    /// Closing parameter reached (0 open, 1 fully flexed).
    pub closure: f64,
    /// Closest distance (m) of the fingerpad vertices to the surface (negative: inside).
    pub fingerpad_distance: f64,
    /// Whether the digit touches (fingerpad or another part of the digit within tolerance).
    pub touching: bool,
}

/// A synthesized grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct Grasp {
    pub pose: HandPose,
    pub digits: Vec<DigitContact>,
    /// Deepest hand vertex inside the object (m, ≥ 0).
    pub max_penetration: f64,
}

/// Tolerances (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspConfig {
    /// A digit touches when its closest vertex is within this of the surface.
    pub contact_tolerance: f64,
    /// Largest allowed depth of any hand vertex inside the object.
    pub max_penetration: f64,
    /// Initial gap between palm surface and object.
    pub palm_standoff: f64,
}

impl Default for GraspConfig {
    fn default() -> Self {
        GraspConfig { contact_tolerance: 0.001, max_penetration: 0.0015, palm_standoff: 0.004 }
    }
}

const DIGITS: [(&str, [usize; 3]); 5] =
    [("index", [1, 2, 3]), ("middle", [4, 5, 6]), ("little", [7, 8, 9]), ("ring", [10, 11, 12]), ("thumb", [13, 14, 15])];

struct Scene<'a> {
    object: SizedObject,
    object_from_world: Isometry3<f64>,
    hand: &'a SkinnedHand,
}

impl Scene<'_> {
    fn sdf(&self, p: &Vector3<f64>) -> f64 {
        self.object.sdf(&(self.object_from_world * nalgebra::Point3::from(*p)).coords)
    }
    fn min_sdf(&self, pose: &HandPose, ids: &[u32]) -> f64 {
        self.hand.vertex_positions(pose, ids).iter().map(|p| self.sdf(p)).fold(f64::INFINITY, f64::min)
    }
}

/// Signed clearance (m) of the hand at `pose` from `object` at `world_from_object`: the smallest
/// exact signed distance over all hand vertices (negative: the hand penetrates that deep).
pub fn clearance(hand: &SkinnedHand, object: impl Into<SizedObject>, world_from_object: &Isometry3<f64>, pose: &HandPose) -> f64 {
    let scene = Scene { object: object.into(), object_from_world: world_from_object.inverse(), hand };
    let all: Vec<u32> = (0..hand.rest_vertices.len() as u32).collect();
    scene.min_sdf(pose, &all)
}

/// Set digit `d`'s articulation for closure `c` (all joints) and `c2` (extra distal flexion).
fn set_digit(art: &mut [f64], d: usize, c: f64, c2: f64, thumb_axis: &Vector3<f64>, limits: &[[f64; 2]]) {
    let joints = DIGITS[d].1;
    if DIGITS[d].0 == "thumb" {
        for (k, w) in [0.5, 0.7, 0.9].iter().enumerate() {
            let theta = w * (c + if k > 0 { c2 } else { 0.0 });
            let o = 3 * (joints[k] - 1);
            for a in 0..3 {
                art[o + a] = thumb_axis[a] * theta;
            }
        }
        return;
    }
    for (k, w) in [1.0, 1.1, 0.8].iter().enumerate() {
        let o = 3 * (joints[k] - 1) + 1; // flexion: y component
        let hi = limits[o][1];
        let extra = if k > 0 { c2 } else { 0.0 };
        art[o] = (w * (c + extra) * hi / 1.6).min(hi);
    }
}

/// Sphere-trace from `from` along `dir` to the object surface (object SDF), world frame.
fn surface_along(scene: &Scene, from: Vector3<f64>, dir: Vector3<f64>) -> Option<Vector3<f64>> {
    let mut p = from;
    for _ in 0..256 {
        let d = scene.sdf(&p);
        if d < 1e-5 {
            return Some(p);
        }
        p += dir * d.max(1e-4);
        if (p - from).norm() > 1.0 {
            return None;
        }
    }
    None
}

/// Synthesize a grasp of `object` (at `world_from_object`) with the open hand `hand`.
pub fn synthesize(
    hand: &SkinnedHand,
    object: impl Into<SizedObject>,
    world_from_object: &Isometry3<f64>,
    approach: &Approach,
    style: GraspStyle,
    cfg: &GraspConfig,
) -> Option<Grasp> {
    let scene = Scene { object: object.into(), object_from_world: world_from_object.inverse(), hand };
    let n = approach.palm_normal.normalize();
    let f = (approach.finger_dir - n * approach.finger_dir.dot(&n)).normalize();
    // Hand frame: x fingers, z = −palm normal, y = z × x.
    let z = -n;
    let y = z.cross(&f);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[f, y, z]));
    let q = UnitQuaternion::from_rotation_matrix(&r);
    // Palm surface point in the hand's model frame (front face of the palm, between the MCPs).
    let palm_point = Vector3::new(0.05, 0.0, -0.011);
    let surface = surface_along(&scene, approach.target - n * 0.15, n)?;
    let limits = &hand.limits;
    let thumb_dir = hand.skeleton.joints[14].pivot - hand.skeleton.joints[13].pivot;
    let thumb_axis = thumb_dir.cross(&-Vector3::z()).normalize();
    let all: Vec<u32> = (0..hand.rest_vertices.len() as u32).collect();
    let mut art = vec![0.0; 45];
    let mut standoff = cfg.palm_standoff;
    let mut pose;
    loop {
        let t = surface - n * standoff - q * palm_point;
        pose = HandPose { global: q.scaled_axis(), translation: t, articulation: art.clone() };
        if scene.min_sdf(&pose, &all) > cfg.contact_tolerance || standoff > 0.05 {
            break;
        }
        standoff += 0.002;
    }
    let mut digits = Vec::new();
    for (d, (name, joints)) in DIGITS.iter().enumerate() {
        let ids = hand.vertices_of_joints(joints);
        let pad = hand.fingerpads.get(*name).cloned().unwrap_or_default();
        let closing = style == GraspStyle::Power || *name == "thumb" || *name == "index";
        let c_max = if closing { 1.0 } else { 0.45 };
        let eval = |art: &mut Vec<f64>, c: f64, c2: f64| -> f64 {
            set_digit(art, d, c, c2, &thumb_axis, limits);
            let p = HandPose { articulation: art.clone(), ..pose.clone() };
            scene.min_sdf(&p, &ids)
        };
        // Stage 1: all joints until first touch.
        let (mut lo, mut hi) = (0.0, None);
        let step: f64 = 0.025;
        let mut c: f64 = 0.0;
        while c < c_max {
            let next = (c + step).min(c_max);
            if eval(&mut art, next, 0.0) < cfg.contact_tolerance {
                hi = Some(next);
                break;
            }
            lo = next;
            c = next;
        }
        let mut touching = false;
        let mut c1 = lo;
        if let Some(mut h) = hi {
            for _ in 0..12 {
                let mid = 0.5 * (lo + h);
                if eval(&mut art, mid, 0.0) < cfg.contact_tolerance {
                    h = mid;
                } else {
                    lo = mid;
                }
            }
            c1 = lo;
            touching = true;
        }
        eval(&mut art, c1, 0.0);
        // Stage 2: distal joints until the fingerpad touches (closing digits only).
        let mut c2 = 0.0;
        let pad_dist = |art: &Vec<f64>| {
            let p = HandPose { articulation: art.clone(), ..pose.clone() };
            scene.min_sdf(&p, &pad)
        };
        if closing && touching && !pad.is_empty() && pad_dist(&art) > cfg.contact_tolerance {
            let mut lo2 = 0.0;
            let mut hi2 = None;
            let mut x = 0.0;
            while x < 0.8 {
                let next = x + step;
                let finger = eval(&mut art, c1, next);
                if pad_dist(&art) < cfg.contact_tolerance || finger < -cfg.max_penetration * 0.5 {
                    hi2 = Some(next);
                    break;
                }
                lo2 = next;
                x = next;
            }
            if let Some(mut h) = hi2 {
                for _ in 0..12 {
                    let mid = 0.5 * (lo2 + h);
                    let finger = eval(&mut art, c1, mid);
                    if pad_dist(&art) < cfg.contact_tolerance || finger < -cfg.max_penetration * 0.5 {
                        h = mid;
                    } else {
                        lo2 = mid;
                    }
                }
            }
            c2 = lo2;
            eval(&mut art, c1, c2);
        }
        let fingerpad_distance = if pad.is_empty() { f64::INFINITY } else { pad_dist(&art) };
        digits.push(DigitContact { digit: name, closure: c1 + c2, fingerpad_distance, touching });
    }
    let pose = HandPose { articulation: art, ..pose };
    let max_penetration = (-scene.min_sdf(&pose, &all)).max(0.0);
    Some(Grasp { pose, digits, max_penetration })
}

/// A side approach to a vertical object: the palm faces the object's axis at `height` (object
/// frame), fingers horizontal and tangent, from azimuth `azimuth` (rad, about the object's z),
/// with the thumb on top for either hand (as people grasp a standing can).
pub fn side_approach(world_from_object: &Isometry3<f64>, height: f64, azimuth: f64, side: hoiprior_schemas::Side) -> Approach {
    let radial = Vector3::new(azimuth.cos(), azimuth.sin(), 0.0);
    let target = world_from_object * nalgebra::Point3::new(0.0, 0.0, height);
    let n = world_from_object.rotation * -radial;
    // Right hand: thumb along z × fingers; with fingers along +tangent that is up. The left hand
    // is mirrored, so its fingers point the other way round the object.
    let sign = if side == hoiprior_schemas::Side::Right { -1.0 } else { 1.0 };
    let tangent = world_from_object.rotation * (Vector3::new(-azimuth.sin(), azimuth.cos(), 0.0) * sign);
    Approach { target: target.coords, palm_normal: n, finger_dir: tangent }
}

/// A top-down approach: palm facing down onto the object at `point` (object frame), fingers
/// along `heading` (rad, about z).
pub fn top_approach(world_from_object: &Isometry3<f64>, point: Vector3<f64>, heading: f64) -> Approach {
    let target = world_from_object * nalgebra::Point3::from(point);
    Approach {
        target: target.coords,
        palm_normal: world_from_object.rotation * -Vector3::z(),
        finger_dir: world_from_object.rotation * Vector3::new(heading.cos(), heading.sin(), 0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects::ObjectKind;
    use hoiprior_core::hand::open::open_hand_cached;
    use hoiprior_schemas::Side;

    /// `pads`: digits whose fingerpad must be within 2 mm of the surface; every digit in
    /// `touching` must touch with some part; nothing deeper than 2 mm.
    fn check(g: &Grasp, pads: &[&str], touching: &[&str], what: &str) {
        for name in pads {
            let d = g.digits.iter().find(|d| d.digit == *name).unwrap();
            assert!(d.fingerpad_distance <= 0.002, "{what}: {name} fingerpad at {} m: {:?}", d.fingerpad_distance, g.digits);
        }
        for name in touching {
            assert!(g.digits.iter().any(|d| d.digit == *name && d.touching), "{what}: {name} does not touch: {:?}", g.digits);
        }
        assert!(g.max_penetration <= 0.002, "{what}: penetration {} m", g.max_penetration);
    }

    #[test]
    fn power_grasps_touch_with_the_fingerpads_without_penetrating() {
        let world_from_object = Isometry3::translation(0.4, 0.1, 0.75);
        for side in Side::BOTH {
            let hand = open_hand_cached(side);
            for (kind, height) in [(ObjectKind::Can, 0.06), (ObjectKind::Bottle, 0.08), (ObjectKind::Cylinder, 0.08)] {
                let a = side_approach(&world_from_object, height, std::f64::consts::PI, side);
                let g = synthesize(hand, kind, &world_from_object, &a, GraspStyle::Power, &GraspConfig::default()).expect("grasp");
                // Power grasp: the four fingers' pads on the surface, the thumb bracing (its pad
                // does not always reach round a 5–7 cm cylinder: see the module note).
                check(&g, &["index", "middle", "ring", "little"], &["thumb"], &format!("{side:?} {}", kind.name()));
            }
        }
    }

    #[test]
    fn pinch_grasp_of_a_ball_from_above() {
        let world_from_object = Isometry3::translation(0.3, 0.0, 0.75);
        let hand = open_hand_cached(Side::Right);
        let a = top_approach(&world_from_object, Vector3::new(0.0, 0.0, 0.07), 0.0);
        let g = synthesize(hand, ObjectKind::Ball, &world_from_object, &a, GraspStyle::Pinch, &GraspConfig::default()).expect("grasp");
        check(&g, &["thumb", "index"], &["thumb", "index"], "ball pinch");
    }
}
