//! # hoiprior-core
//!
//! Shared math of hoiprior, used by every adapter and stage.
//!
//! * [`frames`]: poses (`T_a_from_b`) as nalgebra isometries, conversion of source worlds
//!   (y up, millimetres) into ours (z up, metres).
//! * [`mesh`]: triangle meshes: glTF binary (`.glb`) import, OBJ/PLY import and export,
//!   duplicate-vertex merging, watertightness check, bounding box, marching tetrahedra.
//! * [`metrics`]: hand–object metrics (signed distance, penetration depth, interpenetration
//!   volume, contact ratio, fingerpad contact): the one implementation every stage uses.
//! * [`sdf`]: signed-distance primitives for generated closed meshes.
//! * [`hand`]: the [`hand::HandModel`] interface and its models (open default hand, MANO from a
//!   converted npz, UmeTrack), a generic skeleton with linear blend skinning and analytic
//!   Jacobians, and IK to tracked keypoints; [`hand::umetrack`]: the UmeTrack hand model (JSON,
//!   millimetres) and its forward kinematics to the 21 keypoints of our landmark order.
//! * [`sim`]: simulation displacement (rapier3d): the object, convex-decomposed, falls under
//!   gravity against the fixed hand for a fixed number of steps; its centre-of-mass displacement.
//! * [`quality`]: grasp quality: the contacts of a posed hand on an object and their
//!   Ferrari–Canny ε (force closure under a stated friction cone).
//! * [`stage`]: what every stage shares: the warning [`stage::Reporter`] and the run key
//!   (hash of stage, version, config and inputs) for incremental reprocessing.
//!
//! Inputs are bytes or typed values; outputs are typed values. This crate does no file-system
//! walking and no logging (callers pass bytes and report warnings).

pub mod charts;
pub mod contact;
pub mod frames;
pub mod hand;
pub mod mesh;
pub mod metrics;
pub mod quality;
pub mod rng;
pub mod sdf;
pub mod sim;
pub mod stage;

/// Errors of the core math and parsers.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// The bytes are not a valid mesh of the stated format.
    #[error("invalid {format} mesh: {reason}")]
    Mesh { format: &'static str, reason: String },
    /// A hand-model description is malformed.
    #[error("invalid hand model: field `{field}`: {reason}")]
    HandModel { field: String, reason: String },
    /// The physics simulation ([`sim`]) got an invalid input or failed.
    #[error("simulation: {what}: {reason}")]
    Sim { what: &'static str, reason: String },
}
