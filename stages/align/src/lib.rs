//! # hoiprior-align — stage `align`
//!
//! Repairs the disagreement between tracked hands and reconstructed objects at each grasp:
//! the hand model is fitted to the tracked keypoints by IK, then the object's translation
//! offset and a hand pose correction are optimised so the fingerpads that should touch the
//! object do, without deep penetration (FlowHOI's third step).
//!
//! * Input ([`Input`]): an episode (hand tracks), a hand model per side, and the grasps to align
//!   ([`GraspObject`]: hand, frame, the object mesh and `T_world_from_object`, from `lift` or a
//!   catalog mesh with its pose).
//! * Output ([`Output`]): per grasp the aligned hand pose, the object offset and corrected pose,
//!   the fingerpads attracted, solver figures, and the metrics of [`hoiprior_core::metrics`]
//!   before and after; warnings go to the [`Reporter`] (object mesh not watertight, no contact
//!   possible, both hands on one object).
//! * Does not: read files ([`files`] is the I/O edge the CLI and Python share), detect transitions, reconstruct objects, or
//!   align frames other than the grasps (propagation is the next stage).
//!
//! The solver itself ([`hoiprior_core::contact`]) is shared with `propagate` (repairs) and the
//! generators (SNS-Grasp refinement).

pub mod eval;
pub mod files;
pub mod track;

use hoiprior_core::contact::check::{CheckObject, check_grasp};
use hoiprior_core::contact::{ContactError, align_grasp, grasp_targets, hold_frames};
use hoiprior_core::frames::pose_from_iso;
use hoiprior_core::hand::HandModel;
use hoiprior_core::hand::ik::{IkConfig, fit};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::{Solid, query_band};
use hoiprior_core::stage::{Reporter, RunKey, Scope, Stage, Warn};
use hoiprior_schemas::align::{AlignReport, AlignedGrasp};
use hoiprior_schemas::stage::{Severity, StageWarning};
use hoiprior_schemas::{Episode, SCHEMA_VERSION, Side};
use nalgebra::{Isometry3, Translation3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The stage's config (the contact solver's settings), its per-grasp result and helpers.
pub use hoiprior_core::contact::{Config, GraspResult, SolveTiming, grasp_metrics, targets};

/// Stage name (warnings, run keys).
pub const NAME: &str = "align";
/// Stage version: bump when results change for the same config and input.
pub const VERSION: &str = "1.3.0";

const WARN: Warn = Warn { stage: NAME };

/// `coarse_prior_m` for objects at the source's own poses (mocap, synthetic) when the config
/// leaves it at 0: those poses are near exact, so the coarse search should not slide the object
/// along directions the contacts leave open.
pub const SOURCE_POSE_PRIOR_M: f64 = 0.01;
/// `offset_weight` for those poses when the config leaves the default (0.01): a 1 mm offset
/// costs three times a 1 mm contact residual, so the hand correction, not the object, takes up
/// the tracking error (`docs/decisions/0012-source-pose-prior.md`).
pub const SOURCE_POSE_OFFSET_WEIGHT: f64 = 3.0;

/// The config for objects at the source's own poses: [`SOURCE_POSE_PRIOR_M`] and
/// [`SOURCE_POSE_OFFSET_WEIGHT`] where `cfg` leaves those fields at their defaults.
pub fn config_for_source_poses(cfg: &Config) -> Config {
    let mut c = cfg.clone();
    let d = Config::default();
    if c.coarse_prior_m == d.coarse_prior_m {
        c.coarse_prior_m = SOURCE_POSE_PRIOR_M;
    }
    if c.offset_weight == d.offset_weight {
        c.offset_weight = SOURCE_POSE_OFFSET_WEIGHT;
    }
    c
}

/// The record stage `propagate` reads: the grasp with the offset applied to the object.
pub fn aligned_grasp(g: &GraspObject, r: &GraspResult) -> hoiprior_datasets::prior::AlignedGrasp {
    hoiprior_datasets::prior::AlignedGrasp {
        hand: g.hand,
        frame: g.frame,
        uid: g.uid.clone(),
        mesh: g.mesh.clone(),
        world_from_object: Isometry3::from_parts(Translation3::from(r.offset), nalgebra::UnitQuaternion::identity()) * g.world_from_object,
        offset: r.offset,
        pose: r.pose.clone(),
        attracted: r.attracted.clone(),
    }
}

