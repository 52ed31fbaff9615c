//! Simulation displacement: does the hand hold the object? (`../shared/DESIGN.md`, "Simulation
//! displacement".)
//!
//! The hand is fixed, the object is a dynamic rigid body under gravity; after a fixed number of
//! steps the displacement of the object's centre of mass is the metric, and the grasp succeeds
//! when it stays below a threshold. Public reference: the pybullet protocol of GraspTTA and its
//! successors (1/240 s, 35 steps, friction 3, object mass 1 kg, success below 3 cm); the
//! defaults of [`SimConfig`] are those.
//!
//! * Inputs: the posed hand mesh in world coordinates, the object mesh in its own frame and the
//!   object's pose (`world_from_object`), all in metres; a [`SimConfig`]. World z is up only
//!   through the default gravity `[0, 0, −9.81]` m/s².
//! * Output: [`SimResult`]: displacement (m), success, the object's final pose, and how many
//!   convex pieces its collider had.
//! * Engine: rapier3d (f32 build, on the workspace's parry3d; see the workspace manifest), its
//!   default solver (4 substeps a step). The object's collider is its convex hull when the object
//!   is convex (hull volume within 1 % of the mesh's), otherwise a convex decomposition (parry's
//!   V-HACD, at most [`SimConfig::max_convex_hulls`] pieces, see [`SimObject::new`]; the convex
//!   hull again if the decomposition yields nothing usable). Its mass properties (centre of mass,
//!   inertia) come from the closed mesh itself (exact for a watertight mesh, independent of the
//!   decomposition), scaled to [`SimConfig::object_mass_kg`]; an open mesh falls back to the
//!   pieces' volume.
//! * Hand ([`SimHand`]), fixed, two ways. [`SimHand::mesh`] (what [`simulate`] uses): the
//!   triangle mesh itself, one-sided with internal-edge correction; exact, but every triangle
//!   near the object is a contact test each step. [`SimHand::convex_pieces`] (what
//!   [`simulate_grasp`] uses): convex hulls of cell-sized patches of the mesh, split by bone
//!   ([`skinned_parts`]), far cheaper and with the same verdicts; pieces rather than a V-HACD of
//!   the posed hand, which would cost an object's decomposition for every pose. Timings and the
//!   comparison: `docs/benchmarks/ik-simulation.md`, `docs/decisions/0014-convex-piece-hand-collider.md`.
//! * Contact: friction [`SimConfig::friction`] on both colliders with the `Max` combine rule, so
//!   the contact coefficient is exactly the configured value (Bullet's default multiplies the
//!   two coefficients, so setting both there gives μ²; compare protocols with that in mind).
//!   No restitution. A grasp that squeezes (the hand slightly inside the object, as
//!   reconstructed grasps are) holds by friction: rapier's penetration recovery gives the normal
//!   force, as Bullet's does. Contact points are recomputed every step (no recycling).
//! * Units and scale: SI inside. rapier's tolerances are set for hand-sized scenes
//!   ([`LENGTH_UNIT_M`]). The scene is simulated in a frame centred on the object's start
//!   position (f32 keeps sub-micrometre precision there) and mapped back.
//! * Determinism: no randomness, single-threaded, inputs processed in index order; the same
//!   inputs give the same result on the same build.
//! * Cost: the decomposition is the expensive part; build a [`SimObject`] once per object and
//!   call [`simulate_with`] for each grasp ([`simulate`] does both).
//!
//! * Protocols: [`SimConfig::default`] is the GraspTTA protocol above (the row compared with
//!   published results: gravity −z only, friction 3, 35 steps). [`SimConfig::strict`] with
//!   [`simulate_grasp_strict`] / [`simulate_strict_with`] is the strict one (module `strict`):
//!   friction [`STRICT_FRICTION`], a 1 s hold, gravity along each of six directions
//!   ([`STRICT_GRAVITY_DIRECTIONS`]), held only if held in all; 41 times the steps, 8–10 times the time per grasp.
//! * Other engines: [`SimObject::piece_vertices`], [`SimObject::mass_properties`] and
//!   [`SimHand::piece_vertices`] give the collision pieces and mass properties exactly as
//!   simulated, for a cross-check with another engine (`docs/guide/simulation.md`).
//!
//! Known limit: where a decomposed object slides past a finger, the edge of one of its pieces
//! (a seam on its surface) meeting an edge of the hand can catch (rapier's speculative contacts
//! see the edges approach; Bullet has the same artefact with compound shapes). A frictionless
//! 4 cm cube forced into 9 pieces, between two 1 cm fingertips touching its sides, moved 8.2 cm
//! with the mesh hand and 1.9 cm with the convex-piece hand instead of falling 10.5 cm. It
//! makes a slipping grasp of a concave object look steadier, most with [`SimHand::convex_pieces`]
//! (whose pieces have many edges); prefer [`SimHand::mesh`] where that matters. Convex objects
//! have one piece and do not catch: a box falls past touching fingers of either kind as if free.
//!
//! What this does not do: move the hand (it does not close or follow), soft contact or hand
//! compliance, continuous collision detection (after 35 steps of 1/240 s a falling object moves
//! 6 mm a step, less than half a finger's thickness), restitution, or any statistics over
//! grasps.

