//! Provider interfaces of the stage and their defaults.
//!
//! Three steps are pluggable, each behind a small trait: [`DepthProvider`] (metric depth of a
//! frame), [`MaskProvider`] (the target object's mask in a frame, prompted by the fingertips)
//! and [`MeshProvider`] (the object's mesh and pose from the masked observations). Configs name
//! them as strings ([`ProviderSpec`]): a built-in name, or `python:module:function` for a
//! Python callable run in a worker process ([`crate::python`]). The learned models of FlowHOI
//! (DepthAnything3, SAM3, SAM3D) plug in that way; `docs/guide/lift.md` has an example.

use crate::LiftError;
use crate::depth::{GrayView, MvsConfig, hand_pixels, pick_sources, plane_sweep};
use crate::geometry::{Bones, Pinhole};
use crate::image::{Depth, Rgb};
use crate::mask::{MaskParams, Prompts, object_mask};
use crate::python::{Array, Worker};
use crate::source::FrameSource;
use hoiprior_core::mesh::TriMesh;
use nalgebra::{Isometry3, Matrix4, Point3, Vector3};
use std::collections::BTreeMap;

/// A provider named in a config.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ProviderSpec {
    /// A built-in provider (`auto`, `channel`, `mvs`, `default`, `tsdf`, `catalog`).
    Builtin(String),
    /// `python:module:function`.
    Python(String),
}

impl ProviderSpec {
    /// Parse `name` for a step whose built-ins are `builtins`.
    pub fn parse(step: &str, name: &str, builtins: &[&str]) -> Result<Self, LiftError> {
        if let Some(spec) = name.strip_prefix("python:") {
            let (module, function) = spec.split_once(':').unwrap_or(("", ""));
            if module.is_empty() || function.is_empty() {
                return Err(LiftError::Config(format!("{step}: `{name}` is not `python:module:function`")));
            }
            return Ok(ProviderSpec::Python(spec.to_string()));
        }
        if builtins.contains(&name) {
            Ok(ProviderSpec::Builtin(name.to_string()))
        } else {
            Err(LiftError::Config(format!(
                "{step}: unknown provider `{name}` (built-in: {}; or python:module:function)",
                builtins.join(", ")
            )))
        }
    }
}

fn matrix_of(t: &Isometry3<f64>) -> Array {
    let m = t.to_homogeneous();
    Array::F64(vec![4, 4], (0..16).map(|i| m[(i / 4, i % 4)]).collect())
}

fn k_of(k: &Pinhole) -> Array {
    let m = k.matrix();
    Array::F64(vec![3, 3], (0..9).map(|i| m[(i / 3, i % 3)]).collect())
}

fn rgb_of(img: &Rgb) -> Array {
    Array::U8(vec![img.height as u64, img.width as u64, 3], img.data.clone())
}

/// What a depth provider is asked.
#[derive(Debug)]
pub struct DepthRequest<'a> {
    pub frame: usize,
    pub k: &'a Pinhole,
    pub world_from_camera: Isometry3<f64>,
    /// Frames around it with their poses (before the grasp, object static): MVS sources.
    pub window: &'a [(usize, Isometry3<f64>)],
    /// Fingertips at the transition (world): where the object is, for depth ranges.
    pub anchors: &'a [Vector3<f64>],
    /// Bones of both tracked hands (world) at the window's frames, where known.
    pub hand_bones: &'a BTreeMap<usize, Bones>,
}

