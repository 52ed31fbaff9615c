//! `hoi ik`: fit a hand model to an episode's tracked keypoints and summarize the fit per hand.

use crate::render::Render;
use anyhow::Result;
use hoiprior_datasets::load_episode;
use std::path::Path;

/// One hand's IK fit: frames fitted and bridged, keypoint error, time per frame.
#[derive(Debug, serde::Serialize)]
pub struct IkSummary {
    pub side: String,
    pub frames: usize,
    pub fitted: usize,
    pub bridged: usize,
    pub mean_error_mm: Option<f64>,
    pub max_error_mm: Option<f64>,
    pub ms_per_frame: f64,
}

/// The IK fit of one episode (what `hoi ik --json` prints).
#[derive(Debug, serde::Serialize)]
pub struct IkReport {
    pub id: String,
    pub model: String,
    pub hands: Vec<IkSummary>,
}

/// `hoi ik PATH`: load the episode and fit `model` to both hands.
pub fn ik(path: &Path, model: &str) -> Result<IkReport> {
    ik_episode(&load_episode(path)?.episode, model)
}

/// Fit `model` (a `ModelSpec`) to both hands of an episode already loaded.
pub fn ik_episode(ep: &hoiprior_schemas::Episode, model: &str) -> Result<IkReport> {
    use hoiprior_core::hand::{ModelSpec, ik as hik};
    let spec = ModelSpec::parse(model)?;
    let mut hands = Vec::new();
    for side in hoiprior_schemas::Side::BOTH {
        let hand = spec.load(side)?;
        let track = ep.hand(side);
        let kp: Vec<f64> = track.iter().flat_map(|f| f.keypoints.iter().flat_map(|k| k.unwrap_or([f64::NAN; 3]))).collect();
        let conf: Vec<f64> = track.iter().flat_map(|f| f.confidence.iter().map(|c| *c as f64)).collect();
        let t = std::time::Instant::now();
        let r = hik::fit_arrays(&hand, &kp, Some(&conf), ep.meta.fps, true, &hik::IkConfig::default());
        let ms = t.elapsed().as_secs_f64() * 1e3 / r.frames.max(1) as f64;
        let errs: Vec<f64> = r.mean_error.iter().copied().filter(|e| e.is_finite()).collect();
        hands.push(IkSummary {
            side: side.as_str().into(),
            frames: r.frames,
            fitted: r.mean_error.iter().zip(&r.observed).filter(|(e, o)| e.is_finite() && **o > 0).count(),
            bridged: r.observed.iter().zip(&r.global).filter(|(o, g)| **o == 0 && g.is_finite()).count(),
            mean_error_mm: (!errs.is_empty()).then(|| errs.iter().sum::<f64>() / errs.len() as f64 * 1e3),
            max_error_mm: errs.iter().copied().reduce(f64::max).map(|e| e * 1e3),
            ms_per_frame: ms,
        });
    }
    Ok(IkReport { id: ep.meta.id.clone(), model: model.to_string(), hands })
}

impl Render for IkReport {
    fn text(&self) {
        let r = self;
        println!("{}  IK with model {}", r.id, r.model);
        for h in &r.hands {
            let f = |v: Option<f64>| v.map(|x| format!("{x:.2} mm")).unwrap_or_else(|| "-".into());
            println!(
                "  {:<5}  {:>5} frames, {:>5} fitted, {:>3} bridged, mean error {}, max {}, {:.3} ms/frame",
                h.side,
                h.frames,
                h.fitted,
                h.bridged,
                f(h.mean_error_mm),
                f(h.max_error_mm),
                h.ms_per_frame
            );
        }
    }
}