use crate::CoreError;
use crate::mesh::TriMesh;
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use parry3d::transformation::try_convex_hull;
use parry3d::transformation::vhacd::{VHACD, VHACDParameters};
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, MassProperties, PhysicsWorld, Pose, RigidBodyBuilder, Rotation, SharedShape, TriMeshFlags,
    Vector,
};

/// Typical object size (m) that rapier's length-scaled tolerances are set for: slop 0.5 mm
/// (`0.005 ×` this), contact prediction distance 2 mm, largest push-out speed 0.3 m/s.
/// rapier's default (1 m, for human-sized bodies) would predict contacts 2 cm away, a finger's
/// width, and push penetrations out at 3 m/s.
pub const LENGTH_UNIT_M: f64 = 0.1;

/// Cell size (m) for [`SimHand::convex_pieces`] on a human hand: pieces a finger's width
/// across, each filling at most a fraction of a millimetre of concavity; about 330 pieces for the
/// open default hand, built in about 20 ms.
pub const HAND_CELL_M: f64 = 0.015;

/// Parameters of the simulation (SI units).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Time step (s). Default 1/240 (pybullet's).
    pub timestep_s: f64,
    /// Number of steps. Default 35.
    pub steps: usize,
    /// Coulomb friction coefficient of hand and object (both colliders). Default 3.
    pub friction: f64,
    /// Object mass (kg). Default 1.
    pub object_mass_kg: f64,
    /// Gravity (m/s², world frame). Default `[0, 0, −9.81]` (world z up).
    pub gravity_m_s2: [f64; 3],
    /// Success when the centre of mass moved less than this (m). Default 0.03 (GraspTTA accepts
    /// a displacement below 3 cm).
    pub success_threshold_m: f64,
    /// Largest number of convex pieces of the object's decomposition. Default 16.
    pub max_convex_hulls: usize,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            timestep_s: 1.0 / 240.0,
            steps: 35,
            friction: 3.0,
            object_mass_kg: 1.0,
            gravity_m_s2: [0.0, 0.0, -9.81],
            success_threshold_m: 0.03,
            max_convex_hulls: 16,
        }
    }
}

impl SimConfig {
    /// Check every field (finite, in range).
    pub fn validate(&self) -> Result<(), CoreError> {
        let bad = |what: &'static str, reason: String| Err(CoreError::Sim { what, reason });
        if !(self.timestep_s.is_finite() && self.timestep_s > 0.0) {
            return bad("config", format!("timestep_s must be finite and > 0, got {}", self.timestep_s));
        }
        if self.steps == 0 {
            return bad("config", "steps must be ≥ 1".into());
        }
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return bad("config", format!("friction must be finite and ≥ 0, got {}", self.friction));
        }
        if !(self.object_mass_kg.is_finite() && self.object_mass_kg > 0.0) {
            return bad("config", format!("object_mass_kg must be finite and > 0, got {}", self.object_mass_kg));
        }
        if self.gravity_m_s2.iter().any(|g| !g.is_finite()) {
            return bad("config", format!("gravity_m_s2 must be finite, got {:?}", self.gravity_m_s2));
        }
        if !(self.success_threshold_m.is_finite() && self.success_threshold_m >= 0.0) {
            return bad("config", format!("success_threshold_m must be finite and ≥ 0, got {}", self.success_threshold_m));
        }
        if self.max_convex_hulls == 0 {
            return bad("config", "max_convex_hulls must be ≥ 1".into());
        }
        Ok(())
    }
}

