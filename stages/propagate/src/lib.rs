//! # hoiprior-propagate — stage `propagate`
//!
//! Carries one aligned grasp (stage `align`) through the whole episode, FlowHOI's last
//! reconstruction step: a full aligned hand–object sequence.
//!
//! * Input ([`Input`]): the episode (hand tracks, and object poses where the source has them),
//!   the hand model of the grasping side, and the aligned grasp ([`AlignedGrasp`]: frame, object
//!   mesh and aligned `T_world_from_object`, the aligned hand pose, the attracted fingerpads).
//! * Output ([`Output`]): per frame the hand pose, `T_world_from_object`, the phase (before,
//!   approach, manipulation, after), whether the frame was repaired, and the hand–object metrics
//!   of [`hoiprior_core::metrics`]; warnings go to the [`Reporter`].
//! * Does not: read or write files, detect transitions, align the grasp itself, or export.
//!
//! How: the hand model is fitted to the whole track ([`fit_sequence`]: warm starts, glitch
//! rejection, short gaps bridged). The correction `align` found at the transition (wrist rotation,
//! wrist translation, articulation: aligned pose minus the track's fit there) is faded in over the
//! grasp window with a smoothstep (0 at the window start: no pop) and held through manipulation.
//! Before the transition the object is static. From the transition to the release it rides
//! rigidly with the hand: the hand's motion is a robust weighted rigid fit of the tracked
//! keypoints (palm keypoints weighted up, moving fingers down-weighted by Geman–McClure),
//! smoothed by a local quadratic regression over time and anchored at the transition frame. The wrist
//! rides with the same motion, so the hand–object relation of the aligned grasp is kept; the
//! fingers follow the track plus the correction. Where the source has object poses
//! (HOT3D, GRAB, synthetic) [`ObjectMotion::Auto`] uses them instead, moved by `align`'s offset.
//! The release is where the fingers leave their grip configuration (their drift from the
//! palm's rigid motion passes `release_distance_m`, walked back to where it started); after it
//! the object stays where it was put and the correction fades out. Every frame whose hand
//! penetrates the object deeper than `repair_threshold_m` is pushed out by the align solver
//! (penetration hinge, closeness to the frame's keypoints, prior; object fixed).

use hoiprior_datasets::prior::PropagatedFrame as Frame;

use hoiprior_core::frames::{pose_from_iso, rigid_fit};
use hoiprior_core::hand::{HandModel, HandPose};
use hoiprior_core::metrics::{MetricsConfig, Solid};
use hoiprior_core::stage::{Reporter, RunKey, Scope, Stage, Warn};
/// The stage's input grasp and its output record (shared with `export` through `datasets`).
pub use hoiprior_datasets::prior::{AlignedGrasp, Propagated as Output};
use hoiprior_schemas::prior::{FrameMetrics, Phase, PropagateReport};
use hoiprior_schemas::{Episode, NUM_KEYPOINTS, SCHEMA_VERSION};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Stage name (warnings, run keys).
pub const NAME: &str = "propagate";
/// Stage version: bump when results change for the same config and input.
pub const VERSION: &str = "1.1.0";

/// The release is walked back to where the finger drift first rose above this share of
/// `release_distance_m`: the fingers' opening is then out of the grip's rigid fits (at 0.3 the
/// frame before the detected release still held it, 3.2 mm off at worst on 20 episodes; 2.3 mm at
/// 0.15).
const RELEASE_ONSET: f64 = 0.15;

const WARN: Warn = Warn { stage: NAME };

/// Palm keypoints (wrist, thumb CMC, the four MCPs): rigid with the wrist in every hand model.
const PALM: [usize; 6] = [0, 1, 5, 9, 13, 17];

/// Where the object's poses through manipulation come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ObjectMotion {
    /// The source's object poses when it has them at the transition, else [`ObjectMotion::Hand`].
    Auto,
    /// Rigidly with the hand from the transition to the release.
    Hand,
    /// The source's object poses (moved by the align offset); an error without them.
    Source,
}

