//! The object's mesh: from the mesh provider when one is set; else a catalog mesh registered
//! by ICP when one fits ([`catalog_fit`]); else TSDF fusion of the masked depth with a shape
//! prior for the unseen side ([`reconstruct`]).

use super::Grasp;
use super::masks::{Seen, SupportPlane};
use crate::geometry::{Pinhole, Plane, plane_frame, pt};
use crate::provider::{MeshProvider, ObservedView};
use crate::source::FrameSource;
use crate::{Completion, Config, LiftError, StepTimes, WARN, register, silhouette, tsdf};
use hoiprior_core::mesh::TriMesh;
use hoiprior_schemas::lift::ShapeMethod;
use hoiprior_schemas::stage::{Severity, StageWarning};
use nalgebra::{Isometry3, Translation3, Vector3};
use std::time::Instant;

/// The object's mesh (object frame), `T_world_from_object`, how it was made, its uid, and the
/// symmetry residual and verdict of the TSDF path.
pub(super) struct Shape {
    pub(super) mesh: TriMesh,
    pub(super) world_from_object: Isometry3<f64>,
    pub(super) method: ShapeMethod,
    pub(super) uid: String,
    pub(super) symmetry_residual: Option<f64>,
    pub(super) symmetric: bool,
}

/// The object's mesh: the mesh provider's, else the catalog's best fit when it fits well
/// enough (`mesh` is not `tsdf`), else the TSDF reconstruction.
#[allow(clippy::too_many_arguments)]
pub(super) fn object_mesh(
    g: &Grasp<'_>,
    provider: Option<&mut Box<dyn MeshProvider>>,
    frames: &mut dyn FrameSource,
    catalog: &[(String, TriMesh)],
    seen: &Seen,
    plane: &SupportPlane,
    points: &[Vector3<f64>],
    estimated: bool,
    warnings: &mut Vec<StageWarning>,
    times: &mut StepTimes,
) -> Result<Shape, LiftError> {
    let (cfg, k, side, frame) = (g.cfg, g.k, g.side, g.frame);
    let (observed, rays, ray_scale) = (&seen.observed, &seen.rays, seen.ray_scale);
    let (support, noise) = (&plane.support, plane.noise);
    let shape = if let Some(mp) = provider {
        let t0 = Instant::now();
        let m = mp.mesh(k, observed, &plane.prompts, frames)?;
        times.meshing_s += t0.elapsed().as_secs_f64();
        Shape {
            mesh: m.mesh,
            world_from_object: m.world_from_object,
            method: ShapeMethod::Provider,
            uid: format!("object-{}-{frame}", side.as_str()),
            symmetry_residual: None,
            symmetric: false,
        }
    } else {
        let mut chosen = None;
        if cfg.mesh != "tsdf" && !catalog.is_empty() {
            chosen = catalog_fit(g, catalog, points, support, warnings, times);
        }
        match chosen {
            Some(c) => c,
            None => {
                // A ray's scale: `silhouette_px` pixels at the object's mean distance.
                let sigma_rays = cfg.silhouette_px * ray_scale / observed.len().max(1) as f64;
                let r = reconstruct(cfg, k, observed, points, (rays, sigma_rays), estimated, support, noise, times);
                Shape {
                    mesh: r.0,
                    world_from_object: r.1,
                    method: r.2,
                    uid: format!("object-{}-{frame}", side.as_str()),
                    symmetry_residual: r.3,
                    symmetric: r.4,
                }
            }
        }
    };
    Ok(shape)
}

/// The catalog mesh that registers best to the object points (those within the height error
/// first, then by inlier fraction, then by residual), when it fits within the catalog limits;
/// a warning when the best one fits poorly.
fn catalog_fit(
    g: &Grasp<'_>,
    catalog: &[(String, TriMesh)],
    points: &[Vector3<f64>],
    support: &Plane,
    warnings: &mut Vec<StageWarning>,
    times: &mut StepTimes,
) -> Option<Shape> {
    let (cfg, side, frame) = (g.cfg, g.side, g.frame);
    let mut chosen = None;
    let t0 = Instant::now();
    let mut best: Option<(String, register::Registration, TriMesh)> = None;
    for (uid, m) in catalog {
        if let Some(r) = register::register(m, points, support, 0.004) {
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
            chosen = Some(Shape {
                mesh: m,
                world_from_object: r.world_from_object,
                method: ShapeMethod::Catalog,
                uid,
                symmetry_residual: None,
                symmetric: false,
            });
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
    chosen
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
