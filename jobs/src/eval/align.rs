//! `hoi eval align`: the true grasp perturbed, aligned and scored.

use super::{Context, Result, bail, truth_pairs};
use hoiprior_align::Config;
use hoiprior_align::eval::{EvalRow, evaluate, perturbation};
use hoiprior_core::contact::check::CheckObject;
use hoiprior_core::frames::iso_from_pose;
use hoiprior_core::hand::ik::{IkConfig, fit};
use hoiprior_core::rng::Lcg;
use hoiprior_datasets::load_episode;
use hoiprior_schemas::Side;
use hoiprior_schemas::align::GraspCheck;
use nalgebra::Vector3;
use serde::Serialize;
use std::path::Path;
/// `hoi eval align DIR`.
#[derive(Debug, Clone, Serialize)]
pub struct AlignEval {
    pub grasps: usize,
    pub max_offset_m: f64,
    pub articulation_noise_rad: f64,
    /// Aligned from the true hand pose (`--true-hand`), not the IK fit with noise.
    pub true_hand: bool,
    pub contact_threshold_m: f64,
    pub voxel_pitch_m: f64,
    pub before_penetration_cm: f64,
    pub after_penetration_cm: f64,
    pub before_volume_cm3: f64,
    pub after_volume_cm3: f64,
    pub before_contact_ratio: f64,
    pub after_contact_ratio: f64,
    /// Truly touching fingerpads in contact (share), before and after.
    pub before_true_contact: f64,
    pub after_true_contact: f64,
    /// Mean and p90 of the offset error along the constrained directions, over the grasps whose
    /// true fingerpad contacts constrain at least one direction (`constrained_grasps`); a grasp
    /// without any (a hook round a mug's handle touches with the fingers' sides, no pad) has
    /// nothing to measure there and is left out rather than counted as 0.
    pub offset_error_constrained_mm: f64,
    pub constrained_grasps: usize,
    pub offset_error_full_mm: f64,
    pub offset_error_constrained_p90_mm: f64,
    pub offset_error_constrained_median_mm: f64,
    /// Grasps checked ([`hoiprior_align::Config::check`]; 0 with the checks off), the shares
    /// that hold under the GraspTTA and the strict protocol before and after alignment, and
    /// the mean ε before and after.
    pub checked: usize,
    pub before_held_grasptta: f64,
    pub after_held_grasptta: f64,
    pub before_held_strict: f64,
    pub after_held_strict: f64,
    pub before_epsilon: f64,
    pub after_epsilon: f64,
    pub mean_perturbation_mm: f64,
    /// Grasps that still held as given and were polished without the offset search.
    pub polished: usize,
    pub ms_per_grasp: f64,
    pub rows: Vec<EvalRow>,
    pub errors: Vec<String>,
}

/// Articulation noise added to the IK fit by default ("pose noise"), radians.
pub const POSE_NOISE_RAD: f64 = 0.05;