/// Stage settings (lengths in metres, times in seconds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Grasp-window length in frames, ending at the transition (FlowHOI: 50); the correction
    /// fades in over it.
    pub window_frames: usize,
    /// Half-widths of the local polynomial regression of the hand's rigid motion (s): of its
    /// translation and of its rotation; and the polynomial's degree (2 to 6).
    pub motion_window_s: f64,
    pub rotation_window_s: f64,
    pub motion_order: usize,
    /// Geman–McClure scale of the rigid fit's keypoint weights.
    pub robust_scale_m: f64,
    /// Weight of the palm keypoints relative to the finger keypoints in the rigid fit.
    pub palm_weight: f64,
    /// Drift of the finger keypoints from their grip configuration (seen from the palm) that
    /// means release.
    pub release_distance_m: f64,
    /// The drift must last this many frames.
    pub release_frames: usize,
    /// The correction fades out over this after the release (s).
    pub fade_out_s: f64,
    pub object_motion: ObjectMotion,
    /// Frames penetrating deeper than this are pushed out.
    pub repair_threshold_m: f64,
    /// Solver settings of the repair (the align solver; nothing is attracted).
    pub repair: hoiprior_core::contact::Config,
    /// Contact threshold and voxel pitch of the per-frame metrics.
    pub metrics: MetricsConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            window_frames: 50,
            motion_window_s: 0.1,
            rotation_window_s: 0.2,
            motion_order: 2,
            robust_scale_m: 0.03,
            palm_weight: 2.0,
            release_distance_m: 0.01,
            release_frames: 3,
            fade_out_s: 0.3,
            object_motion: ObjectMotion::Auto,
            repair_threshold_m: 0.002,
            repair: hoiprior_core::contact::Config { max_iterations: 15, ..hoiprior_core::contact::Config::default() },
            metrics: MetricsConfig::default(),
        }
    }
}

impl Config {
    pub fn validate(&self) -> Result<(), PropagateError> {
        let bad = |m: &str| Err(PropagateError::Config(m.to_string()));
        if self.window_frames == 0 {
            return bad("window_frames must be at least 1");
        }
        if !(2..=6).contains(&self.motion_order) {
            return bad(&format!("motion_order must be 2 to 6 (got {})", self.motion_order));
        }
        for (name, v) in [
            ("motion_window_s", self.motion_window_s),
            ("rotation_window_s", self.rotation_window_s),
            ("fade_out_s", self.fade_out_s),
            ("repair_threshold_m", self.repair_threshold_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(&format!("{name} must be a finite number ≥ 0 (got {v})"));
            }
        }
        for (name, v) in
            [("robust_scale_m", self.robust_scale_m), ("release_distance_m", self.release_distance_m), ("palm_weight", self.palm_weight)]
        {
            if !(v.is_finite() && v > 0.0) {
                return bad(&format!("{name} must be a finite number > 0 (got {v})"));
            }
        }
        self.repair.validate().map_err(|e| PropagateError::Config(format!("repair: {e}")))
    }
}

/// Parse a JSON config (unknown fields refused).
pub fn config_from_json(text: &str) -> Result<Config, PropagateError> {
    let c: Config = serde_json::from_str(text).map_err(|e| PropagateError::Config(e.to_string()))?;
    c.validate()?;
    Ok(c)
}

#[derive(Debug, thiserror::Error)]
pub enum PropagateError {
    #[error("propagate config: {0}")]
    Config(String),
    #[error("episode {episode}: {reason}")]
    Episode { episode: String, reason: String },
    #[error("object {uid}: {reason}")]
    Object { uid: String, reason: String },
}

/// Stage input.
#[derive(Debug)]
pub struct Input<'a> {
    pub episode: &'a Episode,
    /// Hand model of the grasping side.
    pub model: &'a dyn HandModel,
    pub grasp: AlignedGrasp,
}

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// A pose correction: wrist rotation (applied on the left), wrist translation, articulation.
#[derive(Debug, Clone)]
struct Correction {
    rotation: UnitQuaternion<f64>,
    translation: Vector3<f64>,
    articulation: Vec<f64>,
}

impl Correction {
    /// `to` minus `from`.
    fn between(from: &HandPose, to: &HandPose) -> Self {
        let r = UnitQuaternion::from_scaled_axis(to.global) * UnitQuaternion::from_scaled_axis(from.global).inverse();
        Correction {
            rotation: r,
            translation: to.translation - from.translation,
            articulation: to.articulation.iter().zip(&from.articulation).map(|(a, b)| a - b).collect(),
        }
    }

    /// `pose` with the fraction `w` of the correction.
    fn apply(&self, pose: &HandPose, w: f64) -> HandPose {
        let r = UnitQuaternion::identity().slerp(&self.rotation, w) * UnitQuaternion::from_scaled_axis(pose.global);
        HandPose {
            global: r.scaled_axis(),
            translation: pose.translation + self.translation * w,
            articulation: pose.articulation.iter().zip(&self.articulation).map(|(a, d)| a + d * w).collect(),
        }
    }
}

