//! Scoring generated grasps with the metric code QA uses (`core::metrics::hand_object`, the
//! GraspTTA-protocol simulation of `hoiprior_core::sim::simulate_grasp` and the strict protocol
//! of `hoiprior_core::sim::simulate_strict_with`), and the summary figures of a validation run.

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
    /// Strict protocol ([`SimConfig::strict`]): the largest displacement over the six gravity
    /// directions (cm) and whether the object stayed within the threshold under all of them;
    /// `None` for a sample outside the strict sample ([`strict_sample`]).
    #[serde(default)]
    pub strict_displacement_cm: Option<f64>,
    #[serde(default)]
    pub strict_success: Option<bool>,
}

/// Which of `total` scored samples also run the strict protocol: `n` of them (all when
/// `n ≥ total`), chosen by a seeded hash of their index so that every model of one validation
/// run is held to the same samples.
pub fn strict_sample(total: usize, n: usize, seed: u64) -> Vec<bool> {
    let mix = |i: u64| {
        let mut z = seed ^ i.wrapping_mul(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    let mut order: Vec<usize> = (0..total).collect();
    order.sort_by_key(|&i| (mix(i as u64), i));
    let mut pick = vec![false; total];
    for &i in order.iter().take(n) {
        pick[i] = true;
    }
    pick
}

/// Score `pose` against the sample's object at its pose at the transition.
pub fn score_pose(
    pose: &HandPose,
    sample: &Sample,
    model: &SkinnedHand,
    parts: &[u32],
    metrics: &MetricsConfig,
    sim: &SimConfig,
    strict: bool,
) -> Result<GraspScore, String> {
    use hoiprior_core::hand::HandModel as _;
    let solid = Solid::new(&sample.mesh, sample.world_from_object).map_err(|e| e.to_string())?;
    let verts = model.vertices(pose);
    let m = hand_object(&verts, model.faces(), model.fingerpads(), &solid, metrics).map_err(|e| e.to_string())?;
    let hand_mesh = TriMesh { vertices: verts.iter().map(|v| [v.x, v.y, v.z]).collect(), triangles: model.faces().to_vec() };
    use hoiprior_core::sim::{HAND_CELL_M, SimHand, SimObject, simulate_strict_with, simulate_with};
    let err = |e: hoiprior_core::CoreError| e.to_string();
    let object = SimObject::new(&sample.mesh, sim.max_convex_hulls).map_err(err)?;
    let hand = SimHand::convex_pieces(&hand_mesh, Some(parts), HAND_CELL_M).map_err(err)?;
    let s = simulate_with(&object, &hand, &sample.world_from_object, sim).map_err(err)?;
    let strict_cfg = SimConfig { max_convex_hulls: sim.max_convex_hulls, ..SimConfig::strict() };
    let strict =
        if strict { Some(simulate_strict_with(&object, &hand, &sample.world_from_object, &strict_cfg).map_err(err)?) } else { None };
    Ok(GraspScore {
        penetration_depth_cm: 100.0 * m.penetration_depth_m,
        intersection_volume_cm3: 1e6 * m.intersection_volume_m3,
        contact_ratio: m.contact_ratio,
        in_contact: m.in_contact,
        sim_displacement_cm: 100.0 * s.displacement_m,
        sim_success: s.success,
        strict_displacement_cm: strict.as_ref().map(|r| 100.0 * r.max_displacement_m),
        strict_success: strict.map(|r| r.holds),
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
    /// Strict protocol, over the strict sample: mean largest displacement over the six gravity
    /// directions (cm), the share of samples that hold under all six, and how many samples ran
    /// it (`None` / 0 when none did).
    #[serde(default)]
    pub strict_displacement_cm: Option<f64>,
    #[serde(default)]
    pub strict_success_rate: Option<f64>,
    #[serde(default)]
    pub strict_samples: usize,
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
    let strict_mean = |f: &dyn Fn(&GraspScore) -> Option<f64>| {
        let v: Vec<f64> = scores.iter().filter_map(f).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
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
        strict_displacement_cm: strict_mean(&|s| s.strict_displacement_cm),
        strict_success_rate: strict_mean(&|s| s.strict_success.map(|h| h as u8 as f64)),
        strict_samples: scores.iter().filter(|s| s.strict_success.is_some()).count(),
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

/// The figures the flow model is held to against the DDPM baseline (penetration depth, contact
/// ratio, simulation success under both protocols), each model over its runs (one report per
/// training seed). A figure some report lacks (the strict success rate of a run without a
/// strict sample) is left out.
pub fn compare_quality(model: &[ModelReport], baseline: &[ModelReport]) -> Vec<FigureComparison> {
    type Figure = (&'static str, bool, fn(&ModelReport) -> Option<f64>);
    let figures: [Figure; 4] = [
        ("penetration_depth_cm", false, |m| Some(m.penetration_depth_cm)),
        ("contact_ratio", true, |m| Some(m.contact_ratio)),
        ("sim_success_rate", true, |m| Some(m.sim_success_rate)),
        ("strict_success_rate", true, |m| m.strict_success_rate),
    ];
    figures
        .into_iter()
        .filter_map(|(figure, higher_is_better, f)| {
            let a = MeanSe::of(&model.iter().map(f).collect::<Option<Vec<_>>>()?);
            let b = MeanSe::of(&baseline.iter().map(f).collect::<Option<Vec<_>>>()?);
            let better = if higher_is_better { a.mean - b.mean } else { b.mean - a.mean };
            let se = (a.se.powi(2) + b.se.powi(2)).sqrt();
            Some(FigureComparison {
                figure: figure.into(),
                higher_is_better,
                model: a,
                baseline: b,
                equal_or_better: better >= 0.0,
                better_by_se: if se > 0.0 { better / se } else { 0.0 },
            })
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
        ModelReport { strict_success_rate: Some(sim / 2.0), ..report_without_strict(pen, contact, sim) }
    }

    fn report_without_strict(pen: f64, contact: f64, sim: f64) -> ModelReport {
        let s = GraspScore {
            penetration_depth_cm: pen,
            intersection_volume_cm3: 0.0,
            contact_ratio: contact,
            in_contact: true,
            sim_displacement_cm: 0.0,
            sim_success: false,
            strict_displacement_cm: None,
            strict_success: None,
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
        assert_eq!(names, ["penetration_depth_cm", "contact_ratio", "sim_success_rate", "strict_success_rate"]);
        // Lower penetration is better; equal mean contact counts as equal; higher success.
        assert!(c.iter().all(|f| f.equal_or_better), "{c:?}");
        assert!(c[0].better_by_se > 0.0 && c[1].better_by_se.abs() < 1e-9 && c[2].better_by_se > 0.0);
        // Penetration: the difference 0.02 over √(0.02² + 0.02²) standard errors.
        assert!((c[0].better_by_se - 0.02 / (2.0f64 * 0.0004).sqrt()).abs() < 1e-9);
        let worse = compare_quality(&base, &flow);
        assert!(!worse[0].equal_or_better && worse[1].equal_or_better && !worse[2].equal_or_better);
        assert!(!worse[3].equal_or_better && worse[3].better_by_se < 0.0);
        // A run without a strict sample leaves the strict figure out.
        let no_strict = [report_without_strict(0.30, 0.0625, 0.30), report(0.34, 0.1875, 0.40)];
        let names: Vec<String> = compare_quality(&no_strict, &base).into_iter().map(|f| f.figure).collect();
        assert_eq!(names, ["penetration_depth_cm", "contact_ratio", "sim_success_rate"]);
    }

    #[test]
    fn strict_sample_is_seeded_sized_and_stable() {
        let a = strict_sample(100, 16, 7);
        assert_eq!(a.iter().filter(|&&p| p).count(), 16);
        assert_eq!(a, strict_sample(100, 16, 7));
        assert_ne!(a, strict_sample(100, 16, 8));
        assert!(strict_sample(10, 64, 0).iter().all(|&p| p));
        assert!(strict_sample(10, 0, 0).iter().all(|&p| !p));
        // The sample is spread over the list, not its head.
        assert!(a[50..].iter().any(|&p| p));
    }

    #[test]
    fn summary_of_strict_figures_covers_the_strict_sample_only() {
        let mut s = report_without_strict(0.0, 0.0, 0.0);
        assert_eq!((s.strict_success_rate, s.strict_samples), (None, 0));
        let score = |strict: Option<bool>| GraspScore {
            penetration_depth_cm: 0.1,
            intersection_volume_cm3: 0.0,
            contact_ratio: 0.0,
            in_contact: true,
            sim_displacement_cm: 1.0,
            sim_success: true,
            strict_displacement_cm: strict.map(|h| if h { 1.0 } else { 9.0 }),
            strict_success: strict,
        };
        s = summarize("m", 1, &[score(Some(true)), score(None), score(Some(false)), score(Some(true))], 0.0, None, 0.0, 0);
        assert_eq!(s.strict_samples, 3);
        assert!((s.strict_success_rate.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.strict_displacement_cm.unwrap() - 11.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.sim_success_rate, 1.0);
    }
}