/// Outcome of one simulated grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct SimResult {
    /// Distance (m) between the object's centre of mass (world) at the start and after
    /// [`SimResult::steps`] steps.
    pub displacement_m: f64,
    /// `displacement_m < success_threshold_m`.
    pub success: bool,
    /// Steps simulated.
    pub steps: usize,
    /// Convex pieces of the object's collider.
    pub hulls: usize,
    /// The object's pose after the last step.
    pub final_world_from_object: Isometry3<f64>,
}

/// An object prepared for simulation: its convex decomposition and mass properties, built once
/// and reused for every grasp of the object.
#[derive(Clone)]
pub struct SimObject {
    shape: SharedShape,
    /// Mass properties for 1 kg, object frame.
    unit_mass: MassProperties,
    hulls: usize,
    decomposed: bool,
    local_com: Vector3<f64>,
}

impl std::fmt::Debug for SimObject {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimObject")
            .field("hulls", &self.hulls)
            .field("decomposed", &self.decomposed)
            .field("local_com", &self.local_com)
            .finish()
    }
}

fn sim_err(what: &'static str, reason: impl Into<String>) -> CoreError {
    CoreError::Sim { what, reason: reason.into() }
}

fn check_mesh(mesh: &TriMesh, what: &'static str) -> Result<(), CoreError> {
    if mesh.vertices.is_empty() || mesh.triangles.is_empty() {
        return Err(sim_err(what, format!("empty mesh ({} vertices, {} triangles)", mesh.vertices.len(), mesh.triangles.len())));
    }
    mesh.validate("simulation").map_err(|e| sim_err(what, e.to_string()))
}

/// A mesh whose convex hull exceeds its volume by at most this share is treated as convex.
const CONVEX_VOLUME_TOLERANCE: f32 = 0.01;

/// V-HACD pieces of a closed mesh, each the convex hull of
/// * the part's share of the surface (the mesh's triangles clipped to the part's voxels), and
/// * the part's interior voxels as full cubes (they lie inside the mesh). Taking the cubes, not
///   their centres, makes neighbouring pieces meet flush at the cutting planes (with centres,
///   each seam is a V-shaped notch half a voxel deep). The cubes' hull is the hull of the
///   centres grown by one cube, so only the corners of the centres' hull vertices are needed.
///
/// A part whose points are all on one plane also gets its surface voxels' centres (at most half
/// a voxel outside the surface); a part with no hull at all is dropped.
fn decompose(points: &[Vector], indices: &[[u32; 3]], max_convex_hulls: usize) -> Vec<(Pose, SharedShape)> {
    let params = VHACDParameters { max_convex_hulls: max_convex_hulls.min(u32::MAX as usize) as u32, ..Default::default() };
    let decomposition = VHACD::decompose(&params, points, indices, true);
    let mut parts = Vec::new();
    for part in decomposition.voxel_parts() {
        let mut pts = part.compute_primitive_intersections(points, indices);
        let centres: Vec<Vector> = part.voxels().iter().filter(|v| !v.is_on_surface).map(|v| part.get_voxel_point(v)).collect();
        let half = 0.5 * part.scale;
        let corners = |c: Vector| {
            (0..8).map(move |k| {
                c + Vector::new(
                    if k & 1 == 0 { -half } else { half },
                    if k & 2 == 0 { -half } else { half },
                    if k & 4 == 0 { -half } else { half },
                )
            })
        };
        match try_convex_hull(&centres) {
            Ok((vertices, _)) => pts.extend(vertices.into_iter().flat_map(corners)),
            Err(_) => pts.extend(centres.into_iter().flat_map(corners)),
        }
        let mut hull = checked_hull(&pts);
        if hull.is_none() {
            pts.extend(part.voxels().iter().map(|v| part.get_voxel_point(v)));
            hull = checked_hull(&pts);
        }
        if let Some(h) = hull {
            parts.push((Pose::IDENTITY, h));
        }
    }
    parts
}

fn vec32(v: [f64; 3]) -> Vector {
    Vector::new(v[0] as f32, v[1] as f32, v[2] as f32)
}