/// The grasp checks of `r` ([`hoiprior_core::contact::check`]): before, the IK fit on the
/// object as given (moved by `fixed`, the offset the other hand decided, if any); after, the
/// aligned pose on the moved object.
pub fn check_result(
    cfg: &Config,
    model: &dyn HandModel,
    parts: &[u32],
    r: &mut GraspResult,
    object: &CheckObject,
    world_from_object: &Isometry3<f64>,
    fixed: Option<Vector3<f64>>,
) -> Result<(), hoiprior_core::CoreError> {
    let t0 = fixed.unwrap_or_else(Vector3::zeros);
    r.check_before = Some(check_grasp(&cfg.check, model, parts, &r.ik_pose, object, world_from_object, &t0)?);
    r.check_after = if r.aligned {
        Some(check_grasp(&cfg.check, model, parts, &r.pose, object, world_from_object, &r.offset)?)
    } else {
        r.check_before.clone()
    };
    Ok(())
}

/// Parse a JSON config (unknown fields are refused).
pub fn config_from_json(text: &str) -> Result<Config, AlignError> {
    Ok(hoiprior_core::contact::config_from_json(text)?)
}

/// Errors of the stage.
#[derive(Debug, thiserror::Error)]
pub enum AlignError {
    /// The solver's config or an object it cannot measure.
    #[error(transparent)]
    Contact(#[from] ContactError),
    #[error("align config: {0}")]
    Config(String),
    #[error("episode {episode}: {reason}")]
    Episode { episode: String, reason: String },
    #[error("{path}: {reason}")]
    Input { path: std::path::PathBuf, reason: String },
    /// Reading the episode or its meshes (the message starts with the path).
    #[error(transparent)]
    Dataset(#[from] hoiprior_datasets::DatasetError),
}

/// One grasp to align: the object as lifted (or a catalog mesh with its pose).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GraspObject {
    pub hand: Side,
    pub frame: usize,
    pub uid: String,
    pub mesh: TriMesh,
    pub world_from_object: Isometry3<f64>,
}

/// Stage input.
#[derive(Debug)]
pub struct Input<'a> {
    pub episode: &'a Episode,
    pub left: &'a dyn HandModel,
    pub right: &'a dyn HandModel,
    pub grasps: Vec<GraspObject>,
    /// The hand part of each vertex of the left and right models
    /// (`hoiprior_core::sim::skinned_parts`), for the grasp checks: contacts and simulation
    /// pieces never span two parts. Empty: grouped by cell only.
    pub left_parts: Vec<u32>,
    pub right_parts: Vec<u32>,
}

impl<'a> Input<'a> {
    /// The input for two skinned hands, their parts from their skinning weights.
    pub fn skinned(
        episode: &'a Episode,
        left: &'a hoiprior_core::hand::SkinnedHand,
        right: &'a hoiprior_core::hand::SkinnedHand,
        grasps: Vec<GraspObject>,
    ) -> Self {
        use hoiprior_core::sim::skinned_parts;
        Input { episode, left, right, grasps, left_parts: skinned_parts(left), right_parts: skinned_parts(right) }
    }
}

/// Stage output.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Output {
    pub grasps: Vec<(GraspObject, GraspResult)>,
    pub warnings: Vec<StageWarning>,
}

/// Every (hand, frame, object) where a confident fingertip keypoint (confidence ≥ 0.3) is
/// within `max_distance` of the object's surface, for sources that carry object poses per
/// frame; sorted by frame, object, hand.
pub fn contact_frames(episode: &Episode, meshes: &[(String, TriMesh)], max_distance: f64) -> Vec<GraspObject> {
    const TIPS: [usize; 5] = [4, 8, 12, 16, 20];
    let mut out = Vec::new();
    for (uid, mesh) in meshes {
        let Some(poses) = episode.object_poses.get(uid) else { continue };
        for (frame, pose) in poses.iter().enumerate() {
            let Some(pose) = pose else { continue };
            let world_from_object = hoiprior_core::frames::iso_from_pose(pose);
            let Ok(solid) = Solid::new(mesh, world_from_object) else { continue };
            for side in Side::BOTH {
                let Some(h) = episode.hand(side).get(frame) else { continue };
                let touching = TIPS.iter().any(|&i| {
                    h.confidence.get(i).is_some_and(|c| *c >= 0.3)
                        && h.keypoints
                            .get(i)
                            .copied()
                            .flatten()
                            .is_some_and(|k| query_band(&solid, &Vector3::from(k), max_distance).is_some())
                });
                if touching {
                    out.push(GraspObject { hand: side, frame, uid: uid.clone(), mesh: mesh.clone(), world_from_object });
                }
            }
        }
    }
    out.sort_by(|a, b| (a.frame, &a.uid, a.hand).cmp(&(b.frame, &b.uid, b.hand)));
    out
}

