//! Lifting one grasped object (one transition), step by step: the grasp's tracked fingertips,
//! the fused frames ([`views`]), their depth ([`depths`]), the support plane and the object masks
//! ([`masks`]), the hand-occlusion and depth-scale checks ([`checks`]), the mesh ([`mesh`]) and
//! the record with its quality figures ([`record`]).

mod checks;
pub(crate) mod depths;
pub(crate) mod masks;
mod mesh;
mod record;
mod views;

use crate::geometry::{Bones, Pinhole, hand_segments};
use crate::{Config, FINGERTIPS, Input, LiftError, LiftedObject, Providers, StepTimes};
use hoiprior_schemas::stage::StageWarning;
use hoiprior_schemas::{Episode, Side};
use nalgebra::Vector3;
use std::time::Instant;

/// The grasp being lifted: the settings, the episode, the camera, the grasping hand and the
/// transition frame, with the hand's tracked fingertips there and their centre.
pub(crate) struct Grasp<'a> {
    pub(crate) cfg: &'a Config,
    pub(crate) ep: &'a Episode,
    pub(crate) k: &'a Pinhole,
    pub(crate) side: Side,
    pub(crate) frame: usize,
    pub(crate) tips: Vec<Vector3<f64>>,
    pub(crate) center: Vector3<f64>,
}

impl Grasp<'_> {
    /// The bones of both tracked hands at frame `f` (world capsule segments).
    pub(crate) fn bones_at(&self, f: usize) -> Bones {
        Side::BOTH
            .iter()
            .flat_map(|s| self.ep.hand(*s).get(f).map(|h| hand_segments(h, self.cfg.min_confidence)).unwrap_or_default())
            .collect()
    }
}

/// The grasp at `frame`: its fingertips above `min_confidence` (at least 2) and their centre.
fn grasp<'a>(cfg: &'a Config, ep: &'a Episode, k: &'a Pinhole, side: Side, frame: usize) -> Result<Grasp<'a>, LiftError> {
    let episode_err = LiftError::Object;
    let n = ep.len();
    if frame >= n {
        return Err(episode_err(format!("transition frame {frame} is past the episode's {n} frames")));
    }
    let hand = &ep.hand(side)[frame];
    let tips: Vec<Vector3<f64>> = FINGERTIPS
        .iter()
        .filter(|&&i| hand.confidence.get(i).is_some_and(|c| *c >= cfg.min_confidence))
        .filter_map(|&i| hand.keypoints.get(i).copied().flatten().map(Vector3::from))
        .collect();
    if tips.len() < 2 {
        return Err(episode_err(format!("the {} hand is not tracked at frame {frame} (fewer than 2 fingertips)", side.as_str())));
    }
    let center = tips.iter().sum::<Vector3<f64>>() / tips.len() as f64;
    Ok(Grasp { cfg, ep, k, side, frame, tips, center })
}

/// Lift the object grasped by `side` at `frame`: fingertips, fused frames, depth, support
/// plane and masks, checks, mesh, record. Warnings go to `warnings`, step times to `times`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn lift_one(
    cfg: &Config,
    input: &mut Input<'_>,
    k: &Pinhole,
    prov: &mut Providers,
    side: Side,
    frame: usize,
    warnings: &mut Vec<StageWarning>,
    times: &mut StepTimes,
) -> Result<LiftedObject, LiftError> {
    let g = grasp(cfg, input.episode, k, side, frame)?;

    // Frames: the window before the transition with a camera pose.
    let window = views::window(&g)?;
    // Depth estimated from the pixels (stereo, a learned provider) rather than recorded.
    let estimated = prov.depth.name() != "channel";
    let views = views::fused_views(&g, &window, estimated);
    let t0 = Instant::now();
    let all: Vec<usize> = window.iter().map(|w| w.0).collect();
    input.frames.prepare(&all)?;
    times.frames_s += t0.elapsed().as_secs_f64();

    // Depth of every fused frame.
    let (depths, depth_points) =
        depths::fused_depths(&g, &mut *prov.depth, &mut *input.frames, &window, &views, estimated, warnings, times)?;

    // Support plane, then the masks.
    let t0 = Instant::now();
    let plane = masks::support_plane(&g, &depths, &views, warnings);
    let seen = masks::object_views(&g, &mut *prov.mask, &mut *input.frames, depths, &plane.prompts, estimated)?;
    let object_points = masks::count_object_points(&g, &seen.observed, times, t0)?;
    let points = masks::object_points(k, &seen.observed);

    // Checks: hand occlusion at the transition, depth scale against the fingertips.
    let hand_occlusion = checks::hand_occlusion(&g, &seen.observed, &points, warnings);
    let anchor_scale = checks::anchor_scale(&g, &seen.observed, warnings);

    // Mesh.
    let depth_source = prov.depth.name();
    let shape =
        mesh::object_mesh(&g, prov.mesh.as_mut(), &mut *input.frames, &input.catalog, &seen, &plane, &points, estimated, warnings, times)?;

    // Quality and outputs.
    let counts = record::Counts { depth_points, object_points, hand_occlusion, anchor_scale };
    Ok(record::lifted_object(&g, shape, depth_source, seen.observed, &points, &plane.support, counts, warnings))
}