/// Metric depth of one frame.
pub trait DepthProvider {
    fn name(&self) -> String;
    fn depth(&mut self, req: &DepthRequest<'_>, frames: &mut dyn FrameSource) -> Result<Depth, LiftError>;
}

/// The recording's depth channel.
#[derive(Debug, Default)]
pub struct ChannelDepth;

impl DepthProvider for ChannelDepth {
    fn name(&self) -> String {
        "channel".into()
    }
    fn depth(&mut self, req: &DepthRequest<'_>, frames: &mut dyn FrameSource) -> Result<Depth, LiftError> {
        frames
            .depth(req.frame)?
            .ok_or_else(|| LiftError::Frames { path: frames.describe().into(), reason: format!("frame {} has no depth image", req.frame) })
    }
}

/// Multi-view stereo from the head's motion ([`crate::depth`]).
#[derive(Debug, Default)]
pub struct MvsDepth {
    pub cfg: MvsConfig,
    views: BTreeMap<usize, GrayView>,
}

impl MvsDepth {
    pub fn new(cfg: MvsConfig) -> Self {
        MvsDepth { cfg, views: BTreeMap::new() }
    }

    fn view(
        &mut self,
        frame: usize,
        pose: Isometry3<f64>,
        req: &DepthRequest<'_>,
        frames: &mut dyn FrameSource,
    ) -> Result<Option<&GrayView>, LiftError> {
        if let std::collections::btree_map::Entry::Vacant(slot) = self.views.entry(frame) {
            let Some(rgb) = frames.rgb(frame)? else { return Ok(None) };
            let gray = if self.cfg.channel == "luma" { rgb.gray() } else { rgb.value() };
            let hand = match req.hand_bones.get(&frame) {
                Some(bones) if self.cfg.hand_radius_m > 0.0 && rgb.width == req.k.width && rgb.height == req.k.height => {
                    hand_pixels(req.k, &pose, bones, self.cfg.hand_radius_m)
                }
                _ => Vec::new(),
            };
            slot.insert(GrayView { frame, world_from_camera: pose, gray, hand });
        }
        Ok(self.views.get(&frame))
    }
}

impl DepthProvider for MvsDepth {
    fn name(&self) -> String {
        "mvs".into()
    }
    fn depth(&mut self, req: &DepthRequest<'_>, frames: &mut dyn FrameSource) -> Result<Depth, LiftError> {
        let desc = frames.describe();
        let reference = self
            .view(req.frame, req.world_from_camera, req, frames)?
            .cloned()
            .ok_or_else(|| LiftError::Frames { path: desc.into(), reason: format!("frame {} has no image for stereo", req.frame) })?;
        let mut candidates = Vec::new();
        for &(f, pose) in req.window {
            if let Some(v) = self.view(f, pose, req, frames)? {
                candidates.push(v.clone());
            }
        }
        let target = req.anchors.iter().sum::<Vector3<f64>>() / req.anchors.len().max(1) as f64;
        // Sources where the hand hides little of the object come first (the hand approaches
        // it, so the late frames of the window often cover it); the others fill up.
        let (clear, covered): (Vec<GrayView>, Vec<GrayView>) =
            candidates.into_iter().partition(|v| hand_cover(req.k, v, &target, 0.06) < 0.25);
        let mut sources = pick_sources(&reference, &clear, &target, self.cfg.sources, self.cfg.min_baseline_m, self.cfg.max_baseline_m);
        if sources.len() < self.cfg.sources {
            let more = pick_sources(
                &reference,
                &covered,
                &target,
                self.cfg.sources - sources.len(),
                self.cfg.min_baseline_m,
                self.cfg.max_baseline_m,
            );
            sources.extend(more);
        }
        if sources.is_empty() {
            return Err(LiftError::NoDepthAt {
                provider: "mvs".into(),
                frame: req.frame,
                reason: format!(
                    "no frame in the window moved at least {} m across the line of sight to the object: the head barely moved sideways, so stereo has no baseline",
                    self.cfg.min_baseline_m
                ),
            });
        }
        // Depth range and image region from the fingertip anchors.
        let cam_from_world = req.world_from_camera.inverse();
        let in_cam: Vec<Vector3<f64>> = req.anchors.iter().map(|a| (cam_from_world * Point3::from(*a)).coords).collect();
        let zs: Vec<f64> = in_cam.iter().map(|p| p.z).filter(|z| *z > 0.05).collect();
        if zs.is_empty() {
            return Err(LiftError::Provider {
                provider: "mvs".into(),
                reason: format!("frame {}: the fingertips are behind the camera", req.frame),
            });
        }
        let zmin = zs.iter().copied().fold(f64::INFINITY, f64::min);
        let zmax = zs.iter().copied().fold(0.0, f64::max);
        let c = in_cam.iter().sum::<Vector3<f64>>() / in_cam.len() as f64;
        let k = req.k;
        let (cu, cv) = k.project(&c).unwrap_or((k.cx, k.cy));
        let radius_px = k.fx * 0.2 / c.z.max(0.1);
        let clampu = |x: f64| x.clamp(0.0, k.width as f64) as usize;
        let clampv = |x: f64| x.clamp(0.0, k.height as f64) as usize;
        let roi = [clampu(cu - radius_px), clampv(cv - radius_px), clampu(cu + radius_px), clampv(cv + radius_px)];
        let near = (zmin - self.cfg.depth_margin_m).max(0.1);
        let far = zmax + self.cfg.depth_margin_m;
        Ok(plane_sweep(k, &reference, &sources, roi, near, far, &self.cfg))
    }
}

/// The fraction of the disc of radius `radius` (m) around `target` (world), seen in `view`,
/// that its hand mask covers (0 without a mask or when the target is out of view).
fn hand_cover(k: &Pinhole, view: &GrayView, target: &Vector3<f64>, radius: f64) -> f64 {
    if view.hand.is_empty() {
        return 0.0;
    }
    let c = (view.world_from_camera.inverse() * Point3::from(*target)).coords;
    let Some((u, v)) = k.project(&c).filter(|_| c.z > 0.05) else { return 0.0 };
    let (mut hit, mut all) = (0usize, 0usize);
    for i in crate::geometry::disc_pixels(k, u, v, k.fx * radius / c.z) {
        all += 1;
        hit += view.hand[i] as usize;
    }
    hit as f64 / all.max(1) as f64
}

/// What a mask provider is asked.
#[derive(Debug)]
pub struct MaskRequest<'a> {
    pub frame: usize,
    pub k: &'a Pinhole,
    pub world_from_camera: Isometry3<f64>,
    pub depth: &'a Depth,
    pub prompts: &'a Prompts,
    /// Bones of both hands at this frame (world), to exclude hand pixels.
    pub hand_bones: &'a [(Vector3<f64>, Vector3<f64>)],
}

