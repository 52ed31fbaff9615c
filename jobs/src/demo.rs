//! `hoi demo`: every source and stage on embedded data, step by step (sources, conversion and
//! inspection, IK, transitions, lift and align, the prior dataset) under one output folder.

use crate::align_cmd::{self, ObjectSource};
use crate::export_cmd;
use crate::ik_cmd::{IkReport, ik_episode};
use crate::inspect_cmd::convert;
use crate::lift_cmd::{self, LiftOpts};
use crate::render::{Render, emit};
use crate::synth_cmd::{SynthOpts, synth};
use crate::transitions_cmd;
use anyhow::{Context, Result, bail};
use hoiprior_datasets::{detect_source, fixtures, inspect};
use hoiprior_schemas::transitions::TransitionsReport;
use std::path::{Path, PathBuf};

/// `hoi demo --out DIR --hot3d DIR`: run every step, then fail when any episode failed.
pub fn demo(out: &Path, hot3d: &Path) -> Result<()> {
    let sources = sources(out, hot3d)?;
    let (fits, transitions, mut failures) = convert_and_inspect(&sources, &out.join("mcap"));
    failures += ik(fits);
    failures += transitions_step(transitions);
    let synthetic: Vec<&PathBuf> = sources.iter().filter(|s| s.extension().is_some_and(|e| e == "mcap")).collect();
    failures += lift_and_align(out, &synthetic);
    failures += prior(out, &synthetic);
    if failures > 0 {
        bail!("{failures} demo episodes failed");
    }
    Ok(())
}

/// Print a failed step's error; one failure.
fn failed(e: anyhow::Error) -> usize {
    eprintln!("error: {e:#}");
    1
}

