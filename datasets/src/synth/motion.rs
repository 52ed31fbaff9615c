//! The scripted motion of a synthetic episode: the right hand's interaction (reach, close,
//! carry, put down, release, retreat, with the target riding on it), the left hand's
//! distractor reach into the air, and the head camera's drift and lean.

use super::{lerp_iso, lerp_vec, min_jerk, pose_of};
use crate::grasp::{self, Approach, GraspConfig, GraspStyle};
use crate::objects::SizedObject;
use crate::synth::SynthConfig;
use hoiprior_core::frames::pose_from_iso;
use hoiprior_core::hand::{HandPose, SkinnedHand};
use hoiprior_core::rng::Lcg;
use hoiprior_schemas::{Pose, Side};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// The reach to the pre-grasp pose: from `from` (rest, or the hover point of a hesitation)
/// between frames `t_hover_end` and `t_pre`, the fingers opening from `open` to `preshape`.
pub(super) struct Reach {
    from: Isometry3<f64>,
    pre_iso: Isometry3<f64>,
    pub(super) open: Vec<f64>,
    pub(super) preshape: Vec<f64>,
    t_hover_end: usize,
    t_pre: usize,
}

impl Reach {
    /// The wrist and articulation at frame `f` of the reach, lifted by `arc` (m) at its middle
    /// (zero rate at both ends).
    fn at(&self, f: usize, arc: f64) -> (Isometry3<f64>, Vec<f64>) {
        let s = min_jerk((f - self.t_hover_end) as f64 / (self.t_pre - self.t_hover_end) as f64);
        let mut iso = lerp_iso(&self.from, &self.pre_iso, s);
        iso.translation.vector.z += arc * 4.0 * s * (1.0 - s);
        (iso, lerp_vec(&self.open, &self.preshape, s))
    }
}

/// The right hand's scripted interaction: the grasp, the poses it passes through, and the
/// frames where each phase ends.
pub(super) struct RightScript {
    pub(super) grasp: grasp::Grasp,
    pub(super) approach: Approach,
    pub(super) style: GraspStyle,
    pub(super) region: &'static str,
    obj0: Isometry3<f64>,
    grasp_iso: Isometry3<f64>,
    rest_r: Isometry3<f64>,
    hover: Isometry3<f64>,
    reach: Reach,
    /// Lift of the reach's arc (m) that keeps the hand out of the target.
    arc: f64,
    pub(super) hesitation: bool,
    pub(super) t_reach0: usize,
    pub(super) t_hover: usize,
    pub(super) t_hover_end: usize,
    pub(super) t_pre: usize,
    pub(super) t_touch: usize,
    pub(super) t_transition: usize,
    t_lift_end: usize,
    t_carry_end: usize,
    t_down: usize,
    pub(super) t_release: usize,
    t_open_end: usize,
    t_retreat_end: usize,
    /// Frames of the episode (raised so the release and the opening fit).
    pub(super) n: usize,
}