/// The run key: config, stage version, the grasps' frames, meshes and poses, and the tracked
/// keypoints of the frames their IK targets read ([`hold_frames`]).
fn run_key(cfg: &Config, input: &Input<'_>) -> String {
    let mut k = RunKey::new(NAME, VERSION, cfg);
    k.bytes(input.episode.meta.id.as_bytes());
    k.bytes(input.left.name().as_bytes()).bytes(input.right.name().as_bytes());
    for g in &input.grasps {
        k.bytes(g.hand.as_str().as_bytes()).bytes(g.uid.as_bytes());
        k.f64s(&[g.frame as f64]);
        k.f64s(&g.mesh.vertices.iter().flatten().copied().collect::<Vec<f64>>());
        k.f64s(&g.mesh.triangles.iter().flatten().map(|&i| i as f64).collect::<Vec<f64>>());
        let p = pose_from_iso(&g.world_from_object);
        k.f64s(&p.translation).f64s(&p.rotation_wxyz);
        let frames = input.episode.hand(g.hand);
        for h in frames.get(hold_frames(cfg, frames, g.frame)).unwrap_or(&[]) {
            k.f64s(&[h.timestamp_ns as f64]);
            k.f64s(&h.keypoints.iter().flat_map(|p| p.unwrap_or([f64::NAN; 3])).collect::<Vec<f64>>());
            k.f64s(&h.confidence.iter().map(|c| *c as f64).collect::<Vec<f64>>());
        }
    }
    k.finish()
}

/// Stage `align`: IK at each grasp, then the contact solver ([`hoiprior_core::contact`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct Align;

impl Stage for Align {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = VERSION;
    const SCOPE: Scope = Scope::Episode;
    type Config = Config;
    type Input<'a> = Input<'a>;
    type Output = Output;
    type Error = AlignError;

    fn run_key(config: &Config, input: &Input<'_>) -> String {
        run_key(config, input)
    }

