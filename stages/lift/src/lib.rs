//! # hoiprior-lift — stage `lift`
//!
//! For each grasp transition: find the grasped object, measure metric depth, reconstruct the
//! object's mesh and place it in the world frame (FlowHOI's second step, with its learned models
//! replaced by pluggable providers that have working defaults).
//!
//! * Input ([`Input`]): an episode (camera calibration, `T_world_from_camera` per frame, hand
//!   tracks), its pixels through a [`source::FrameSource`], the transitions to lift (hand,
//!   frame; from the `transitions` stage), and optional catalog meshes.
//! * Output ([`Output`]): per transition a [`LiftedObject`]: mesh in the object frame,
//!   `T_world_from_object` at the transition, the masks, fused depth maps and fused points (QA
//!   artifacts), and
//!   the quality figures of [`hoiprior_schemas::lift::LiftQuality`]; warnings (hand occludes too
//!   much, too few depth points, mesh not closed, ...) go to the [`Reporter`].
//! * Does not: fit hands to the object (that is `align`), track the object after the grasp
//!   (`propagate`), or write files (the `hoi lift` command does).
//!
//! Steps, each behind a provider ([`provider`]):
//! 1. depth per fused frame — the recording's depth channel; else multi-view stereo from the
//!    head's motion ([`depth`], metric through the camera poses, checked against the fingertips
//!    at the grasp, which lie on the object; sources chosen and scored where the tracked hand
//!    does not cover the object; kept where other frames agree with it and do not see past
//!    it); else a clear per-episode error;
//! 2. support plane by RANSAC, then the object mask by region growing from the fingertips,
//!    refined by colour where depth cannot decide ([`mask`]), eroded at depth edges when the
//!    depth is estimated (stereo smears the object's depth over the background beside its
//!    silhouette); a flat object's mask holes get the plane's depth at the height measured
//!    near them;
//! 3. mesh — a catalog mesh registered by ICP when one fits ([`register`]), else TSDF fusion of
//!    the masked depth with a shape prior for the unseen side ([`tsdf`]: revolve for
//!    rotationally symmetric objects, extrude toward the support plane otherwise). With
//!    estimated depth the axis and radius profile of a symmetric object are fitted to the
//!    points and the rays grazing the mask's sides together ([`silhouette`]).
//!
//! Everything is in metres, in the world frame of the episode (z up), through
//! `T_world_from_camera`.

mod contract;
pub mod depth;
pub mod files;
pub mod geometry;
pub mod image;
pub mod mask;
pub mod metrics;
pub mod provider;
pub mod python;
pub mod register;
pub mod silhouette;
pub mod source;
pub mod tsdf;

pub use contract::Lift;

use geometry::{Pinhole, Plane, hand_segments, plane_frame, pt, ransac_plane};
use hoiprior_core::frames::{iso_from_pose, pose_from_iso};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::stage::{Reporter, RunKey, Warn};
use hoiprior_schemas::lift::{LiftObject, LiftQuality, LiftReport, ShapeMethod};
use hoiprior_schemas::stage::{Severity, StageWarning};
use hoiprior_schemas::{Episode, SCHEMA_VERSION, Side};
use mask::{MaskParams, Prompts};
use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use provider::{
    ChannelDepth, DefaultMask, DepthProvider, DepthRequest, MaskProvider, MaskRequest, MeshProvider, MvsDepth, ObservedView, ProviderSpec,
    PythonProvider,
};
use serde::{Deserialize, Serialize};
use source::FrameSource;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

pub use depth::MvsConfig;

/// Stage name (warnings, run keys).
pub const NAME: &str = "lift";
/// Stage version: bump when results change for the same config and input.
pub const VERSION: &str = "1.4.0";

const WARN: Warn = Warn { stage: NAME };

/// Fingertip keypoints (thumb, index, middle, ring, little).
const FINGERTIPS: [usize; 5] = [4, 8, 12, 16, 20];

/// Errors of the stage. Messages name the file or provider and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum LiftError {
    #[error("lift config: {0}")]
    Config(String),
    #[error("{path}: {reason}")]
    Frames { path: PathBuf, reason: String },
    #[error(transparent)]
    Dataset(#[from] hoiprior_datasets::DatasetError),
    #[error("provider {provider}: {reason}")]
    Provider { provider: String, reason: String },
    /// A depth provider has no depth for one frame (stereo without baseline there): the frame
    /// is skipped, and the object fails only when no frame has depth.
    #[error("provider {provider}: frame {frame}: {reason}")]
    NoDepthAt { provider: String, frame: usize, reason: String },
    #[error("episode {episode}: {reason}")]
    Episode { episode: String, reason: String },
    /// One object could not be lifted (collected into `NothingLifted` or a warning).
    #[error("{0}")]
    Object(String),
    #[error("episode {episode}: no object lifted: {}", reasons.join("; "))]
    NothingLifted { episode: String, reasons: Vec<String> },
}

/// How the mesh is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Completion {
    /// Revolve when the observed surface is rotationally symmetric, extrude otherwise.
    #[default]
    Auto,
    Revolve,
    Extrude,
    /// No shape prior: only what was seen, closed by free-space carving.
    None,
}