/// Perturb, align and score the true grasp of every synthetic episode of `dir`.
/// `true_hand`: start from the true hand pose instead of the IK fit of the tracked keypoints
/// (no tracking or pose noise): the solver's own floor.
pub fn eval(dir: &Path, cfg: &Config, max_offset_m: f64, pose_noise_rad: f64, seed: u64, true_hand: bool) -> Result<AlignEval> {
    if !(pose_noise_rad.is_finite() && pose_noise_rad >= 0.0) {
        bail!("--pose-noise-rad must be a finite number ≥ 0, not {pose_noise_rad}");
    }
    let pairs = truth_pairs(dir)?;
    if pairs.is_empty() {
        bail!("{}: no episodes with ground truth (make some with `hoi synth`)", dir.display());
    }
    let hand = hoiprior_core::hand::open::open_hand_cached(Side::Right);
    let parts = hoiprior_core::sim::skinned_parts(hand);
    let mut objects: std::collections::BTreeMap<String, CheckObject> = std::collections::BTreeMap::new();
    let (mut rows, mut errors) = (Vec::new(), Vec::new());
    let (mut before_hit, mut after_hit, mut total) = (0usize, 0usize, 0usize);
    for (i, (ep_path, truth_path)) in pairs.iter().enumerate() {
        let row = (|| -> Result<(EvalRow, usize, usize, usize)> {
            let t = super::read_truth(truth_path)?;
            let frame = *t.transitions.get("right").and_then(|v| v.first()).context("truth has no right-hand transition")?;
            let true_pose = t.hand_poses.get("right").and_then(|p| p.get(frame)).context("truth has no hand pose")?.pose();
            let start = if true_hand {
                true_pose.clone()
            } else {
                let loaded = load_episode(ep_path)?;
                let (targets, _) = hoiprior_core::contact::grasp_targets(cfg, &loaded.episode, Side::Right, frame)
                    .context("transition past the episode")?;
                let mut noisy = fit(hand, &targets, &IkConfig::default()).pose;
                // Pose noise on top of the tracking noise.
                let mut rng = Lcg::new(seed ^ (i as u64).wrapping_mul(0x9e37_79b9));
                for a in noisy.articulation.iter_mut() {
                    *a += rng.gauss(pose_noise_rad);
                }
                noisy
            };
            let object = t.target_object().with_context(|| format!("unknown target {}", t.target))?;
            let pose = iso_from_pose(t.object_poses.get(&t.target).and_then(|p| p.get(frame)).context("truth has no object pose")?);
            let shift = perturbation(seed.wrapping_add(i as u64), max_offset_m);
            let mesh = object.mesh();
            let (mut r, constrained, k, secs) = evaluate(cfg, hand, &start, &true_pose, &mesh, &pose, &t.contact_fingerpads, shift)?;
            if cfg.check.enabled {
                let kind = object.kind.name().to_string();
                if !objects.contains_key(&kind) {
                    objects.insert(kind.clone(), CheckObject::new(&mesh)?);
                }
                let given = nalgebra::Translation3::from(shift) * pose;
                hoiprior_align::check_result(cfg, hand, &parts, &mut r, &objects[&kind], &given, None)?;
            }
            let hit = |m: &hoiprior_core::metrics::HandObjectMetrics| {
                t.contact_fingerpads.iter().filter(|c| m.fingerpads_in_contact.contains(c)).count()
            };
            let row = EvalRow {
                episode: t.id.clone(),
                object: object.kind.name().into(),
                perturbation_m: [shift.x, shift.y, shift.z],
                offset_error_m: (r.offset + shift).norm(),
                constrained_offset_error_m: constrained,
                constrained_directions: k,
                before_penetration_cm: 100.0 * r.before.penetration_depth_m,
                after_penetration_cm: 100.0 * r.after.penetration_depth_m,
                before_volume_cm3: 1e6 * r.before.intersection_volume_m3,
                after_volume_cm3: 1e6 * r.after.intersection_volume_m3,
                before_contact_ratio: r.before.contact_ratio,
                after_contact_ratio: r.after.contact_ratio,
                true_contacts: t.contact_fingerpads.clone(),
                after_contacts: r.after.fingerpads_in_contact.clone(),
                attracted: r.attracted.clone(),
                polished: r.polished,
                iterations: r.iterations,
                aligned: r.aligned,
                seconds: secs,
                check_before: r.check_before.clone(),
                check_after: r.check_after.clone(),
            };
            Ok((row, hit(&r.before), hit(&r.after), t.contact_fingerpads.len()))
        })();
        match row {
            Ok((r, b, a, n)) => {
                before_hit += b;
                after_hit += a;
                total += n;
                rows.push(r);
            }
            Err(e) => errors.push(format!("{}: {e:#}", ep_path.display())),
        }
    }
    let n = rows.len().max(1) as f64;
    let mean = |f: &dyn Fn(&EvalRow) -> f64| rows.iter().map(f).sum::<f64>() / n;
    let mut cons: Vec<f64> = rows.iter().filter(|r| r.constrained_directions > 0).map(|r| r.constrained_offset_error_m).collect();
    cons.sort_by(f64::total_cmp);
    let checks: Vec<(&GraspCheck, &GraspCheck)> =
        rows.iter().filter_map(|r| Some((r.check_before.as_ref()?, r.check_after.as_ref()?))).collect();
    let m = checks.len().max(1) as f64;
    let share = |f: &dyn Fn(&(&GraspCheck, &GraspCheck)) -> bool| checks.iter().filter(|c| f(c)).count() as f64 / m;
    let median = if cons.is_empty() {
        f64::NAN
    } else if cons.len() % 2 == 1 {
        cons[cons.len() / 2]
    } else {
        0.5 * (cons[cons.len() / 2 - 1] + cons[cons.len() / 2])
    };
    Ok(AlignEval {
        grasps: rows.len(),
        max_offset_m,
        articulation_noise_rad: if true_hand { 0.0 } else { pose_noise_rad },
        true_hand,
        contact_threshold_m: cfg.metrics.contact_threshold_m,
        voxel_pitch_m: cfg.metrics.voxel_pitch_m,
        before_penetration_cm: mean(&|r| r.before_penetration_cm),
        after_penetration_cm: mean(&|r| r.after_penetration_cm),
        before_volume_cm3: mean(&|r| r.before_volume_cm3),
        after_volume_cm3: mean(&|r| r.after_volume_cm3),
        before_contact_ratio: mean(&|r| r.before_contact_ratio),
        after_contact_ratio: mean(&|r| r.after_contact_ratio),
        before_true_contact: before_hit as f64 / total.max(1) as f64,
        after_true_contact: after_hit as f64 / total.max(1) as f64,
        offset_error_constrained_mm: 1e3 * cons.iter().sum::<f64>() / cons.len().max(1) as f64,
        constrained_grasps: cons.len(),
        offset_error_full_mm: 1e3 * mean(&|r| r.offset_error_m),
        offset_error_constrained_p90_mm: 1e3 * cons.get((cons.len() * 9) / 10).copied().unwrap_or(f64::NAN),
        offset_error_constrained_median_mm: 1e3 * median,
        checked: checks.len(),
        before_held_grasptta: share(&|c| c.0.grasptta_holds),
        after_held_grasptta: share(&|c| c.1.grasptta_holds),
        before_held_strict: share(&|c| c.0.strict_holds == Some(true)),
        after_held_strict: share(&|c| c.1.strict_holds == Some(true)),
        before_epsilon: checks.iter().map(|c| c.0.epsilon).sum::<f64>() / m,
        after_epsilon: checks.iter().map(|c| c.1.epsilon).sum::<f64>() / m,
        mean_perturbation_mm: 1e3 * mean(&|r| Vector3::from(r.perturbation_m).norm()),
        polished: rows.iter().filter(|r| r.polished).count(),
        ms_per_grasp: 1e3 * mean(&|r| r.seconds),
        rows,
        errors,
    })
}
