//! The summary behind `hoi inspect` and `hoiprior.inspect`.

use crate::LoadedEpisode;
use hoiprior_schemas::{CameraSummary, HandSummary, InspectReport, ObjectSummary, SCHEMA_VERSION, Side, SourceKind};
use std::collections::BTreeMap;
use std::path::Path;

/// Summarize a loaded episode read from `path` (`source` is the adapter that read it).
pub fn summarize(loaded: &LoadedEpisode, path: &Path, source: SourceKind) -> InspectReport {
    let ep = &loaded.episode;
    let mut hands = BTreeMap::new();
    for side in Side::BOTH {
        let track = ep.hand(side);
        let (mut sum, mut cnt) = (0.0f64, 0usize);
        for f in track {
            for (k, c) in f.keypoints.iter().zip(&f.confidence) {
                if k.is_some() {
                    sum += *c as f64;
                    cnt += 1;
                }
            }
        }
        hands.insert(
            side.as_str().to_string(),
            HandSummary {
                valid_frames: ep.valid_frames(side),
                complete_frames: track.iter().filter(|f| f.keypoints.iter().all(Option::is_some)).count(),
                mean_confidence: (cnt > 0).then(|| sum / cnt as f64),
            },
        );
    }
    let posed = ep.camera_poses.iter().filter(|p| p.is_some()).count();
    let images = ep.camera_frames.iter().flatten().filter(|f| f.image.is_some()).count();
    let camera = (!ep.meta.cameras.is_empty() || posed > 0).then(|| CameraSummary {
        calibrations: ep.meta.cameras.clone(),
        posed_frames: posed,
        image_frames: images,
    });
    let objects = ep
        .meta
        .objects
        .iter()
        .map(|o| ObjectSummary {
            uid: o.uid.clone(),
            name: o.name.clone(),
            posed_frames: ep.object_poses.get(&o.uid).map_or(0, |t| t.iter().filter(|p| p.is_some()).count()),
            mesh: o.mesh.clone(),
            mesh_missing_reason: o.mesh_missing_reason.clone(),
        })
        .collect();
    InspectReport {
        schema_version: SCHEMA_VERSION.into(),
        id: ep.meta.id.clone(),
        source,
        origin: ep.meta.source,
        path: path.to_string_lossy().into_owned(),
        frames: ep.len(),
        fps: ep.meta.fps,
        duration_s: ep.duration_s(),
        start_time_ns: ep.timestamps_ns.first().copied(),
        source_frame: ep.meta.source_frame.clone(),
        instruction: ep.meta.instruction.clone(),
        hand_source: ep.meta.hand_source.clone(),
        hands,
        camera,
        objects,
        warnings: ep.meta.warnings.clone(),
    }
}

/// Read any source and summarize it.
pub fn inspect(path: &Path) -> crate::Result<InspectReport> {
    let source = crate::detect_source(path)?;
    let loaded = crate::load_episode(path)?;
    Ok(summarize(&loaded, path, source))
}