/// Stage settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Depth provider: `auto` (depth channel, else multi-view stereo), `channel`, `mvs`, or
    /// `python:module:function`.
    pub depth: String,
    /// Mask provider: `default` (depth region growing from the fingertips) or `python:...`.
    pub mask: String,
    /// Mesh provider: `auto` (catalog mesh when one fits, else TSDF), `tsdf`, `catalog`, or
    /// `python:...`.
    pub mesh: String,
    /// Shape prior of the TSDF path.
    pub completion: Completion,
    /// Interpreter for Python providers.
    pub python: String,
    /// Frames this long before the transition are fused (s); the object must be static there.
    /// Long enough to reach frames before the hand arrives: an object the hand hovers over
    /// for the last second is seen unoccluded only earlier.
    pub window_s: f64,
    /// Number of frames fused (evenly spaced over the window, ending at the transition).
    pub views: usize,
    /// TSDF voxel size (m).
    pub voxel_m: f64,
    /// TSDF truncation, in voxels.
    pub truncation_voxels: f64,
    /// The object lies within this distance of the fingertips (m).
    pub roi_radius_m: f64,
    /// Points closer than this to the support plane are the plane (m).
    pub plane_tolerance_m: f64,
    /// Points closer than this to a hand bone are the hand (m).
    pub hand_clearance_m: f64,
    /// Mask seeds: object pixels within this of a fingertip (m).
    pub seed_radius_m: f64,
    /// Region growing joins neighbouring pixels closer than this in 3-D (m).
    pub connect_step_m: f64,
    /// Colour refinement of the default mask: a pixel connected to the object in the image
    /// joins it when its depth cannot decide (within the support plane's band, or none) and its
    /// chromaticity is within this Mahalanobis distance of the object's (and nearer to it than
    /// to the table's); 0 turns it off.
    pub colour_distance: f64,
    /// Keypoints below this confidence are ignored.
    pub min_confidence: f32,
    /// Fewer valid depth pixels than this over the fused frames is an error.
    pub min_depth_points: usize,
    /// Fewer object pixels than this over the fused frames: the object was not seen.
    pub min_object_points: usize,
    /// Warn when the hand hides more than this fraction of the object at the transition.
    pub max_hand_occlusion: f64,
    /// Symmetry test: median residual to the fitted surface of revolution (m) ...
    pub symmetry_tolerance_m: f64,
    /// ... and the fraction of observed points within `4 × symmetry_tolerance_m` of it.
    pub symmetry_min_inliers: f64,
    /// Catalog fit accepted below this mean residual (m) ...
    pub catalog_max_residual_m: f64,
    /// ... with at least this fraction of observed points within 4 mm ...
    pub catalog_min_inliers: f64,
    /// ... and the catalog mesh's height above the plane matching the observed one within (m).
    pub catalog_max_height_error_m: f64,
    /// Warn when the fingertip anchors and the depth disagree in scale by more than this.
    pub max_anchor_scale_error: f64,
    /// Estimated depth (not the recorded channel): fuse only frames where both hands are at
    /// least this far from the grasp point (m; 0 = all frames), when 3 or more such frames exist.
    pub min_hand_distance_m: f64,
    /// Estimated depth (not the recorded channel): keep a pixel only when at least this many
    /// other fused frames agree with it (0 = no check) ...
    pub min_consistent_views: usize,
    /// ... within this fraction of the depth.
    pub consistency_tolerance: f64,
    /// ... and a pixel that more than this many times as many other frames see past (their
    /// depth at its point's pixel farther, beyond `consistency_tolerance`) as agree with it
    /// floats in front of the scene: stereo smeared next to the moving hand (0 = no test).
    pub max_free_space_ratio: f64,
    /// Estimated depth: object pixels within this many pixels of a non-object pixel with depth
    /// are dropped (window matching smears the object's depth over the background next to
    /// its silhouette, by up to the window's half size; 0 = keep them).
    pub edge_erosion_px: usize,
    /// Estimated depth, symmetric objects: the axis and radii are fitted to the observed points
    /// and the rays grazing the mask's sides together, a ray's residual scaled by this many
    /// pixels (0 = points only).
    pub silhouette_px: f64,
    /// Multi-view stereo settings.
    pub mvs: MvsConfig,
    /// RANSAC seed (deterministic outputs).
    pub seed: u64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            depth: "auto".into(),
            mask: "default".into(),
            mesh: "auto".into(),
            completion: Completion::Auto,
            python: "python3".into(),
            window_s: 3.0,
            views: 10,
            voxel_m: 0.002,
            truncation_voxels: 4.0,
            roi_radius_m: 0.25,
            plane_tolerance_m: 0.006,
            hand_clearance_m: 0.023,
            seed_radius_m: 0.035,
            connect_step_m: 0.012,
            colour_distance: 3.0,
            min_confidence: 0.3,
            min_depth_points: 500,
            min_object_points: 200,
            max_hand_occlusion: 0.5,
            symmetry_tolerance_m: 0.002,
            symmetry_min_inliers: 0.7,
            catalog_max_residual_m: 0.003,
            catalog_min_inliers: 0.8,
            catalog_max_height_error_m: 0.015,
            max_anchor_scale_error: 0.05,
            min_hand_distance_m: 0.1,
            min_consistent_views: 3,
            consistency_tolerance: 0.005,
            max_free_space_ratio: 1.0,
            edge_erosion_px: 2,
            silhouette_px: 1.0,
            mvs: MvsConfig::default(),
            seed: 1,
        }
    }
}

impl Config {
    /// Check values and provider names.
    pub fn validate(&self) -> Result<(), LiftError> {
        ProviderSpec::parse("depth", &self.depth, &["auto", "channel", "mvs"])?;
        ProviderSpec::parse("mask", &self.mask, &["default"])?;
        ProviderSpec::parse("mesh", &self.mesh, &["auto", "tsdf", "catalog"])?;
        let positive = [
            ("window_s", self.window_s),
            ("voxel_m", self.voxel_m),
            ("truncation_voxels", self.truncation_voxels),
            ("roi_radius_m", self.roi_radius_m),
            ("plane_tolerance_m", self.plane_tolerance_m),
            ("seed_radius_m", self.seed_radius_m),
            ("connect_step_m", self.connect_step_m),
            ("symmetry_tolerance_m", self.symmetry_tolerance_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(LiftError::Config(format!("{name} must be a positive number, got {v}")));
            }
        }
        if !["value", "luma"].contains(&self.mvs.channel.as_str()) {
            return Err(LiftError::Config(format!("mvs.channel must be \"value\" or \"luma\", got {:?}", self.mvs.channel)));
        }
        if !(self.silhouette_px >= 0.0 && self.silhouette_px.is_finite()) {
            return Err(LiftError::Config(format!("silhouette_px must be zero or positive, got {}", self.silhouette_px)));
        }
        if !(self.colour_distance >= 0.0 && self.colour_distance.is_finite()) {
            return Err(LiftError::Config(format!("colour_distance must be zero or positive, got {}", self.colour_distance)));
        }
        if self.views < 1 {
            return Err(LiftError::Config("views must be at least 1".into()));
        }
        if self.voxel_m < 0.0005 {
            return Err(LiftError::Config(format!("voxel_m {} is below 0.5 mm: the volume would not fit in memory", self.voxel_m)));
        }
        Ok(())
    }
}

/// Parse a JSON config (unknown fields are errors).
pub fn config_from_json(text: &str) -> Result<Config, LiftError> {
    let cfg: Config = serde_json::from_str(text).map_err(|e| LiftError::Config(e.to_string()))?;
    cfg.validate()?;
    Ok(cfg)
}

/// What the stage runs on.
pub struct Input<'a> {
    pub episode: &'a Episode,
    pub frames: &'a mut dyn FrameSource,
    /// Transitions to lift: grasping hand and frame.
    pub transitions: Vec<(Side, usize)>,
    /// Known meshes (object frame, metres) by uid: HOT3D's object library, user meshes.
    pub catalog: Vec<(String, TriMesh)>,
}

impl std::fmt::Debug for Input<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Input").field("episode", &self.episode.meta.id).field("transitions", &self.transitions).finish()
    }
}

/// Seconds spent per step (summed over objects).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StepTimes {
    pub frames_s: f64,
    pub depth_s: f64,
    pub mask_s: f64,
    pub fusion_s: f64,
    pub meshing_s: f64,
}

/// One lifted object.
#[derive(Debug, Clone)]
pub struct LiftedObject {
    pub record: LiftObject,
    /// Mesh in the object frame (m).
    pub mesh: TriMesh,
    pub world_from_object: Isometry3<f64>,
    /// Fused object points (world, m): the QA point cloud.
    pub points: Vec<[f32; 3]>,
    /// Object masks of the fused frames (`1` = object), with their frame index.
    pub masks: Vec<(usize, Vec<u8>)>,
    /// Metric depth of the fused frames (m along the optical axis, 0 = none), as fused (after
    /// the consistency filter for estimated depth), in the order of `masks`.
    pub depths: Vec<Vec<f32>>,
    pub width: usize,
    pub height: usize,
}

/// Stage output.
#[derive(Debug, Clone)]
pub struct Output {
    pub objects: Vec<LiftedObject>,
    pub warnings: Vec<StageWarning>,
    pub times: StepTimes,
}

impl Output {
    /// The summary record (mesh paths are filled in by the writer).
    pub fn report(&self, episode: &Episode, run_key: String) -> LiftReport {
        LiftReport {
            schema_version: SCHEMA_VERSION.to_string(),
            episode: episode.meta.id.clone(),
            stage_version: VERSION.to_string(),
            objects: self.objects.iter().map(|o| o.record.clone()).collect(),
            warnings: self.warnings.clone(),
            run_key,
        }
    }
}