/// The convex hull of `points`, checked: parry's quickhull (f32) can return a malformed hull
/// when many points are nearly coplanar or nearly coincident (as clipped triangles and voxel
/// corners are), with faces that fold over each other: a piece of a 2 × 2 × 3.9 cm block came
/// out with 29 % more volume than its bounding box. So the points are first merged on a grid (1 µm, then
/// 10 µm and 100 µm if the hull is still malformed) and the hull is accepted only when every
/// point lies behind every face plane. `None` for fewer than four points, flat sets, or a hull
/// that stays malformed.
fn checked_hull(points: &[Vector]) -> Option<SharedShape> {
    for grid in [1e-6f32, 1e-5, 1e-4] {
        let mut seen = std::collections::HashSet::new();
        let pts: Vec<Vector> =
            points.iter().filter(|p| p.is_finite() && seen.insert([p.x, p.y, p.z].map(|c| (c / grid).round() as i64))).copied().collect();
        let Ok((v, faces)) = try_convex_hull(&pts) else {
            return None;
        };
        let scale = v.iter().fold(0.0f32, |m, p| m.max(p.abs().max_element())).max(grid);
        let eps = 1e-5 * scale;
        let convex = faces.len() >= 4
            && faces.iter().all(|f| {
                let [a, b, c] = f.map(|i| v[i as usize]);
                let n = (b - a).cross(c - a);
                let len = n.length();
                // A sliver face has no reliable plane; its neighbours carry the check.
                len <= 1e-12 || v.iter().all(|p| n.dot(*p - a) / len <= eps)
            });
        if convex {
            return SharedShape::convex_mesh(v, &faces);
        }
    }
    None
}

impl SimObject {
    /// Prepare `object` (its own frame, metres): a convex object (hull volume within 1 % of the
    /// mesh's) is its own convex hull; otherwise it is decomposed into at most
    /// `max_convex_hulls` convex pieces (V-HACD at its default resolution, 64 voxels along the
    /// longest side, concavity 0.01), falling back to the convex hull when no piece is usable
    /// (`max_convex_hulls == 1` asks for the hull). Mass properties come from the mesh when it
    /// is closed (watertight as given or after merging coincident vertices, or enclosing a volume
    /// within 10 % of the collider's), otherwise from the collider's pieces. Fails on an empty mesh, a bad index, a non-finite vertex, or a mesh with no volume.
    pub fn new(object: &TriMesh, max_convex_hulls: usize) -> Result<Self, CoreError> {
        check_mesh(object, "object mesh")?;
        if max_convex_hulls == 0 {
            return Err(sim_err("config", "max_convex_hulls must be ≥ 1"));
        }
        let points: Vec<Vector> = object.vertices.iter().map(|v| vec32(*v)).collect();
        let indices = &object.triangles;
        let hull = checked_hull(&points);
        let hull_volume = hull.as_ref().map_or(0.0, |h| h.mass_properties(1.0).mass());
        // The mesh's own mass properties (signed-volume integration, orientation-independent),
        // meaningful when it is closed.
        let mesh_mass = MassProperties::from_trimesh(1.0, &points, indices);
        let volume = mesh_mass.mass();
        let near = |a: f32, b: f32, tol: f32| a.is_finite() && b > 0.0 && (a - b).abs() <= tol * b;
        // A convex object (its hull within 1 % of its volume) is its own hull: no decomposition.
        let convex = hull.is_some() && near(volume, hull_volume, CONVEX_VOLUME_TOLERANCE);
        let mut parts = if convex || max_convex_hulls == 1 { Vec::new() } else { decompose(&points, indices, max_convex_hulls) };
        let decomposed = !parts.is_empty();
        let (shape, hulls) = match parts.len() {
            0 => (hull.ok_or_else(|| sim_err("object mesh", "no convex hull (flat or degenerate mesh)"))?, 1),
            1 => (parts.remove(0).1, 1),
            n => (SharedShape::compound(parts), n),
        };
        // Closed: watertight (as given, or once coincident vertices are merged), or (a mesh with a
        // few stray edges) a volume within 10 % of the collider's. Otherwise the collider gives
        // the mass.
        let collider_mass = shape.mass_properties(1.0);
        let watertight = object.is_watertight() || object.merged(1e-9).is_watertight();
        let closed = volume > 0.0 && (watertight || near(volume, collider_mass.mass(), 0.1));
        let mut unit_mass = if closed { mesh_mass } else { collider_mass };
        if !(unit_mass.mass().is_finite() && unit_mass.mass() > 0.0) {
            return Err(sim_err("object mesh", "zero volume"));
        }
        unit_mass.set_mass(1.0, true);
        let c = unit_mass.local_com;
        Ok(SimObject { shape, unit_mass, hulls, decomposed, local_com: Vector3::new(c.x as f64, c.y as f64, c.z as f64) })
    }