/// The target object's mask in one frame (`1` = object), row-major.
pub trait MaskProvider {
    fn name(&self) -> String;
    fn mask(&mut self, req: &MaskRequest<'_>, frames: &mut dyn FrameSource) -> Result<Vec<u8>, LiftError>;
}

/// Depth region growing from the fingertips, refined by colour where depth cannot decide
/// ([`crate::mask`]).
#[derive(Debug)]
pub struct DefaultMask(pub MaskParams);

impl MaskProvider for DefaultMask {
    fn name(&self) -> String {
        "default".into()
    }
    fn mask(&mut self, req: &MaskRequest<'_>, frames: &mut dyn FrameSource) -> Result<Vec<u8>, LiftError> {
        let rgb = if self.0.colour_distance > 0.0 { frames.rgb(req.frame)? } else { None };
        Ok(object_mask(req.k, &req.world_from_camera, req.depth, rgb.as_ref(), req.prompts, req.hand_bones, &self.0).0)
    }
}

/// One fused view as given to a mesh provider.
#[derive(Debug, Clone)]
pub struct ObservedView {
    pub frame: usize,
    pub world_from_camera: Isometry3<f64>,
    pub depth: Depth,
    pub mask: Vec<u8>,
}

/// A mesh provider's answer: mesh in the object frame and `T_world_from_object`.
#[derive(Debug, Clone)]
pub struct ProvidedMesh {
    pub mesh: TriMesh,
    pub world_from_object: Isometry3<f64>,
}

/// Object mesh from the masked observations (replaces TSDF fusion and catalog registration).
pub trait MeshProvider {
    fn name(&self) -> String;
    fn mesh(
        &mut self,
        k: &Pinhole,
        views: &[ObservedView],
        prompts: &Prompts,
        frames: &mut dyn FrameSource,
    ) -> Result<ProvidedMesh, LiftError>;
}

/// A Python callable behind any of the three interfaces. Argument names (NumPy arrays unless
/// noted):
/// * depth: `rgb` (H×W×3 uint8), `K` (3×3), `T_world_from_camera` (4×4), `frame` (int) →
///   H×W float depth in metres (0 = unknown);
/// * mask: the depth arguments plus `depth` (H×W float32, m), `prompts_world` (N×3 fingertips),
///   `prompts_px` (N×2 pixel positions) → H×W mask (non-zero = object);
/// * mesh: `rgbs` (V×H×W×3), `depths` (V×H×W), `masks` (V×H×W uint8), `K`,
///   `T_world_from_camera` (V×4×4), `prompts_world` → dict with `vertices` (N×3, object frame),
///   `triangles` (M×3) and `T_world_from_object` (4×4).
#[derive(Debug)]
pub struct PythonProvider {
    spec: String,
    python: String,
    worker: Option<Worker>,
}

impl PythonProvider {
    pub fn new(python: &str, spec: &str) -> Self {
        PythonProvider { spec: spec.to_string(), python: python.to_string(), worker: None }
    }