/// Run key: stage, version, config, the episode's camera poses and hand tracks near the
/// transitions, and the catalog meshes. (Pixels are identified by the episode's source path.)
pub fn run_key(cfg: &Config, input: &Input<'_>) -> String {
    let mut k = RunKey::new(NAME, VERSION, cfg);
    let ep = input.episode;
    k.bytes(ep.meta.id.as_bytes()).bytes(ep.meta.source_path.as_bytes());
    for (side, f) in &input.transitions {
        k.bytes(side.as_str().as_bytes()).f64s(&[*f as f64]);
    }
    let poses: Vec<f64> = ep.camera_poses.iter().flatten().flat_map(|p| p.translation.into_iter().chain(p.rotation_wxyz)).collect();
    k.f64s(&poses);
    for side in Side::BOTH {
        let kp: Vec<f64> = ep.hand(side).iter().flat_map(|h| h.keypoints.iter().flatten().flat_map(|p| *p)).collect();
        k.f64s(&kp);
    }
    for (uid, m) in &input.catalog {
        k.bytes(uid.as_bytes()).f64s(&m.vertices.iter().flatten().copied().collect::<Vec<_>>());
    }
    k.finish()
}

struct Providers {
    depth: Box<dyn DepthProvider>,
    mask: Box<dyn MaskProvider>,
    mesh: Option<Box<dyn MeshProvider>>,
}

fn providers(cfg: &Config, frames: &dyn FrameSource, has_poses: bool, episode: &str) -> Result<Providers, LiftError> {
    let depth: Box<dyn DepthProvider> = match ProviderSpec::parse("depth", &cfg.depth, &["auto", "channel", "mvs"])? {
        ProviderSpec::Python(s) => Box::new(PythonProvider::new(&cfg.python, &s)),
        ProviderSpec::Builtin(b) => match b.as_str() {
            "channel" => Box::new(ChannelDepth),
            "mvs" => Box::new(MvsDepth::new(cfg.mvs.clone())),
            _ if frames.has_depth() => Box::new(ChannelDepth),
            _ if has_poses => Box::new(MvsDepth::new(cfg.mvs.clone())),
            _ => {
                return Err(LiftError::Episode {
                    episode: episode.into(),
                    reason: format!(
                        "no depth: {} has no depth channel, no stereo pair, and the episode has no camera poses for multi-view stereo; give a depth provider (depth = \"python:module:function\")",
                        frames.describe()
                    ),
                });
            }
        },
    };
    let mask: Box<dyn MaskProvider> = match ProviderSpec::parse("mask", &cfg.mask, &["default"])? {
        ProviderSpec::Python(s) => Box::new(PythonProvider::new(&cfg.python, &s)),
        ProviderSpec::Builtin(_) => Box::new(DefaultMask(mask_params(cfg))),
    };
    let mesh: Option<Box<dyn MeshProvider>> = match ProviderSpec::parse("mesh", &cfg.mesh, &["auto", "tsdf", "catalog"])? {
        ProviderSpec::Python(s) => Some(Box::new(PythonProvider::new(&cfg.python, &s))),
        ProviderSpec::Builtin(_) => None,
    };
    Ok(Providers { depth, mask, mesh })
}

fn mask_params(cfg: &Config) -> MaskParams {
    MaskParams {
        roi_radius: cfg.roi_radius_m,
        plane_tolerance: cfg.plane_tolerance_m,
        hand_clearance: cfg.hand_clearance_m,
        seed_radius: cfg.seed_radius_m,
        connect_step: cfg.connect_step_m,
        colour_distance: cfg.colour_distance,
    }
}

