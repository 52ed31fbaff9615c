//! Synthetic egocentric episodes with exact ground truth (the episode script of `hoi synth`).
//!
//! One episode: a table (top at [`TABLE_HEIGHT`]), 1–3 objects from [`crate::objects`], a
//! head-mounted pinhole camera drifting like a head, the right hand performing one scripted
//! interaction — reach (minimum-jerk), close onto the object (physical contact from
//! [`crate::grasp`]), lift/carry/rotate with the object attached rigidly, put down, release,
//! retreat — and the left hand as a distractor (reach into the air, pause with an open hand,
//! return); 40 % of the right hand's reaches hesitate mid-air first. Intent (`use` / `hold`) picks the grasp region and style (handle/neck pinch vs body
//! power grasp) and the instruction text. Tracks get realistic noise: keypoint jitter, per-joint
//! confidence, one short glitch and one dropout outside the grasp window.
//!
//! Frames are ray-cast into RGB, depth and instance masks ([`crate::render`]); the EgoDex layout
//! is written by [`crate::egodex_export`]. Deterministic for a seed on every machine
//! ([`hoiprior_core::rng::Lcg`]).

use crate::grasp::{self, Approach, GraspConfig, GraspStyle};
use crate::objects::{ObjectKind, SizedObject};
use crate::{LoadedEpisode, MeshBlob};
use hoiprior_core::frames::pose_from_iso;
use hoiprior_core::hand::open::open_hand_cached;
use hoiprior_core::hand::{HandModel, HandPose, SkinnedHand};
use hoiprior_core::rng::Lcg;
use hoiprior_schemas::{
    CameraCalibration, CameraModelKind, Episode, EpisodeMeta, HandFrame, HandParams, ObjectInfo, Pose, SCHEMA_VERSION, Side, SourceFrame,
    SourceKind,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Height of the table top (m).
pub const TABLE_HEIGHT: f64 = 0.75;

/// Episode settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Frames per episode; raised to what the script needs (about 4.6 s).
    pub frames: usize,
    pub fps: f64,
    pub width: u32,
    pub height: u32,
    /// Keypoint jitter (m, standard deviation).
    pub jitter: f64,
    /// Add one 3-frame, 5 cm glitch and one 4-frame dropout outside the grasp window.
    pub glitches: bool,
    /// Ray-cast RGB, depth and instance masks for every frame.
    pub render: bool,
    /// Let some reaches (40 %) hesitate mid-air before going on to the object.
    pub hesitations: bool,
    /// The target object's size varies per episode: its scale against the kind as built is
    /// drawn uniformly from `[lo, hi]` (recorded in the truth's `target_scale`; distractors stay
    /// as built). `[1, 1]`: every object as built, and the episode is bit-identical to one made
    /// before this option. The grasps hold from 0.95 to 1.25 at least; below about 0.93 the
    /// pinch of a ball loses its thumb or index pad and a cylinder its middle finger
    /// (see [`check_size_range`]).
    pub size_range: [f64; 2],
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            frames: 150,
            fps: 30.0,
            width: 320,
            height: 240,
            jitter: 0.002,
            glitches: true,
            render: true,
            hesitations: true,
            size_range: [1.0, 1.0],
        }
    }
}

/// Ground truth of one episode (`<id>.truth.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub schema_version: String,
    pub id: String,
    pub seed: u64,
    pub intent: String,
    pub instruction: String,
    /// Uid of the grasped object, the grasp region and style.
    pub target: String,
    pub region: String,
    pub style: String,
    /// Scale of the target object against its kind as built (see `SynthConfig::size_range`).
    #[serde(default = "unit_scale")]
    pub target_scale: f64,
    /// Per hand: grasp-transition frames (grasp established, manipulation starts).
    pub transitions: BTreeMap<String, Vec<usize>>,
    /// Per hand: release frames (fingers start opening after the carry).
    pub releases: BTreeMap<String, Vec<usize>>,
    /// Digits whose fingerpad is within 2 mm of the surface at the transition.
    pub contact_fingerpads: Vec<String>,
    /// Deepest hand vertex inside the object at the transition (m).
    pub transition_penetration: f64,
    /// Per object uid: `T_world_from_object` per frame.
    pub object_poses: BTreeMap<String, Vec<Pose>>,
    /// Per hand: true pose parameters per frame (`global` rotation vector, wrist `translation`,
    /// 45 `articulation` values) and clean keypoints (21 × 3).
    pub hand_poses: BTreeMap<String, Vec<TruthHandPose>>,
    /// Per hand: grasp dwells `[touch, transition]` (the hand rests on the object while the
    /// fingers close; a detection inside counts as correct).
    #[serde(default)]
    pub dwells: BTreeMap<String, Vec<[usize; 2]>>,
    /// Per hand: mid-air pauses `[start, end]` with an open hand (not grasps).
    #[serde(default)]
    pub pauses: BTreeMap<String, Vec<[usize; 2]>>,
    /// Frames with an injected glitch / dropout per hand.
    pub glitch_frames: BTreeMap<String, Vec<usize>>,
    pub dropout_frames: BTreeMap<String, Vec<usize>>,
}

/// One hand's true pose at one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthHandPose {
    pub global: [f64; 3],
    pub translation: [f64; 3],
    pub articulation: Vec<f64>,
    pub keypoints: Vec<[f64; 3]>,
}