/// Robust weighted rigid fit of `src` onto the tracked keypoints `dst` (None = missing) with base
/// weights `base`; three reweighting rounds. Returns the transform and the residuals.
fn robust_fit(
    src: &[Vector3<f64>; NUM_KEYPOINTS],
    dst: &[Option<Vector3<f64>>; NUM_KEYPOINTS],
    base: &[f64; NUM_KEYPOINTS],
    scale: f64,
) -> Option<(Isometry3<f64>, [f64; NUM_KEYPOINTS])> {
    let idx: Vec<usize> = (0..NUM_KEYPOINTS).filter(|&k| dst[k].is_some() && base[k] > 0.0).collect();
    let s: Vec<Vector3<f64>> = idx.iter().map(|&k| src[k]).collect();
    let d: Vec<Vector3<f64>> = idx.iter().map(|&k| dst[k].expect("filtered")).collect();
    let mut w: Vec<f64> = idx.iter().map(|&k| base[k]).collect();
    let mut t = rigid_fit(&s, &d, Some(&w))?;
    for _ in 0..3 {
        for (i, &k) in idx.iter().enumerate() {
            let r = ((t * Point3::from(s[i])).coords - d[i]).norm() / scale;
            w[i] = base[k] / (1.0 + r * r).powi(2);
        }
        t = rigid_fit(&s, &d, Some(&w))?;
    }
    let mut res = [f64::NAN; NUM_KEYPOINTS];
    for (i, &k) in idx.iter().enumerate() {
        res[k] = ((t * Point3::from(s[i])).coords - d[i]).norm();
    }
    Some((t, res))
}

/// Local polynomial regression (Savitzky–Golay) of rigid transforms: at each frame of `lo..hi`,
/// a polynomial of degree `order` in time is fitted by least squares to the transforms within
/// `half` frames (those of `fits` that exist, also after `hi`) and evaluated at the frame. Each
/// transform is parametrized about `pivot` (its image, and its rotation relative to the centre
/// frame's as a rotation vector), so a rotation far from the world origin does not leak into
/// the translation. Where the window is symmetric an even degree is also exact for the next odd
/// one: degree 4 follows a minimum-jerk (quintic) stroke without bias, degree 2 flattens its
/// fourth-order term, and a Gaussian every acceleration. Hand-written: a few lines of normal
/// equations on nalgebra, with missing fits simply left out of the sums.
fn regress_motion(
    fits: &[Option<Isometry3<f64>>],
    lo: usize,
    hi: usize,
    half: usize,
    order: usize,
    pivot: &Point3<f64>,
) -> Vec<Option<Isometry3<f64>>> {
    let n = fits.len();
    let terms = order + 1;
    let mut out = vec![None; n];
    for f in lo..hi {
        let Some(centre) = fits[f].or_else(|| (1..=half).find_map(|d| fits.get(f + d).copied().flatten().or(fits[f.saturating_sub(d)])))
        else {
            continue;
        };
        // Rows: [1, τ, τ², …] with τ = dt / half (conditioning) → 6 coordinates (pivot image,
        // rotation vector about the centre).
        let mut ata = nalgebra::DMatrix::<f64>::zeros(terms, terms);
        let mut atb = nalgebra::DMatrix::<f64>::zeros(terms, 6);
        let mut count = 0;
        for s in f.saturating_sub(half)..(f + half + 1).min(n) {
            let Some(t) = fits[s] else { continue };
            let tau = (s as f64 - f as f64) / half as f64;
            let row = nalgebra::DVector::<f64>::from_iterator(terms, (0..terms).map(|k| tau.powi(k as i32)));
            let p = (t * pivot).coords;
            let r = (t.rotation * centre.rotation.inverse()).scaled_axis();
            let y = nalgebra::RowDVector::<f64>::from_row_slice(&[p.x, p.y, p.z, r.x, r.y, r.z]);
            ata += &row * row.transpose();
            atb += &row * y;
            count += 1;
        }
        // Fewer samples than terms: no fit; keep the transform as it is.
        let coef = if count >= terms { ata.try_inverse().map(|inv| inv * atb) } else { None };
        out[f] = Some(match coef {
            Some(c) => {
                let rot = UnitQuaternion::from_scaled_axis(Vector3::new(c[(0, 3)], c[(0, 4)], c[(0, 5)])) * centre.rotation;
                let p = Vector3::new(c[(0, 0)], c[(0, 1)], c[(0, 2)]);
                Isometry3::from_parts(Translation3::from(p - rot * pivot.coords), rot)
            }
            None => centre,
        });
    }
    out
}

