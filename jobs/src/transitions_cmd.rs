//! `hoi transitions` and `hoi eval transitions`: I/O around the `transitions` stage.

use anyhow::{Context, Result, bail};
use hoiprior_core::stage::Collect;
use hoiprior_datasets::load_episode;
use hoiprior_datasets::synth::Truth;
use hoiprior_schemas::Side;
use hoiprior_schemas::transitions::TransitionsReport;
use hoiprior_transitions::eval::{HandTruth, Summary, match_hand};
use hoiprior_transitions::{Config, Input, TransitionMode};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub fn parse_mode(s: &str) -> Result<TransitionMode> {
    match s {
        "paper" => Ok(TransitionMode::Paper),
        "default" => Ok(TransitionMode::Default),
        other => bail!("--mode {other:?}: expected paper or default"),
    }
}

/// Detect on one episode; optionally write the SVG plot (temp file, then rename).
pub fn detect(path: &Path, mode: TransitionMode, plot: Option<&Path>) -> Result<TransitionsReport> {
    let ep = load_episode(path)?.episode;
    detect_with_plot(&ep, mode, plot).with_context(|| format!("{}: transitions", path.display()))
}

/// Detect on an episode already loaded.
pub fn detect_episode(ep: &hoiprior_schemas::Episode, mode: TransitionMode) -> Result<TransitionsReport> {
    detect_with_plot(ep, mode, None).with_context(|| format!("{}: transitions", ep.meta.id))
}

fn detect_with_plot(ep: &hoiprior_schemas::Episode, mode: TransitionMode, plot: Option<&Path>) -> Result<TransitionsReport> {
    let cfg = Config { mode, keep_series: plot.is_some(), ..Config::default() };
    let input = Input::from_episode(ep);
    let mut rep = Collect::default();
    let out = hoiprior_transitions::run(&cfg, &input, &mut rep)?;
    if let Some(p) = plot {
        if p.extension().and_then(|e| e.to_str()).is_none_or(|e| !e.eq_ignore_ascii_case("svg")) {
            bail!("--plot {}: only SVG is written (name the file *.svg)", p.display());
        }
        let svg = hoiprior_transitions::plot::svg(&out, &format!("{} — transitions ({})", ep.meta.id, mode.as_str()))
            .map_err(|e| anyhow::anyhow!("{}: cannot draw the plot: {e}", p.display()))?;
        crate::write_atomic(p, svg.as_bytes())?;
    }
    let key = hoiprior_transitions::run_key(&cfg, &input.digest());
    Ok(out.report(&ep.meta.id, rep.0, key))
}

pub fn print(r: &TransitionsReport) {
    println!("{}  mode {}  {:.1} fps", r.episode, r.mode.as_str(), r.fps);
    for (side, s) in &r.stats {
        println!(
            "  {:<5} tracked {}/{} frames, {} glitch frames dropped, {} bridged, {} not bridged",
            side.as_str(),
            s.tracked_frames,
            s.frames,
            s.glitch_frames,
            s.bridged_frames,
            s.unbridged_frames
        );
    }
    if r.transitions.is_empty() {
        println!("  no transitions");
    }
    for t in &r.transitions {
        let x = &t.features;
        println!(
            "  {:<5} frame {:>5}  t {:>8.3} s  score {:.2}  speed {:.3} m/s  turn {:>5.1}°  rotate {:>5.1}°  curl {:>+5.1}°  carry {:.1} cm",
            t.hand.as_str(),
            t.frame,
            t.timestamp_ns as f64 / 1e9,
            t.score,
            x.speed_mps,
            x.direction_change_deg,
            x.orientation_change_deg,
            x.curl_change_deg.unwrap_or(f64::NAN),
            x.carry_m * 100.0
        );
    }
    if !r.rejected.is_empty() {
        let mut by: BTreeMap<&str, usize> = BTreeMap::new();
        for c in &r.rejected {
            *by.entry(c.reason.as_str()).or_default() += 1;
        }
        let list: Vec<String> = by.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!("  rejected candidates: {}", list.join(", "));
    }
    for w in &r.warnings {
        println!("  warning [{}]: {}", w.code, w.message);
    }
}

/// `hoi eval transitions` output.
#[derive(Debug, Serialize)]
pub struct EvalReport {
    pub dir: String,
    pub tolerance_frames: usize,
    pub modes: BTreeMap<String, Summary>,
    pub errors: Vec<String>,
}

/// Episodes with ground truth in `dir`: `<stem>.truth.json` next to `<stem>.mcap` or
/// `<stem>.hdf5` (the `hoi synth` layouts), searched one folder deep too.
pub(crate) fn truth_pairs(dir: &Path) -> Result<Vec<(PathBuf, PathBuf)>> {
    let mut out = Vec::new();
    let mut dirs = vec![dir.to_path_buf()];
    let rd = std::fs::read_dir(dir).with_context(|| format!("{}: cannot list", dir.display()))?;
    for e in rd.flatten() {
        if e.path().is_dir() {
            dirs.push(e.path());
        }
    }
    for d in dirs {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            let Some(stem) = p.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_suffix(".truth.json")) else { continue };
            let ep = ["mcap", "hdf5"].iter().map(|x| d.join(format!("{stem}.{x}"))).find(|c| c.exists());
            if let Some(ep) = ep {
                out.push((ep, p));
            }
        }
    }
    out.sort();
    Ok(out)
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
            let text = std::fs::read_to_string(&truth_path).with_context(|| format!("{}: cannot read", truth_path.display()))?;
            let t: Truth = serde_json::from_str(&text).with_context(|| format!("{}: not a truth file", truth_path.display()))?;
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
            let out = match hoiprior_transitions::run(&cfg, &Input::from_episode(&ep), &mut Collect::default()) {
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

pub fn print_eval(r: &EvalReport) {
    println!("transition detection on {} (correct: within {} frames or inside the grasp dwell)", r.dir, r.tolerance_frames);
    println!(
        "{:<8} {:>8} {:>5} {:>5} {:>5} {:>9} {:>7} {:>6} {:>11}  false positives by kind",
        "mode", "episodes", "TP", "FP", "FN", "precision", "recall", "F1", "|offset| fr"
    );
    for (mode, s) in &r.modes {
        let kinds: Vec<String> = s.false_positives_by_kind.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!(
            "{:<8} {:>8} {:>5} {:>5} {:>5} {:>9.3} {:>7.3} {:>6.3} {:>11.2}  {}",
            mode,
            s.episodes,
            s.counts.true_positives,
            s.counts.false_positives,
            s.counts.false_negatives,
            s.precision,
            s.recall,
            s.f1,
            s.mean_abs_offset_frames,
            if kinds.is_empty() { "-".into() } else { kinds.join(", ") }
        );
    }
    for e in &r.errors {
        eprintln!("error: {e}");
    }
}