/// The demo's sources: an EgoDex- and a GRAB-layout file, two synthetic episodes, and the HOT3D
/// clips under `hot3d` when present.
fn sources(out: &Path, hot3d: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create the demo folder", out.display()))?;
    let mut sources: Vec<PathBuf> = Vec::new();
    let egodex_dir = out.join("egodex/basic_pick_place");
    std::fs::create_dir_all(&egodex_dir).with_context(|| format!("{}: cannot create", egodex_dir.display()))?;
    let egodex = egodex_dir.join("0.hdf5");
    fixtures::write_egodex(&egodex, &fixtures::EgodexFixture::default())
        .with_context(|| format!("{}: cannot write the EgoDex demo file", egodex.display()))?;
    sources.push(egodex);
    let grab_dir = out.join("grab/s1");
    std::fs::create_dir_all(&grab_dir).with_context(|| format!("{}: cannot create", grab_dir.display()))?;
    let grab = grab_dir.join("mug_drink_1.npz");
    fixtures::write_grab_flat(&grab, 240).with_context(|| format!("{}: cannot write the GRAB demo file", grab.display()))?;
    sources.push(grab);
    let synth_dir = out.join("synth");
    let opts = SynthOpts { episodes: 2, seed: 0, frames: 150, fps: 30.0, render: true, jitter_m: 0.002 };
    emit(&synth(&synth_dir, &opts, [1.0, 1.0], "320x240", "mcap", None)?, false);
    let mut synth_files: Vec<PathBuf> = std::fs::read_dir(&synth_dir)
        .with_context(|| format!("{}: cannot list", synth_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    synth_files.sort();
    sources.extend(synth_files);
    for headset in ["Quest3", "Aria"] {
        let dir = hot3d.join(headset);
        if let Ok(rd) = std::fs::read_dir(&dir) {
            let mut clips: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
            clips.sort();
            sources.extend(clips);
        }
    }
    Ok(sources)
}

/// Convert every source into `mcap_dir` and print a table of the written recordings; the IK fits
/// and transitions of the converted episodes, and the number of failures.
fn convert_and_inspect(sources: &[PathBuf], mcap_dir: &Path) -> (Vec<Result<IkReport>>, Vec<Result<TransitionsReport>>, usize) {
    let mut failures = 0;
    let mut fits = Vec::new();
    let mut transitions = Vec::new();
    println!("{:<34} {:>7} {:>7} {:>9} {:>9} {:>8}  file", "episode", "source", "frames", "left", "right", "objects");
    for src in sources {
        let kind = detect_source(src).map(|k| k.as_str()).unwrap_or("?");
        let name = src.file_stem().and_then(|s| s.to_str()).unwrap_or("episode").to_string();
        let target = mcap_dir.join(format!("{kind}-{name}.mcap"));
        // Inspect the written recording (not the source) to show the file reads back; fit the
        // hands on the episode already in memory.
        match convert(src, &target, true).and_then(|c| {
            let tr = transitions_cmd::detect_episode(&c.loaded.episode, hoiprior_transitions::TransitionMode::Default);
            Ok((inspect::inspect(&target)?, ik_episode(&c.loaded.episode, "open"), tr))
        }) {
            Ok((r, fit, tr)) => {
                fits.push(fit);
                transitions.push(tr);
                println!(
                    "{:<34} {:>7} {:>7} {:>9} {:>9} {:>8}  {}",
                    r.id,
                    r.origin.as_str(),
                    r.frames,
                    r.hands["left"].valid_frames,
                    r.hands["right"].valid_frames,
                    r.objects.len(),
                    target.display()
                )
            }
            Err(e) => failures += failed(e),
        }
    }
    println!(
        "\n{} episodes converted into {} ({} failed). Inspect one with `hoi inspect FILE.mcap`.",
        sources.len() - failures,
        mcap_dir.display(),
        failures
    );
    (fits, transitions, failures)
}

/// The open default hand's fit on every episode with tracked keypoints; the failures.
fn ik(fits: Vec<Result<IkReport>>) -> usize {
    println!("\nIK of the open default hand to the tracked keypoints:");
    let mut failures = 0;
    for fit in fits {
        match fit {
            Ok(r) if r.hands.iter().any(|h| h.fitted > 0) => r.text(),
            Ok(_) => {}
            Err(e) => failures += failed(e),
        }
    }
    failures
}

/// The grasp-to-manipulation frames per hand of every episode (stage `transitions`); the failures.
fn transitions_step(transitions: Vec<Result<TransitionsReport>>) -> usize {
    println!("\nGrasp-to-manipulation transitions (stage `transitions`, default mode):");
    let mut failures = 0;
    for tr in transitions {
        match tr {
            Ok(r) => {
                let list: Vec<String> =
                    r.transitions.iter().map(|t| format!("{} frame {} (score {:.2})", t.hand.as_str(), t.frame, t.score)).collect();
                println!("  {:<34} {}", r.episode, if list.is_empty() { "none".to_string() } else { list.join(", ") });
            }
            Err(e) => failures += failed(e),
        }
    }
    failures
}

/// Stage `lift` (TSDF reconstruction and catalog registration) on the synthetic episodes, and
/// stage `align` on each lifted object; the failures.
fn lift_and_align(out: &Path, synthetic: &[&PathBuf]) -> usize {
    println!(
        "\nGrasped objects (stage `lift`) and hand–object alignment (stage `align`), written under {} and {}:",
        out.join("lift").display(),
        out.join("align").display()
    );
    let mut failures = 0;
    for src in synthetic {
        let name = src.file_stem().and_then(|s| s.to_str()).unwrap_or("episode").to_string();
        for mesh in ["tsdf", "catalog"] {
            let o = LiftOpts {
                config: None,
                depth: None,
                mask: None,
                mesh: Some(mesh.into()),
                completion: None,
                frame: None,
                hand: hoiprior_schemas::Side::Right,
            };
            let dir = out.join("lift").join(format!("{name}-{mesh}"));
            match lift_cmd::lift(src, &dir, &o) {
                Ok(r) => r.text(),
                Err(e) => {
                    failures += failed(e);
                    continue;
                }
            }
            let aligned = out.join("align").join(format!("{name}-{mesh}"));
            match align_cmd::align(src, &ObjectSource::Lifted(dir), "open", &hoiprior_align::Config::default(), Some(&aligned)) {
                Ok(r) => r.text(),
                Err(e) => failures += failed(e),
            }
        }
    }
    failures
}

/// Stages `propagate` and `export`: the prior dataset of the synthetic episodes (their own object
/// meshes and poses at each detected transition); the failures.
fn prior(out: &Path, synthetic: &[&PathBuf]) -> usize {
    let prior = out.join("prior");
    println!("\nPrior dataset (stages `propagate` and `export`) under {}:", prior.display());
    let settings = hoiprior_jobs::pipeline::Settings::default();
    let mut failures = 0;
    for src in synthetic {
        match export_cmd::export(src, &hoiprior_jobs::pipeline::Objects::Episode, &settings, &prior) {
            Ok(r) => r.text(),
            Err(e) => failures += failed(e),
        }
    }
    failures
}
