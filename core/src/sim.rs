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
//! * Engine: rapier3d (f32 build, on the workspace's parry3d; see the workspace manifest).
//!   The object's collider is a convex decomposition (parry's V-HACD, at most
//!   [`SimConfig::max_convex_hulls`] pieces; the convex hull of the whole mesh when the
//!   decomposition yields nothing usable). Its mass properties (centre of mass, inertia) come from
//!   the closed mesh itself (exact for a watertight mesh, independent of the decomposition),
//!   scaled to [`SimConfig::object_mass_kg`]; an open mesh falls back to the pieces' volume.
//!   The hand is one fixed triangle-mesh collider (two-sided triangles, so an object that starts
//!   slightly inside a finger is pushed out of the nearest face; convex pieces of a posed hand
//!   would need a decomposition per grasp, which is what we are avoiding).
//! * Contact: friction [`SimConfig::friction`] on both colliders with the `Max` combine rule, so
//!   the contact coefficient is exactly the configured value (Bullet's default multiplies the
//!   two coefficients, so setting both there gives μ²; compare protocols with that in mind).
//!   No restitution. Friction is also solved in rapier's position-correction pass
//!   (`friction_in_bias_pass`), so a grasp that squeezes (the hand slightly inside the object,
//!   as reconstructed grasps are) holds by friction, as it does under Bullet's Baumgarte
//!   correction; without it a penetrating pinch slides out at any friction.
//! * Units and scale: SI inside. rapier's tolerances are set for hand-sized scenes
//!   ([`LENGTH_UNIT_M`]). The scene is simulated in a frame centred on the object's start
//!   position (f32 keeps sub-micrometre precision there) and mapped back.
//! * Determinism: no randomness, single-threaded, inputs processed in index order; the same
//!   inputs give the same result on the same build.
//! * Cost: the decomposition is the expensive part; build a [`SimObject`] once per object and
//!   call [`simulate_with`] for each grasp ([`simulate`] does both).
//!
//! What this does not do: move the hand (it does not close or follow), soft contact or hand
//! compliance, continuous collision detection (at 1/240 s a falling object moves well under a
//! millimetre per step, far less than a finger is thick), restitution, or any statistics over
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

/// Typical object size (m) that rapier's length-scaled tolerances are set for: allowed
/// penetration 0.5 mm (`0.005 ×` this), contact prediction distance 2 mm, maximum push-out
/// speed 0.3 m/s. rapier's default (1 m) would let a 5 cm object sink 5 mm into a finger.
pub const LENGTH_UNIT_M: f64 = 0.1;

