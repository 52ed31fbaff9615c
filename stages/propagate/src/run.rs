//! The stage's steps, in order: the hand model fitted through the track, the hand's rigid
//! motion from the transition to the release, the object's poses, the hand's poses per phase,
//! and the metrics of every frame with the repair of the frames that penetrate.

use crate::{
    Config, Correction, Frame, Input, ObjectMotion, Output, PALM, PropagateError, RELEASE_ONSET, WARN, push_out, regress_motion,
    robust_fit, smoothstep,
};
use hoiprior_core::contact::solve::{Problem, pose_of};
use hoiprior_core::hand::ik::{IkConfig, IkTargets, fit_sequence};
use hoiprior_core::hand::{HandModel, HandPose};
use hoiprior_core::metrics::{HandObjectMetrics, Solid, hand_object};
use hoiprior_core::stage::Reporter;
use hoiprior_datasets::prior::AlignedGrasp;
use hoiprior_schemas::prior::Phase;
use hoiprior_schemas::stage::{Severity, StageWarning};
use hoiprior_schemas::{Episode, NUM_KEYPOINTS};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// Run the stage.
pub(crate) fn run(cfg: &Config, input: &Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, PropagateError> {
    cfg.validate()?;
    let ep = input.episode;
    let g = &input.grasp;
    let model = input.model;
    let n = ep.len();
    let ep_err = |reason: String| PropagateError::Episode { episode: ep.meta.id.clone(), reason };
    if g.frame >= n {
        return Err(ep_err(format!("transition frame {} is past the episode's {} frames", g.frame, n)));
    }
    if model.side() != g.hand {
        return Err(ep_err(format!("the hand model is a {} hand, the grasp is by the {} hand", model.side().as_str(), g.hand.as_str())));
    }
    let mut warnings = Vec::new();
    let (targets, ik) = hand_track(ep, g, model, &mut warnings)?;
    let correction = Correction::between(&ik[g.frame], &g.pose);
    let (motion, release) = hand_motion(cfg, ep, g, model, &targets, &ik)?;
    let release_source = if release < n { "detected" } else { "end" };
    let (objects, use_source) = object_poses(cfg, ep, g, &motion, release)?;
    let (poses, phases, window_start) = hand_poses(cfg, ep, g, &ik, &correction, &motion, release, use_source);
    let frames = measure_and_repair(cfg, g, model, &poses, &phases, &objects)?;
    frame_warnings(cfg, g, &frames, &mut warnings);
    for w in &warnings {
        reporter.report(w.clone());
    }
    Ok(Output {
        hand: g.hand,
        uid: g.uid.clone(),
        frames,
        transition: g.frame,
        release,
        release_source: release_source.to_string(),
        window_start,
        object_motion: if use_source { "source" } else { "hand" }.to_string(),
        warnings,
    })
}

/// The IK targets of every tracked frame, and the hand model fitted through the whole track
/// (unfitted frames hold the nearest fit, the earlier on a tie).
fn hand_track(
    ep: &Episode,
    g: &AlignedGrasp,
    model: &dyn HandModel,
    warnings: &mut Vec<StageWarning>,
) -> Result<(Vec<IkTargets>, Vec<HandPose>), PropagateError> {
    let n = ep.len();
    let track = ep.hand(g.hand);
    let targets: Vec<_> = track.iter().map(hoiprior_core::contact::targets).collect();
    let fits = fit_sequence(model, &targets, ep.meta.fps.max(1.0), &IkConfig::default());
    let fitted: Vec<usize> = (0..n).filter(|&f| fits[f].is_some()).collect();
    if fitted.is_empty() {
        return Err(PropagateError::Episode {
            episode: ep.meta.id.clone(),
            reason: format!("the {} hand could not be fitted at any frame", g.hand.as_str()),
        });
    }
    let held = n - fitted.len();
    if held > 0 {
        warnings.push(WARN.make(
            Severity::Info,
            "frames_held",
            format!("{held} frames of the {} hand had no fit and hold the nearest fitted pose", g.hand.as_str()),
            Some(g.hand),
            None,
        ));
    }
    let ik: Vec<HandPose> = (0..n)
        .map(|f| {
            // `fitted` is sorted: the nearest is one of the two around `f` (the earlier on a tie).
            let i = fitted.partition_point(|&h| h < f);
            let nearest = match (i.checked_sub(1).map(|j| fitted[j]), fitted.get(i).copied()) {
                (Some(a), Some(b)) => {
                    if f - a <= b - f {
                        a
                    } else {
                        b
                    }
                }
                (Some(a), None) => a,
                (None, Some(b)) => b,
                (None, None) => unreachable!("fitted is not empty"),
            };
            fits[nearest].as_ref().expect("fitted").pose.clone()
        })
        .collect();
    Ok((targets, ik))
}

/// The tracked keypoints of frame `f` that have confidence.
fn tracked(targets: &[IkTargets], f: usize) -> [Option<Vector3<f64>>; NUM_KEYPOINTS] {
    let mut d = [None; NUM_KEYPOINTS];
    for k in 0..NUM_KEYPOINTS {
        if targets[f].confidence[k] > 0.0 {
            d[k] = targets[f].keypoints[k];
        }
    }
    d
}

/// The hand's rigid motion relative to the transition, per frame (identity before it, held
/// after the release), and the release frame (`n` when the grip holds to the end).
fn hand_motion(
    cfg: &Config,
    ep: &Episode,
    g: &AlignedGrasp,
    model: &dyn HandModel,
    targets: &[IkTargets],
    ik: &[HandPose],
) -> Result<(Vec<Isometry3<f64>>, usize), PropagateError> {
    let n = ep.len();
    let src = model.keypoints(&ik[g.frame]);
    let mut base = [0.0; NUM_KEYPOINTS];
    // Weights constant over the sequence (a keypoint's per-frame confidence would move the fit
    // whenever the model's keypoints and the tracked ones disagree); a missing keypoint drops out.
    for k in 0..NUM_KEYPOINTS {
        base[k] = if PALM.contains(&k) { cfg.palm_weight } else { 1.0 };
    }
    let half = ((cfg.motion_window_s * ep.meta.fps).round() as usize).max(1);
    let half_r = ((cfg.rotation_window_s * ep.meta.fps).round() as usize).max(1);
    let wide = half.max(half_r);
    let mut palm_only = [0.0; NUM_KEYPOINTS];
    for k in PALM {
        palm_only[k] = 1.0;
    }
    // Rigid fits of every keypoint (robust: fingers still closing just before the transition,
    // or shifting during manipulation, lose weight).
    let mut raw: Vec<Option<(Isometry3<f64>, [f64; NUM_KEYPOINTS])>> = vec![None; n];
    for f in g.frame.saturating_sub(wide)..n {
        raw[f] = robust_fit(&src, &tracked(targets, f), &base, cfg.robust_scale_m);
    }
    let Some((anchor, _)) = raw[g.frame] else {
        return Err(PropagateError::Episode {
            episode: ep.meta.id.clone(),
            reason: format!("the {} hand has fewer than 3 tracked keypoints at the transition frame {}", g.hand.as_str(), g.frame),
        });
    };
    let release = detect_release(cfg, g, &src, targets, &palm_only, wide, n);
    // After the release the fingers open: the palm alone carries the regression's last window.
    for f in release..n.min(release + wide + 1) {
        raw[f] = robust_fit(&src, &tracked(targets, f), &palm_only, cfg.robust_scale_m);
    }
    // Motion relative to the transition: the regressed fits (missing ones held), anchored at the
    // regressed fit of the transition frame.
    let pivot = Point3::from(src.iter().sum::<Vector3<f64>>() / NUM_KEYPOINTS as f64);
    let fits_only: Vec<Option<Isometry3<f64>>> = raw.iter().map(|r| r.map(|(t, _)| t)).collect();
    // Translation (the pivot's path) and rotation regressed over their own windows: the
    // pivot's path bends with the carry's accelerations (a short window), a single fit's
    // rotation is noisy (a longer window).
    let lo = g.frame.saturating_sub(wide);
    let path = regress_motion(&fits_only, lo, release, half, cfg.motion_order, &pivot);
    let turn = regress_motion(&fits_only, lo, release, half_r, cfg.motion_order, &pivot);
    let regressed: Vec<Option<Isometry3<f64>>> = path
        .iter()
        .zip(&turn)
        .map(|(p, r)| match (p, r) {
            (Some(p), Some(r)) => {
                Some(Isometry3::from_parts(Translation3::from((p * pivot).coords - r.rotation * pivot.coords), r.rotation))
            }
            _ => *p,
        })
        .collect();
    let anchor = regressed[g.frame].unwrap_or(anchor);
    let mut motion: Vec<Isometry3<f64>> = vec![Isometry3::identity(); n];
    let mut last = Isometry3::identity();
    for f in g.frame..release {
        if let Some(t) = regressed[f] {
            last = t * anchor.inverse();
        }
        motion[f] = last;
    }
    Ok((motion, release))
}

/// The release: the fingers leave the grip configuration, seen from the palm (mean distance of
/// the finger keypoints from where the palm's rigid motion carries them, above its level just
/// after the transition), walked back to its onset. `n` when the grip holds to the end.
fn detect_release(
    cfg: &Config,
    g: &AlignedGrasp,
    src: &[Vector3<f64>; NUM_KEYPOINTS],
    targets: &[IkTargets],
    palm_only: &[f64; NUM_KEYPOINTS],
    wide: usize,
    n: usize,
) -> usize {
    let drift: Vec<f64> = (0..n)
        .map(|f| {
            if f < g.frame {
                return f64::NAN;
            }
            let Some((p, _)) = robust_fit(src, &tracked(targets, f), palm_only, 1.0) else { return f64::NAN };
            let d = tracked(targets, f);
            let v: Vec<f64> = (0..NUM_KEYPOINTS)
                .filter(|k| !PALM.contains(k))
                .filter_map(|k| d[k].map(|q| ((p * Point3::from(src[k])).coords - q).norm()))
                .collect();
            if v.len() < 3 { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 }
        })
        .collect();
    let mut early: Vec<f64> = drift[g.frame..(g.frame + wide + 1).min(n)].iter().copied().filter(|d| d.is_finite()).collect();
    early.sort_by(f64::total_cmp);
    let level = early.get(early.len() / 2).copied().unwrap_or(0.0);
    let need = cfg.release_frames.max(1);
    let mut run_len = 0;
    for f in g.frame + 1..n {
        if drift[f] - level > cfg.release_distance_m {
            run_len += 1;
            if run_len >= need {
                let mut start = f + 1 - run_len;
                while start > g.frame + 1
                    && drift[start - 1].is_finite()
                    && drift[start - 1] - level > RELEASE_ONSET * cfg.release_distance_m
                {
                    start -= 1;
                }
                return start;
            }
        } else {
            run_len = 0;
        }
    }
    n
}

/// `T_world_from_object` per frame: the source's poses (shifted by the align offset) when
/// `object_motion` says so and the source has them, else the aligned object riding on the
/// hand's motion until the release and put down there. Also whether the source's were used.
fn object_poses(
    cfg: &Config,
    ep: &Episode,
    g: &AlignedGrasp,
    motion: &[Isometry3<f64>],
    release: usize,
) -> Result<(Vec<Isometry3<f64>>, bool), PropagateError> {
    let n = ep.len();
    let source = ep.object_poses.get(&g.uid).filter(|p| p.get(g.frame).is_some_and(Option::is_some));
    let use_source = match cfg.object_motion {
        ObjectMotion::Auto => source.is_some(),
        ObjectMotion::Hand => false,
        ObjectMotion::Source => {
            if source.is_none() {
                return Err(PropagateError::Object {
                    uid: g.uid.clone(),
                    reason: "object_motion is `source` but the episode has no pose of this object at the transition".into(),
                });
            }
            true
        }
    };
    let shift = Isometry3::from_parts(Translation3::from(g.offset), UnitQuaternion::identity());
    let objects: Vec<Isometry3<f64>> = if let (true, Some(poses)) = (use_source, source) {
        let mut last = g.world_from_object;
        (0..n)
            .map(|f| {
                if let Some(p) = poses.get(f).copied().flatten() {
                    last = shift * hoiprior_core::frames::iso_from_pose(&p);
                }
                if f == g.frame { g.world_from_object } else { last }
            })
            .collect()
    } else {
        let mut v = vec![g.world_from_object; n];
        for f in g.frame..release {
            v[f] = motion[f] * g.world_from_object;
        }
        let put = v[release.saturating_sub(1).max(g.frame)];
        for p in v.iter_mut().skip(release) {
            *p = put;
        }
        v
    };
    Ok((objects, use_source))
}

/// The hand pose and phase of every frame: the IK fit before the grasp window, the correction
/// faded in over the approach, the aligned grasp riding on the hand's motion during the
/// manipulation, and the correction and the riding wrist faded out after the release. Also the
/// window's first frame.
#[allow(clippy::too_many_arguments)]
fn hand_poses(
    cfg: &Config,
    ep: &Episode,
    g: &AlignedGrasp,
    ik: &[HandPose],
    correction: &Correction,
    motion: &[Isometry3<f64>],
    release: usize,
    use_source: bool,
) -> (Vec<HandPose>, Vec<Phase>, usize) {
    let n = ep.len();
    let window_start = (g.frame + 1).saturating_sub(cfg.window_frames);
    let fade_out = ((cfg.fade_out_s * ep.meta.fps).round() as usize).max(1);
    let aligned_wrist = g.pose.world_from_wrist();
    let riding = |f: usize| -> HandPose {
        let mut p = correction.apply(&ik[f], 1.0);
        if !use_source {
            let w = motion[f] * aligned_wrist;
            p.global = w.rotation.scaled_axis();
            p.translation = w.translation.vector;
        }
        p
    };
    // At the release the riding wrist hands over to the tracked one: the difference fades out.
    let last_ride = release.saturating_sub(1).max(g.frame);
    let handover = {
        let r = riding(last_ride).world_from_wrist();
        let c = correction.apply(&ik[last_ride], 1.0).world_from_wrist();
        r * c.inverse()
    };
    let mut poses = Vec::with_capacity(n);
    let mut phases = Vec::with_capacity(n);
    for f in 0..n {
        let (pose, phase) = if f == g.frame {
            (g.pose.clone(), Phase::Manipulation)
        } else if f < window_start {
            (ik[f].clone(), Phase::Before)
        } else if f < g.frame {
            let w = smoothstep((f - window_start + 1) as f64 / (g.frame - window_start + 1) as f64);
            (correction.apply(&ik[f], w), Phase::Approach)
        } else if f < release {
            (riding(f), Phase::Manipulation)
        } else {
            let s = smoothstep((f - release + 1) as f64 / fade_out as f64);
            let mut p = correction.apply(&ik[f], 1.0 - s);
            let h = Isometry3::from_parts(
                Translation3::from(handover.translation.vector * (1.0 - s)),
                UnitQuaternion::identity().slerp(&handover.rotation, 1.0 - s),
            );
            let w = h * p.world_from_wrist();
            p.global = w.rotation.scaled_axis();
            p.translation = w.translation.vector;
            (p, Phase::After)
        };
        poses.push(pose);
        phases.push(phase);
    }
    (poses, phases, window_start)
}

/// The metrics of every frame (the hand moved into the object's frame: one solid for all), with
/// the frames that penetrate deeper than `repair_threshold_m` repaired.
fn measure_and_repair(
    cfg: &Config,
    g: &AlignedGrasp,
    model: &dyn HandModel,
    poses: &[HandPose],
    phases: &[Phase],
    objects: &[Isometry3<f64>],
) -> Result<Vec<Frame>, PropagateError> {
    let solid =
        Solid::new(&g.mesh, Isometry3::identity()).map_err(|e| PropagateError::Object { uid: g.uid.clone(), reason: e.to_string() })?;
    let metrics_at = |pose: &HandPose, object: &Isometry3<f64>| -> Result<HandObjectMetrics, PropagateError> {
        let inv = object.inverse();
        let verts: Vec<Vector3<f64>> = model.vertices(pose).iter().map(|v| (inv * Point3::from(*v)).coords).collect();
        hand_object(&verts, model.faces(), model.fingerpads(), &solid, &cfg.metrics)
            .map_err(|e| PropagateError::Object { uid: g.uid.clone(), reason: e.to_string() })
    };
    let mut frames = Vec::with_capacity(poses.len());
    for f in 0..poses.len() {
        let mut pose = poses[f].clone();
        let mut m = metrics_at(&pose, &objects[f])?;
        let mut repaired = false;
        if f != g.frame && m.penetration_depth_m > cfg.repair_threshold_m {
            let (best_pose, best) = repair(cfg, g, model, &solid, &pose, &m, phases[f], &objects[f], &metrics_at)?;
            if best.penetration_depth_m < m.penetration_depth_m {
                pose = best_pose;
                m = best;
                repaired = true;
            }
        }
        frames.push(Frame { pose, world_from_object: objects[f], phase: phases[f], repaired, metrics: m });
    }
    Ok(frames)
}

/// The metrics of a hand pose against the object at a pose.
type MetricsAt<'a> = dyn Fn(&HandPose, &Isometry3<f64>) -> Result<HandObjectMetrics, PropagateError> + 'a;

/// The least penetrating of: the pose as given, the contact solver's repair in the object's
/// frame (offset frozen at 0; the attracted fingerpads kept in contact during manipulation),
/// and that repair pushed out along the penetrating vertices' mean surface normal.
#[allow(clippy::too_many_arguments)]
fn repair(
    cfg: &Config,
    g: &AlignedGrasp,
    model: &dyn HandModel,
    solid: &Solid,
    pose: &HandPose,
    m: &HandObjectMetrics,
    phase: Phase,
    object: &Isometry3<f64>,
    metrics_at: &MetricsAt<'_>,
) -> Result<(HandPose, HandObjectMetrics), PropagateError> {
    let inv = object.inverse();
    let local = HandPose {
        global: (inv.rotation * UnitQuaternion::from_scaled_axis(pose.global)).scaled_axis(),
        translation: (inv * Point3::from(pose.translation)).coords,
        articulation: pose.articulation.clone(),
    };
    let mut problem = Problem::new(&cfg.repair, model, &local, solid, Some(Vector3::zeros()));
    problem.translation_only = false;
    if phase == Phase::Manipulation {
        problem.attract(&g.attracted);
    }
    let s = problem.solve(problem.start(Vector3::zeros()));
    let fixed = pose_of(&s.z);
    let back = HandPose {
        global: (object.rotation * UnitQuaternion::from_scaled_axis(fixed.global)).scaled_axis(),
        translation: (object * Point3::from(fixed.translation)).coords,
        articulation: fixed.articulation,
    };
    let (mut best_pose, mut best) = (pose.clone(), m.clone());
    let m2 = metrics_at(&back, object)?;
    if m2.penetration_depth_m < best.penetration_depth_m {
        (best_pose, best) = (back, m2);
    }
    // What the solver leaves (its soft hinge balances the keypoint closeness): the whole hand
    // pushed out along the penetrating vertices' mean surface normal.
    if best.penetration_depth_m > cfg.repair_threshold_m
        && let Some(out) = push_out(model, &best_pose, object, solid, 0.5 * cfg.repair_threshold_m)
    {
        let m3 = metrics_at(&out, object)?;
        if m3.penetration_depth_m < best.penetration_depth_m {
            (best_pose, best) = (out, m3);
        }
    }
    Ok((best_pose, best))
}

/// The warnings about the frames: how many were repaired, and an approach that still
/// penetrates more than 3 mm after repair.
fn frame_warnings(cfg: &Config, g: &AlignedGrasp, frames: &[Frame], warnings: &mut Vec<StageWarning>) {
    let repaired = frames.iter().filter(|f| f.repaired).count();
    if repaired > 0 {
        warnings.push(WARN.make(
            Severity::Info,
            "frames_repaired",
            format!("{repaired} frames penetrated the object deeper than {:.1} mm and were pushed out", 1e3 * cfg.repair_threshold_m),
            Some(g.hand),
            None,
        ));
    }
    let deepest = frames
        .iter()
        .enumerate()
        .filter(|(_, f)| f.phase == Phase::Approach)
        .max_by(|a, b| a.1.metrics.penetration_depth_m.total_cmp(&b.1.metrics.penetration_depth_m));
    if let Some((f, fr)) = deepest
        && fr.metrics.penetration_depth_m > 0.003
    {
        warnings.push(WARN.make(
            Severity::Warning,
            "approach_penetration",
            format!("the approach still penetrates the object by {:.1} mm at frame {f} after repair", 1e3 * fr.metrics.penetration_depth_m),
            Some(g.hand),
            Some(f),
        ));
    }
}