/// Run the stage. Objects that cannot be lifted are reported and skipped; when none can, the
/// episode fails with every reason.
pub fn run(cfg: &Config, input: &mut Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, LiftError> {
    cfg.validate()?;
    let ep = input.episode;
    let id = ep.meta.id.clone();
    let cam = ep.meta.cameras.first().ok_or_else(|| LiftError::Episode { episode: id.clone(), reason: "no camera calibration".into() })?;
    let mut k = Pinhole::from_calibration(cam);
    if let Some((w, h)) = input.frames.size()
        && (w, h) != (k.width, k.height)
    {
        // EgoDex HDF5 files do not record the video size; the video knows it.
        if k.cx <= 0.0 || k.cy <= 0.0 || k.cx >= w as f64 || k.cy >= h as f64 {
            return Err(LiftError::Episode {
                episode: id,
                reason: format!("the principal point ({}, {}) lies outside the {w}×{h} frames of {}", k.cx, k.cy, input.frames.describe()),
            });
        }
        k.width = w;
        k.height = h;
    }
    let has_poses = ep.camera_poses.iter().any(Option::is_some);
    let mut prov = providers(cfg, &*input.frames, has_poses, &id)?;
    let mut out = Output { objects: Vec::new(), warnings: Vec::new(), times: StepTimes::default() };
    let mut reasons = Vec::new();
    let mut warn = |w: StageWarning, out: &mut Output| {
        out.warnings.push(w.clone());
        reporter.report(w);
    };
    if input.transitions.is_empty() {
        return Err(LiftError::NothingLifted { episode: id, reasons: vec!["no grasp transition to lift".into()] });
    }
    for &(side, frame) in &input.transitions.clone() {
        let mut local = Vec::new();
        match lift_one(cfg, input, &k, &mut prov, side, frame, &mut local, &mut out.times) {
            Ok(obj) => out.objects.push(obj),
            // A provider that fails (missing module, crashed worker) fails every object alike.
            Err(e @ (LiftError::Provider { .. } | LiftError::Config(_))) => return Err(e),
            Err(e) => {
                reasons.push(format!("{} hand, frame {frame}: {e}", side.as_str()));
                local.push(WARN.make(Severity::Warning, "object_not_lifted", e.to_string(), Some(side), Some(frame)));
            }
        }
        for w in local {
            warn(w, &mut out);
        }
    }
    if out.objects.is_empty() {
        return Err(LiftError::NothingLifted { episode: id, reasons });
    }
    Ok(out)
}

#[allow(clippy::too_many_arguments)]
fn lift_one(
    cfg: &Config,
    input: &mut Input<'_>,
    k: &Pinhole,
    prov: &mut Providers,
    side: Side,
    frame: usize,
    warnings: &mut Vec<StageWarning>,
    times: &mut StepTimes,
) -> Result<LiftedObject, LiftError> {
    let ep = input.episode;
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

    // Frames: the window before the transition with a camera pose.
    let fps = if ep.meta.fps > 0.0 { ep.meta.fps } else { 30.0 };
    let first = frame.saturating_sub((cfg.window_s * fps).round() as usize);
    let window: Vec<(usize, Isometry3<f64>)> = (first..=frame).filter_map(|f| ep.camera_poses[f].map(|p| (f, iso_from_pose(&p)))).collect();
    if window.is_empty() {
        return Err(episode_err(format!("no camera pose in frames {first}..={frame}")));
    }
    // Depth estimated from the pixels (stereo, a learned provider) rather than recorded.
    let estimated = prov.depth.name() != "channel";
    // Estimated depth is unreliable on the moving hand, whose pixels can land near the object:
    // fuse only frames where the hand is still away from where it will grasp (when enough are).
    let bones_at = |f: usize| -> Vec<(Vector3<f64>, Vector3<f64>)> {
        Side::BOTH.iter().flat_map(|s| ep.hand(*s).get(f).map(|h| hand_segments(h, cfg.min_confidence)).unwrap_or_default()).collect()
    };
    let mut fusable = window.clone();
    if cfg.min_hand_distance_m > 0.0 && estimated {
        let away: Vec<(usize, Isometry3<f64>)> = window
            .iter()
            .copied()
            .filter(|(f, _)| geometry::distance_to_segments(&center, &bones_at(*f)) >= cfg.min_hand_distance_m)
            .collect();
        if away.len() >= 3 {
            fusable = away;
        }
    }
    let views: Vec<(usize, Isometry3<f64>)> = if fusable.len() <= cfg.views {
        fusable.clone()
    } else {
        let mut v: Vec<(usize, Isometry3<f64>)> =
            (0..cfg.views).map(|i| fusable[(i * (fusable.len() - 1)) / (cfg.views - 1).max(1)]).collect();
        v.dedup_by_key(|x| x.0);
        v
    };
    let t0 = Instant::now();
    let all: Vec<usize> = window.iter().map(|w| w.0).collect();
    input.frames.prepare(&all)?;
    times.frames_s += t0.elapsed().as_secs_f64();

    // Depth of every fused frame.
    let t0 = Instant::now();
    let mut depths = Vec::with_capacity(views.len());
    let mut skipped = Vec::new();
    let hand_bones: BTreeMap<usize, geometry::Bones> = window.iter().map(|(f, _)| (*f, bones_at(*f))).collect();
    for &(f, pose) in &views {
        let req = DepthRequest { frame: f, k, world_from_camera: pose, window: &window, anchors: &tips, hand_bones: &hand_bones };
        match prov.depth.depth(&req, input.frames) {
            Ok(d) if d.width == k.width && d.height == k.height => depths.push((f, pose, d)),
            Ok(d) => {
                return Err(LiftError::Provider {
                    provider: prov.depth.name(),
                    reason: format!("frame {f}: depth is {}×{}, the camera is {}×{}", d.width, d.height, k.width, k.height),
                });
            }
            Err(e @ LiftError::NoDepthAt { .. }) => skipped.push(e.to_string()),
            Err(e) => return Err(e),
        }
    }
    if depths.is_empty() {
        return Err(episode_err(format!("no depth in any of the {} frames: {}", views.len(), skipped.join("; "))));
    }
    if !skipped.is_empty() {
        warnings.push(WARN.make(
            Severity::Info,
            "frames_without_depth",
            format!("{} of {} frames had no depth and were skipped: {}", skipped.len(), views.len(), skipped[0]),
            Some(side),
            Some(frame),
        ));
    }
    if cfg.min_consistent_views > 0 && estimated && depths.len() > cfg.min_consistent_views {
        consistency_filter(k, &mut depths, cfg.min_consistent_views, cfg.consistency_tolerance, cfg.max_free_space_ratio);
    }
    let depth_points: usize = depths.iter().map(|d| d.2.valid()).sum();
    times.depth_s += t0.elapsed().as_secs_f64();
    if depth_points < cfg.min_depth_points {
        return Err(episode_err(format!(
            "too few depth points: {depth_points} valid pixels over {} frames (need {}), depth from {}",
            depths.len(),
            cfg.min_depth_points,
            prov.depth.name()
        )));
    }

    // Support plane (RANSAC over the scene points near the fingertips, hands excluded).
    let t0 = Instant::now();
    let mut scene = Vec::new();
    for (f, pose, d) in &depths {
        let bones = bones_at(*f);
        for v in (0..k.height).step_by(2) {
            for u in (0..k.width).step_by(2) {
                let z = d.at(u, v) as f64;
                if z > 0.0 {
                    let x = (pose * pt(&k.unproject(u, v, z))).coords;
                    // The plane may lie farther than the object (a bottle grasped by the neck).
                    if (x - center).norm() < cfg.roi_radius_m + 0.1 && geometry::distance_to_segments(&x, &bones) > cfg.hand_clearance_m {
                        scene.push(x);
                    }
                }
            }
        }
        if scene.len() > 20_000 {
            break;
        }
    }
    let up_hint = views[0].1.translation.vector - center;
    let support = match ransac_plane(&scene, cfg.plane_tolerance_m, 300, &up_hint, cfg.seed) {
        Some((p, count)) if count * 5 >= scene.len() && p.distance(&center) > -0.01 => p,
        _ => {
            warnings.push(WARN.make(
                Severity::Warning,
                "no_support_plane",
                "no support plane under the fingertips: the object is taken to rest on a horizontal plane under its lowest point".into(),
                Some(side),
                Some(frame),
            ));
            let low = scene.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
            Plane { n: Vector3::z(), d: -(if low.is_finite() { low } else { center.z - 0.1 }) }
        }
    };
    // Depth noise, from the spread of the points about the plane: thresholds scale with it
    // (recorded depth: about a millimetre; stereo from video: several).
    let mut near_plane: Vec<f64> = scene.iter().map(|p| support.distance(p)).filter(|d| d.abs() < 0.02).collect();
    near_plane.sort_by(f64::total_cmp);
    let noise = if near_plane.len() > 50 {
        let med = near_plane[near_plane.len() / 2];
        let mut dev: Vec<f64> = near_plane.iter().map(|d| (d - med).abs()).collect();
        dev.sort_by(f64::total_cmp);
        1.4826 * dev[dev.len() / 2]
    } else {
        0.0
    };
    let plane_tolerance = cfg.plane_tolerance_m.max(3.0 * noise);
    let prompts = Prompts { fingertips: tips.clone(), center, support, plane_tolerance };

    // Masks.
    let mut observed: Vec<ObservedView> = Vec::with_capacity(depths.len());
    let mut rays: Vec<silhouette::Ray> = Vec::new();
    let mut ray_scale = 0.0;
    for (f, pose, d) in depths {
        let bones = bones_at(f);
        let req = MaskRequest { frame: f, k, world_from_camera: pose, depth: &d, prompts: &prompts, hand_bones: &bones };
        let mut m = prov.mask.mask(&req, input.frames)?;
        if m.len() != k.width * k.height {
            return Err(LiftError::Provider { provider: prov.mask.name(), reason: format!("frame {f}: mask has {} pixels", m.len()) });
        }
        if estimated && cfg.silhouette_px > 0.0 {
            // The silhouette before the erosion below, which moves it inward.
            let hand = depth::hand_pixels(k, &pose, &bones, 0.6 * cfg.hand_clearance_m);
            rays.extend(silhouette::edge_rays(k, &pose, &m, &d.data, &hand, &center, &support.n));
            ray_scale += (pose.translation.vector - center).norm() / k.fx;
        }
        if estimated && cfg.edge_erosion_px > 0 {
            erode_at_depth_edges(&mut m, &d, cfg.edge_erosion_px);
        }
        observed.push(ObservedView { frame: f, world_from_camera: pose, depth: d, mask: m });
    }
    fill_flat_object(k, &mut observed, &support, plane_tolerance);
    let counts: Vec<usize> =
        observed.iter().map(|v| v.mask.iter().zip(&v.depth.data).filter(|(m, z)| **m == 1 && **z > 0.0).count()).collect();
    times.mask_s += t0.elapsed().as_secs_f64();
    let object_points: usize = counts.iter().sum();
    if object_points < cfg.min_object_points {
        return Err(episode_err(format!(
            "object not visible: {object_points} object pixels over {} frames near the {} hand's fingertips at frame {frame} (need {})",
            observed.len(),
            side.as_str(),
            cfg.min_object_points
        )));
    }
    let mut points: Vec<Vector3<f64>> = Vec::new();
    for v in &observed {
        for (i, (&m, &z)) in v.mask.iter().zip(&v.depth.data).enumerate() {
            if m == 1 && z > 0.0 {
                points.push((v.world_from_camera * pt(&k.unproject(i % k.width, i / k.width, z as f64))).coords);
            }
        }
    }

    // Hand occlusion at the transition: of the object points seen in any fused frame, the
    // fraction that the last frame (the transition) sees hidden behind something that is not
    // the object (the hand).
    let hand_occlusion = {
        let last = observed.last().expect("at least one view");
        let inv = last.world_from_camera.inverse();
        let (mut hidden, mut seen) = (0usize, 0usize);
        for p in points.iter().step_by((points.len() / 5000).max(1)) {
            let c = (inv * pt(p)).coords;
            let Some((u, v)) = k.project(&c).and_then(|(u, v)| k.pixel(u, v)) else { continue };
            let i = v * k.width + u;
            let d = last.depth.data[i] as f64;
            if last.mask[i] == 1 {
                seen += 1;
            } else if d > 0.0 && d < c.z - 0.02 {
                hidden += 1;
            }
        }
        hidden as f64 / (hidden + seen).max(1) as f64
    };
    if hand_occlusion > cfg.max_hand_occlusion {
        warnings.push(WARN.make(
            Severity::Warning,
            "hand_occludes_object",
            format!("the hand hides {:.0} % of the object at the transition; earlier frames carry the shape", 100.0 * hand_occlusion),
            Some(side),
            Some(frame),
        ));
    }

    // Scale check against the fingertip anchors: where the hand has not arrived yet, the pixel
    // of a fingertip shows the object surface the fingertip will touch.
    let mut ratios = Vec::new();
    for v in &observed {
        let bones = bones_at(v.frame);
        let inv = v.world_from_camera.inverse();
        for t in &tips {
            if geometry::distance_to_segments(t, &bones) < 0.06 {
                continue;
            }
            let c = (inv * pt(t)).coords;
            if let Some((u, vv)) = k.project(&c).and_then(|(u, vv)| k.pixel(u, vv)) {
                let d = v.depth.at(u, vv) as f64;
                if d > 0.0 && (d - c.z).abs() < 0.1 {
                    ratios.push(c.z / d);
                }
            }
        }
    }
    // Lower quartile: a fingertip on the far side of the object (a top or wrap grasp) sees the
    // object's near surface in its pixel and reads high; a wrong depth scale moves them all.
    ratios.sort_by(f64::total_cmp);
    let anchor_scale = (!ratios.is_empty()).then(|| ratios[ratios.len() / 4]);
    if let Some(s) = anchor_scale
        && (s - 1.0).abs() > cfg.max_anchor_scale_error
    {
        warnings.push(WARN.make(
            Severity::Warning,
            "depth_scale_mismatch",
            format!("depth and the tracked fingertips disagree in scale by {:.1} %", 100.0 * (s - 1.0)),
            Some(side),
            Some(frame),
        ));
    }

    // Mesh.
    let depth_source = prov.depth.name();
    let (mesh, world_from_object, method, uid, symmetry_residual, symmetric) = if let Some(mp) = prov.mesh.as_mut() {
        let t0 = Instant::now();
        let m = mp.mesh(k, &observed, &prompts, input.frames)?;
        times.meshing_s += t0.elapsed().as_secs_f64();
        (m.mesh, m.world_from_object, ShapeMethod::Provider, format!("object-{}-{frame}", side.as_str()), None, false)
    } else {
        let mut chosen = None;
        if cfg.mesh != "tsdf" && !input.catalog.is_empty() {
            let t0 = Instant::now();
            let mut best: Option<(String, register::Registration, TriMesh)> = None;
            for (uid, m) in &input.catalog {
                if let Some(r) = register::register(m, &points, &support, 0.004) {
                    let ok = r.height_error_m <= cfg.catalog_max_height_error_m;
                    let better = best.as_ref().is_none_or(|(_, b, _)| {
                        (ok, r.inlier_fraction, -r.residual_m)
                            > (b.height_error_m <= cfg.catalog_max_height_error_m, b.inlier_fraction, -b.residual_m)
                    });
                    if better {
                        best = Some((uid.clone(), r, m.clone()));
                    }
                }
            }
            times.meshing_s += t0.elapsed().as_secs_f64();
            match best {
                Some((uid, r, m))
                    if r.residual_m <= cfg.catalog_max_residual_m
                        && r.inlier_fraction >= cfg.catalog_min_inliers
                        && r.height_error_m <= cfg.catalog_max_height_error_m =>
                {
                    chosen = Some((m, r.world_from_object, ShapeMethod::Catalog, uid, Some(r.residual_m), false));
                }
                Some((uid, r, _)) => warnings.push(WARN.make(
                    Severity::Warning,
                    "catalog_fit_poor",
                    format!(
                        "best catalog mesh {uid} fits poorly (mean residual {:.1} mm, {:.0} % inliers, height off by {:.1} mm): reconstructing instead",
                        1000.0 * r.residual_m,
                        100.0 * r.inlier_fraction,
                        1000.0 * r.height_error_m
                    ),
                    Some(side),
                    Some(frame),
                )),
                None => {}
            }
        }
        match chosen {
            Some(c) => (c.0, c.1, c.2, c.3, None, false),
            None => {
                // A ray's scale: `silhouette_px` pixels at the object's mean distance.
                let sigma_rays = cfg.silhouette_px * ray_scale / observed.len().max(1) as f64;
                let r = reconstruct(cfg, k, &observed, &points, (&rays, sigma_rays), estimated, &support, noise, times);
                (r.0, r.1, r.2, format!("object-{}-{frame}", side.as_str()), r.3, r.4)
            }
        }
    };

    // Quality.
    let watertight = mesh.is_watertight();
    let volume_m3 = mesh.signed_volume();
    if !watertight {
        warnings.push(WARN.make(Severity::Warning, "mesh_not_closed", "the object mesh is not watertight".into(), Some(side), Some(frame)));
    }
    let placed = metrics::Placed::new(&mesh, world_from_object);
    let step = (points.len() / 2000).max(1);
    let sample: Vec<Vector3<f64>> = points.iter().step_by(step).copied().collect();
    let fit_residual_m =
        placed.as_ref().map_or(f64::NAN, |p| sample.iter().map(|q| p.distance(q)).sum::<f64>() / sample.len().max(1) as f64);
    let observed_fraction = observed_fraction(&mesh, &world_from_object, &points, 0.003);
    let (lo, hi) = mesh.bbox().unwrap_or(([0.0; 3], [0.0; 3]));
    let record = LiftObject {
        hand: side,
        frame,
        timestamp_ns: ep.timestamps_ns[frame],
        uid,
        mesh: None,
        method,
        depth_source,
        world_from_object: pose_from_iso(&world_from_object),
        support_plane: [support.n.x, support.n.y, support.n.z, support.d],
        quality: LiftQuality {
            views: observed.len(),
            depth_points,
            object_points,
            observed_fraction,
            fit_residual_m,
            symmetry_residual_m: symmetry_residual,
            symmetric,
            hand_occlusion,
            anchor_scale,
            watertight,
            volume_m3,
            extent_m: [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]],
        },
        frames: observed.iter().map(|v| v.frame).collect(),
    };
    let step = (points.len() / 20_000).max(1);
    let (masks, depths) = observed.into_iter().map(|v| ((v.frame, v.mask), v.depth.data)).unzip();
    Ok(LiftedObject {
        record,
        mesh,
        world_from_object,
        points: points.iter().step_by(step).map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
        masks,
        depths,
        width: k.width,
        height: k.height,
    })
}

