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

use crate::LoadedEpisode;
use crate::grasp::{self, Approach, GraspStyle};
use crate::objects::{ObjectKind, SizedObject};
use hoiprior_core::hand::open::open_hand_cached;
use hoiprior_core::hand::{HandModel, HandPose, SkinnedHand};
use hoiprior_core::rng::Lcg;
use hoiprior_schemas::{
    CameraCalibration, CameraModelKind, Episode, EpisodeMeta, ObjectInfo, Pose, SCHEMA_VERSION, Side, SourceFrame, SourceKind,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

mod motion;
mod tracks;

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

/// The objects on the table: their kinds (the first is the target, graspable), the target's
/// scale, the intent, the placements (spaced) and the uids.
struct Layout {
    target_kind: ObjectKind,
    scale: f64,
    target: SizedObject,
    sizes: Vec<SizedObject>,
    intent: &'static str,
    placements: Vec<Isometry3<f64>>,
    uids: Vec<String>,
}

/// Objects on the table, spaced; the first is the target. Draws the kinds, the intent and the
/// placements from `rng`, the target's size from its own stream.
fn layout(rng: &mut Lcg, seed: u64, index: usize, cfg: &SynthConfig) -> Layout {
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
    Layout { target_kind, scale, target, sizes, intent, placements, uids }
}

/// Generate episode `index` of the set with `seed`: the table's objects, the right hand's
/// scripted interaction, the left hand's distraction, the head camera, the noisy tracks, the
/// objects' tracks, then the episode, its truth and (with `render`) its frames.
pub fn generate(seed: u64, index: usize, cfg: &SynthConfig) -> SynthEpisode {
    let mut rng = Lcg::new(seed.wrapping_mul(1_000_003).wrapping_add(index as u64));
    let n = cfg.frames.max(60);
    let dt = 1.0 / cfg.fps;
    let id = episode_id(seed, index);

    // Objects on the table, spaced; the first is the target.
    let Layout { target_kind, scale, target, sizes, intent, placements, uids } = layout(&mut rng, seed, index, cfg);

    // Right hand: rest, reach, close, carry, put down, release, retreat.
    let hand_r: &SkinnedHand = open_hand_cached(Side::Right);
    let hand_l: &SkinnedHand = open_hand_cached(Side::Left);
    let script = motion::RightScript::plan(&mut rng, seed, index, cfg, n, hand_r, target, intent, placements[0]);
    let n = script.n;
    let (right, target_track) = script.track();

    // Left hand: distractor — reach into the air, pause open, come back, idle drift.
    let (left, [p1, p2]) = motion::left_track(cfg, n, dt);

    // Head camera.
    let camera_poses = motion::camera_track(&mut rng, seed, index, cfg, n, dt, script.t_reach0, script.t_touch);

    // Tracks with realistic noise.
    let sec = |s: f64| (s * cfg.fps).round() as usize;
    let grasp_window = script.t_pre.saturating_sub(sec(0.3))..(script.t_release + sec(0.4)).min(n);
    let tracks::Tracks { timestamps, mut hand_tracks, truth_poses, glitch_frames, dropout_frames } =
        tracks::noisy_tracks(&mut rng, cfg, n, dt, grasp_window, [(Side::Left, &left, hand_l), (Side::Right, &right, hand_r)]);

    // Objects: meshes (OBJ text: exact, small) and poses.
    let tracks::Objects { meshes, objects, object_poses, truth_objects } = tracks::objects(&sizes, &uids, &placements, &target_track, n);

    // Contact at the transition, from the exact SDF.
    let g = &script.grasp;
    let contact_fingerpads = g.digits.iter().filter(|d| d.fingerpad_distance <= 0.002).map(|d| d.digit.to_string()).collect();
    let instruction_text = instruction(target_kind, intent, script.region);
    let meta = episode_meta(seed, index, cfg, id.clone(), instruction_text.clone(), intent, &uids[0], objects);
    let episode = Episode {
        meta,
        timestamps_ns: timestamps,
        left: hand_tracks.remove(&Side::Left).unwrap_or_default(),
        right: hand_tracks.remove(&Side::Right).unwrap_or_default(),
        camera_poses,
        camera_frames: vec![None; n],
        object_poses,
    };
    let (t_touch, t_transition, t_release) = (script.t_touch, script.t_transition, script.t_release);
    let truth = Truth {
        schema_version: SCHEMA_VERSION.into(),
        id,
        seed,
        intent: intent.into(),
        instruction: instruction_text,
        target: uids[0].clone(),
        region: script.region.into(),
        style: format!("{:?}", script.style).to_lowercase(),
        target_scale: scale,
        transitions: BTreeMap::from([("right".into(), vec![t_transition]), ("left".into(), vec![])]),
        releases: BTreeMap::from([("right".into(), vec![t_release]), ("left".into(), vec![])]),
        dwells: BTreeMap::from([("right".into(), vec![[t_touch, t_transition]]), ("left".into(), vec![])]),
        pauses: BTreeMap::from([
            ("right".into(), if script.hesitation { vec![[script.t_hover, script.t_hover_end]] } else { vec![] }),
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

/// The episode's metadata: source, world frame, instruction, annotations (intent, target),
/// the head camera's calibration and the objects.
#[allow(clippy::too_many_arguments)]
fn episode_meta(
    seed: u64,
    index: usize,
    cfg: &SynthConfig,
    id: String,
    instruction_text: String,
    intent: &str,
    target_uid: &str,
    objects: Vec<ObjectInfo>,
) -> EpisodeMeta {
    EpisodeMeta {
        schema_version: SCHEMA_VERSION.into(),
        id,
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
        instruction: Some(instruction_text),
        annotations: BTreeMap::from([("intent".to_string(), intent.to_string()), ("target".to_string(), target_uid.to_string())]),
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
    }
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
mod tests;
