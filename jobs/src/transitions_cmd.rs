//! `hoi transitions` and `hoi eval transitions`: I/O around the `transitions` stage.

use crate::render::Render;
use anyhow::{Context, Result, bail};
use hoiprior_core::stage::Collect;
use hoiprior_core::stage::Stage as _;
use hoiprior_datasets::load_episode;
use hoiprior_jobs::eval::transitions::EvalReport;
use hoiprior_schemas::transitions::TransitionsReport;
use hoiprior_transitions::{Config, Input, TransitionMode};
use std::collections::BTreeMap;
use std::path::Path;

/// `--mode`: `paper` or `default`.
pub fn parse_mode(s: &str) -> Result<TransitionMode> {
    match s {
        "paper" => Ok(TransitionMode::Paper),
        "default" => Ok(TransitionMode::Default),
        other => bail!("--mode {other:?}: expected paper or default"),
    }
}

/// `--mode` of `hoi eval transitions`: `both`, or one mode.
pub fn parse_modes(s: &str) -> Result<Vec<TransitionMode>> {
    if s == "both" { Ok(vec![TransitionMode::Paper, TransitionMode::Default]) } else { parse_mode(s).map(|m| vec![m]) }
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
    let mut input = Input::from_episode(ep);
    let mut rep = Collect::default();
    let out = hoiprior_transitions::Transitions::run(&cfg, &mut input, &mut rep)?;
    if let Some(p) = plot {
        if p.extension().and_then(|e| e.to_str()).is_none_or(|e| !e.eq_ignore_ascii_case("svg")) {
            bail!("--plot {}: only SVG is written (name the file *.svg)", p.display());
        }
        let svg = hoiprior_transitions::plot::svg(&out, &format!("{} — transitions ({})", ep.meta.id, mode.as_str()))
            .map_err(|e| anyhow::anyhow!("{}: cannot draw the plot: {e}", p.display()))?;
        hoiprior_datasets::write_atomic(p, svg.as_bytes())?;
    }
    let key = hoiprior_transitions::Transitions::run_key(&cfg, &input);
    Ok(out.report(&ep.meta.id, rep.0, key))
}

impl Render for TransitionsReport {
    fn text(&self) {
        let r = self;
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
}

impl Render for EvalReport {
    fn text(&self) {
        let r = self;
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
}