/// A flat object (four fifths of its measured mask pixels lower than twice the support plane's
/// tolerance, as a spatula lying on the table, or five times as many holes as measured pixels
/// with the median measured pixel that low): its mask pixels without depth (the colour
/// refinement adds them, stereo leaves holes on thin parts such as a handle) get the depth of
/// the plane raised to the median measured height within 1.5 cm of them (the object's median
/// where fewer than 5 pixels are measured there; at most the tolerance), so fusion
/// sees the object's whole footprint. Other objects are left as they are: a hole on a can's
/// side is not on the plane.
fn fill_flat_object(k: &Pinhole, views: &mut [ObservedView], support: &Plane, tolerance: f64) {
    let mut measured = Vec::new();
    let mut holes = 0usize;
    for v in views.iter() {
        for (i, (&m, &z)) in v.mask.iter().zip(&v.depth.data).enumerate() {
            if m != 1 {
                continue;
            }
            if z > 0.0 {
                measured.push((v.world_from_camera * pt(&k.unproject(i % k.width, i / k.width, z as f64))).coords);
            } else {
                holes += 1;
            }
        }
    }
    if holes == 0 || measured.len() < 20 {
        return;
    }
    let mut heights: Vec<f64> = measured.iter().map(|x| support.distance(x)).collect();
    heights.sort_by(f64::total_cmp);
    // A thin handle is mostly holes: its few measured pixels are its edges and the blade, so
    // the 80th percentile can sit on a raised edge; five holes per measured pixel with a low
    // median still says flat.
    let mostly_holes = holes >= 5 * heights.len() && heights[heights.len() / 2] < 2.0 * tolerance;
    if heights[heights.len() * 4 / 5] >= 2.0 * tolerance && !mostly_holes {
        return;
    }
    let median = heights[heights.len() / 2].clamp(0.002, tolerance);
    // The height near each hole: the median of the measured pixels within `CELL` of it (in
    // the plane), so a handle standing higher than the blade keeps its height.
    const CELL: f64 = 0.015;
    let frame = geometry::plane_frame(support, &measured[0]).inverse();
    let cell = |x: &Vector3<f64>| {
        let p = (frame * pt(x)).coords;
        ((p.x / CELL).floor() as i64, (p.y / CELL).floor() as i64)
    };
    let mut cells: Vec<((i64, i64), f64)> = measured.iter().map(|x| (cell(x), support.distance(x))).collect();
    cells.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let local = |x: &Vector3<f64>| -> f64 {
        let (a, b) = cell(x);
        let mut near: Vec<f64> = Vec::new();
        for da in -1..=1 {
            let lo = cells.partition_point(|c| c.0 < (a + da, b - 1));
            let hi = cells.partition_point(|c| c.0 <= (a + da, b + 1));
            near.extend(cells[lo..hi].iter().map(|c| c.1));
        }
        if near.len() < 5 {
            return median;
        }
        near.sort_by(f64::total_cmp);
        near[near.len() / 2].clamp(0.002, tolerance)
    };
    for v in views.iter_mut() {
        let origin = v.world_from_camera.translation.vector;
        let to_camera = v.world_from_camera.inverse();
        for i in 0..v.mask.len() {
            if v.mask[i] != 1 || v.depth.data[i] > 0.0 {
                continue;
            }
            let ray = v.world_from_camera.rotation * k.unproject(i % k.width, i / k.width, 1.0);
            let Some(x) = support.ray_at_height(&origin, &ray, median) else { continue };
            if let Some(x) = support.ray_at_height(&origin, &ray, local(&x)) {
                v.depth.data[i] = (to_camera * pt(&x)).coords.z as f32;
            }
        }
    }
}

