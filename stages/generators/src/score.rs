//! Scoring generated grasps with the metric code QA uses (`core::metrics::hand_object` and the
//! simulation of `hoiprior_core::sim::simulate_grasp`), and the summary figures of a validation run.

use crate::data::Sample;
use hoiprior_core::hand::{HandPose, SkinnedHand};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::{MetricsConfig, Solid, hand_object};
use hoiprior_core::sim::SimConfig;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// The figures of one generated grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspScore {
    pub penetration_depth_cm: f64,
    pub intersection_volume_cm3: f64,
    /// Share of hand vertices within 5 mm of the object (inside included).
    pub contact_ratio: f64,
    /// Whether any hand vertex is within 5 mm.
    pub in_contact: bool,
    pub sim_displacement_cm: f64,
    pub sim_success: bool,
}

/// Score `pose` against the sample's object at its pose at the transition.
pub fn score_pose(
    pose: &HandPose,
    sample: &Sample,
    model: &SkinnedHand,
    parts: &[u32],
    metrics: &MetricsConfig,
    sim: &SimConfig,
) -> Result<GraspScore, String> {
    use hoiprior_core::hand::HandModel as _;
    let solid = Solid::new(&sample.mesh, sample.world_from_object).map_err(|e| e.to_string())?;
    let verts = model.vertices(pose);
    let m = hand_object(&verts, model.faces(), model.fingerpads(), &solid, metrics).map_err(|e| e.to_string())?;
    let hand_mesh = TriMesh { vertices: verts.iter().map(|v| [v.x, v.y, v.z]).collect(), triangles: model.faces().to_vec() };
    let s =
        hoiprior_core::sim::simulate_grasp(&hand_mesh, parts, &sample.mesh, &sample.world_from_object, sim).map_err(|e| e.to_string())?;
    Ok(GraspScore {
        penetration_depth_cm: 100.0 * m.penetration_depth_m,
        intersection_volume_cm3: 1e6 * m.intersection_volume_m3,
        contact_ratio: m.contact_ratio,
        in_contact: m.in_contact,
        sim_displacement_cm: 100.0 * s.displacement_m,
        sim_success: s.success,
    })
}

/// Mean pairwise distance (cm) of the 21 keypoints of samples drawn for one condition: the
/// mean over keypoints of their distance, averaged over pairs.
pub fn diversity_cm(keypoints: &[[Vector3<f64>; 21]]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0;
    for i in 0..keypoints.len() {
        for j in i + 1..keypoints.len() {
            sum += keypoints[i].iter().zip(&keypoints[j]).map(|(a, b)| (a - b).norm()).sum::<f64>() / 21.0;
            n += 1;
        }
    }
    if n == 0 { 0.0 } else { 100.0 * sum / n as f64 }
}

/// The validation figures of one model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelReport {
    pub model: String,
    /// Conditions (test grasps) and samples scored.
    pub conditions: usize,
    pub samples: usize,
    pub penetration_depth_cm: f64,
    pub intersection_volume_cm3: f64,
    pub contact_ratio: f64,
    /// Share of samples with any hand vertex within 5 mm of the object.
    pub contact_rate: f64,
    pub sim_displacement_cm: f64,
    /// Share of samples the object stays in (displacement below the threshold).
    pub sim_success_rate: f64,
    /// Mean pairwise keypoint distance between samples of one condition (cm).
    pub diversity_cm: f64,
    /// Share of samples whose intent the recognizer reads as the requested one (`null` when
    /// the checkpoint has no recognizer).
    pub intent_accuracy: Option<f64>,
    /// Wall time per sample (s), batched over the test conditions, excluding scoring.
    pub inference_s_per_sample: f64,
    /// Samples that gave no valid pose or could not be scored.
    pub failed: usize,
}

/// Aggregate per-sample scores.
pub fn summarize(
    model: &str,
    conditions: usize,
    scores: &[GraspScore],
    diversity: f64,
    intent_accuracy: Option<f64>,
    seconds_per_sample: f64,
    failed: usize,
) -> ModelReport {
    let n = scores.len().max(1) as f64;
    let mean = |f: &dyn Fn(&GraspScore) -> f64| scores.iter().map(f).sum::<f64>() / n;
    ModelReport {
        model: model.into(),
        conditions,
        samples: scores.len(),
        penetration_depth_cm: mean(&|s| s.penetration_depth_cm),
        intersection_volume_cm3: mean(&|s| s.intersection_volume_cm3),
        contact_ratio: mean(&|s| s.contact_ratio),
        contact_rate: mean(&|s| s.in_contact as u8 as f64),
        sim_displacement_cm: mean(&|s| s.sim_displacement_cm),
        sim_success_rate: mean(&|s| s.sim_success as u8 as f64),
        diversity_cm: diversity,
        intent_accuracy,
        inference_s_per_sample: seconds_per_sample,
        failed,
    }
}