    fn run(config: &Config, input: &mut Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, AlignError> {
        run(config, input, reporter)
    }
}

/// Run the stage: IK at each grasp, then alignment. Grasps of the same object at the same
/// frame by both hands share one offset: the first (left before right) decides it, the other is
/// aligned with it fixed (and a `both_hands` info warning says so).
fn run(cfg: &Config, input: &Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, AlignError> {
    cfg.validate()?;
    let ep = input.episode;
    let mut warnings = Vec::new();
    let mut grasps: Vec<(GraspObject, GraspResult)> = Vec::new();
    let mut order: Vec<usize> = (0..input.grasps.len()).collect();
    order.sort_by_key(|&i| (input.grasps[i].frame, input.grasps[i].uid.clone(), input.grasps[i].hand));
    let mut decided: BTreeMap<(usize, String), Vector3<f64>> = BTreeMap::new();
    let mut checked: BTreeMap<String, CheckObject> = BTreeMap::new();
    for i in order {
        let g = &input.grasps[i];
        let (model, parts) = match g.hand {
            Side::Left => (input.left, &input.left_parts),
            Side::Right => (input.right, &input.right_parts),
        };
        let Some((t, ik_frames)) = grasp_targets(cfg, ep, g.hand, g.frame) else {
            return Err(AlignError::Episode {
                episode: ep.meta.id.clone(),
                reason: format!("grasp frame {} is past the episode's {} frames", g.frame, ep.len()),
            });
        };
        if t.valid() < 6 {
            warnings.push(WARN.make(
                Severity::Warning,
                "hand_not_tracked",
                format!("the {} hand is not tracked at frame {} (fewer than 6 keypoints): not aligned", g.hand.as_str(), g.frame),
                Some(g.hand),
                Some(g.frame),
            ));
            continue;
        }
        let ik = fit(model, &t, &IkConfig::default());
        let object =
            Solid::new(&g.mesh, g.world_from_object).map_err(|e| ContactError::Object { uid: g.uid.clone(), reason: e.to_string() })?;
        if !object.watertight() {
            warnings.push(WARN.make(
                Severity::Warning,
                "object_not_watertight",
                format!("object {} is not watertight: inside/outside near its holes may be wrong", g.uid),
                Some(g.hand),
                Some(g.frame),
            ));
        }
        let key = (g.frame, g.uid.clone());
        let fixed = decided.get(&key).copied();
        // Two hands on one object at one frame: the second keeps the first's offset.
        let mut r = align_grasp(cfg, model, &ik.pose, &object, fixed).map_err(|e| match e {
            ContactError::Object { reason, .. } => ContactError::Object { uid: g.uid.clone(), reason },
            e => e,
        })?;
        r.ik_frames = ik_frames;
        if cfg.check.enabled {
            let cached = match checked.entry(g.uid.clone()) {
                std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
                std::collections::btree_map::Entry::Vacant(e) => {
                    e.insert(CheckObject::new(&g.mesh).map_err(|e| ContactError::Object { uid: g.uid.clone(), reason: e.to_string() })?)
                }
            };
            check_result(cfg, model, parts, &mut r, cached, &g.world_from_object, fixed).map_err(|e| ContactError::Object {
                uid: g.uid.clone(),
                reason: format!("grasp check of the {} hand at frame {}: {e}", g.hand.as_str(), g.frame),
            })?;
        }
        if fixed.is_some() {
            warnings.push(WARN.make(
                Severity::Info,
                "both_hands",
                format!(
                    "both hands hold {} at frame {}: the {} hand was aligned with the offset the other hand fixed",
                    g.uid,
                    g.frame,
                    g.hand.as_str()
                ),
                Some(g.hand),
                Some(g.frame),
            ));
        }
        if !r.aligned {
            warnings.push(WARN.make(
                Severity::Warning,
                "no_contact_possible",
                format!(
                    "the {} hand is farther than {:.0} mm from {} at frame {} with every fingerpad: no contact is possible, the grasp is left as fitted",
                    g.hand.as_str(),
                    1000.0 * cfg.max_contact_distance_m,
                    g.uid,
                    g.frame
                ),
                Some(g.hand),
                Some(g.frame),
            ));
            r.offset = fixed.unwrap_or_else(Vector3::zeros);
        } else if fixed.is_none() {
            decided.insert(key, r.offset);
        }
        grasps.push((g.clone(), r));
    }
    // A hand that could not touch an object the other hand holds keeps that hand's offset.
    for (g, r) in grasps.iter_mut() {
        if !r.aligned
            && let Some(t) = decided.get(&(g.frame, g.uid.clone()))
        {
            r.offset = *t;
        }
    }
    for w in &warnings {
        reporter.report(w.clone());
    }
    Ok(Output { grasps, warnings })
}

impl Output {
    /// The `summary.json` record.
    pub fn report(&self, episode: &Episode, cfg: &Config, hand_model: &str, run_key: String) -> AlignReport {
        AlignReport {
            schema_version: SCHEMA_VERSION.to_string(),
            episode: episode.meta.id.clone(),
            stage_version: VERSION.to_string(),
            run_key,
            hand_model: hand_model.to_string(),
            contact_threshold_m: cfg.metrics.contact_threshold_m,
            voxel_pitch_m: cfg.metrics.voxel_pitch_m,
            checks: cfg.check.enabled.then(|| cfg.check.settings()),
            grasps: self
                .grasps
                .iter()
                .map(|(g, r)| {
                    let moved =
                        Isometry3::from_parts(Translation3::from(r.offset), nalgebra::UnitQuaternion::identity()) * g.world_from_object;
                    AlignedGrasp {
                        hand: g.hand,
                        frame: g.frame,
                        timestamp_ns: episode.timestamps_ns.get(g.frame).copied().unwrap_or(0),
                        object: g.uid.clone(),
                        before: grasp_metrics(&r.before),
                        after: grasp_metrics(&r.after),
                        object_offset_m: [r.offset.x, r.offset.y, r.offset.z],
                        world_from_object: pose_from_iso(&moved),
                        hand_global: [r.pose.global.x, r.pose.global.y, r.pose.global.z],
                        hand_translation: [r.pose.translation.x, r.pose.translation.y, r.pose.translation.z],
                        hand_articulation: r.pose.articulation.clone(),
                        attracted: r.attracted.clone(),
                        iterations: r.iterations,
                        restart: r.restart,
                        converged: r.converged,
                        cost_before: r.cost_before,
                        cost_after: r.cost_after,
                        contact_residual_m: r.contact_residual_m,
                        keypoint_change_m: r.keypoint_change_m,
                        aligned: r.aligned,
                        ik_frames: r.ik_frames,
                        polished: r.polished,
                        check_before: r.check_before.clone(),
                        check_after: r.check_after.clone(),
                    }
                })
                .collect(),
            warnings: self.warnings.clone(),
        }
    }
}

/// The grasp of `hand` at `frame` on the episode's own objects (sources with object poses and
/// meshes): the object whose surface is nearest to the hand's confident fingertips, when one is
/// within `max_distance`.
pub fn episode_grasp(episode: &Episode, meshes: &[(String, TriMesh)], hand: Side, frame: usize, max_distance: f64) -> Option<GraspObject> {
    const TIPS: [usize; 5] = [4, 8, 12, 16, 20];
    let h = episode.hand(hand).get(frame)?;
    let mut best: Option<(f64, GraspObject)> = None;
    for (uid, mesh) in meshes {
        let Some(pose) = episode.object_poses.get(uid).and_then(|p| p.get(frame)).copied().flatten() else { continue };
        let world_from_object = hoiprior_core::frames::iso_from_pose(&pose);
        let Ok(solid) = Solid::new(mesh, world_from_object) else { continue };
        let d = TIPS
            .iter()
            .filter(|&&i| h.confidence.get(i).is_some_and(|c| *c >= 0.3))
            .filter_map(|&i| h.keypoints.get(i).copied().flatten())
            .filter_map(|k| query_band(&solid, &Vector3::from(k), max_distance).map(|q| q.distance.abs()))
            .fold(f64::INFINITY, f64::min);
        if d.is_finite() && best.as_ref().is_none_or(|(b, _)| d < *b) {
            best = Some((d, GraspObject { hand, frame, uid: uid.clone(), mesh: mesh.clone(), world_from_object }));
        }
    }
    best.map(|(_, g)| g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::perturbed_grasp;
    use hoiprior_core::contact::solve::Problem;
    use hoiprior_core::contact::{GripSearch, coarse_offset_reference};
    use hoiprior_core::hand::ik::IkTargets;
    use hoiprior_core::hand::open::open_hand_cached;
    use hoiprior_schemas::NUM_KEYPOINTS;

    fn keypoint_error(t: &IkTargets, truth: &[[f64; 3]]) -> f64 {
        t.keypoints.iter().zip(truth).map(|(k, p)| (k.unwrap() - Vector3::from(*p)).norm()).sum::<f64>() / NUM_KEYPOINTS as f64
    }

    #[test]
    fn the_held_frames_average_out_tracking_noise() {
        use hoiprior_datasets::synth::{SynthConfig, generate};
        let (mut single, mut held) = (0.0, 0.0);
        for i in 0..4 {
            let ep = generate(7, i, &SynthConfig { render: false, jitter: 0.003, ..Default::default() });
            let episode = &ep.loaded.episode;
            let frame = ep.truth.transitions["right"][0];
            let truth = &ep.truth.hand_poses["right"][frame].keypoints;
            let off = Config { hold_window_s: 0.0, ..Config::default() };
            let (one, n) = grasp_targets(&off, episode, Side::Right, frame).unwrap();
            assert_eq!(n, 1);
            assert_eq!(one, targets(&episode.hand(Side::Right)[frame]), "a zero window is the grasp frame as tracked");
            let cfg = Config::default();
            let (avg, n) = grasp_targets(&cfg, episode, Side::Right, frame).unwrap();
            // 0.2 s at 30 fps: the grasp frame and the 6 after it, all holding the grasp.
            assert_eq!(n, hold_frames(&cfg, episode.hand(Side::Right), frame).len());
            assert_eq!(n, 7);
            single += keypoint_error(&one, truth);
            held += keypoint_error(&avg, truth);
        }
        // Seven frames: the independent jitter shrinks by about √7 (the hand moves meanwhile).
        assert!(held < 0.6 * single, "held {held} against single {single}");
    }

    #[test]
    fn a_held_frame_that_moved_rigidly_counts_and_one_that_changed_shape_does_not() {
        use hoiprior_datasets::synth::{SynthConfig, generate};
        let ep = generate(7, 1, &SynthConfig { render: false, ..Default::default() });
        let frame = ep.truth.transitions["right"][0];
        let cfg = Config::default();
        let (reference, n) = grasp_targets(&cfg, &ep.loaded.episode, Side::Right, frame).unwrap();
        // Move one held frame rigidly by 10 cm and 0.5 rad: it is registered back, and the
        // average is the same.
        let mut moved = ep.loaded.episode.clone();
        let iso = Isometry3::new(Vector3::new(0.1, -0.05, 0.02), Vector3::new(0.2, 0.5, -0.1));
        let later = &mut moved.right[frame + 3];
        for k in later.keypoints.iter_mut().flatten() {
            *k = (iso * nalgebra::Point3::from(*k)).coords.into();
        }
        let (same, m) = grasp_targets(&cfg, &moved, Side::Right, frame).unwrap();
        assert_eq!(m, n);
        assert!(keypoint_error(&same, &reference.keypoints.map(|k| k.unwrap().into())) < 1e-6);
        // Open the fingers of another: left out.
        let later = &mut moved.right[frame + 4];
        for tip in [8usize, 12, 16, 20] {
            if let Some(k) = later.keypoints[tip].as_mut() {
                k[2] += 0.05;
            }
        }
        let (_, m) = grasp_targets(&cfg, &moved, Side::Right, frame).unwrap();
        assert_eq!(m, n - 1, "a frame whose shape changed is left out");
        // The window stops at the episode's end.
        let last = ep.loaded.episode.len() - 1;
        assert_eq!(hold_frames(&cfg, ep.loaded.episode.hand(Side::Right), last), last..last + 1);
        assert_eq!(grasp_targets(&cfg, &ep.loaded.episode, Side::Right, last + 1), None);
    }

    #[test]
    fn the_pruned_grip_search_picks_what_the_plain_search_picks() {
        let hand = open_hand_cached(Side::Right);
        let (mut made, mut skipped, mut plain) = (0, 0, 0);
        for (i, prior) in [(0usize, 0.0), (1, 0.0), (2, 0.0), (3, 0.01), (5, 0.0), (6, 0.0)] {
            let cfg = Config { coarse_prior_m: prior, ..Config::default() };
            let (ik, kind, object) = perturbed_grasp(&Config::default(), hand, 3, i, 0.03);
            let problem = Problem::new(&cfg, hand, &ik, &object, None);
            let (best, reference) = coarse_offset_reference(&cfg, &problem, Vector3::zeros());
            let mut search = GripSearch::new(&cfg, &problem, Vector3::zeros());
            let pruned = search.run();
            assert_eq!(pruned, reference, "grasp {i} ({}): the winners differ", kind.name());
            let mut fresh = GripSearch::new(&cfg, &problem, Vector3::zeros());
            let part = fresh.pad_part(&pruned);
            let again = fresh.with_penetration(&pruned, part, f64::NEG_INFINITY).unwrap();
            assert!((again - best).abs() < 1e-12, "grasp {i}: the winner's score {again} differs from {best}");
            let stride = problem.ik_vertices.len().div_ceil(cfg.max_solver_vertices);
            let near: Vec<u32> = (0..problem.ik_vertices.len() as u32)
                .step_by(stride)
                .filter(|&v| query_band(&object, &problem.ik_vertices[v as usize], cfg.candidate_distance_m).is_some())
                .collect();
            assert_eq!(problem.candidates, near, "grasp {i}: the penetration candidates differ");
            made += search.queries;
            skipped += search.skipped;
            plain += 53 * (search.pads.iter().map(Vec::len).sum::<usize>() + search.penetration.len());
        }
        // The point of the pruning: a fraction of the plain search's queries are made.
        assert!(2 * made < plain, "{made} queries made of the plain search's {plain} ({skipped} skipped by their bounds)");
    }
}
