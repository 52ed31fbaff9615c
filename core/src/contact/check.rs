//! Whether an aligned grasp holds: its force-closure measure ([`crate::quality`]) and
//! both simulation protocols of [`crate::sim`] (GraspTTA's, the row compared with the
//! papers, and the strict one: gravity along six directions, each held at least a second),
//! before and after alignment.

use crate::CoreError;
use crate::hand::{HandModel, HandPose};
use crate::mesh::TriMesh;
use crate::metrics::Solid;
use crate::quality::{QualityConfig, grasp_quality};
use crate::sim::{HAND_CELL_M, SimConfig, SimHand, SimObject, simulate_strict_with, simulate_with};
use hoiprior_schemas::align::{CheckSettings, GraspCheck};
use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

/// Which checks the stage runs on each grasp, and under what settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct CheckConfig {
    /// Run the checks at all (ε and the GraspTTA simulation, before and after).
    pub enabled: bool,
    /// Also the strict simulation (about 40 GraspTTA simulations' time per grasp and side).
    pub strict: bool,
    /// The force-closure measure's friction cone and contact band.
    pub quality: QualityConfig,
}

impl Default for CheckConfig {
    fn default() -> Self {
        CheckConfig { enabled: true, strict: true, quality: QualityConfig::default() }
    }
}

impl CheckConfig {
    /// The protocols as the report states them.
    pub fn settings(&self) -> CheckSettings {
        let (tta, strict) = (SimConfig::default(), SimConfig::strict());
        CheckSettings {
            epsilon_friction: self.quality.friction,
            epsilon_cone_edges: self.quality.cone_edges,
            contact_band_m: self.quality.contact_band_m,
            grasptta_friction: tta.friction,
            grasptta_steps: tta.steps,
            strict_friction: strict.friction,
            strict_steps: strict.steps,
            timestep_s: strict.timestep_s,
            object_mass_kg: strict.object_mass_kg,
            threshold_m: strict.success_threshold_m,
        }
    }
}

/// An object prepared once for every check of it: its solid and its convex decomposition.
#[derive(Debug)]
pub struct CheckObject {
    pub mesh: TriMesh,
    pub sim: SimObject,
}

impl CheckObject {
    pub fn new(mesh: &TriMesh) -> Result<Self, CoreError> {
        Ok(CheckObject { mesh: mesh.clone(), sim: SimObject::new(mesh, SimConfig::default().max_convex_hulls)? })
    }
}

/// The checks of `model` at `pose` holding `object` at `world_from_object` moved by `offset`
/// (world). `parts`: the hand part of each vertex (e.g. `crate::sim::skinned_parts`), or
/// empty to group contacts and simulation pieces by cell only.
pub fn check_grasp(
    cfg: &CheckConfig,
    model: &dyn HandModel,
    parts: &[u32],
    pose: &HandPose,
    object: &CheckObject,
    world_from_object: &Isometry3<f64>,
    offset: &Vector3<f64>,
) -> Result<GraspCheck, CoreError> {
    let placed = Translation3::from(*offset) * world_from_object;
    let verts = model.vertices(pose);
    let zeros;
    let parts = if parts.len() == verts.len() {
        parts
    } else {
        zeros = vec![0u32; verts.len()];
        &zeros
    };
    let solid = Solid::new(&object.mesh, placed)?;
    let com = (placed * Point3::from(object.sim.local_center_of_mass())).coords;
    let q = grasp_quality(&solid, &com, &verts, parts, &cfg.quality);
    let penetration = q.contacts.iter().map(|c| c.depth_m).fold(0.0f64, f64::max);
    let hand_mesh = TriMesh { vertices: verts.iter().map(|v| [v.x, v.y, v.z]).collect(), triangles: model.faces().to_vec() };
    let hand = SimHand::convex_pieces(&hand_mesh, Some(parts), HAND_CELL_M)?;
    let tta = simulate_with(&object.sim, &hand, &placed, &SimConfig::default())?;
    let strict = if cfg.strict { Some(simulate_strict_with(&object.sim, &hand, &placed, &SimConfig::strict())?) } else { None };
    Ok(GraspCheck {
        epsilon: q.epsilon,
        contacts: q.contacts.len(),
        penetration_depth_cm: 100.0 * penetration,
        grasptta_holds: tta.success,
        grasptta_displacement_cm: 100.0 * tta.displacement_m,
        strict_holds: strict.as_ref().map(|s| s.holds),
        strict_max_displacement_cm: strict.as_ref().map(|s| 100.0 * s.max_displacement_m),
    })
}
