//! `hoi export` and `hoi eval propagate`: I/O around the pipeline's propagate and export stages.

use crate::render::Render;
use anyhow::{Context, Result, bail};
use hoiprior_jobs::eval::propagate::PropagateEval;
use hoiprior_jobs::pipeline::{EpisodeResult, Objects, Settings, prior_episode};
use std::path::{Path, PathBuf};

/// Settings from an optional config file (sections `transitions`, `align`, `propagate`,
/// `export`), the model and the window.
pub fn settings(config: Option<&Path>, model: &str, window: Option<usize>) -> Result<Settings> {
    let mut s = match config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
            Settings::from_json(&text, model).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        None => Settings { model: model.to_string(), ..Settings::default() },
    };
    if let Some(w) = window {
        if w == 0 {
            bail!("--window must be at least 1 frame");
        }
        s.export.window_frames = w;
    }
    Ok(s)
}

/// `--object`: `episode` or a lift folder.
pub fn objects(arg: &Path) -> Result<Objects> {
    if arg.as_os_str() == "episode" {
        Ok(Objects::Episode)
    } else if arg.is_dir() {
        Ok(Objects::Lifted(arg.to_path_buf()))
    } else {
        bail!("--object {}: expected `episode` or a `hoi lift` output folder", arg.display())
    }
}

/// `hoi export PATH --out DATASET`: the episode's prior added to the dataset.
pub fn export(path: &Path, objects: &Objects, s: &Settings, out: &Path) -> Result<Exported> {
    Ok(Exported { result: prior_episode(path, objects, s, out)?, out: out.to_path_buf() })
}

/// One exported episode and its dataset folder; serializes as `{file, row, propagate, warnings}`.
pub struct Exported {
    pub result: EpisodeResult,
    pub out: PathBuf,
}

impl serde::Serialize for Exported {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let r = &self.result;
        let v = serde_json::json!({ "file": r.added.file, "row": r.added.row, "propagate": r.reports, "warnings": r.warnings });
        serde::Serialize::serialize(&v, s)
    }
}

impl Render for Exported {
    fn text(&self) {
        let (r, out) = (&self.result, &self.out);
        println!("exported {} → {} (split {})", r.id, r.added.file.display(), r.added.row.split);
        println!("hand  object           transition release  approach pen cm  manipulation pen cm  repaired  contacts at transition");
        for (q, rep) in r.added.row.grasps.iter().zip(&r.reports) {
            println!(
                "{:5} {:16} {:10} {:7}{}  {:15.3}  {:19.3}  {:8}  {}",
                q.hand.as_str(),
                q.object,
                q.transition_frame,
                q.release_frame,
                if rep.release_source == "end" { "*" } else { " " },
                q.max_approach_penetration_cm,
                q.max_manipulation_penetration_cm,
                q.repaired_frames,
                q.fingerpads_in_contact.join(", ")
            );
        }
        for w in &r.warnings {
            println!("warning {} [{}]: {}", w.stage, w.code, w.message);
        }
        println!("dataset: {} (manifest.jsonl, meta/info.json)", out.display());
    }
}

impl Render for PropagateEval {
    fn text(&self) {
        let e = self;
        println!("propagate on {} synthetic episodes (true grasp aligned, object riding on the hand)", e.episodes);
        println!(
            "episode          object mm mean/max  rot deg mean/max  motion max mm  transition mm  release  approach pen cm (true hand)"
        );
        for (id, s) in &e.rows {
            println!(
                "{:16} {:6.2} / {:6.2}     {:5.2} / {:5.2}     {:6.2}         {:6.2}        {:+4}     {:.3} ({:.3})",
                id,
                s.object_error_mean_mm,
                s.object_error_max_mm,
                s.rotation_error_mean_deg,
                s.rotation_error_max_deg,
                s.motion_error_max_mm,
                s.transition_error_mm,
                s.release_error_frames,
                s.max_approach_penetration_cm,
                s.true_approach_penetration_cm
            );
        }
        println!(
            "mean over episodes: object {:.2} mm (max {:.2}), rotation {:.2}° (max {:.2}), motion max {:.2} mm, transition (align) {:.2} mm",
            e.object_error_mean_mm,
            e.object_error_max_mm,
            e.rotation_error_mean_deg,
            e.rotation_error_max_deg,
            e.motion_error_max_mm,
            e.transition_error_mm
        );
        println!(
            "worst: motion {:.2} mm, rotation {:.2}°, approach penetration {:.3} cm (true hand {:.3} cm); approach ≤ 0.3 cm {}/{}, true contacts kept {}/{}, release within 3 frames {}/{}",
            e.worst_motion_error_mm,
            e.worst_rotation_error_deg,
            e.worst_approach_penetration_cm,
            e.worst_true_approach_penetration_cm,
            e.approach_within_3mm,
            e.episodes,
            e.contacts_kept,
            e.episodes,
            e.release_within_3_frames,
            e.episodes
        );
        for err in &e.errors {
            println!("error: {err}");
        }
    }
}
