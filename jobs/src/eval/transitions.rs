//! `hoi eval transitions`: detected transitions against the true ones.

use super::{Result, bail, truth_pairs};
use hoiprior_core::stage::{Collect, Stage as _};
use hoiprior_datasets::load_episode;
use hoiprior_datasets::synth::Truth;
use hoiprior_schemas::Side;
use hoiprior_transitions::eval::{HandTruth, Summary, match_hand};
use hoiprior_transitions::{Config, Input, TransitionMode};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
/// `hoi eval transitions` output.
#[derive(Debug, Serialize)]
pub struct EvalReport {
    pub dir: String,
    pub tolerance_frames: usize,
    pub modes: BTreeMap<String, Summary>,
    pub errors: Vec<String>,
}

fn hand_truth(t: &Truth, side: Side) -> HandTruth {
    let s = side.as_str();
    let get = |m: &BTreeMap<String, Vec<usize>>| m.get(s).cloned().unwrap_or_default();
    let get2 = |m: &BTreeMap<String, Vec<[usize; 2]>>| m.get(s).cloned().unwrap_or_default();
    HandTruth {
        transitions: get(&t.transitions),
        dwells: get2(&t.dwells),
        releases: get(&t.releases),
        pauses: get2(&t.pauses),
        glitches: get(&t.glitch_frames),
    }
}

pub fn eval(dir: &Path, modes: &[TransitionMode], tolerance: usize) -> Result<EvalReport> {
    let pairs = truth_pairs(dir)?;
    if pairs.is_empty() {
        bail!(
            "{}: no episodes with ground truth (<id>.truth.json beside <id>.mcap or <n>.hdf5; make some with `hoi synth`)",
            dir.display()
        );
    }
    let mut summaries: BTreeMap<String, Summary> = modes.iter().map(|m| (m.as_str().to_string(), Summary::default())).collect();
    let mut errors = Vec::new();
    for (ep_path, truth_path) in pairs {
        // One bad episode never stops the evaluation: it is reported and skipped.
        let loaded = load_episode(&ep_path).map_err(anyhow::Error::from).and_then(|l| {
            let t = super::read_truth(&truth_path)?;
            Ok((l.episode, t))
        });
        let (ep, truth) = match loaded {
            Ok(x) => x,
            Err(e) => {
                errors.push(format!("{e:#}"));
                continue;
            }
        };
        for &mode in modes {
            let cfg = Config { mode, ..Config::default() };
            let out = match hoiprior_transitions::Transitions::run(&cfg, &mut Input::from_episode(&ep), &mut Collect::default()) {
                Ok(o) => o,
                Err(e) => {
                    errors.push(format!("{}: {e}", ep_path.display()));
                    continue;
                }
            };
            let s = summaries.get_mut(mode.as_str()).expect("mode summary");
            s.episodes += 1;
            for side in Side::BOTH {
                let det: Vec<usize> = out.hands[&side].transitions.iter().map(|t| t.frame).collect();
                s.add(&match_hand(&det, &hand_truth(&truth, side), tolerance, out.fps));
            }
        }
    }
    Ok(EvalReport { dir: dir.display().to_string(), tolerance_frames: tolerance, modes: summaries, errors })
}