    /// Convex pieces of the collider.
    pub fn hulls(&self) -> usize {
        self.hulls
    }

    /// `false` when the collider is the object's convex hull (a convex object, a budget of one
    /// piece, or a decomposition that gave nothing).
    pub fn decomposed(&self) -> bool {
        self.decomposed
    }

    /// Centre of mass (m, object frame).
    pub fn local_center_of_mass(&self) -> Vector3<f64> {
        self.local_com
    }
}

/// The fixed hand, prepared for simulation.
///
/// * [`SimHand::mesh`]: the hand's triangle mesh itself (exact surface; cost grows with the
///   triangles near the object; see `docs/benchmarks/ik-simulation.md`).
/// * [`SimHand::convex_pieces`]: convex pieces of cell-sized patches of the mesh (split by bone
///   when labels are given: [`skinned_parts`]); some 20 times cheaper, at the price of filling
///   each patch's own concavity (a fraction of a millimetre).
///
/// The two agreed on the benchmark's grasps (the hand at most 1.5 mm inside the object).
/// Deeper, they can part: with a thumb left 14 mm inside a can (an earlier version of that
/// grasp), the pieces held the can and the mesh let it fall, its one-sided triangles, seen from
/// inside the object, giving little push. Check penetration ([`crate::metrics`]) before
/// trusting either.
#[derive(Clone)]
pub struct SimHand {
    shape: SharedShape,
    /// Where the shape's frame sits in the world (its vertices' centre), so that f32 coordinates
    /// stay small.
    origin: Vector3<f64>,
    pieces: usize,
}

impl std::fmt::Debug for SimHand {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimHand").field("pieces", &self.pieces).field("origin", &self.origin).finish()
    }
}

impl SimHand {
    /// The posed hand mesh (world coordinates, metres) as one fixed triangle-mesh collider:
    /// one-sided (outward triangles; a closed mesh with negative signed volume is flipped) with
    /// internal-edge correction. Without that correction an object sliding past the edge of a
    /// finger's triangle got bogus edge contacts (a box falling past two fingertips 1 mm away,
    /// frictionless, was spun at 15 rad/s); one-sided, a finger that starts slightly inside the
    /// object pushes it outward, never deeper.
    pub fn mesh(hand: &TriMesh) -> Result<Self, CoreError> {
        check_mesh(hand, "hand mesh")?;
        let origin = centre(hand);
        let points: Vec<Vector> = hand.vertices.iter().map(|v| vec32(sub(*v, &origin))).collect();
        let triangles =
            if hand.signed_volume() < 0.0 { hand.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect() } else { hand.triangles.clone() };
        let shape = SharedShape::trimesh_with_flags(points, triangles, TriMeshFlags::FIX_INTERNAL_EDGES)
            .map_err(|e| sim_err("hand mesh", format!("{e:?}")))?;
        Ok(SimHand { shape, origin, pieces: 1 })
    }