/// Drop object pixels within `e` pixels (square neighbourhood) of a pixel that has depth and is
/// not the object: the silhouette, where window matching smears depth. Holes in the depth do
/// not erode.
fn erode_at_depth_edges(mask: &mut [u8], depth: &image::Depth, e: usize) {
    let (w, h) = (depth.width, depth.height);
    let edge: Vec<bool> = (0..w * h).map(|i| mask[i] != 1 && depth.data[i] > 0.0).collect();
    let src = mask.to_vec();
    for v in 0..h {
        for u in 0..w {
            if src[v * w + u] != 1 {
                continue;
            }
            let near =
                (v.saturating_sub(e)..(v + e + 1).min(h)).any(|y| (u.saturating_sub(e)..(u + e + 1).min(w)).any(|x| edge[y * w + x]));
            if near {
                mask[v * w + u] = 0;
            }
        }
    }
}

/// Multi-view consistency (as in COLMAP's fusion): a depth pixel is kept when its point,
/// projected into the other fused frames, agrees with their depth within `tol` (relative) in
/// at least `min_views` of them and (with `free_ratio` > 0) no more than `free_ratio` times as
/// many see past it. The object is static before the grasp, so mismatches are stereo outliers
/// (or the moving hand, which the mask drops anyway).
fn consistency_filter(k: &Pinhole, depths: &mut [(usize, Isometry3<f64>, image::Depth)], min_views: usize, tol: f64, free_ratio: f64) {
    let snapshot: Vec<(Isometry3<f64>, image::Depth)> = depths.iter().map(|d| (d.1.inverse(), d.2.clone())).collect();
    for (i, (_, pose, d)) in depths.iter_mut().enumerate() {
        for v in 0..k.height {
            for u in 0..k.width {
                let z = d.data[v * k.width + u] as f64;
                if z <= 0.0 {
                    continue;
                }
                let x = *pose * pt(&k.unproject(u, v, z));
                let (agree, past) = depth_votes(k, &snapshot, &x, tol, i);
                if agree < min_views || (free_ratio > 0.0 && past as f64 > free_ratio * agree as f64) {
                    d.data[v * k.width + u] = 0.0;
                }
            }
        }
    }
}

/// How many of the depth maps (`(camera_from_world, depth)`, all but the `skip`th) see the
/// world point `x` (their depth at its pixel within `tol` × its depth), and how many see past
/// it (farther by more than that).
fn depth_votes(k: &Pinhole, depths: &[(Isometry3<f64>, image::Depth)], x: &Point3<f64>, tol: f64, skip: usize) -> (usize, usize) {
    let (mut agree, mut past) = (0, 0);
    for (j, (inv, other)) in depths.iter().enumerate() {
        if j == skip {
            continue;
        }
        let c = (inv * x).coords;
        if let Some((pu, pv)) = k.project(&c).and_then(|(a, b)| k.pixel(a, b)) {
            let dz = other.data[pv * k.width + pu] as f64;
            if dz > 0.0 && (dz - c.z).abs() < tol * c.z {
                agree += 1;
            } else if dz > c.z * (1.0 + tol) {
                past += 1;
            }
        }
    }
    (agree, past)
}