/// `pose` translated out of the object (at `world_from_object`; `solid` in the object's frame)
/// until its deepest vertex is within `target`: each step moves the wrist along the
/// depth-weighted mean outward gradient of the penetrating vertices by the deepest depth. `None`
/// when nothing penetrates or the gradients cancel.
fn push_out(model: &dyn HandModel, pose: &HandPose, world_from_object: &Isometry3<f64>, solid: &Solid, target: f64) -> Option<HandPose> {
    let inv = world_from_object.inverse();
    let mut p = pose.clone();
    let mut moved = false;
    for _ in 0..6 {
        let (mut dir, mut deepest) = (Vector3::zeros(), 0.0f64);
        for v in model.vertices(&p) {
            let local = (inv * Point3::from(v)).coords;
            if let Some(h) = hoiprior_core::metrics::query_band(solid, &local, 0.0)
                && h.distance < 0.0
            {
                dir += world_from_object.rotation * h.gradient * -h.distance;
                deepest = deepest.max(-h.distance);
            }
        }
        if deepest <= target {
            break;
        }
        let d = dir.try_normalize(1e-12)?;
        p.translation += d * (deepest - 0.5 * target);
        moved = true;
    }
    moved.then_some(p)
}

/// The run key: config, stage version, model, the grasp (frame, mesh, poses) and the track.
fn run_key(cfg: &Config, input: &Input<'_>) -> String {
    let g = &input.grasp;
    let mut k = RunKey::new(NAME, VERSION, cfg);
    k.bytes(input.episode.meta.id.as_bytes()).bytes(input.model.name().as_bytes());
    k.bytes(g.hand.as_str().as_bytes()).bytes(g.uid.as_bytes()).f64s(&[g.frame as f64]);
    k.f64s(&g.mesh.vertices.iter().flatten().copied().collect::<Vec<f64>>());
    k.f64s(&g.mesh.triangles.iter().flatten().map(|&i| i as f64).collect::<Vec<f64>>());
    let p = pose_from_iso(&g.world_from_object);
    k.f64s(&p.translation).f64s(&p.rotation_wxyz).f64s(g.offset.as_slice());
    k.f64s(g.pose.to_vec().as_slice());
    for a in &g.attracted {
        k.bytes(a.as_bytes());
    }
    for h in input.episode.hand(g.hand) {
        k.f64s(&h.keypoints.iter().flat_map(|p| p.unwrap_or([f64::NAN; 3])).collect::<Vec<f64>>());
        k.f64s(&h.confidence.iter().map(|c| *c as f64).collect::<Vec<f64>>());
    }
    if let Some(poses) = input.episode.object_poses.get(&g.uid) {
        for p in poses.iter().flatten() {
            k.f64s(&p.translation).f64s(&p.rotation_wxyz);
        }
    }
    k.finish()
}

/// Stage `propagate`: the aligned grasp carried through the whole episode.
#[derive(Debug, Clone, Copy, Default)]
pub struct Propagate;

impl Stage for Propagate {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = VERSION;
    const SCOPE: Scope = Scope::Episode;
    type Config = Config;
    type Input<'a> = Input<'a>;
    type Output = Output;
    type Error = PropagateError;

    fn run_key(config: &Config, input: &Input<'_>) -> String {
        run_key(config, input)
    }

    fn run(config: &Config, input: &mut Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, PropagateError> {
        run(config, input, reporter)
    }
}

/// The `summary.json` record of one propagated grasp.
pub fn report(output: &Output, episode: &Episode, cfg: &Config, run_key: String) -> PropagateReport {
    let max_in =
        |phase: Phase| 100.0 * output.frames.iter().filter(|f| f.phase == phase).map(|f| f.metrics.penetration_depth_m).fold(0.0, f64::max);
    let approach = 100.0
        * output.frames[..output.transition]
            .iter()
            .filter(|f| f.phase == Phase::Approach)
            .map(|f| f.metrics.penetration_depth_m)
            .fold(0.0, f64::max);
    PropagateReport {
        schema_version: SCHEMA_VERSION.to_string(),
        episode: episode.meta.id.clone(),
        stage_version: VERSION.to_string(),
        run_key,
        hand: output.hand,
        object: output.uid.clone(),
        transition_frame: output.transition,
        release_frame: output.release,
        release_source: output.release_source.to_string(),
        window_start: output.window_start,
        object_motion: output.object_motion.to_string(),
        contact_threshold_m: cfg.metrics.contact_threshold_m,
        repaired_frames: output.frames.iter().filter(|f| f.repaired).count(),
        max_approach_penetration_cm: approach,
        max_manipulation_penetration_cm: max_in(Phase::Manipulation),
        frames: output
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| FrameMetrics {
                frame: i,
                phase: f.phase,
                penetration_depth_cm: 100.0 * f.metrics.penetration_depth_m,
                contact_ratio: f.metrics.contact_ratio,
                fingerpads_in_contact: f.metrics.fingerpads_in_contact.clone(),
                repaired: f.repaired,
            })
            .collect(),
        warnings: output.warnings.clone(),
    }
}