    /// The posed hand mesh (world coordinates) as convex pieces: its triangles grouped by the
    /// cell of a grid of pitch `cell_m` (metres) their centroid falls in, and by part label
    /// when `labels` is given (`labels[v]` for vertex `v`, e.g. [`skinned_parts`], so that a
    /// piece never spans two bones or two fingers); each piece is the convex hull of its
    /// triangles' vertices. Neighbouring pieces share the vertices of the triangles between
    /// them, so there are no cracks; a piece fills the concavity of its own patch only (the
    /// sagitta of a cell-sized patch: a fraction of a millimetre for a palm at 1.5 cm). A flat
    /// patch is given 1 mm of thickness behind its surface (against its outward normal).
    /// Fails on a bad mesh, labels that do not match the vertices, or a non-positive pitch.
    pub fn convex_pieces(hand: &TriMesh, labels: Option<&[u32]>, cell_m: f64) -> Result<Self, CoreError> {
        check_mesh(hand, "hand mesh")?;
        if let Some(l) = labels
            && l.len() != hand.vertices.len()
        {
            return Err(sim_err("hand parts", format!("{} labels for {} vertices", l.len(), hand.vertices.len())));
        }
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return Err(sim_err("hand parts", format!("cell size must be finite and > 0, got {cell_m}")));
        }
        let origin = centre(hand);
        let points: Vec<Vector> = hand.vertices.iter().map(|v| vec32(sub(*v, &origin))).collect();
        let flip = hand.signed_volume() < 0.0;
        // Group triangles; BTreeMap so that pieces come in a fixed order.
        let mut groups: std::collections::BTreeMap<(u32, [i64; 3]), Vec<usize>> = std::collections::BTreeMap::new();
        for (k, t) in hand.triangles.iter().enumerate() {
            let c = t.iter().fold(Vector3::zeros(), |acc, &i| acc + Vector3::from(sub(hand.vertices[i as usize], &origin))) / 3.0;
            let cell = [0, 1, 2].map(|a| (c[a] / cell_m).floor() as i64);
            let label = labels.map_or(0, |l| l[t[0] as usize]);
            groups.entry((label, cell)).or_default().push(k);
        }
        let mut parts: Vec<(Pose, SharedShape)> = Vec::with_capacity(groups.len());
        let mut seen = vec![usize::MAX; points.len()];
        for (g, tris) in groups.values().enumerate() {
            let mut pts = Vec::new();
            let mut normal = Vector::ZERO;
            for &k in tris {
                let t = hand.triangles[k];
                let [a, b, c] = t.map(|i| points[i as usize]);
                normal += (b - a).cross(c - a);
                for i in t {
                    if seen[i as usize] != g {
                        seen[i as usize] = g;
                        pts.push(points[i as usize]);
                    }
                }
            }
            let hull = checked_hull(&pts).or_else(|| {
                // Flat patch: thicken it inward.
                let n = if flip { -normal } else { normal };
                let inward = -n.normalize_or_zero() * 0.001;
                let mut thick = pts.clone();
                thick.extend(pts.iter().map(|p| *p + inward));
                checked_hull(&thick)
            });
            if let Some(h) = hull {
                parts.push((Pose::IDENTITY, h));
            }
        }
        let pieces = parts.len();
        let shape = match pieces {
            0 => return Err(sim_err("hand parts", "no piece has a convex hull (degenerate mesh)")),
            1 => parts.remove(0).1,
            _ => SharedShape::compound(parts),
        };
        Ok(SimHand { shape, origin, pieces })
    }

    /// Collider pieces: 1 for [`SimHand::mesh`], the convex pieces for [`SimHand::convex_pieces`].
    pub fn pieces(&self) -> usize {
        self.pieces
    }
}

/// Part labels for [`SimHand::convex_pieces`] from a skinned hand: each vertex's joint of largest
/// skinning weight (ties: the lower joint), so each part is one bone's stretch of skin.
pub fn skinned_parts(hand: &crate::hand::SkinnedHand) -> Vec<u32> {
    hand.vertex_weights
        .iter()
        .map(|w| {
            w.iter()
                .fold((0usize, f64::NEG_INFINITY), |best, &(j, x)| if x > best.1 || (x == best.1 && j < best.0) { (j, x) } else { best })
                .0 as u32
        })
        .collect()
}

fn centre(mesh: &TriMesh) -> Vector3<f64> {
    mesh.bbox().map_or(Vector3::zeros(), |(lo, hi)| (Vector3::from(lo) + Vector3::from(hi)) / 2.0)
}

fn sub(v: [f64; 3], o: &Vector3<f64>) -> [f64; 3] {
    [v[0] - o.x, v[1] - o.y, v[2] - o.z]
}

/// Prepare both sides and simulate one grasp: [`SimObject::new`], [`SimHand::mesh`], then
/// [`simulate_with`].
///
/// `hand`: the posed hand mesh in world coordinates (fixed); `object`: its mesh in the object
/// frame; `world_from_object`: the object's pose. Metres throughout.
pub fn simulate(hand: &TriMesh, object: &TriMesh, world_from_object: &Isometry3<f64>, cfg: &SimConfig) -> Result<SimResult, CoreError> {
    cfg.validate()?;
    let obj = SimObject::new(object, cfg.max_convex_hulls)?;
    simulate_with(&obj, &SimHand::mesh(hand)?, world_from_object, cfg)
}