impl TruthHandPose {
    /// The pose parameters as a [`HandPose`] of the hand model (keypoints left out).
    pub fn pose(&self) -> HandPose {
        HandPose { global: self.global.into(), translation: self.translation.into(), articulation: self.articulation.clone() }
    }
}

fn unit_scale() -> f64 {
    1.0
}

impl Truth {
    /// The grasped object: its kind (from the uid) at its scale; `None` for an unknown uid.
    pub fn target_object(&self) -> Option<SizedObject> {
        ObjectKind::from_uid(&self.target).map(|kind| SizedObject { kind, scale: self.target_scale })
    }
}

/// A generated episode.
#[derive(Debug, Clone)]
pub struct SynthEpisode {
    pub loaded: LoadedEpisode,
    pub truth: Truth,
    /// Encoded frames (empty when rendering is off).
    pub images: Vec<crate::mcap_io::FrameImages>,
}

/// Minimum-jerk profile on [0, 1].
fn min_jerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

fn lerp_iso(a: &Isometry3<f64>, b: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(a.translation.vector.lerp(&b.translation.vector, s)), a.rotation.slerp(&b.rotation, s))
}

fn lerp_vec(a: &[f64], b: &[f64], s: f64) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x + (y - x) * s).collect()
}

fn pose_of(iso: &Isometry3<f64>, art: Vec<f64>) -> HandPose {
    HandPose { global: iso.rotation.scaled_axis(), translation: iso.translation.vector, articulation: art }
}

/// The grasp plan for an object and intent.
fn plan(object: SizedObject, intent: &str, side: Side, world_from_object: &Isometry3<f64>) -> (Approach, GraspStyle, &'static str) {
    use std::f64::consts::PI;
    let toward_body = PI; // approach from the side facing the person (−x)
    let s = object.scale;
    match (object.kind, intent) {
        (ObjectKind::Mug, "use") => {
            // Wrap the fingers round the handle's outer bar from the handle side (+x), fingers
            // horizontal: a hook grasp of a 12 mm bar.
            let target = world_from_object * nalgebra::Point3::from(object.at(Vector3::new(0.07, 0.0, 0.05)));
            let n = world_from_object.rotation * -Vector3::x();
            let sign = if side == Side::Right { 1.0 } else { -1.0 };
            let f = world_from_object.rotation * (Vector3::y() * sign);
            (Approach { target: target.coords, palm_normal: n, finger_dir: f }, GraspStyle::Power, "handle")
        }
        (ObjectKind::Bottle, "use") => (grasp::side_approach(world_from_object, 0.19 * s, toward_body, side), GraspStyle::Pinch, "neck"),
        (ObjectKind::Ball | ObjectKind::Phone | ObjectKind::Spatula | ObjectKind::Bowl, _) => {
            let top = match object.kind {
                ObjectKind::Ball => Vector3::new(0.0, 0.0, 0.07),
                ObjectKind::Phone => Vector3::new(0.0, 0.0, 0.008),
                ObjectKind::Spatula => Vector3::new(-0.06, 0.0, 0.016),
                _ => Vector3::new(-0.075, 0.0, 0.07),
            };
            let style = if intent == "use" { GraspStyle::Pinch } else { GraspStyle::Power };
            let region = match object.kind {
                ObjectKind::Spatula => "handle",
                ObjectKind::Bowl => "rim",
                _ => "body",
            };
            (grasp::top_approach(world_from_object, object.at(top), 0.0), style, region)
        }
        (k, _) => {
            let h = match k {
                ObjectKind::Mug => 0.05,
                ObjectKind::Bottle => 0.08,
                ObjectKind::Box => 0.09,
                ObjectKind::Can => 0.06,
                _ => 0.075,
            };
            (grasp::side_approach(world_from_object, h * s, toward_body, side), GraspStyle::Power, "body")
        }
    }
}

fn instruction(kind: ObjectKind, intent: &str, region: &str) -> String {
    let name = kind.name();
    match (intent, region) {
        ("use", "handle") => format!("pick up the {name} by its handle"),
        ("use", "neck") => format!("grab the {name} by the neck to pour"),
        ("use", _) => format!("pick up the {name} with the fingertips to use it"),
        (_, _) => format!("pick up the {name} and hold it"),
    }
}

/// Why `range` is no valid [`SynthConfig::size_range`] (`None`: it is): both finite, `0.5 ≤ lo
/// ≤ hi ≤ 2` (outside that the scripted grasps and the table layout do not hold).
pub fn check_size_range(range: [f64; 2]) -> Option<String> {
    let [lo, hi] = range;
    if !(lo.is_finite() && hi.is_finite() && 0.5 <= lo && lo <= hi && hi <= 2.0) {
        return Some(format!("size range [{lo}, {hi}]: expected 0.5 ≤ lo ≤ hi ≤ 2 (1, 1: objects as built)"));
    }
    None
}

/// The id of synthetic episode `index` of `seed` (what [`generate`] names it).
pub fn episode_id(seed: u64, index: usize) -> String {
    format!("synth-{seed}-{index:04}")
}