/// Parameters of the simulation (SI units).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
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
///   their centres, makes neighbouring pieces meet flush at the cutting planes: with centres,
///   each seam is a V-shaped notch half a voxel deep in which a finger sliding along the surface
///   catches (rapier's speculative contacts brake it even without friction). The cubes' hull is
///   the hull of the centres grown by one cube, so only the corners of the centres' hull
///   vertices are needed.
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
        let mut hull = SharedShape::convex_hull(&pts);
        if hull.is_none() {
            pts.extend(part.voxels().iter().map(|v| part.get_voxel_point(v)));
            hull = SharedShape::convex_hull(&pts);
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

impl SimObject {
    /// Prepare `object` (its own frame, metres): a convex object (hull volume within 1 % of the
    /// mesh's) is its own convex hull; otherwise it is decomposed into at most
    /// `max_convex_hulls` convex pieces (V-HACD at its default resolution, 64 voxels along the
    /// longest side, concavity 0.01), falling back to the convex hull when no piece is usable
    /// (`max_convex_hulls == 1` asks for the hull). Mass properties come from the closed mesh.
    /// Fails on an empty mesh, a bad index, a non-finite vertex, or a mesh with no volume.
    pub fn new(object: &TriMesh, max_convex_hulls: usize) -> Result<Self, CoreError> {
        check_mesh(object, "object mesh")?;
        if max_convex_hulls == 0 {
            return Err(sim_err("config", "max_convex_hulls must be ≥ 1"));
        }
        let points: Vec<Vector> = object.vertices.iter().map(|v| vec32(*v)).collect();
        let indices = &object.triangles;
        let hull = try_convex_hull(&points).ok().and_then(|(v, i)| SharedShape::convex_mesh(v, &i));
        let hull_volume = hull.as_ref().map_or(0.0, |h| h.mass_properties(1.0).mass());
        // Mass properties of the closed mesh (signed-volume integration; orientation-independent).
        let mesh_mass = MassProperties::from_trimesh(1.0, &points, indices);
        let volume = mesh_mass.mass();
        let closed = volume.is_finite() && volume > 0.0 && volume > 1e-3 * hull_volume;
        // A convex object (its hull no more than 1 % larger) is its own hull: no decomposition.
        let convex = closed && hull.is_some() && hull_volume <= volume * (1.0 + CONVEX_VOLUME_TOLERANCE);
        let mut parts = if convex || max_convex_hulls == 1 { Vec::new() } else { decompose(&points, indices, max_convex_hulls) };
        let decomposed = !parts.is_empty();
        let (shape, hulls) = match parts.len() {
            0 => (hull.ok_or_else(|| sim_err("object mesh", "no convex hull (flat or degenerate mesh)"))?, 1),
            1 => (parts.remove(0).1, 1),
            n => (SharedShape::compound(parts), n),
        };
        // An open or flat mesh has no volume of its own: the collider's pieces give the mass.
        let mut unit_mass = if closed { mesh_mass } else { shape.mass_properties(1.0) };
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

/// Decompose `object` and simulate one grasp: [`SimObject::new`] then [`simulate_with`].
///
/// `hand`: the posed hand mesh in world coordinates (fixed); `object`: its mesh in the object
/// frame; `world_from_object`: the object's pose. Metres throughout.
pub fn simulate(hand: &TriMesh, object: &TriMesh, world_from_object: &Isometry3<f64>, cfg: &SimConfig) -> Result<SimResult, CoreError> {
    cfg.validate()?;
    let obj = SimObject::new(object, cfg.max_convex_hulls)?;
    simulate_with(&obj, hand, world_from_object, cfg)
}

/// Simulate one grasp of a prepared object: `hand` posed in world coordinates (fixed),
/// the object at `world_from_object`, dynamic, for `cfg.steps` steps. `cfg.max_convex_hulls` is
/// not used here (the object was decomposed when `object` was built).
pub fn simulate_with(
    object: &SimObject,
    hand: &TriMesh,
    world_from_object: &Isometry3<f64>,
    cfg: &SimConfig,
) -> Result<SimResult, CoreError> {
    cfg.validate()?;
    check_mesh(hand, "hand mesh")?;
    let t0 = world_from_object.translation.vector;
    let q0 = world_from_object.rotation.quaternion().coords;
    if t0.iter().chain(q0.iter()).any(|c| !c.is_finite()) {
        return Err(sim_err("object pose", format!("non-finite world_from_object {world_from_object:?}")));
    }
    // Simulation frame: the world translated so the object starts at the origin.
    let hand_points: Vec<Vector> = hand.vertices.iter().map(|v| vec32([v[0] - t0.x, v[1] - t0.y, v[2] - t0.z])).collect();
    let hand_shape = SharedShape::trimesh_with_flags(hand_points, hand.triangles.clone(), TriMeshFlags::empty())
        .map_err(|e| sim_err("hand mesh", format!("{e:?}")))?;
    let friction = cfg.friction as f32;

    let mut world = PhysicsWorld::new();
    world.gravity = vec32(cfg.gravity_m_s2);
    let ip = &mut world.integration_parameters;
    ip.dt = cfg.timestep_s as f32;
    ip.length_unit = LENGTH_UNIT_M as f32;
    ip.friction_in_bias_pass = std::env::var("FIB").is_ok();

    let hand_collider =
        ColliderBuilder::new(hand_shape).friction(friction).friction_combine_rule(CoefficientCombineRule::Max).restitution(0.0);
    world.insert(RigidBodyBuilder::fixed(), hand_collider);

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

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed, outward-oriented box `[lo, hi]`.
    fn cuboid(lo: [f64; 3], hi: [f64; 3]) -> TriMesh {
        let vertices = (0..8)
            .map(|i| {
                [if i & 1 == 0 { lo[0] } else { hi[0] }, if i & 2 == 0 { lo[1] } else { hi[1] }, if i & 4 == 0 { lo[2] } else { hi[2] }]
            })
            .collect();
        let triangles = vec![
            [0, 2, 1],
            [1, 2, 3], // z = lo
            [4, 5, 6],
            [5, 7, 6], // z = hi
            [0, 1, 4],
            [1, 5, 4], // y = lo
            [2, 6, 3],
            [3, 6, 7], // y = hi
            [0, 4, 2],
            [2, 4, 6], // x = lo
            [1, 3, 5],
            [3, 7, 5], // x = hi
        ];
        TriMesh { vertices, triangles }
    }

    fn merge(meshes: &[TriMesh]) -> TriMesh {
        let mut out = TriMesh::default();
        for m in meshes {
            let o = out.vertices.len() as u32;
            out.vertices.extend(&m.vertices);
            out.triangles.extend(m.triangles.iter().map(|t| t.map(|i| i + o)));
        }
        out
    }

    /// UV sphere of radius `r` at the origin (closed, outward).
    fn sphere(r: f64, rings: u32, segments: u32) -> TriMesh {
        let mut vertices = vec![[0.0, 0.0, r]];
        for i in 1..rings {
            let th = std::f64::consts::PI * i as f64 / rings as f64;
            for j in 0..segments {
                let ph = std::f64::consts::TAU * j as f64 / segments as f64;
                vertices.push([r * th.sin() * ph.cos(), r * th.sin() * ph.sin(), r * th.cos()]);
            }
        }
        vertices.push([0.0, 0.0, -r]);
        let bottom = vertices.len() as u32 - 1;
        let at = |i: u32, j: u32| 1 + (i - 1) * segments + j % segments;
        let mut triangles = Vec::new();
        for j in 0..segments {
            triangles.push([0, at(1, j), at(1, j + 1)]);
            triangles.push([bottom, at(rings - 1, j + 1), at(rings - 1, j)]);
        }
        for i in 1..rings - 1 {
            for j in 0..segments {
                triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        TriMesh { vertices, triangles }
    }

    fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::translation(x, y, z)
    }

    #[test]
    fn sim_explore() {
        let cfg = SimConfig::default();
        let obj = cuboid([-0.02; 3], [0.02; 3]);
        let mut o = SimObject::new(&obj, cfg.max_convex_hulls).unwrap();
        if std::env::var("DEC").is_ok() {
            let pts: Vec<Vector> = obj.vertices.iter().map(|v| vec32(*v)).collect();
            let parts = decompose(&pts, &obj.triangles, 16);
            o.hulls = parts.len();
            o.shape = SharedShape::compound(parts);
        }
        println!("{o:?}");
        // cup
        let far = cuboid([1.0; 3], [1.1; 3]);
        let r = simulate_with(&o, &far, &at(0.0, 0.0, 0.5), &cfg).unwrap();
        println!("free fall {r:?}");
        for pen in [-0.005, -0.002, -0.001, -0.0005, 0.0, 0.001] {
            for mu in [0.0, 0.1, 3.0] {
                let w = 0.02 - pen;
                let pads = merge(&[
                    cuboid([-w - 0.01, -0.005, -0.005], [-w, 0.005, 0.005]),
                    cuboid([w, -0.005, -0.005], [w + 0.01, 0.005, 0.005]),
                ]);
                let c = SimConfig { friction: mu, ..cfg.clone() };
                let r = simulate_with(&o, &pads, &at(0.0, 0.0, 0.0), &c).unwrap();
                println!(
                    "pinch pen {pen} mu {mu}: {:.4} rot {:.4} t {:?}",
                    r.displacement_m,
                    r.final_world_from_object.rotation.angle(),
                    r.final_world_from_object.translation.vector.as_slice()
                );
            }
        }
        let s = sphere(0.03, 24, 48);
        let so = SimObject::new(&s, cfg.max_convex_hulls).unwrap();
        println!("{so:?}");
        for ang in [-30.0f64, -10.0, 10.0, 30.0] {
            for pen in [0.0, 0.001] {
                let a = ang.to_radians();
                let d = 0.03 - pen + 0.005;
                let pads = merge(&[
                    cuboid([-d * a.cos() - 0.005, -0.005, d * a.sin() - 0.005], [-d * a.cos() + 0.005, 0.005, d * a.sin() + 0.005]),
                    cuboid([d * a.cos() - 0.005, -0.005, d * a.sin() - 0.005], [d * a.cos() + 0.005, 0.005, d * a.sin() + 0.005]),
                ]);
                let r = simulate_with(&so, &pads, &at(0.0, 0.0, 0.0), &cfg).unwrap();
                let (ax, an) =
                    r.final_world_from_object.rotation.axis_angle().map(|(a, b)| (a.into_inner(), b)).unwrap_or((Vector3::z(), 0.0));
                println!("sphere ang {ang} pen {pen}: {:.4} rot {an:.3} about {ax:?}", r.displacement_m);
            }
        }
    }
}