pub mod eval;
mod run;
use run::run;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadratic_regression_keeps_accelerations() {
        // A rotation about a pivot far from the origin plus an accelerating translation, one
        // fit missing: exact for the regression (a Gaussian would flatten the acceleration; the
        // cubic term is exact where the window is symmetric).
        let pivot = Point3::new(0.4, -0.1, 0.8);
        let motion = |t: f64| {
            let r = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.01 * t + 0.002 * t * t);
            let d = Vector3::new(0.002 * t * t, 1e-6 * t * t * t, 0.01 * t);
            Isometry3::from_parts(Translation3::from(pivot.coords + d - r * pivot.coords), r)
        };
        let fits: Vec<Option<Isometry3<f64>>> = (0..40).map(|f| (f != 17).then(|| motion(f as f64))).collect();
        let out = regress_motion(&fits, 5, 35, 4, 2, &pivot);
        for f in 5..35 {
            let (a, b) = (out[f].unwrap(), motion(f as f64));
            let e = ((a * pivot) - (b * pivot)).norm();
            // Rotation residual of the small-angle parametrization only.
            assert!(e < 5e-5 && a.rotation.angle_to(&b.rotation) < 1e-3, "frame {f}: {e}");
        }
    }

    #[test]
    fn quartic_regression_follows_a_minimum_jerk_stroke() {
        // A minimum-jerk lift (a quintic in time) with a turning rotation: the even degree 4 is
        // exact for it where the window is symmetric, while degree 2 flattens its peak
        // accelerations.
        let pivot = Point3::new(0.4, -0.1, 0.8);
        let stroke = |t: f64| {
            let s = (t / 40.0).clamp(0.0, 1.0);
            s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
        };
        let motion = |t: f64| {
            let r = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.35 * stroke(t));
            let d = Vector3::new(0.02 * stroke(t), 0.0, 0.12 * stroke(t));
            Isometry3::from_parts(Translation3::from(pivot.coords + d - r * pivot.coords), r)
        };
        let fits: Vec<Option<Isometry3<f64>>> = (0..41).map(|f| Some(motion(f as f64))).collect();
        let worst = |order: usize| {
            let out = regress_motion(&fits, 8, 33, 8, order, &pivot);
            (8..33).map(|f| ((out[f].unwrap() * pivot) - (motion(f as f64) * pivot)).norm()).fold(0.0, f64::max)
        };
        let (quadratic, quartic) = (worst(2), worst(4));
        assert!(quartic < 2e-5, "degree 4: {quartic}");
        assert!(quadratic > 10.0 * quartic, "degree 2 should be biased: {quadratic} vs {quartic}");
    }

    #[test]
    fn correction_fades_between_poses() {
        let from =
            HandPose { global: Vector3::new(0.1, 0.2, 0.3), translation: Vector3::new(0.4, 0.0, 0.9), articulation: vec![0.1, -0.2] };
        let to =
            HandPose { global: Vector3::new(0.2, 0.1, 0.35), translation: Vector3::new(0.41, 0.01, 0.9), articulation: vec![0.3, -0.1] };
        let c = Correction::between(&from, &to);
        let full = c.apply(&from, 1.0);
        assert!((full.global - to.global).norm() < 1e-12 && (full.translation - to.translation).norm() < 1e-12);
        assert!(full.articulation.iter().zip(&to.articulation).all(|(a, b)| (a - b).abs() < 1e-12));
        let none = c.apply(&from, 0.0);
        assert!((none.global - from.global).norm() < 1e-12);
        assert_eq!(smoothstep(0.0), 0.0);
        assert_eq!(smoothstep(1.0), 1.0);
        assert!((smoothstep(0.5) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn bad_configs_are_refused() {
        assert!(config_from_json(r#"{"window_frames": 0}"#).unwrap_err().to_string().contains("window_frames"));
        assert!(config_from_json(r#"{"release_distance_m": -1}"#).is_err());
        assert!(config_from_json(r#"{"nope": 1}"#).is_err());
        assert_eq!(config_from_json("{}").unwrap(), Config::default());
    }
}