/// Generate episode `index` of the set with `seed`.
pub fn generate(seed: u64, index: usize, cfg: &SynthConfig) -> SynthEpisode {
    let mut rng = Lcg::new(seed.wrapping_mul(1_000_003).wrapping_add(index as u64));
    let n = cfg.frames.max(60);
    let dt = 1.0 / cfg.fps;
    let id = episode_id(seed, index);

    // Objects on the table, spaced; the first is the target.
    let count = 1 + (rng.next_u64() % 3) as usize;
    // Flat or open objects (phone, bowl) are distractors only until their grasps (edge pinch,
    // rim pinch) exist.
    let graspable = [
        ObjectKind::Mug,
        ObjectKind::Bottle,
        ObjectKind::Box,
        ObjectKind::Can,
        ObjectKind::Ball,
        ObjectKind::Cylinder,
        ObjectKind::Spatula,
    ];
    let mut kinds = vec![graspable[(rng.next_u64() % graspable.len() as u64) as usize]];
    while kinds.len() < count {
        let k = ObjectKind::ALL[(rng.next_u64() % ObjectKind::ALL.len() as u64) as usize];
        if !kinds.contains(&k) {
            kinds.push(k);
        }
    }
    let target_kind = kinds[0];
    // The target's size, from its own stream (0: as built, and nothing else changes).
    let mut size_rng = Lcg::new(seed.wrapping_mul(15_485_863).wrapping_add(index as u64).wrapping_add(0x512e));
    let [lo, hi] = cfg.size_range;
    let scale = if hi > lo { lo + (hi - lo) * size_rng.uniform() } else { lo };
    let target = SizedObject { kind: target_kind, scale };
    let sizes: Vec<SizedObject> = kinds.iter().enumerate().map(|(i, &k)| if i == 0 { target } else { k.into() }).collect();
    let intent = if rng.uniform() < 0.5 { "use" } else { "hold" };
    let mut placements: Vec<Isometry3<f64>> = Vec::new();
    for (i, _) in kinds.iter().enumerate() {
        let p = if i == 0 {
            Vector3::new(0.42 + 0.04 * rng.centered(), -0.12 + 0.06 * rng.centered(), TABLE_HEIGHT)
        } else {
            Vector3::new(0.5 + 0.05 * rng.centered(), 0.12 * i as f64 + 0.04 * rng.centered(), TABLE_HEIGHT)
        };
        placements.push(Isometry3::from_parts(Translation3::from(p), UnitQuaternion::identity()));
    }
    let uids: Vec<String> = kinds.iter().enumerate().map(|(i, k)| format!("{}-{i}", k.name())).collect();

    // Right hand: rest, reach, close, carry, put down, release, retreat.
    let hand_r: &SkinnedHand = open_hand_cached(Side::Right);
    let hand_l: &SkinnedHand = open_hand_cached(Side::Left);
    let obj0 = placements[0];
    let (approach, style, region) = plan(target, intent, Side::Right, &obj0);
    let g = grasp::synthesize(hand_r, target, &obj0, &approach, style, &GraspConfig::default())
        .expect("synthetic objects are always reachable");
    let grasp_iso = g.pose.world_from_wrist();
    let pre_iso = Isometry3::from_parts(Translation3::from(grasp_iso.translation.vector - approach.palm_normal * 0.08), grasp_iso.rotation);
    let rest_r = Isometry3::from_parts(Translation3::new(0.15, -0.22, 0.9), UnitQuaternion::from_euler_angles(0.0, 0.4, 0.3));
    let open = vec![0.0; 45];
    let preshape = lerp_vec(&open, &g.pose.articulation, 0.35);
    let sec = |s: f64| (s * cfg.fps).round() as usize;
    let t_reach0 = sec(0.5) + (rng.next_u64() % 6) as usize;
    // Some reaches hesitate: the open hand stops mid-air off the straight path, then goes on
    // (a speed minimum with a direction change that is not a grasp). Drawn from its own stream
    // so the rest of the episode does not depend on it.
    let mut hes_rng = Lcg::new(seed.wrapping_mul(7_919).wrapping_add(index as u64).wrapping_add(0x5eed));
    let hesitation = cfg.hesitations && hes_rng.uniform() < 0.4;
    let hover = Isometry3::from_parts(
        Translation3::from(
            rest_r.translation.vector.lerp(&pre_iso.translation.vector, 0.5)
                + Vector3::new(0.0, -0.06 * hes_rng.uniform(), 0.08 + 0.04 * hes_rng.uniform()),
        ),
        rest_r.rotation.slerp(&pre_iso.rotation, 0.5),
    );
    let (t_hover, t_hover_end) = if hesitation { (t_reach0 + sec(0.45), t_reach0 + sec(0.75)) } else { (t_reach0, t_reach0) };
    let t_pre = t_hover_end + if hesitation { sec(0.6) } else { sec(0.9) };
    // The reach to the pre-grasp pose, lifted by `arc` (m) at its middle (zero rate at both
    // ends). A person reaching for a mug's handle on the far side goes over the mug, not
    // through it: when the straight reach would pass the hand through the target, the arc is
    // the lowest, in 2 cm steps up to 30 cm, that keeps every frame 5 mm clear of it. Straight
    // reaches that stay outside are left as they are (and the episode bit-identical).
    let reach_from = if hesitation { hover } else { rest_r };
    let reach = |f: usize, arc: f64| -> (Isometry3<f64>, Vec<f64>) {
        let s = min_jerk((f - t_hover_end) as f64 / (t_pre - t_hover_end) as f64);
        let mut iso = lerp_iso(&reach_from, &pre_iso, s);
        iso.translation.vector.z += arc * 4.0 * s * (1.0 - s);
        (iso, lerp_vec(&open, &preshape, s))
    };
    let reach_clearance = |arc: f64| -> f64 {
        (t_hover_end..t_pre)
            .map(|f| {
                let (iso, art) = reach(f, arc);
                grasp::clearance(hand_r, target, &obj0, &pose_of(&iso, art))
            })
            .fold(f64::INFINITY, f64::min)
    };
    let arc = if reach_clearance(0.0) >= 0.0 {
        0.0
    } else {
        (1..=15).map(|k| 0.02 * k as f64).find(|&a| reach_clearance(a) >= 0.005).unwrap_or(0.3)
    };
    let t_touch = t_pre + sec(0.4);
    let t_transition = t_touch + sec(0.25);
    let t_lift_end = t_transition + sec(0.6);
    let t_carry_end = t_lift_end + sec(0.6);
    let t_down = t_carry_end + sec(0.5);
    let t_release = t_down + sec(0.1);
    let t_open_end = t_release + sec(0.3);
    // The script needs the release and the opening inside the episode.
    let n = n.max(t_open_end + sec(0.3));
    let t_retreat_end = (t_open_end + sec(0.8)).min(n - 1);
    let carry_offset = Vector3::new(0.02, 0.12, 0.0);
    let lift = Vector3::new(0.0, 0.0, 0.12);
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.35);
    let hand_from_object = grasp_iso.inverse() * obj0;
    let mut right = Vec::with_capacity(n);
    let mut target_track = Vec::with_capacity(n);
    for f in 0..n {
        let (iso, art) = if f < t_reach0 {
            (rest_r, open.clone())
        } else if f < t_hover {
            let s = min_jerk((f - t_reach0) as f64 / (t_hover - t_reach0) as f64);
            (lerp_iso(&rest_r, &hover, s), open.clone())
        } else if f < t_hover_end {
            (hover, open.clone())
        } else if f < t_pre {
            reach(f, arc)
        } else if f < t_touch {
            let s = min_jerk((f - t_pre) as f64 / (t_touch - t_pre) as f64);
            (lerp_iso(&pre_iso, &grasp_iso, s), preshape.clone())
        } else if f < t_transition {
            let s = min_jerk((f - t_touch) as f64 / (t_transition - t_touch) as f64);
            (grasp_iso, lerp_vec(&preshape, &g.pose.articulation, s))
        } else if f < t_down {
            // Carry: lift, move and turn, put down.
            let (dp, rot) = if f < t_lift_end {
                let s = min_jerk((f - t_transition) as f64 / (t_lift_end - t_transition) as f64);
                (lift * s, UnitQuaternion::identity().slerp(&yaw, s * 0.3))
            } else if f < t_carry_end {
                let s = min_jerk((f - t_lift_end) as f64 / (t_carry_end - t_lift_end) as f64);
                (lift + carry_offset * s, UnitQuaternion::identity().slerp(&yaw, 0.3 + 0.7 * s))
            } else {
                let s = min_jerk((f - t_carry_end) as f64 / (t_down - t_carry_end) as f64);
                (lift * (1.0 - s) + carry_offset, yaw)
            };
            // Rotate about the object's base centre so the object stays upright.
            let pivot = obj0.translation.vector;
            let moved = Isometry3::from_parts(Translation3::from(pivot + dp), rot)
                * Isometry3::from_parts(Translation3::from(-pivot), UnitQuaternion::identity())
                * grasp_iso;
            (moved, g.pose.articulation.clone())
        } else if f < t_open_end {
            let s = min_jerk((f - t_down) as f64 / (t_open_end - t_down) as f64);
            let placed = right.last().map(HandPose::world_from_wrist).unwrap_or(grasp_iso);
            let art = if f < t_release { g.pose.articulation.clone() } else { lerp_vec(&g.pose.articulation, &preshape, s) };
            (placed, art)
        } else {
            let start = right.get(t_open_end.saturating_sub(1)).map(HandPose::world_from_wrist).unwrap_or(grasp_iso);
            let backed = Isometry3::from_parts(Translation3::from(start.translation.vector - approach.palm_normal * 0.08), start.rotation);
            let s = min_jerk((f - t_open_end) as f64 / (t_retreat_end.max(t_open_end + 1) - t_open_end) as f64);
            let iso = if s < 0.5 { lerp_iso(&start, &backed, s * 2.0) } else { lerp_iso(&backed, &rest_r, (s - 0.5) * 2.0) };
            (iso, lerp_vec(&preshape, &open, s))
        };
        let pose = pose_of(&iso, art);
        // The object rides with the hand between the transition and the release.
        let obj = if f >= t_transition && f < t_release {
            pose.world_from_wrist() * hand_from_object
        } else if f >= t_release {
            *target_track.last().unwrap_or(&obj0)
        } else {
            obj0
        };
        target_track.push(obj);
        right.push(pose);
    }

    // Left hand: distractor — reach into the air, pause open, come back, idle drift.
    let rest_l = Isometry3::from_parts(Translation3::new(0.12, 0.25, 0.88), UnitQuaternion::from_euler_angles(0.0, 0.4, -0.3));
    let air = Isometry3::from_parts(Translation3::new(0.35, 0.28, 0.98), UnitQuaternion::from_euler_angles(0.2, 0.5, -0.2));
    let (p0, p1, p2) = (sec(1.0), sec(1.8), sec(2.6));
    let left: Vec<HandPose> = (0..n)
        .map(|f| {
            let drift =
                Vector3::new(0.004 * (f as f64 * dt * 1.3).sin(), 0.003 * (f as f64 * dt * 0.9).cos(), 0.002 * (f as f64 * dt * 2.1).sin());
            let iso = if f < p0 {
                rest_l
            } else if f < p1 {
                lerp_iso(&rest_l, &air, min_jerk((f - p0) as f64 / (p1 - p0) as f64))
            } else if f < p2 {
                air
            } else {
                lerp_iso(&air, &rest_l, min_jerk((f - p2) as f64 / sec(0.8) as f64))
            };
            let iso = Isometry3::from_parts(Translation3::from(iso.translation.vector + drift), iso.rotation);
            pose_of(&iso, vec![0.0; 45])
        })
        .collect();

    // Head camera: above and behind the table edge, looking down at the table, drifting; the
    // head leans in toward the table as the hand reaches (5–9 cm forward, 2–4 cm down, a few cm
    // sideways), as people do: translation of a few centimetres, no orbit around the object.
    let cam_phase = rng.uniform() * 6.0;
    let mut head_rng = Lcg::new(seed.wrapping_mul(104_729).wrapping_add(index as u64).wrapping_add(0x4ead));
    let lean = Vector3::new(0.05 + 0.04 * head_rng.uniform(), 0.04 * head_rng.centered(), -0.02 - 0.02 * head_rng.uniform());
    let (lean0, lean1) = (t_reach0.saturating_sub(sec(0.3)), t_touch);
    let camera_poses: Vec<Option<Pose>> = (0..n)
        .map(|f| {
            let t = f as f64 * dt;
            let s_lean = if f >= lean1 { 1.0 } else { min_jerk(f.saturating_sub(lean0) as f64 / (lean1 - lean0).max(1) as f64) };
            let pos =
                Vector3::new(-0.05 + 0.02 * (0.3 * t + cam_phase).sin(), 0.01 * (0.5 * t).sin(), 1.45 + 0.01 * (0.7 * t + cam_phase).cos())
                    + lean * s_lean;
            // OpenCV camera: z forward, pitched 50° down toward +x, small yaw/roll wobble.
            let look = UnitQuaternion::from_euler_angles(0.02 * (0.9 * t).sin(), 0.0, 0.03 * (0.4 * t + cam_phase).sin());
            let base = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_2)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2 - 0.87);
            Some(pose_from_iso(&Isometry3::from_parts(Translation3::from(pos), look * base)))
        })
        .collect();

    // Tracks with realistic noise.
    let grasp_window = t_pre.saturating_sub(sec(0.3))..(t_release + sec(0.4)).min(n);
    let mut glitch_frames: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let mut dropout_frames: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let timestamps: Vec<i64> = (0..n).map(|f| (f as f64 * dt * 1e9).round() as i64).collect();
    let mut hand_tracks: BTreeMap<Side, Vec<HandFrame>> = BTreeMap::new();
    let mut truth_poses: BTreeMap<String, Vec<TruthHandPose>> = BTreeMap::new();
    for (side, poses, model) in [(Side::Left, &left, hand_l), (Side::Right, &right, hand_r)] {
        let pick = |rng: &mut Lcg, len: usize| -> Vec<usize> {
            for _ in 0..50 {
                let s = (rng.next_u64() % (n - len) as u64) as usize;
                if (s..s + len).all(|f| !grasp_window.contains(&f) && f > 2) {
                    return (s..s + len).collect();
                }
            }
            vec![]
        };
        let glitch = if cfg.glitches { pick(&mut rng, 3) } else { vec![] };
        let dropout = if cfg.glitches { pick(&mut rng, 4).into_iter().filter(|f| !glitch.contains(f)).collect() } else { vec![] };
        let offset = Vector3::new(0.05 * rng.centered().signum(), 0.03, 0.0);
        let mut frames = Vec::with_capacity(n);
        let mut truth_list = Vec::with_capacity(n);
        for (f, pose) in poses.iter().enumerate() {
            let k = model.keypoints(pose);
            truth_list.push(TruthHandPose {
                global: pose.global.into(),
                translation: pose.translation.into(),
                articulation: pose.articulation.clone(),
                keypoints: k.iter().map(|p| [p.x, p.y, p.z]).collect(),
            });
            let t = timestamps[f];
            if dropout.contains(&f) {
                frames.push(HandFrame::missing(t, side));
                continue;
            }
            let mut hf = HandFrame::missing(t, side);
            for (i, p) in k.iter().enumerate() {
                let mut q = p + Vector3::new(rng.gauss(cfg.jitter), rng.gauss(cfg.jitter), rng.gauss(cfg.jitter));
                if glitch.contains(&f) {
                    q += offset;
                }
                hf.keypoints[i] = Some([q.x, q.y, q.z]);
                let tip = matches!(i, 4 | 8 | 12 | 16 | 20);
                hf.confidence[i] = (if tip { 0.8 } else { 0.93 } + 0.06 * rng.centered()) as f32;
            }
            hf.wrist = Some(pose_from_iso(&pose.world_from_wrist()));
            hf.params = Some(HandParams::Mano { pose: pose.articulation.clone(), betas: vec![], pca: false });
            frames.push(hf);
        }
        glitch_frames.insert(side.as_str().into(), glitch);
        dropout_frames.insert(side.as_str().into(), dropout);
        hand_tracks.insert(side, frames);
        truth_poses.insert(side.as_str().into(), truth_list);
    }

    // Objects: meshes (OBJ text: exact, small) and poses.
    let mut meshes = Vec::new();
    let mut objects = Vec::new();
    let mut object_poses: BTreeMap<String, Vec<Option<Pose>>> = BTreeMap::new();
    let mut truth_objects: BTreeMap<String, Vec<Pose>> = BTreeMap::new();
    for (i, (object, uid)) in sizes.iter().zip(&uids).enumerate() {
        let kind = object.kind;
        let mesh = object.mesh();
        let bytes = mesh.to_obj().into_bytes();
        objects.push(ObjectInfo {
            uid: uid.clone(),
            name: kind.name().into(),
            mesh: Some(crate::mesh_ref(&mesh, format!("attachment:mesh/{uid}.obj"), "obj", &bytes)),
            mesh_missing_reason: None,
        });
        meshes.push(MeshBlob { uid: uid.clone(), format: "obj".into(), bytes });
        let track: Vec<Pose> =
            if i == 0 { target_track.iter().map(pose_from_iso).collect() } else { vec![pose_from_iso(&placements[i]); n] };
        object_poses.insert(uid.clone(), track.iter().copied().map(Some).collect());
        truth_objects.insert(uid.clone(), track);
    }

    // Contact at the transition, from the exact SDF.
    let contact_fingerpads = g.digits.iter().filter(|d| d.fingerpad_distance <= 0.002).map(|d| d.digit.to_string()).collect();
    let instruction_text = instruction(target_kind, intent, region);
    let meta = EpisodeMeta {
        schema_version: SCHEMA_VERSION.into(),
        id: id.clone(),
        source: SourceKind::Synthetic,
        source_path: format!("synth:seed={seed},index={index}"),
        source_frame: SourceFrame {
            name: "synthetic_world".into(),
            up_axis: "+z".into(),
            units: "m".into(),
            world_from_source: Pose::IDENTITY,
            note: "generated in our world frame".into(),
        },
        fps: cfg.fps,
        instruction: Some(instruction_text.clone()),
        annotations: BTreeMap::from([("intent".to_string(), intent.to_string()), ("target".to_string(), uids[0].clone())]),
        cameras: vec![CameraCalibration {
            id: "main".into(),
            label: "synthetic-head".into(),
            model: CameraModelKind::Pinhole,
            width: cfg.width,
            height: cfg.height,
            fx: 0.9 * cfg.width as f64,
            fy: 0.9 * cfg.width as f64,
            cx: cfg.width as f64 / 2.0,
            cy: cfg.height as f64 / 2.0,
            distortion: vec![],
            device_from_camera: None,
        }],
        objects,
        hand_source: "open_default".into(),
        warnings: vec![],
    };
    let episode = Episode {
        meta,
        timestamps_ns: timestamps,
        left: hand_tracks.remove(&Side::Left).unwrap_or_default(),
        right: hand_tracks.remove(&Side::Right).unwrap_or_default(),
        camera_poses,
        camera_frames: vec![None; n],
        object_poses,
    };
    let truth = Truth {
        schema_version: SCHEMA_VERSION.into(),
        id,
        seed,
        intent: intent.into(),
        instruction: instruction_text,
        target: uids[0].clone(),
        region: region.into(),
        style: format!("{style:?}").to_lowercase(),
        target_scale: scale,
        transitions: BTreeMap::from([("right".into(), vec![t_transition]), ("left".into(), vec![])]),
        releases: BTreeMap::from([("right".into(), vec![t_release]), ("left".into(), vec![])]),
        dwells: BTreeMap::from([("right".into(), vec![[t_touch, t_transition]]), ("left".into(), vec![])]),
        pauses: BTreeMap::from([
            ("right".into(), if hesitation { vec![[t_hover, t_hover_end]] } else { vec![] }),
            ("left".into(), vec![[p1, p2]]),
        ]),
        contact_fingerpads,
        transition_penetration: g.max_penetration,
        object_poses: truth_objects,
        hand_poses: truth_poses,
        glitch_frames,
        dropout_frames,
    };
    let images = if cfg.render { render_episode(&episode, &sizes, hand_l, hand_r, &left, &right) } else { vec![] };
    SynthEpisode { loaded: LoadedEpisode { episode, meshes }, truth, images }
}