impl RightScript {
    /// Plan the right hand's interaction with `target` at `obj0`: the grasp for `intent`, the
    /// rest and pre-grasp poses, the hesitation (from its own stream), the reach's arc, and the
    /// phase timing. Draws the reach's start from `rng`.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn plan(
        rng: &mut Lcg,
        seed: u64,
        index: usize,
        cfg: &SynthConfig,
        n: usize,
        hand_r: &SkinnedHand,
        target: SizedObject,
        intent: &str,
        obj0: Isometry3<f64>,
    ) -> RightScript {
        let (approach, style, region) = super::plan(target, intent, Side::Right, &obj0);
        let g = grasp::synthesize(hand_r, target, &obj0, &approach, style, &GraspConfig::default())
            .expect("synthetic objects are always reachable");
        let grasp_iso = g.pose.world_from_wrist();
        let pre_iso =
            Isometry3::from_parts(Translation3::from(grasp_iso.translation.vector - approach.palm_normal * 0.08), grasp_iso.rotation);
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
        let reach = Reach { from: reach_from, pre_iso, open, preshape, t_hover_end, t_pre };
        let reach_clearance = |arc: f64| -> f64 {
            (t_hover_end..t_pre)
                .map(|f| {
                    let (iso, art) = reach.at(f, arc);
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
        RightScript {
            grasp: g,
            approach,
            style,
            region,
            obj0,
            grasp_iso,
            rest_r,
            hover,
            reach,
            arc,
            hesitation,
            t_reach0,
            t_hover,
            t_hover_end,
            t_pre,
            t_touch,
            t_transition,
            t_lift_end,
            t_carry_end,
            t_down,
            t_release,
            t_open_end,
            t_retreat_end,
            n,
        }
    }

    /// The right hand's pose at every frame, and the target's `T_world_from_object` (riding
    /// with the hand between the transition and the release).
    pub(super) fn track(&self) -> (Vec<HandPose>, Vec<Isometry3<f64>>) {
        let RightScript {
            grasp: ref g,
            ref approach,
            obj0,
            grasp_iso,
            rest_r,
            hover,
            arc,
            t_reach0,
            t_hover,
            t_hover_end,
            t_pre,
            t_touch,
            t_transition,
            t_lift_end,
            t_carry_end,
            t_down,
            t_release,
            t_open_end,
            t_retreat_end,
            n,
            ..
        } = *self;
        let (open, preshape) = (&self.reach.open, &self.reach.preshape);
        let pre_iso = self.reach.pre_iso;
        let reach = |f: usize, arc: f64| self.reach.at(f, arc);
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
                (grasp_iso, lerp_vec(preshape, &g.pose.articulation, s))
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
                let art = if f < t_release { g.pose.articulation.clone() } else { lerp_vec(&g.pose.articulation, preshape, s) };
                (placed, art)
            } else {
                let start = right.get(t_open_end.saturating_sub(1)).map(HandPose::world_from_wrist).unwrap_or(grasp_iso);
                let backed =
                    Isometry3::from_parts(Translation3::from(start.translation.vector - approach.palm_normal * 0.08), start.rotation);
                let s = min_jerk((f - t_open_end) as f64 / (t_retreat_end.max(t_open_end + 1) - t_open_end) as f64);
                let iso = if s < 0.5 { lerp_iso(&start, &backed, s * 2.0) } else { lerp_iso(&backed, &rest_r, (s - 0.5) * 2.0) };
                (iso, lerp_vec(preshape, open, s))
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
        (right, target_track)
    }
}

/// The left hand, a distractor: reach into the air, pause open, come back, idle drift. Its
/// pose at every frame, and the mid-air pause `[start, end]` (an open hand, not a grasp).
pub(super) fn left_track(cfg: &SynthConfig, n: usize, dt: f64) -> (Vec<HandPose>, [usize; 2]) {
    let sec = |s: f64| (s * cfg.fps).round() as usize;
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
    (left, [p1, p2])
}

/// Head camera: above and behind the table edge, looking down at the table, drifting; the
/// head leans in toward the table as the hand reaches (5–9 cm forward, 2–4 cm down, a few cm
/// sideways), as people do: translation of a few centimetres, no orbit around the object.
/// Draws the drift's phase from `rng`, the lean from its own stream.
#[allow(clippy::too_many_arguments)]
pub(super) fn camera_track(
    rng: &mut Lcg,
    seed: u64,
    index: usize,
    cfg: &SynthConfig,
    n: usize,
    dt: f64,
    t_reach0: usize,
    t_touch: usize,
) -> Vec<Option<Pose>> {
    let sec = |s: f64| (s * cfg.fps).round() as usize;
    let cam_phase = rng.uniform() * 6.0;
    let mut head_rng = Lcg::new(seed.wrapping_mul(104_729).wrapping_add(index as u64).wrapping_add(0x4ead));
    let lean = Vector3::new(0.05 + 0.04 * head_rng.uniform(), 0.04 * head_rng.centered(), -0.02 - 0.02 * head_rng.uniform());
    let (lean0, lean1) = (t_reach0.saturating_sub(sec(0.3)), t_touch);
    (0..n)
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
        .collect()
}
