//! The strict simulation protocol: the grasp must hold the object for a second against gravity
//! along each of six directions, with a skin-like friction coefficient.
//!
//! The GraspTTA protocol ([`SimConfig::default`]: friction 3, 35 steps, gravity −z only) is the
//! row published results compare with; it accepts a grasp that merely cradles the object from
//! below, and friction 3 hides grasps without real normal force. Dexterous-grasp benchmarks test
//! a grasp as this protocol does: the hand fixed, the object released under gravity along ±x,
//! ±y and ±z of the world in turn (six independent runs from the same start), and the grasp
//! holds only if the object's centre of mass stays within the threshold in all six.
//!
//! Parameters ([`SimConfig::strict`]): friction [`STRICT_FRICTION`] (0.5: skin on household
//! materials, the force-closure measure's cone; see `docs/decisions/0023-strict-simulation-protocol.md`), 240 steps of 1/240 s
//! (a 1 s hold), object mass 1 kg, threshold 3 cm (the public row's mass and threshold).
//! Six runs of 240 steps are 6 × 240 / 35 ≈ 41 times the GraspTTA protocol's steps; per grasp
//! (the hand's collider built once for all six) it cost 8–10 times as much in the benchmark
//! (`docs/benchmarks/ik-simulation.md`).

use super::{HAND_CELL_M, SimConfig, SimHand, SimObject, sim_err, simulate_with};
use crate::CoreError;
use crate::mesh::TriMesh;
use nalgebra::Isometry3;

/// Friction coefficient of the strict protocol: 0.5, the low end of the 0.5–1 range of skin on
/// household materials, and the friction cone of the force-closure measure's default
/// (`hoiprior_core::quality`), so that a grasp in force closure under that cone has the friction
/// the simulation gives it. Why, with the measurements: `docs/decisions/0023-strict-simulation-protocol.md`.
pub const STRICT_FRICTION: f64 = 0.5;

/// Gravity directions of the strict protocol (m/s², world frame), in this order: +x, −x, +y,
/// −y, +z, −z, each of magnitude 9.81.
pub const STRICT_GRAVITY_DIRECTIONS: [[f64; 3]; 6] =
    [[9.81, 0.0, 0.0], [-9.81, 0.0, 0.0], [0.0, 9.81, 0.0], [0.0, -9.81, 0.0], [0.0, 0.0, 9.81], [0.0, 0.0, -9.81]];

impl SimConfig {
    /// The strict protocol: friction [`STRICT_FRICTION`], 240 steps of 1/240 s (1 s), 1 kg,
    /// success below 3 cm, at most 16 convex pieces per object. `gravity_m_s2` (−z, 9.81 m/s²)
    /// only sets the magnitude: [`simulate_strict_with`] turns it along each of
    /// [`STRICT_GRAVITY_DIRECTIONS`].
    pub fn strict() -> SimConfig {
        SimConfig { steps: 240, friction: STRICT_FRICTION, ..SimConfig::default() }
    }
}

/// Outcome of one grasp under the strict protocol.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct StrictResult {
    /// Every displacement below the threshold.
    pub holds: bool,
    /// Displacement (m) of the object's centre of mass after the last step, per gravity
    /// direction (the order of [`STRICT_GRAVITY_DIRECTIONS`]).
    pub displacements_m: [f64; 6],
    /// The largest of [`StrictResult::displacements_m`].
    pub max_displacement_m: f64,
    /// Directions (indices into [`STRICT_GRAVITY_DIRECTIONS`]) under which the object moved
    /// the threshold or more.
    pub failed_directions: Vec<usize>,
    /// Steps simulated per direction.
    pub steps: usize,
    /// Convex pieces of the object's collider.
    pub hulls: usize,
}

/// The grasp under the strict protocol: the object convex-decomposed, the hand as convex pieces
/// split by bone (`parts`: the bone of each vertex, e.g. [`super::skinned_parts`];
/// [`HAND_CELL_M`] cells), the hand fixed, then [`simulate_strict_with`]. `hand` in world
/// coordinates, `object` in its own frame at `world_from_object`; metres. Use `cfg =`
/// [`SimConfig::strict`] for the protocol as stated; other values are taken as given.
pub fn simulate_grasp_strict(
    hand: &TriMesh,
    parts: &[u32],
    object: &TriMesh,
    world_from_object: &Isometry3<f64>,
    cfg: &SimConfig,
) -> Result<StrictResult, CoreError> {
    cfg.validate()?;
    let obj = SimObject::new(object, cfg.max_convex_hulls)?;
    let hand = SimHand::convex_pieces(hand, Some(parts), HAND_CELL_M)?;
    simulate_strict_with(&obj, &hand, world_from_object, cfg)
}

/// The strict protocol on a prepared object and hand: six independent simulations from the same
/// start ([`simulate_with`], `cfg.steps` steps each), gravity of `cfg.gravity_m_s2`'s magnitude
/// along each of [`STRICT_GRAVITY_DIRECTIONS`] in turn; the grasp holds if the displacement
/// stays below `cfg.success_threshold_m` in all six. Fails on an invalid config, zero gravity,
/// or a non-finite pose.
pub fn simulate_strict_with(
    object: &SimObject,
    hand: &SimHand,
    world_from_object: &Isometry3<f64>,
    cfg: &SimConfig,
) -> Result<StrictResult, CoreError> {
    cfg.validate()?;
    let g = cfg.gravity_m_s2.iter().map(|c| c * c).sum::<f64>().sqrt();
    if g <= 0.0 {
        return Err(sim_err("config", "the strict protocol needs gravity of non-zero magnitude (gravity_m_s2 is [0, 0, 0])"));
    }
    let scale = g / 9.81;
    let mut displacements_m = [0.0; 6];
    let mut hulls = 0;
    for (d, dir) in STRICT_GRAVITY_DIRECTIONS.iter().enumerate() {
        let run = SimConfig { gravity_m_s2: dir.map(|c| c * scale), ..cfg.clone() };
        let r = simulate_with(object, hand, world_from_object, &run)?;
        displacements_m[d] = r.displacement_m;
        hulls = r.hulls;
    }
    let failed_directions: Vec<usize> = (0..6).filter(|&d| displacements_m[d] >= cfg.success_threshold_m).collect();
    Ok(StrictResult {
        holds: failed_directions.is_empty(),
        displacements_m,
        max_displacement_m: displacements_m.iter().copied().fold(0.0, f64::max),
        failed_directions,
        steps: cfg.steps,
        hulls,
    })
}
