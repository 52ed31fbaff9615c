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
mod object;
pub mod provider;
pub mod python;
pub mod register;
pub mod silhouette;
pub mod source;
pub mod tsdf;

pub use contract::Lift;

use geometry::Pinhole;
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::stage::{Reporter, RunKey, Warn};
use hoiprior_schemas::lift::{LiftObject, LiftReport};
use hoiprior_schemas::stage::{Severity, StageWarning};
use hoiprior_schemas::{Episode, SCHEMA_VERSION, Side};
use mask::MaskParams;
use nalgebra::Isometry3;
use provider::{ChannelDepth, DefaultMask, DepthProvider, MaskProvider, MeshProvider, MvsDepth, ProviderSpec, PythonProvider};
use serde::{Deserialize, Serialize};
use source::FrameSource;
use std::path::PathBuf;

use object::lift_one;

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
pub(crate) fn run_key(cfg: &Config, input: &Input<'_>) -> String {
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
pub(crate) fn run(cfg: &Config, input: &mut Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, LiftError> {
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

#[cfg(test)]
mod tests;