/// The mean of one figure over repeated runs (training seeds) and its standard error
/// (sample standard deviation / √n; 0 for a single run).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanSe {
    pub mean: f64,
    pub se: f64,
    pub n: usize,
}

impl MeanSe {
    pub fn of(values: &[f64]) -> MeanSe {
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n.max(1) as f64;
        let se =
            if n < 2 { 0.0 } else { (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt() / (n as f64).sqrt() };
        MeanSe { mean, se, n }
    }
}

/// One quality figure of a model against a baseline, each over its runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FigureComparison {
    pub figure: String,
    pub higher_is_better: bool,
    pub model: MeanSe,
    pub baseline: MeanSe,
    /// The model's mean is equal to or better than the baseline's.
    pub equal_or_better: bool,
    /// (model − baseline) / √(se_model² + se_baseline²), signed so that positive is better
    /// (0 when both standard errors are 0): how many standard errors the difference is.
    pub better_by_se: f64,
}

/// The three figures the flow model is held to against the DDPM baseline (penetration depth,
/// contact ratio, simulation success), each model over its runs (one report per training seed).
pub fn compare_quality(model: &[ModelReport], baseline: &[ModelReport]) -> Vec<FigureComparison> {
    type Figure = (&'static str, bool, fn(&ModelReport) -> f64);
    let figures: [Figure; 3] = [
        ("penetration_depth_cm", false, |m| m.penetration_depth_cm),
        ("contact_ratio", true, |m| m.contact_ratio),
        ("sim_success_rate", true, |m| m.sim_success_rate),
    ];
    figures
        .into_iter()
        .map(|(figure, higher_is_better, f)| {
            let a = MeanSe::of(&model.iter().map(f).collect::<Vec<_>>());
            let b = MeanSe::of(&baseline.iter().map(f).collect::<Vec<_>>());
            let better = if higher_is_better { a.mean - b.mean } else { b.mean - a.mean };
            let se = (a.se.powi(2) + b.se.powi(2)).sqrt();
            FigureComparison {
                figure: figure.into(),
                higher_is_better,
                model: a,
                baseline: b,
                equal_or_better: better >= 0.0,
                better_by_se: if se > 0.0 { better / se } else { 0.0 },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diversity_of_identical_samples_is_zero_and_grows_with_spread() {
        let a = [Vector3::zeros(); 21];
        assert_eq!(diversity_cm(&[a, a]), 0.0);
        let b = [Vector3::new(0.01, 0.0, 0.0); 21];
        assert!((diversity_cm(&[a, b]) - 1.0).abs() < 1e-12);
    }

    fn report(pen: f64, contact: f64, sim: f64) -> ModelReport {
        let s = GraspScore {
            penetration_depth_cm: pen,
            intersection_volume_cm3: 0.0,
            contact_ratio: contact,
            in_contact: true,
            sim_displacement_cm: 0.0,
            sim_success: false,
        };
        ModelReport { sim_success_rate: sim, ..summarize("m", 1, &[s], 0.0, None, 0.0, 0) }
    }

    #[test]
    fn mean_and_standard_error_over_runs() {
        let m = MeanSe::of(&[1.0, 2.0, 3.0, 6.0]);
        assert_eq!(m.n, 4);
        assert!((m.mean - 3.0).abs() < 1e-12);
        // Sample variance (4 + 1 + 0 + 9) / 3, over √4.
        assert!((m.se - (14.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        assert_eq!(MeanSe::of(&[5.0]).se, 0.0);
    }

    #[test]
    fn quality_comparison_reads_each_figure_in_its_direction() {
        let flow = [report(0.30, 0.0625, 0.30), report(0.34, 0.1875, 0.40)];
        let base = [report(0.32, 0.125, 0.30), report(0.36, 0.125, 0.20)];
        let c = compare_quality(&flow, &base);
        let names: Vec<&str> = c.iter().map(|f| f.figure.as_str()).collect();
        assert_eq!(names, ["penetration_depth_cm", "contact_ratio", "sim_success_rate"]);
        // Lower penetration is better; equal mean contact counts as equal; higher success.
        assert!(c.iter().all(|f| f.equal_or_better), "{c:?}");
        assert!(c[0].better_by_se > 0.0 && c[1].better_by_se.abs() < 1e-9 && c[2].better_by_se > 0.0);
        // Penetration: the difference 0.02 over √(0.02² + 0.02²) standard errors.
        assert!((c[0].better_by_se - 0.02 / (2.0f64 * 0.0004).sqrt()).abs() < 1e-9);
        let worse = compare_quality(&base, &flow);
        assert!(!worse[0].equal_or_better && worse[1].equal_or_better && !worse[2].equal_or_better);
    }
}