/// Fraction of mesh vertices within `tol` of an observed point.
fn observed_fraction(mesh: &TriMesh, world_from_object: &Isometry3<f64>, points: &[Vector3<f64>], tol: f64) -> f64 {
    let key = |p: &Vector3<f64>| ((p.x / tol).floor() as i64, (p.y / tol).floor() as i64, (p.z / tol).floor() as i64);
    let mut keys: Vec<(i64, i64, i64)> = points.iter().map(key).collect();
    keys.sort_unstable();
    keys.dedup();
    let near = mesh
        .vertices
        .iter()
        .filter(|v| {
            let (a, b, c) = key(&(world_from_object * Point3::from(Vector3::from(**v))).coords);
            (-1..=1).any(|i| (-1..=1).any(|j| (-1..=1).any(|l| keys.binary_search(&(a + i, b + j, c + l)).is_ok())))
        })
        .count();
    near as f64 / mesh.vertices.len().max(1) as f64
}

/// TSDF fusion + completion: mesh (object frame), `T_world_from_object`, method, symmetry
/// residual, symmetric.
#[allow(clippy::too_many_arguments)]
fn reconstruct(
    cfg: &Config,
    k: &Pinhole,
    views: &[ObservedView],
    points: &[Vector3<f64>],
    (rays, sigma_rays): (&[silhouette::Ray], f64),
    estimated: bool,
    support: &Plane,
    noise: f64,
    times: &mut StepTimes,
) -> (TriMesh, Isometry3<f64>, ShapeMethod, Option<f64>, bool) {
    let t0 = Instant::now();
    let centroid = points.iter().sum::<Vector3<f64>>() / points.len().max(1) as f64;
    let mut world_from_object = plane_frame(support, &centroid);
    let object_from_world = world_from_object.inverse();
    let local: Vec<Vector3<f64>> = points.iter().map(|p| (object_from_world * pt(p)).coords).collect();
    // Robust bounds (0.5 % / 99.5 % per axis), grown by a margin, kept inside the ROI.
    let mut lo = Vector3::zeros();
    let mut hi = Vector3::zeros();
    for a in 0..3 {
        let mut v: Vec<f64> = local.iter().map(|p| p[a]).collect();
        v.sort_by(f64::total_cmp);
        lo[a] = v[v.len() / 200];
        hi[a] = v[v.len() - 1 - v.len() / 200];
    }
    let margin = 0.03_f64;
    let r = cfg.roi_radius_m;
    let lo = Vector3::new((lo.x - margin).max(-r), (lo.y - margin).max(-r), -3.0 * cfg.voxel_m);
    let hi = Vector3::new((hi.x + margin).min(r), (hi.y + margin).min(r), (hi.z + margin).min(2.0 * r));
    let trunc = (cfg.truncation_voxels * cfg.voxel_m).max(3.0 * noise);
    let mut vol = tsdf::Volume::new(lo, hi, cfg.voxel_m, trunc);
    for v in views {
        let cam_from_object = v.world_from_camera.inverse() * world_from_object;
        vol.integrate(k, &cam_from_object, &v.depth, &v.mask);
    }
    // Nothing of the object lies below the support plane.
    times.fusion_s += t0.elapsed().as_secs_f64();

    let t0 = Instant::now();
    let above: Vec<Vector3<f64>> =
        local.iter().filter(|p| p.z > cfg.plane_tolerance_m.max(3.0 * noise)).copied().step_by((local.len() / 20_000).max(1)).collect();
    let sym_tol = cfg.symmetry_tolerance_m.max(noise);
    let fit = tsdf::fit_axis(&above, 0.005, 4.0 * sym_tol);
    // A flat object (most of its points within the plane's band) is not fitted an axis: the
    // few points above the band would make a thin spindle of it.
    let mut symmetric = 2 * above.len() * (local.len() / 20_000).max(1) >= local.len()
        && fit.is_some_and(|f| {
            f.median_residual < sym_tol
                && f.inlier_fraction >= cfg.symmetry_min_inliers
                && f.max_radius < cfg.roi_radius_m
                && f.arc >= std::f64::consts::FRAC_PI_2
                && f.cx > lo.x
                && f.cx < hi.x
                && f.cy > lo.y
                && f.cy < hi.y
        });
    // Estimated depth: the axis from the points and the silhouette's grazing rays together
    // (see `silhouette`); the points' circle fit alone otherwise.
    let refined = |f: &tsdf::AxisFit| -> Option<silhouette::AxisProfile> {
        if !(estimated && sigma_rays > 0.0 && rays.len() >= 20) {
            return None;
        }
        let top = tsdf::top_height(&above)?;
        let local: Vec<silhouette::Ray> = rays.iter().map(|r| r.transformed(&object_from_world)).collect();
        silhouette::refine_axis(&above, &local, f.cx, f.cy, 0.004, top, noise.max(0.002), sigma_rays).filter(|a| a.rays_used >= 20)
    };
    // The axis fit to revolve about, if the completion revolves.
    let revolve_about = match cfg.completion {
        Completion::Revolve => fit,
        Completion::Auto if symmetric => Some(fit.expect("symmetric implies a fit")),
        _ => None,
    };
    let (mut prior, mut method, profile) = match (cfg.completion, revolve_about) {
        (Completion::None, _) => (tsdf::Prior::None, ShapeMethod::Tsdf, None),
        (_, Some(f)) => {
            let profile = refined(&f);
            let (cx, cy) = profile.as_ref().map_or((f.cx, f.cy), |a| (a.cx, a.cy));
            (tsdf::Prior::Revolve { cx, cy }, ShapeMethod::TsdfRevolve, profile)
        }
        (_, None) => (tsdf::Prior::Extrude, ShapeMethod::TsdfExtrude, None),
    };
    // Estimated depth (several millimetres of noise with long tails): the surface of
    // revolution from the fitted profile (points and silhouette rays), or from the observed
    // points' median radii without rays; the TSDF profile otherwise (it keeps what is not
    // symmetric, such as a mug's handle, where the depth is good).
    let built = match prior {
        tsdf::Prior::Revolve { cx, cy } if estimated => match &profile {
            Some(a) => tsdf::revolve_profile(&a.radii, a.slice, a.top, cx, cy, cfg.voxel_m),
            None => tsdf::lathe(&above, cx, cy, 0.004, cfg.voxel_m),
        },
        _ => None,
    };
    // A surface of revolution much wider than the object looks across the line of sight
    // (where the depth's errors barely move a point) is not the object: an axis fitted to a
    // box's corner. With `auto`, such an object is extruded instead.
    let plausible = |m: &TriMesh| {
        let cams = views.iter().map(|v| (object_from_world * v.world_from_camera).translation.vector).sum::<Vector3<f64>>()
            / views.len().max(1) as f64;
        let c = above.iter().sum::<Vector3<f64>>() / above.len().max(1) as f64;
        let Some(view) = (c - cams).xy().try_normalize(1e-9) else { return true };
        let across = nalgebra::Vector2::new(-view.y, view.x);
        let mut lateral: Vec<f64> = above.iter().map(|p| p.xy().dot(&across)).collect();
        lateral.sort_by(f64::total_cmp);
        let span = lateral[(lateral.len() - 1) * 98 / 100] - lateral[(lateral.len() - 1) * 2 / 100];
        m.bbox().map_or(0.0, |(lo, hi)| hi[0] - lo[0]) <= 1.5 * span + 0.01
    };
    let lathe = match built {
        Some(m) if !plausible(&m) => {
            if cfg.completion == Completion::Auto {
                prior = tsdf::Prior::Extrude;
                method = ShapeMethod::TsdfExtrude;
                symmetric = false;
            }
            None
        }
        other => other,
    };
    let mut mesh = match lathe {
        Some(m) => m,
        None => tsdf::extract(&vol, &tsdf::complete(&vol, prior)),
    };
    // Symmetric objects: put the object frame's origin on the axis.
    if let tsdf::Prior::Revolve { cx, cy } = prior {
        for v in &mut mesh.vertices {
            v[0] -= cx;
            v[1] -= cy;
        }
        world_from_object *= Translation3::new(cx, cy, 0.0);
    }
    times.meshing_s += t0.elapsed().as_secs_f64();
    (mesh, world_from_object, method, fit.map(|f| f.median_residual), symmetric)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Pinhole {
        Pinhole { width: 40, height: 30, fx: 40.0, fy: 40.0, cx: 20.0, cy: 15.0 }
    }

    /// Silhouette pixels next to background depth are dropped; pixels next to a depth hole
    /// are not.
    #[test]
    fn erosion_takes_the_silhouette_next_to_depth_not_next_to_holes() {
        let k = k();
        let mut depth = image::Depth { width: k.width, height: k.height, data: vec![1.0; k.width * k.height] };
        let mut mask = vec![0u8; k.width * k.height];
        for v in 10..20 {
            for u in 10..20 {
                mask[v * k.width + u] = 1;
            }
        }
        // A hole in the depth to the object's left.
        for v in 0..k.height {
            for u in 0..10 {
                depth.data[v * k.width + u] = 0.0;
            }
        }
        erode_at_depth_edges(&mut mask, &depth, 2);
        let at = |u: usize, v: usize| mask[v * k.width + u];
        assert_eq!(at(10, 15), 1, "next to the hole: kept");
        assert_eq!(at(12, 12), 1, "two pixels in from the top: kept");
        assert_eq!(at(12, 11), 0, "one pixel in from the top: dropped");
        assert_eq!(at(18, 15), 0, "next to the right edge: dropped");
        assert_eq!(at(17, 15), 1);
        assert_eq!(mask.iter().filter(|m| **m == 1).count(), 6 * 8);
    }

    /// A view from the identity pose, 1 m depth everywhere, with the mask on rows 10–19 and
    /// `cols`, whose depth there is `depth_at(u, n)` (`n` counts the mask's pixels row by row).
    fn masked_view(k: &Pinhole, cols: std::ops::Range<usize>, mut depth_at: impl FnMut(usize, usize) -> f32) -> ObservedView {
        let mut depth = image::Depth { width: k.width, height: k.height, data: vec![1.0; k.width * k.height] };
        let mut mask = vec![0u8; k.width * k.height];
        let mut n = 0;
        for v in 10..20 {
            for u in cols.clone() {
                mask[v * k.width + u] = 1;
                depth.data[v * k.width + u] = depth_at(u, n);
                n += 1;
            }
        }
        ObservedView { frame: 0, world_from_camera: Isometry3::identity(), depth, mask }
    }

    /// A flat object's mask pixels without depth get the plane's depth at the object's median
    /// height; a tall object's are left alone.
    #[test]
    fn holes_in_a_flat_objects_mask_get_the_planes_depth() {
        let k = k();
        // The left half measured `top` above the plane (the camera looks along +z at a plane
        // 1 m away whose normal points back at it), the right half a hole.
        let view = |top: f32| masked_view(&k, 10..30, |u, _| if u < 20 { 1.0 - top } else { 0.0 });
        let plane = Plane { n: -Vector3::z(), d: 1.0 };
        let mut flat = [view(0.004)];
        fill_flat_object(&k, &mut flat, &plane, 0.006);
        let z = flat[0].depth.data[15 * k.width + 25] as f64;
        assert!((z - 0.996).abs() < 1e-4, "hole filled at the median height: depth {z}");
        assert_eq!(flat[0].depth.data[5 * k.width + 5], 1.0, "outside the mask: untouched");
        let mut tall = [view(0.05)];
        fill_flat_object(&k, &mut tall, &plane, 0.006);
        assert_eq!(tall[0].depth.data[15 * k.width + 25], 0.0, "a tall object's hole stays a hole");
    }

    /// A thin handle: few measured pixels, a third of them on a raised edge (so the 80th
    /// percentile is not low), most of the mask holes; the median is low, so it is filled.
    #[test]
    fn a_mask_mostly_of_holes_with_a_low_median_is_flat() {
        let k = k();
        let view = |measured: usize| masked_view(&k, 10..30, |_, n| if n < measured { if n % 3 == 0 { 0.98 } else { 0.996 } } else { 0.0 });
        let plane = Plane { n: -Vector3::z(), d: 1.0 };
        let mut thin = [view(30)];
        fill_flat_object(&k, &mut thin, &plane, 0.006);
        let z = thin[0].depth.data[19 * k.width + 29] as f64;
        assert!((z - 0.996).abs() < 1e-4, "170 holes for 30 measured: filled, depth {z}");
        let mut half = [view(100)];
        fill_flat_object(&k, &mut half, &plane, 0.006);
        assert_eq!(half[0].depth.data[19 * k.width + 29], 0.0, "as many holes as measured, raised p80: left alone");
    }

    /// Holes take the height measured near them: beside a part measured 10 mm up (a handle),
    /// 10 mm; beside one measured 4 mm up (a blade), 4 mm.
    #[test]
    fn a_flat_objects_holes_take_the_height_measured_near_them() {
        // 2.5 mm pixels at the plane 1 m away.
        let k = Pinhole { fx: 400.0, fy: 400.0, ..k() };
        // Measured columns 0–4 at 4 mm, 35–39 at 10 mm; holes between.
        let mut views = [masked_view(&k, 0..40, |u, _| match u {
            0..5 => 0.996,
            35..40 => 0.99,
            _ => 0.0,
        })];
        let plane = Plane { n: -Vector3::z(), d: 1.0 };
        fill_flat_object(&k, &mut views, &plane, 0.012);
        let z = |u: usize| views[0].depth.data[15 * k.width + u] as f64;
        assert!((z(6) - 0.996).abs() < 1e-4, "next to the blade: depth {}", z(6));
        assert!((z(33) - 0.99).abs() < 1e-4, "next to the handle: depth {}", z(33));
    }

    /// A pixel the other frames see past is dropped with a free-space ratio, kept without.
    #[test]
    fn the_consistency_filter_drops_points_the_other_frames_see_past() {
        let k = k();
        let frames = |float: bool| -> Vec<(usize, Isometry3<f64>, image::Depth)> {
            (0..6)
                .map(|i| {
                    let pose = Isometry3::translation(0.01 * i as f64, 0.0, 0.0);
                    let mut d = image::Depth { width: k.width, height: k.height, data: vec![1.0; k.width * k.height] };
                    // Frame 0 and 1 see a speck floating at 0.5 m in the middle; the others see
                    // the wall at 1 m behind it.
                    if float && i < 2 {
                        for v in 14..17 {
                            for u in 19..22 {
                                d.data[v * k.width + u] = 0.5;
                            }
                        }
                    }
                    (i, pose, d)
                })
                .collect()
        };
        let mut with = frames(true);
        consistency_filter(&k, &mut with, 1, 0.005, 1.0);
        assert_eq!(with[0].2.data[15 * k.width + 20], 0.0, "seen past by 4, seen by 1: dropped");
        assert!(with[3].2.data[15 * k.width + 20] > 0.0, "the wall is kept");
        let mut without = frames(true);
        consistency_filter(&k, &mut without, 1, 0.005, 0.0);
        assert_eq!(without[0].2.data[15 * k.width + 20], 0.5, "no visibility test: kept");
    }
}
