//! Evaluation against ground truth: a grasp whose true object pose and truly touching
//! fingerpads are known is perturbed (the object moved by a seeded offset), aligned, and
//! scored. The offset error is reported in full and along the directions the true contacts
//! constrain (the span of their surface normals: sliding along a cylinder's axis is not
//! observable from contact).

use crate::{Config, GraspResult, align_grasp};
use hoiprior_core::frames::iso_from_pose;
use hoiprior_core::hand::ik::{IkConfig, fit};
use hoiprior_core::hand::{HandModel, HandPose};
use hoiprior_core::metrics::Solid;
use hoiprior_core::rng::Lcg;
use hoiprior_datasets::objects::ObjectKind;
use hoiprior_datasets::synth::{SynthConfig, generate};
use hoiprior_schemas::Side;
use nalgebra::{Isometry3, Matrix3, SymmetricEigen, Translation3, Vector3};
use serde::Serialize;

/// One evaluated grasp.
#[derive(Debug, Clone, Serialize)]
pub struct EvalRow {
    pub episode: String,
    pub object: String,
    /// The offset applied to the true object (m).
    pub perturbation_m: [f64; 3],
    /// |recovered offset + perturbation| (m).
    pub offset_error_m: f64,
    /// The same error along the directions the true contacts constrain (m).
    pub constrained_offset_error_m: f64,
    /// How many directions the true contacts constrain (0–3).
    pub constrained_directions: usize,
    pub before_penetration_cm: f64,
    pub after_penetration_cm: f64,
    pub before_volume_cm3: f64,
    pub after_volume_cm3: f64,
    pub before_contact_ratio: f64,
    pub after_contact_ratio: f64,
    /// Truly touching fingerpads and those in contact after alignment.
    pub true_contacts: Vec<String>,
    pub after_contacts: Vec<String>,
    pub attracted: Vec<String>,
    /// The moved grasp still held as given and was polished without the offset search.
    pub polished: bool,
    pub iterations: usize,
    pub aligned: bool,
    pub seconds: f64,
    /// Whether the grasp holds before and after (when the config's checks are on).
    pub check_before: Option<hoiprior_schemas::align::GraspCheck>,
    pub check_after: Option<hoiprior_schemas::align::GraspCheck>,
}

/// A seeded perturbation: uniform direction, length uniform in `[0.3, 1] × max_m`.
pub fn perturbation(seed: u64, max_m: f64) -> Vector3<f64> {
    let mut rng = Lcg::new(seed.wrapping_mul(2_654_435_761).wrapping_add(17));
    let dir = loop {
        let v = Vector3::new(rng.centered(), rng.centered(), rng.centered());
        if v.norm() > 0.1 && v.norm() <= 1.0 {
            break v.normalize();
        }
    };
    dir * max_m * (0.3 + 0.7 * rng.uniform())
}

/// A generated grasp prepared as the benchmark and the search tests use it: synthetic episode
/// `index` of `seed` (tracks only, 3 mm tracking jitter), `hand` fitted by IK to the tracked
/// keypoints at the right hand's first true transition (the stage's [`crate::grasp_targets`]), the true object moved by
/// [`perturbation`]`(index, max_m)`; the held frames averaged as `cfg` says. Returns the IK
/// pose, the object kind and the moved solid.
pub fn perturbed_grasp(cfg: &Config, hand: &dyn HandModel, seed: u64, index: usize, max_m: f64) -> (HandPose, ObjectKind, Solid) {
    let ep = generate(seed, index, &SynthConfig { render: false, jitter: 0.003, ..Default::default() });
    let t = &ep.truth;
    let frame = t.transitions["right"][0];
    let (targets, _) = crate::grasp_targets(cfg, &ep.loaded.episode, Side::Right, frame).expect("the transition is inside the episode");
    let ik = fit(hand, &targets, &IkConfig::default()).pose;
    let kind = ObjectKind::from_uid(&t.target).expect("a synthetic target is a known kind");
    let pose = Translation3::from(perturbation(index as u64, max_m)) * iso_from_pose(&t.object_poses[&t.target][frame]);
    let object = Solid::new(&kind.mesh(), pose).expect("a synthetic object mesh is a valid solid");
    (ik, kind, object)
}

/// Directions constrained by the contact normals at the true pose: eigenvectors of `Σ n nᵀ`
/// with an eigenvalue of at least 10 % of the trace.
pub fn constrained_projector(model: &dyn HandModel, true_pose: &HandPose, object: &Solid, contacts: &[String]) -> (Matrix3<f64>, usize) {
    let verts = model.vertices(true_pose);
    let mut n = Matrix3::zeros();
    for name in contacts {
        let Some(ids) = model.fingerpads().get(name) else { continue };
        let best = ids.iter().map(|&i| object.query(&verts[i as usize])).min_by(|a, b| a.distance.total_cmp(&b.distance));
        if let Some(h) = best {
            n += h.gradient * h.gradient.transpose();
        }
    }
    let e = SymmetricEigen::new(n);
    let trace = e.eigenvalues.sum().max(1e-12);
    let mut p = Matrix3::zeros();
    let mut k = 0;
    for i in 0..3 {
        if e.eigenvalues[i] >= 0.1 * trace {
            let v = e.eigenvectors.column(i);
            p += v * v.transpose();
            k += 1;
        }
    }
    (p, k)
}

/// Perturb, align and score one grasp. `ik_pose` is the IK fit of the tracked (noisy)
/// keypoints; `true_pose` the hand's true pose (for the constrained directions).
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    cfg: &Config,
    model: &dyn HandModel,
    ik_pose: &HandPose,
    true_pose: &HandPose,
    mesh: &hoiprior_core::mesh::TriMesh,
    world_from_object: &Isometry3<f64>,
    true_contacts: &[String],
    perturbation: Vector3<f64>,
) -> Result<(GraspResult, f64, usize, f64), crate::AlignError> {
    let bad = |e: hoiprior_core::CoreError| {
        crate::AlignError::Contact(hoiprior_core::contact::ContactError::Object { uid: "truth".into(), reason: e.to_string() })
    };
    let truth = Solid::new(mesh, *world_from_object).map_err(bad)?;
    let (proj, k) = constrained_projector(model, true_pose, &truth, true_contacts);
    let moved = Solid::new(mesh, Translation3::from(perturbation) * world_from_object).map_err(bad)?;
    let t0 = std::time::Instant::now();
    let r = align_grasp(cfg, model, ik_pose, &moved, None)?;
    let secs = t0.elapsed().as_secs_f64();
    let err = r.offset + perturbation;
    Ok((r, (proj * err).norm(), k, secs))
}