/// Simulate one grasp of a prepared object and hand: the hand fixed, the object at
/// `world_from_object`, dynamic, for `cfg.steps` steps. `cfg.max_convex_hulls` is not used
/// here (the object was decomposed when `object` was built).
pub fn simulate_with(
    object: &SimObject,
    hand: &SimHand,
    world_from_object: &Isometry3<f64>,
    cfg: &SimConfig,
) -> Result<SimResult, CoreError> {
    cfg.validate()?;
    let t0 = world_from_object.translation.vector;
    let q0 = world_from_object.rotation.quaternion().coords;
    if t0.iter().chain(q0.iter()).any(|c| !c.is_finite()) {
        return Err(sim_err("object pose", format!("non-finite world_from_object {world_from_object:?}")));
    }
    let friction = cfg.friction as f32;
    let mut world = PhysicsWorld::new();
    world.gravity = vec32(cfg.gravity_m_s2);
    let ip = &mut world.integration_parameters;
    ip.dt = cfg.timestep_s as f32;
    ip.length_unit = LENGTH_UNIT_M as f32;
    // Contact recycling keeps a pair's contact points until the bodies moved 5 % of the length
    // unit (5 mm here): too coarse for fingers; recompute them every step.
    ip.contact_recycling = false;

    // Simulation frame: the world translated so the object starts at the origin.
    let hand_at = vec32(sub(hand.origin.into(), &t0));
    let hand_collider =
        ColliderBuilder::new(hand.shape.clone()).friction(friction).friction_combine_rule(CoefficientCombineRule::Max).restitution(0.0);
    world.insert(RigidBodyBuilder::fixed().pose(Pose::from_translation(hand_at)), hand_collider);

    let r = world_from_object.rotation;
    let start = Pose::from_parts(Vector::ZERO, Rotation::from_xyzw(r.i as f32, r.j as f32, r.k as f32, r.w as f32).normalize());
    let mut mass = object.unit_mass;
    mass.set_mass(cfg.object_mass_kg as f32, true);
    let object_collider = ColliderBuilder::new(object.shape.clone())
        .friction(friction)
        .friction_combine_rule(CoefficientCombineRule::Max)
        .restitution(0.0)
        .mass_properties(mass);
    let body = RigidBodyBuilder::dynamic().pose(start).can_sleep(false);
    let (handle, _) = world.insert(body, object_collider);

    for _ in 0..cfg.steps {
        world.step();
    }
    let end = *world.bodies.get(handle).ok_or_else(|| sim_err("simulation", "object body vanished"))?.position();
    let q = end.rotation;
    let rot = UnitQuaternion::from_quaternion(Quaternion::new(q.w as f64, q.x as f64, q.y as f64, q.z as f64));
    let tr = Vector3::new(end.translation.x as f64, end.translation.y as f64, end.translation.z as f64);
    if !(tr.iter().all(|c| c.is_finite()) && rot.coords.iter().all(|c| c.is_finite())) {
        return Err(sim_err("simulation", "the object's pose became non-finite"));
    }
    let final_world_from_object = Isometry3::from_parts(Translation3::from(t0 + tr), rot);
    let com = Point3::from(object.local_com);
    let displacement_m = ((final_world_from_object * com) - (world_from_object * com)).norm();
    Ok(SimResult {
        displacement_m,
        success: displacement_m < cfg.success_threshold_m,
        steps: cfg.steps,
        hulls: object.hulls,
        final_world_from_object,
    })
}

/// The benchmark's realistic grasp, shared with the tests.
#[cfg(test)]
#[path = "../../benches/sim/grasp.rs"]
mod grasp_fixture;

#[cfg(test)]
use crate::hand::{HandModel, HandPose, SkinnedHand};

#[cfg(test)]
mod tests;

#[cfg(test)]
mod realistic;

mod pieces;
mod strict;
pub use pieces::ObjectMass;
pub use strict::{STRICT_FRICTION, STRICT_GRAVITY_DIRECTIONS, StrictResult, simulate_grasp_strict, simulate_strict_with};

#[cfg(test)]
mod strict_tests;

/// The simulation of one grasp as the QA report and the generators' validation run it: the
/// object convex-decomposed, the hand as convex pieces split by bone (`parts`: the bone of each
/// vertex, [`HAND_CELL_M`] cells), the hand fixed.
pub fn simulate_grasp(
    hand: &crate::mesh::TriMesh,
    parts: &[u32],
    object: &crate::mesh::TriMesh,
    world_from_object: &nalgebra::Isometry3<f64>,
    cfg: &SimConfig,
) -> Result<SimResult, crate::CoreError> {
    let obj = SimObject::new(object, cfg.max_convex_hulls)?;
    let hand = SimHand::convex_pieces(hand, Some(parts), HAND_CELL_M)?;
    simulate_with(&obj, &hand, world_from_object, cfg)
}
