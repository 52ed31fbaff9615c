//! `hoi inspect` and `hoi convert`: the summary of an episode source, and its conversion to MCAP.

use crate::render::Render;
use anyhow::{Result, bail};
use hoiprior_datasets::{LoadedEpisode, inspect, load_episode, mcap_io};
use hoiprior_schemas::InspectReport;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A spinner on stderr when it is a terminal, hidden otherwise.
fn spinner(msg: String) -> ProgressBar {
    let pb = if std::io::stderr().is_terminal() { ProgressBar::new_spinner() } else { ProgressBar::hidden() };
    pb.set_style(ProgressStyle::with_template("{spinner} {msg} [{elapsed}]").expect("valid template"));
    pb.set_message(msg);
    pb.enable_steady_tick(Duration::from_millis(100));
    pb
}

impl Render for InspectReport {
    fn text(&self) {
        let r = self;
        println!("{}  ({} via {})", r.id, r.origin.as_str(), r.source.as_str());
        println!("  path:        {}", r.path);
        println!("  frames:      {} at {:.2} fps, {:.2} s", r.frames, r.fps, r.duration_s);
        println!("  world frame: z up, metres (source up {}, {}) — {}", r.source_frame.up_axis, r.source_frame.units, r.source_frame.note);
        if let Some(i) = &r.instruction {
            println!("  instruction: {i}");
        }
        println!("  hands ({}):", r.hand_source);
        for (side, h) in &r.hands {
            let conf = h.mean_confidence.map(|c| format!("{c:.2}")).unwrap_or_else(|| "-".into());
            println!("    {side:<5}  valid {:>6}  complete {:>6}  mean confidence {conf}", h.valid_frames, h.complete_frames);
        }
        match &r.camera {
            Some(c) => {
                println!("  camera:      {} posed frames, {} image frames", c.posed_frames, c.image_frames);
                for k in &c.calibrations {
                    println!(
                        "    {:<10} {:<18} {:?} {}×{}  f=({:.1}, {:.1}) c=({:.1}, {:.1})",
                        k.id, k.label, k.model, k.width, k.height, k.fx, k.fy, k.cx, k.cy
                    );
                }
            }
            None => println!("  camera:      none"),
        }
        println!("  objects:     {}", r.objects.len());
        for o in &r.objects {
            let mesh = match (&o.mesh, &o.mesh_missing_reason) {
                (Some(m), _) => {
                    format!("mesh {} v / {} tri{}", m.vertices, m.triangles, if m.watertight { ", watertight" } else { ", open" })
                }
                (None, Some(r)) => format!("no mesh: {r}"),
                (None, None) => "no mesh".into(),
            };
            println!("    {:<16} {:<14} {:>5} posed frames, {mesh}", o.uid, o.name, o.posed_frames);
        }
        if r.warnings.is_empty() {
            println!("  warnings:    none");
        } else {
            println!("  warnings:");
            for w in &r.warnings {
                println!("    - {w}");
            }
        }
    }
}

/// A converted episode: the episode in memory, the written file and its summary (serializes
/// as the summary).
#[derive(serde::Serialize)]
#[serde(transparent)]
pub struct Converted {
    #[serde(skip)]
    pub loaded: LoadedEpisode,
    #[serde(skip)]
    pub out: PathBuf,
    pub report: InspectReport,
}

impl Render for Converted {
    fn text(&self) {
        let r = &self.report;
        println!(
            "wrote {} ({} frames; valid frames left {}, right {})",
            self.out.display(),
            r.frames,
            r.hands["left"].valid_frames,
            r.hands["right"].valid_frames
        );
    }
}

/// `hoi convert PATH --out OUT`: read any supported source and write it as canonical MCAP.
pub fn convert(path: &Path, out: &Path, force: bool) -> Result<Converted> {
    if out.exists() && !force {
        bail!("{}: output exists (pass --force to replace it)", out.display());
    }
    let pb = spinner(format!("reading {}", path.display()));
    let loaded = load_episode(path)?;
    pb.set_message(format!("writing {}", out.display()));
    mcap_io::write_episode_file(&loaded, out)?;
    pb.finish_and_clear();
    let report = inspect::summarize(&loaded, out, hoiprior_schemas::SourceKind::Mcap);
    Ok(Converted { loaded, out: out.to_path_buf(), report })
}
