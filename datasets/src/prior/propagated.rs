//! The records stages `align`, `propagate` and `export` hand on: the aligned grasp at the
//! transition and the grasp carried through the episode.

use hoiprior_core::hand::HandPose;
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::HandObjectMetrics;
use hoiprior_schemas::Side;
use hoiprior_schemas::prior::Phase;
use hoiprior_schemas::stage::StageWarning;
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

/// The aligned grasp to propagate (stage `align`'s result, stage `propagate`'s input).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AlignedGrasp {
    pub hand: Side,
    /// The transition frame.
    pub frame: usize,
    pub uid: String,
    /// Object mesh in its own frame.
    pub mesh: TriMesh,
    /// Aligned `T_world_from_object` (the offset applied).
    pub world_from_object: Isometry3<f64>,
    /// The align offset (world translation applied to the object).
    pub offset: Vector3<f64>,
    /// Aligned hand pose at the transition.
    pub pose: HandPose,
    /// Fingerpads align attracted (the gripping digits).
    pub attracted: Vec<String>,
}

/// One propagated frame.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PropagatedFrame {
    pub pose: HandPose,
    pub world_from_object: Isometry3<f64>,
    pub phase: Phase,
    pub repaired: bool,
    pub metrics: HandObjectMetrics,
}

/// The aligned grasp through the whole episode (stage `propagate`'s output, stage `export`'s input).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Propagated {
    pub hand: Side,
    pub uid: String,
    pub frames: Vec<PropagatedFrame>,
    pub transition: usize,
    /// First frame after the grip (`frames.len()` when held to the end).
    pub release: usize,
    pub release_source: String,
    pub window_start: usize,
    pub object_motion: String,
    pub warnings: Vec<StageWarning>,
}