/// Ray-cast every frame of a generated episode (objects, both posed hands, the table).
fn render_episode(
    episode: &Episode,
    objects: &[SizedObject],
    hand_l: &SkinnedHand,
    hand_r: &SkinnedHand,
    left: &[HandPose],
    right: &[HandPose],
) -> Vec<crate::mcap_io::FrameImages> {
    use crate::render::{self, SceneMesh};
    use hoiprior_core::frames::iso_from_pose;
    let cam = &episode.meta.cameras[0];
    let k = render::Intrinsics { width: cam.width, height: cam.height, fx: cam.fx, fy: cam.fy, cx: cam.cx, cy: cam.cy };
    let table = render::Table { z: TABLE_HEIGHT, x: [0.1, 0.9], y: [-0.6, 0.6] };
    let palette = [[0.85, 0.25, 0.2], [0.2, 0.55, 0.85], [0.3, 0.75, 0.35]];
    let mut objects: Vec<SceneMesh> = objects
        .iter()
        .enumerate()
        .filter_map(|(i, object)| {
            let m = object.mesh();
            SceneMesh::new(&m.vertices, &m.triangles, Isometry3::identity(), render::MASK_OBJECT0 + i as u8, palette[i % 3])
        })
        .collect();
    let uids: Vec<&String> = episode.object_poses.keys().collect();
    let mut out = Vec::with_capacity(episode.len());
    for f in 0..episode.len() {
        for (i, o) in objects.iter_mut().enumerate() {
            // object_poses is keyed by uid (sorted); find this object's track by its index suffix.
            let uid = uids.iter().find(|u| u.ends_with(&format!("-{i}"))).expect("object track");
            if let Some(Some(p)) = episode.object_poses[*uid].get(f) {
                o.world_from_mesh = iso_from_pose(p);
            }
        }
        let mut meshes: Vec<SceneMesh> = Vec::with_capacity(objects.len() + 2);
        for (hand, poses, id) in [(hand_l, left, render::MASK_LEFT_HAND), (hand_r, right, render::MASK_RIGHT_HAND)] {
            let v: Vec<[f64; 3]> = hand.vertices(&poses[f]).iter().map(|p| [p.x, p.y, p.z]).collect();
            if let Some(m) = SceneMesh::new(&v, &hand.faces, Isometry3::identity(), id, [0.93, 0.76, 0.64]) {
                meshes.push(m);
            }
        }
        let cam_pose = episode.camera_poses[f].map(|p| iso_from_pose(&p)).unwrap_or_else(Isometry3::identity);
        let all: Vec<&SceneMesh> = objects.iter().chain(meshes.iter()).collect();
        let r = render::render_refs(&cam_pose, &k, &table, &all);
        out.push(crate::mcap_io::FrameImages {
            rgb_png: render::png8(r.width, r.height, 3, &r.rgb),
            depth_png: render::png_depth_mm(r.width, r.height, &r.depth),
            mask_png: render::png8(r.width, r.height, 1, &r.mask),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use hoiprior_core::frames::iso_from_pose;

    #[test]
    fn reaches_stay_outside_the_target() {
        // Seed 11 draws mugs grasped by the handle on the far side (episodes 0 and 15), whose
        // straight reach went through the mug; the others reach straight.
        // Also at other sizes (the reach is planned against the scaled target).
        let plain = SynthConfig { render: false, ..Default::default() };
        let sized = SynthConfig { size_range: [0.95, 1.25], ..plain.clone() };
        let hand = open_hand_cached(Side::Right);
        let cases = (0..20).map(|i| (11, i, &plain)).chain((0..8).map(|i| (7, i, &plain))).chain((0..20).map(|i| (11, i, &sized)));
        for (seed, index, cfg) in cases {
            let t = generate(seed, index, cfg).truth;
            let kind = t.target_object().expect("a synthetic uid");
            let object = iso_from_pose(&t.object_poses[&t.target][0]);
            let [touch, _] = t.dwells["right"][0];
            let worst = (0..touch)
                .map(|f| (grasp::clearance(hand, kind, &object, &t.hand_poses["right"][f].pose()), f))
                .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a });
            assert!(
                worst.0 > 0.0,
                "{}: the hand is {:.2} mm inside {} at frame {} of the approach",
                t.id,
                -1e3 * worst.0,
                t.target,
                worst.1
            );
        }
    }

    #[test]
    fn episodes_are_deterministic_and_physically_consistent() {
        let cfg = SynthConfig { render: false, ..Default::default() };
        for index in 0..16 {
            let a = generate(7, index, &cfg);
            let b = generate(7, index, &cfg);
            assert_eq!(a.truth, b.truth, "deterministic for a seed");
            let t = &a.truth;
            let tr = t.transitions["right"][0];
            let rel = t.releases["right"][0];
            assert!(tr < rel && rel < a.loaded.episode.len(), "{}: transition {tr}, release {rel}", t.id);
            let [touch, end] = t.dwells["right"][0];
            assert!(touch < end && end == tr, "{}: dwell {touch}..{end} ends at the transition {tr}", t.id);
            for [p0, p1] in &t.pauses["right"] {
                assert!(p1 < &touch && p0 < p1, "{}: the hesitation comes before the grasp", t.id);
            }
            // Contact at the transition: the grasp touches with fingerpads, without penetration.
            assert!(t.contact_fingerpads.len() >= 2, "{}: contacts {:?}", t.id, t.contact_fingerpads);
            assert!(t.transition_penetration <= 0.002, "{}: penetration {}", t.id, t.transition_penetration);
            // The object does not move before the grasp, and moves during the carry.
            let track = &t.object_poses[&t.target];
            for f in 0..tr {
                assert_eq!(track[f], track[0], "{}: object moved at frame {f}", t.id);
            }
            let lifted = iso_from_pose(&track[(tr + rel) / 2]).translation.vector - iso_from_pose(&track[0]).translation.vector;
            assert!(lifted.norm() > 0.05, "{}: object should move with the hand", t.id);
            // The hand at the transition is exactly the synthesized grasp (keypoints are stored).
            assert_eq!(t.hand_poses["right"][tr].keypoints.len(), 21);
            // Noise: glitches and dropouts stay outside the grasp window.
            for f in t.glitch_frames["right"].iter().chain(&t.dropout_frames["right"]) {
                assert!(*f + 5 < tr || *f > rel, "{}: corruption at {f} near the grasp ({tr}..{rel})", t.id);
            }
        }
    }

    #[test]
    fn sized_targets_are_grasped_and_their_meshes_scaled() {
        let plain = SynthConfig { render: false, ..Default::default() };
        let sized = SynthConfig { size_range: [0.95, 1.25], ..plain.clone() };
        let mut scales = Vec::new();
        for index in 0..24 {
            let a = generate(5, index, &sized);
            let t = &a.truth;
            assert!((0.95..=1.25).contains(&t.target_scale), "{}: scale {}", t.id, t.target_scale);
            scales.push(t.target_scale);
            // The same grasp checks as for objects as built (the mug's handle is hooked by the
            // fingers' sides, not their pads, at any size: `contacts` is empty for it).
            let hook = t.region == "handle" && t.target.starts_with("mug");
            assert!(hook || t.contact_fingerpads.len() >= 2, "{} (scale {:.3}): contacts {:?}", t.id, t.target_scale, t.contact_fingerpads);
            assert!(t.transition_penetration <= 0.002, "{}: penetration {}", t.id, t.transition_penetration);
            // The recorded mesh is the kind's mesh scaled; the truth names it.
            let object = t.target_object().unwrap();
            let blob = a.loaded.meshes.iter().find(|m| m.uid == t.target).unwrap();
            let mesh = hoiprior_core::mesh::TriMesh::from_obj(std::str::from_utf8(&blob.bytes).unwrap()).unwrap();
            let built = object.kind.mesh();
            let ratio = (mesh.signed_volume() / built.signed_volume()).cbrt();
            assert!((ratio - t.target_scale).abs() < 1e-6, "{}: mesh scaled by {ratio}, truth says {}", t.id, t.target_scale);
            // The size is drawn from its own stream: the task and the scene are those of the
            // episode made without it.
            if index < 4 {
                let b = generate(5, index, &plain).truth;
                assert_eq!(b.target_scale, 1.0);
                assert_eq!((&b.target, &b.intent, &b.instruction), (&t.target, &t.intent, &t.instruction));
                assert_eq!(b.object_poses[&b.target][0], t.object_poses[&t.target][0]);
            }
        }
        let spread = scales.iter().copied().fold(f64::NEG_INFINITY, f64::max) - scales.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(spread > 0.2, "scales {scales:?}");
        assert!(check_size_range([0.95, 1.25]).is_none() && check_size_range([1.0, 1.0]).is_none());
        for bad in [[1.2, 1.0], [0.0, 1.0], [1.0, 3.0], [f64::NAN, 1.0]] {
            assert!(check_size_range(bad).is_some(), "{bad:?}");
        }
    }

    #[test]
    fn egodex_layout_reads_back_to_the_same_tracks() {
        let ep = generate(4, 1, &SynthConfig { frames: 60, render: false, ..Default::default() });
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("synthetic");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("1.hdf5");
        crate::egodex_export::write_hdf5(&ep.loaded.episode, &path).unwrap();
        let back = crate::egodex::read(&path).unwrap().episode;
        let src = &ep.loaded.episode;
        assert_eq!(back.len(), src.len());
        assert_eq!(back.meta.instruction, src.meta.instruction);
        for side in Side::BOTH {
            for (a, b) in src.hand(side).iter().zip(back.hand(side)) {
                if !a.is_valid() {
                    assert!(b.confidence.iter().all(|c| *c == 0.0), "a dropout reads back with confidence 0");
                    continue;
                }
                for (p, q) in a.keypoints.iter().zip(&b.keypoints) {
                    let (p, q) = (p.unwrap(), q.unwrap());
                    let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
                    assert!(d < 1e-5, "{side:?}: keypoint moved by {d} m through the EgoDex layout");
                }
            }
        }
        for (a, b) in src.camera_poses.iter().zip(&back.camera_poses) {
            let (a, b) = (iso_from_pose(&a.unwrap()), iso_from_pose(&b.unwrap()));
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-5 && a.rotation.angle_to(&b.rotation) < 1e-5);
        }
    }

    #[test]
    fn mcap_round_trip_reports_frames_and_hands() {
        let ep = generate(3, 0, &SynthConfig { frames: 60, width: 80, height: 60, ..Default::default() });
        let n = ep.loaded.episode.len();
        assert!((60..=150).contains(&n), "the script needs about 4.6 s: {n} frames");
        assert_eq!(ep.images.len(), n);
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join(format!("{}.mcap", ep.truth.id));
        crate::mcap_io::write_episode_file_with_images(&ep.loaded, &ep.images, &path).unwrap();
        let r = crate::inspect::inspect(&path).unwrap();
        assert_eq!(r.frames, n);
        assert_eq!(r.origin, SourceKind::Synthetic);
        let dropped = ep.truth.dropout_frames["right"].len();
        assert_eq!(r.hands["right"].valid_frames, n - dropped);
        assert_eq!(r.camera.as_ref().unwrap().image_frames, n, "every frame references its rendered image");
        assert_eq!(r.objects.len(), ep.loaded.episode.meta.objects.len());
        assert!(r.objects.iter().all(|o| o.mesh.as_ref().is_some_and(|m| m.watertight)));
    }
}