    fn call(
        &mut self,
        arrays: BTreeMap<&str, Array>,
        values: serde_json::Value,
    ) -> Result<BTreeMap<String, crate::python::Reply>, LiftError> {
        if self.worker.is_none() {
            self.worker = Some(Worker::start(&self.python, &self.spec)?);
        }
        let result = self.worker.as_mut().expect("started above").call(&arrays, values);
        if result.is_err() {
            // A failed worker is restarted on the next call.
            self.worker = None;
        }
        result
    }

    fn bad(&self, reason: String) -> LiftError {
        LiftError::Provider { provider: format!("python:{}", self.spec), reason }
    }

    fn image_reply(&self, out: &BTreeMap<String, crate::python::Reply>, k: &Pinhole, what: &str) -> Result<Vec<f64>, LiftError> {
        let r = out.get("result").ok_or_else(|| self.bad(format!("returned no {what} array")))?;
        if r.data.len() != k.width * k.height {
            return Err(self.bad(format!("{what} has shape {:?}, expected {}×{}", r.shape, k.height, k.width)));
        }
        Ok(r.data.clone())
    }
}

fn rgb_or_err(frames: &mut dyn FrameSource, frame: usize) -> Result<Rgb, LiftError> {
    frames.rgb(frame)?.ok_or_else(|| LiftError::Frames { path: frames.describe().into(), reason: format!("frame {frame} has no image") })
}

impl DepthProvider for PythonProvider {
    fn name(&self) -> String {
        format!("python:{}", self.spec)
    }
    fn depth(&mut self, req: &DepthRequest<'_>, frames: &mut dyn FrameSource) -> Result<Depth, LiftError> {
        let rgb = rgb_or_err(frames, req.frame)?;
        let arrays =
            BTreeMap::from([("rgb", rgb_of(&rgb)), ("K", k_of(req.k)), ("T_world_from_camera", matrix_of(&req.world_from_camera))]);
        let out = self.call(arrays, serde_json::json!({ "frame": req.frame }))?;
        let d = self.image_reply(&out, req.k, "depth")?;
        Ok(Depth {
            width: req.k.width,
            height: req.k.height,
            data: d.iter().map(|v| if v.is_finite() && *v > 0.0 { *v as f32 } else { 0.0 }).collect(),
        })
    }
}

impl MaskProvider for PythonProvider {
    fn name(&self) -> String {
        format!("python:{}", self.spec)
    }
    fn mask(&mut self, req: &MaskRequest<'_>, frames: &mut dyn FrameSource) -> Result<Vec<u8>, LiftError> {
        let rgb = rgb_or_err(frames, req.frame)?;
        let cam_from_world = req.world_from_camera.inverse();
        let px: Vec<f64> = req
            .prompts
            .fingertips
            .iter()
            .flat_map(|f| {
                let (u, v) = req.k.project(&(cam_from_world * Point3::from(*f)).coords).unwrap_or((f64::NAN, f64::NAN));
                [u, v]
            })
            .collect();
        let n = req.prompts.fingertips.len() as u64;
        let arrays = BTreeMap::from([
            ("rgb", rgb_of(&rgb)),
            ("depth", Array::F32(vec![req.k.height as u64, req.k.width as u64], req.depth.data.clone())),
            ("K", k_of(req.k)),
            ("T_world_from_camera", matrix_of(&req.world_from_camera)),
            ("prompts_world", Array::F64(vec![n, 3], req.prompts.fingertips.iter().flat_map(|f| [f.x, f.y, f.z]).collect())),
            ("prompts_px", Array::F64(vec![n, 2], px)),
        ]);
        let out = self.call(arrays, serde_json::json!({ "frame": req.frame }))?;
        Ok(self.image_reply(&out, req.k, "mask")?.iter().map(|v| u8::from(*v != 0.0)).collect())
    }
}

impl MeshProvider for PythonProvider {
    fn name(&self) -> String {
        format!("python:{}", self.spec)
    }
    fn mesh(
        &mut self,
        k: &Pinhole,
        views: &[ObservedView],
        prompts: &Prompts,
        frames: &mut dyn FrameSource,
    ) -> Result<ProvidedMesh, LiftError> {
        let (h, w, nv) = (k.height as u64, k.width as u64, views.len() as u64);
        let mut rgbs = Vec::new();
        for v in views {
            rgbs.extend(rgb_or_err(frames, v.frame)?.data);
        }
        let poses: Vec<f64> = views
            .iter()
            .flat_map(|v| {
                let m = v.world_from_camera.to_homogeneous();
                (0..16).map(move |i| m[(i / 4, i % 4)])
            })
            .collect();
        let n = prompts.fingertips.len() as u64;
        let arrays = BTreeMap::from([
            ("rgbs", Array::U8(vec![nv, h, w, 3], rgbs)),
            ("depths", Array::F32(vec![nv, h, w], views.iter().flat_map(|v| v.depth.data.iter().copied()).collect())),
            ("masks", Array::U8(vec![nv, h, w], views.iter().flat_map(|v| v.mask.iter().copied()).collect())),
            ("K", k_of(k)),
            ("T_world_from_camera", Array::F64(vec![nv, 4, 4], poses)),
            ("prompts_world", Array::F64(vec![n, 3], prompts.fingertips.iter().flat_map(|f| [f.x, f.y, f.z]).collect())),
        ]);
        let out = self.call(arrays, serde_json::json!({}))?;
        let get = |name: &str| out.get(name).ok_or_else(|| self.bad(format!("mesh provider returned no `{name}`")));
        let (v, t, m) = (get("vertices")?, get("triangles")?, get("T_world_from_object")?);
        if v.data.len() % 3 != 0 || t.data.len() % 3 != 0 || m.data.len() != 16 {
            return Err(
                self.bad(format!("bad mesh shapes: vertices {:?}, triangles {:?}, T_world_from_object {:?}", v.shape, t.shape, m.shape))
            );
        }
        let nverts = v.data.len() / 3;
        let mesh = TriMesh {
            vertices: v.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
            triangles: t.data.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect(),
        };
        if mesh.triangles.iter().flatten().any(|&i| i as usize >= nverts) {
            return Err(self.bad("a triangle indexes past the vertices".into()));
        }
        let mat = Matrix4::from_row_slice(&m.data);
        let world_from_object = hoiprior_core::frames::iso_from_matrix(&mat).map_err(|e| self.bad(format!("T_world_from_object: {e}")))?;
        Ok(ProvidedMesh { mesh, world_from_object })
    }
}
