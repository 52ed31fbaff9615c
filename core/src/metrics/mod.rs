//! Hand–object metrics: the one implementation `align`, `qa` and the generators share.
//!
//! * [`Solid`]: a closed triangle mesh placed in the world, answering signed distance (negative
//!   inside, metres), the closest surface point and the distance gradient. Point queries are
//!   parry's BVH projection onto the mesh; inside/outside comes from its angle-weighted
//!   pseudo-normals (built with `TriMeshFlags::ORIENTED`, duplicates merged), which is exact for
//!   watertight, outward-oriented meshes. [`Solid::watertight`] says whether that holds; on an
//!   open mesh the sign near a hole may be wrong, and callers report it.
//! * [`hand_object`]: the per-frame metrics of `../shared/DESIGN.md` §7 for one hand and one
//!   object: penetration depth (deepest hand vertex inside the object), interpenetration volume
//!   (voxel centres inside both solids × pitch³, at a stated pitch, 5 mm by default, counted in
//!   the region around the hand vertices inside the object, see [`hand_object`]), contact
//!   ratio (share of the hand's **vertices** within the contact threshold of the surface,
//!   inside included, 5 mm by default; computed for every frame, penetrating or not) and
//!   per-fingerpad contact (signed distance of the fingerpad's closest vertex).
//!
//! Everything is in SI units (m, m³); reports convert to the cm / cm³ of DESIGN.md §7 and
//! name the unit in the field. What this does not do: simulation displacement (physics), and
//! any aggregation over frames or datasets (the QA report does that).

use crate::CoreError;
use crate::mesh::TriMesh;
use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::math::Vector as PVec;
use parry3d::query::PointQuery;
use parry3d::shape::{TriMesh as PMesh, TriMeshFlags};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// One signed-distance query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SdfHit {
    /// Signed distance (m): negative inside.
    pub distance: f64,
    /// Closest surface point (world).
    pub closest: Vector3<f64>,
    /// Gradient of the signed distance at the query point (unit; points out of the solid).
    pub gradient: Vector3<f64>,
}

/// A closed mesh placed in the world for distance and containment queries.
pub struct Solid {
    /// The query structure in the mesh frame, shared by the solids of one mesh (see [`BUILT`]).
    mesh: Arc<PMesh>,
    world_from_mesh: Isometry3<f64>,
    watertight: bool,
    /// World bounding box of the vertices.
    lo: Vector3<f64>,
    hi: Vector3<f64>,
}

/// The object meshes most recently made into solids, newest first: the mesh, its query
/// structure (mesh frame) and whether it is closed. The stages of one episode place the same
/// object mesh again and again, and building parry's structure (duplicate merging,
/// pseudo-normals, the BVH, the watertightness check) costs far more than placing a built one at
/// another pose. A hit is an equal mesh, compared in full (no hash is trusted), so the solid is
/// the one a fresh build gives.
static BUILT: std::sync::Mutex<Vec<(TriMesh, Arc<PMesh>, bool)>> = std::sync::Mutex::new(Vec::new());

/// Meshes [`BUILT`] keeps.
const BUILT_KEPT: usize = 4;

fn built_lookup(mesh: &TriMesh) -> Option<(Arc<PMesh>, bool)> {
    let mut built = BUILT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let i = built.iter().position(|(m, _, _)| m == mesh)?;
    let entry = built.remove(i);
    let found = (Arc::clone(&entry.1), entry.2);
    built.insert(0, entry);
    Some(found)
}

fn built_insert(mesh: &TriMesh, pm: &Arc<PMesh>, watertight: bool) {
    let mut built = BUILT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if built.iter().any(|(m, _, _)| m == mesh) {
        return;
    }
    built.insert(0, (mesh.clone(), Arc::clone(pm), watertight));
    built.truncate(BUILT_KEPT);
}

impl std::fmt::Debug for Solid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Solid").field("triangles", &self.mesh.indices().len()).field("watertight", &self.watertight).finish()
    }
}

impl Solid {
    /// `mesh` (mesh frame) placed at `world_from_mesh`. Fails on an empty or degenerate mesh.
    pub fn new(mesh: &TriMesh, world_from_mesh: Isometry3<f64>) -> Result<Self, CoreError> {
        Solid::build(mesh, world_from_mesh, true)
    }

    fn build(mesh: &TriMesh, world_from_mesh: Isometry3<f64>, check: bool) -> Result<Self, CoreError> {
        let bad = |reason: String| CoreError::Mesh { format: "solid", reason };
        if mesh.triangles.is_empty() {
            return Err(bad("the mesh has no triangles".into()));
        }
        let built = if check { built_lookup(mesh) } else { None };
        let (pm, watertight) = match built {
            Some(b) => b,
            None => {
                let verts: Vec<PVec> = mesh.vertices.iter().map(|v| PVec::new(v[0] as f32, v[1] as f32, v[2] as f32)).collect();
                // Meshes from files may repeat vertices per face (merge them, or pseudo-normals
                // are wrong); a posed model mesh is indexed already.
                let flags = if check { TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES } else { TriMeshFlags::ORIENTED };
                let pm = Arc::new(PMesh::with_flags(verts, mesh.triangles.clone(), flags).map_err(|e| bad(format!("{e:?}")))?);
                let watertight = !check || mesh.is_watertight();
                if check {
                    built_insert(mesh, &pm, watertight);
                }
                (pm, watertight)
            }
        };
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for v in &mesh.vertices {
            let p = (world_from_mesh * Point3::new(v[0], v[1], v[2])).coords;
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        Ok(Solid { mesh: pm, world_from_mesh, watertight, lo, hi })
    }

    /// A solid from the world-frame vertices and triangles of a posed hand model (indexed,
    /// closed by construction: no duplicate merging and no watertightness check, which is what
    /// makes this cheap enough to do per frame).
    pub fn from_world(vertices: &[Vector3<f64>], triangles: &[[u32; 3]]) -> Result<Self, CoreError> {
        let mesh = TriMesh { vertices: vertices.iter().map(|v| [v.x, v.y, v.z]).collect(), triangles: triangles.to_vec() };
        Solid::build(&mesh, Isometry3::identity(), false)
    }

    /// Moves the vertices of a solid made by [`Solid::from_world`] to `vertices` (same count,
    /// same triangles): parry refits its BVH in place and recomputes the pseudo-normals,
    /// instead of building the topology and the tree again. The answers are those of a fresh
    /// [`Solid::from_world`] on the same vertices (the tree's shape only changes the search
    /// order; tested).
    pub fn set_world_vertices(&mut self, vertices: &[Vector3<f64>]) -> Result<(), CoreError> {
        if vertices.len() != self.mesh.vertices().len() || self.world_from_mesh != Isometry3::identity() {
            return Err(CoreError::Mesh {
                format: "solid",
                reason: format!("cannot move {} vertices of a {}-vertex world solid", vertices.len(), self.mesh.vertices().len()),
            });
        }
        let verts: Vec<PVec> = vertices.iter().map(|v| PVec::new(v.x as f32, v.y as f32, v.z as f32)).collect();
        // A world solid is never shared ([`BUILT`] holds object meshes only): no copy here.
        Arc::make_mut(&mut self.mesh).set_vertices(&verts);
        let (mut lo, mut hi) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
        for v in vertices {
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        (self.lo, self.hi) = (lo, hi);
        Ok(())
    }

    /// Whether the mesh is closed (every edge shared by exactly two triangles): the sign of
    /// the distance is exact then.
    pub fn watertight(&self) -> bool {
        self.watertight
    }

    /// World bounding box.
    pub fn bbox(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.lo, self.hi)
    }

    /// Distance from `p` to the world bounding box (0 inside it): a lower bound on the signed
    /// distance of a point outside the box.
    pub fn box_distance(&self, p: &Vector3<f64>) -> f64 {
        (self.lo - p).sup(&(p - self.hi)).map(|v| v.max(0.0)).norm()
    }

    pub fn world_from_mesh(&self) -> &Isometry3<f64> {
        &self.world_from_mesh
    }

    fn local(&self, p: &Vector3<f64>) -> PVec {
        let q = self.world_from_mesh.inverse_transform_point(&Point3::from(*p));
        PVec::new(q.x as f32, q.y as f32, q.z as f32)
    }

    fn hit(&self, p: &Vector3<f64>, closest: PVec, inside: bool) -> SdfHit {
        let c = (self.world_from_mesh * Point3::new(closest.x as f64, closest.y as f64, closest.z as f64)).coords;
        let d = (p - c).norm();
        let sign = if inside { -1.0 } else { 1.0 };
        let gradient = match ((p - c) * sign).try_normalize(1e-9) {
            Some(g) => g,
            // Exactly on the surface: parry does not expose the pseudo-normal here; the
            // direction from the bounding-box centre is a stand-in (rare, zero distances).
            None => (p - (self.lo + self.hi) * 0.5).try_normalize(1e-9).unwrap_or_else(Vector3::z),
        };
        SdfHit { distance: sign * d, closest: c, gradient }
    }

    /// Signed distance, closest point and gradient at world point `p`.
    pub fn query(&self, p: &Vector3<f64>) -> SdfHit {
        let q = self.local(p);
        let proj = self.mesh.project_local_point(q, false);
        self.hit(p, proj.point, proj.is_inside)
    }

    /// [`Solid::query`] only when the surface is within `max_dist` of `p` (a BVH traversal
    /// that prunes early: far points are cheap).
    pub fn query_within(&self, p: &Vector3<f64>, max_dist: f64) -> Option<SdfHit> {
        let q = self.local(p);
        let proj = self.mesh.project_local_point_with_max_dist(q, false, max_dist as f32)?;
        Some(self.hit(p, proj.point, proj.is_inside))
    }

    /// Signed distance at `p` (m, negative inside).
    pub fn signed_distance(&self, p: &Vector3<f64>) -> f64 {
        self.query(p).distance
    }

    /// Whether `p` is inside.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        if (0..3).any(|i| p[i] < self.lo[i] || p[i] > self.hi[i]) {
            return false;
        }
        self.mesh.project_local_point(self.local(p), false).is_inside
    }
}

/// Metric parameters (stated in every report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct MetricsConfig {
    /// A vertex within this distance of the surface (or inside) is in contact (m).
    pub contact_threshold_m: f64,
    /// Voxel pitch of the interpenetration volume (m).
    pub voxel_pitch_m: f64,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        MetricsConfig { contact_threshold_m: 0.005, voxel_pitch_m: 0.005 }
    }
}

/// Per-frame metrics of one hand against one object (SI units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandObjectMetrics {
    /// Deepest hand vertex inside the object (m; 0 without penetration).
    pub penetration_depth_m: f64,
    /// Voxel centres inside both the hand and the object × pitch³ (m³).
    pub intersection_volume_m3: f64,
    /// Share of hand vertices within the contact threshold of the object (inside included).
    pub contact_ratio: f64,
    /// Whether any hand vertex is in contact.
    pub in_contact: bool,
    /// Per fingerpad: signed distance of its closest vertex to the object (m).
    pub fingerpad_distance_m: BTreeMap<String, f64>,
    /// Fingerpads within the contact threshold.
    pub fingerpads_in_contact: Vec<String>,
    /// Whether the object mesh is closed (the signs are exact).
    pub object_watertight: bool,
}

/// The query at `p` when it matters for contact and penetration: `None` when `p` is outside
/// and farther than `band` from the surface; otherwise the exact hit (inside points at any
/// depth). Cheap for far points (bounding box, then a BVH traversal that prunes at `band`).
pub fn query_band(object: &Solid, p: &Vector3<f64>, band: f64) -> Option<SdfHit> {
    query_band_bound(object, p, band).ok()
}

/// [`query_band`], saying when there is no hit what the query learnt: a lower bound on the
/// (positive) signed distance at `p` — the distance to the bounding box, or the exact distance
/// of the full projection made to rule out the inside. Searches that move the points a known
/// length use it to skip queries whose answer is already decided (the signed distance is
/// 1-Lipschitz).
pub fn query_band_bound(object: &Solid, p: &Vector3<f64>, band: f64) -> Result<SdfHit, f64> {
    let outside = object.box_distance(p);
    if outside > band {
        return Err(outside);
    }
    if let Some(h) = object.query_within(p, band) {
        return Ok(h);
    }
    // Not within the band: only a point inside matters, and one full projection gives both
    // the side and the depth.
    let h = object.query(p);
    if h.distance < 0.0 { Ok(h) } else { Err(h.distance.max(outside)) }
}

/// Lipschitz bounds on the signed distance of f32 meshes are trusted with this margin (m).
pub const BOUND_MARGIN_M: f64 = 1e-6;

/// The point of `points` with the smallest signed distance to `object` (the first of equals),
/// with its exact hit; `None` for no points. One full projection for the first point `p₀`;
/// every other point `p` can only be nearer than the best so far `d` or inside deeper than
/// `−(d₀ − |p − p₀|)` (the signed distance is 1-Lipschitz; a point outside the bounding box
/// cannot be inside at all), so its query is bounded by that radius (cheap where no surface is
/// that close) or skipped when the bound already loses.
/// How a fingerpad's distance is found (metrics, the solver's contact term).
pub fn nearest(object: &Solid, points: &[Vector3<f64>]) -> Option<(usize, SdfHit)> {
    let first = points.first()?;
    let h0 = object.query(first);
    let d0 = h0.distance;
    let mut best = (0, h0);
    for (i, p) in points.iter().enumerate().skip(1) {
        let d = best.1.distance;
        // A point outside the bounding box is outside by at least its distance to the box.
        let outside = object.box_distance(p);
        let lipschitz = d0 - (p - first).norm();
        let lb = if outside > 0.0 { lipschitz.max(outside) } else { lipschitz };
        if lb - BOUND_MARGIN_M >= d {
            continue;
        }
        let depth = if outside > 0.0 { 0.0 } else { -lipschitz + BOUND_MARGIN_M };
        let radius = d.max(0.0).max(depth) + BOUND_MARGIN_M;
        if let Some(h) = object.query_within(p, radius)
            && h.distance < d
        {
            best = (i, h);
        }
    }
    Some(best)
}

/// Signed distances of `points` to `object` (m): exact within `band` of the surface and for
/// every point inside; points farther outside than `band` read `band` (a lower bound), which is
/// all contact and penetration need and is several times cheaper on a big mesh.
///
/// The same values as a [`query_band`] of every point, with fewer queries: the signed distance
/// is 1-Lipschitz, so a point whose [`RecentBounds`] prove it outside and beyond the band reads
/// `band` unqueried. Consecutive points of a hand mesh are mostly neighbours, so the full
/// projections that prove points in the object's bounding box outside are made once per
/// neighbourhood instead of once per vertex. Points outside the bounding box by more than
/// `band` are decided by the box alone, before the bounds are looked at.
pub fn signed_distances(object: &Solid, points: &[Vector3<f64>], band: f64) -> Vec<f64> {
    let mut recent = RecentBounds::default();
    points
        .iter()
        .map(|p| {
            // The bounding box first: it decides most of a hand away from the object for less
            // than the recent bounds cost.
            if object.box_distance(p) > band || recent.proves_above(p, band + BOUND_MARGIN_M) {
                return band;
            }
            match query_band_bound(object, p, band) {
                Ok(h) => {
                    recent.record(*p, h.distance, h.distance);
                    h.distance
                }
                Err(lo) => {
                    recent.record(*p, lo, f64::INFINITY);
                    band
                }
            }
        })
        .collect()
}

/// Bounds on the signed distance at a point from the last few points queried near it: a
/// point `r` from one whose signed distance lies in `[lo, hi]` has its own in
/// `[lo − r, hi + r]` (the signed distance is 1-Lipschitz). Sweeps over the vertices of a mesh
/// use it to skip the queries those bounds already decide ([`signed_distances`], the align
/// solver's candidate vertices).
#[derive(Debug, Clone, Default)]
pub struct RecentBounds {
    /// (point, lower bound, upper bound), at most [`RecentBounds::KEPT`], oldest replaced first.
    kept: Vec<(Vector3<f64>, f64, f64)>,
    recorded: usize,
}

impl RecentBounds {
    /// Points kept.
    pub const KEPT: usize = 16;

    /// `(lower, upper)` bounds at `p` (infinite when nothing bounds it).
    pub fn bounds(&self, p: &Vector3<f64>) -> (f64, f64) {
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for (q, l, h) in &self.kept {
            let r = (p - q).norm();
            lo = lo.max(l - r);
            hi = hi.min(h + r);
        }
        (lo, hi)
    }

    /// Whether the bounds prove the signed distance at `p` above `x`: the same answer as
    /// `bounds(p).0 > x`, cheaper (no square root; the newest points first, stopping at the
    /// first that proves it).
    pub fn proves_above(&self, p: &Vector3<f64>, x: f64) -> bool {
        let n = self.kept.len();
        (0..n).map(|k| &self.kept[(self.recorded + n - 1 - k) % n]).any(|(q, l, _)| {
            let room = l - x;
            room > 0.0 && (p - q).norm_squared() < room * room
        })
    }

    /// What a query at `p` learnt: its signed distance lies in `[lo, hi]`.
    pub fn record(&mut self, p: Vector3<f64>, lo: f64, hi: f64) {
        if self.kept.len() < Self::KEPT {
            self.kept.push((p, lo, hi));
        } else {
            self.kept[self.recorded % Self::KEPT] = (p, lo, hi);
        }
        self.recorded += 1;
    }
}

/// Interpenetration volume of two solids: voxel centres (a grid aligned to the world origin at
/// `pitch`) inside both, × pitch³ (m³). Exact for that count: blocks of voxels are accepted or
/// rejected whole when the signed distance at their centre exceeds their half-diagonal, and
/// split otherwise (an octree over the overlap of the bounding boxes), instead of testing
/// every voxel.
pub fn intersection_volume(a: &Solid, b: &Solid, pitch: f64) -> f64 {
    let (alo, ahi) = a.bbox();
    let (blo, bhi) = b.bbox();
    intersection_volume_in(a, b, pitch, alo.sup(&blo), ahi.inf(&bhi))
}

/// [`intersection_volume`] over the voxels whose centres lie in the box `[lo, hi]` (callers
/// that know where the overlap can be).
pub fn intersection_volume_in(a: &Solid, b: &Solid, pitch: f64, lo: Vector3<f64>, hi: Vector3<f64>) -> f64 {
    intersection_volume_blocks(a, b, pitch, lo, hi, DIRECT_BLOCK)
}

/// [`intersection_volume_in`] with blocks of at most `direct_block` voxels counted voxel by
/// voxel (1: the octree down to single voxels). On proper solids the count is the same for
/// every value (the benchmark compares the times); on a self-intersecting one (a flexed hand
/// model) the block tests undercount and larger values stay nearer the voxel-by-voxel count.
pub fn intersection_volume_blocks(a: &Solid, b: &Solid, pitch: f64, lo: Vector3<f64>, hi: Vector3<f64>, direct_block: u64) -> f64 {
    let (alo, ahi) = a.bbox();
    let (blo, bhi) = b.bbox();
    let lo = lo.sup(&alo).sup(&blo);
    let hi = hi.inf(&ahi).inf(&bhi);
    if (0..3).any(|i| lo[i] >= hi[i]) || pitch <= 0.0 {
        return 0.0;
    }
    // Voxel index range whose centres lie in the overlap.
    let i0 = lo.map(|v| (v / pitch - 0.5).ceil() as i64);
    let i1 = hi.map(|v| (v / pitch - 0.5).floor() as i64 + 1);
    if (0..3).any(|i| i1[i] <= i0[i]) {
        return 0.0;
    }
    let count = count_inside(a, b, pitch, [i0.x, i0.y, i0.z], [i1.x, i1.y, i1.z], direct_block.max(1));
    count as f64 * pitch.powi(3)
}

/// Blocks of at most this many voxels (4 × 4 × 4) that the block test cannot decide are counted
/// voxel by voxel instead of split further: splitting a small block costs up to two queries per
/// node of its split tree, testing its centres at most two per voxel (the hand only where the
/// object holds the centre); big fully inside blocks still count whole. Why 64:
/// `docs/decisions/0019-volume-octree-blocks-of-64.md`.
const DIRECT_BLOCK: u64 = 64;

fn count_inside(a: &Solid, b: &Solid, pitch: f64, lo: [i64; 3], hi: [i64; 3], direct: u64) -> u64 {
    let n = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let total = (n[0] * n[1] * n[2]) as u64;
    if total == 0 {
        return 0;
    }
    // Centre of the block's voxel centres and the radius that covers them.
    let c = Vector3::new((lo[0] + hi[0]) as f64 * 0.5 * pitch, (lo[1] + hi[1]) as f64 * 0.5 * pitch, (lo[2] + hi[2]) as f64 * 0.5 * pitch);
    let r = 0.5 * pitch * (((n[0] - 1).pow(2) + (n[1] - 1).pow(2) + (n[2] - 1).pow(2)) as f64).sqrt();
    let da = a.signed_distance(&c);
    if da > r {
        return 0;
    }
    let db = b.signed_distance(&c);
    if db > r {
        return 0;
    }
    if total == 1 {
        return u64::from(da < 0.0 && db < 0.0);
    }
    if da < -r && db < -r {
        return total;
    }
    if total <= direct {
        // Voxel by voxel; `a` only where `b` holds the centre.
        let mut inside = 0;
        for i in lo[0]..hi[0] {
            for j in lo[1]..hi[1] {
                for k in lo[2]..hi[2] {
                    let p = Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * pitch;
                    if b.signed_distance(&p) < 0.0 && a.signed_distance(&p) < 0.0 {
                        inside += 1;
                    }
                }
            }
        }
        return inside;
    }
    let axis = (0..3).max_by_key(|&i| n[i]).unwrap_or(0);
    let mid = lo[axis] + n[axis] / 2;
    let (mut hi1, mut lo2) = (hi, lo);
    hi1[axis] = mid;
    lo2[axis] = mid;
    count_inside(a, b, pitch, lo, hi1, direct) + count_inside(a, b, pitch, lo2, hi, direct)
}

/// Where a hand's overlap with an object can be, from the hand's `vertices` and their signed
/// distances `sd` to the object: the bounding box of the vertices inside, grown by the
/// penetration depth and one `pitch` (the object's surface inside the hand bulges at most about
/// that far beyond them). Empty (inverted) when no vertex is inside.
pub fn overlap_box(vertices: &[Vector3<f64>], sd: &[f64], pitch: f64) -> (Vector3<f64>, Vector3<f64>) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    let mut penetration = 0.0f64;
    for (v, d) in vertices.iter().zip(sd) {
        if *d < 0.0 {
            lo = lo.inf(v);
            hi = hi.sup(v);
            penetration = penetration.max(-d);
        }
    }
    let grow = Vector3::repeat(penetration + pitch);
    (lo - grow, hi + grow)
}

// The last posed hand solid of this thread, with its triangles: the next frame of the same
// hand model only moves its vertices ([`Solid::set_world_vertices`]).
thread_local! {
    static HAND_SOLID: std::cell::RefCell<Option<(Vec<[u32; 3]>, Solid)>> = const { std::cell::RefCell::new(None) };
}

/// `f` on the solid of the posed hand (`vertices`, `triangles`, world frame). Frames of one hand
/// model (the same triangles as the call before on this thread) refit the solid built for the
/// first one; a BVH refit and the pseudo-normals cost a fraction of building the mesh topology
/// and the tree (the align bench times both in one run). Another model builds a new one.
pub fn with_hand_solid<R>(vertices: &[Vector3<f64>], triangles: &[[u32; 3]], f: impl FnOnce(&Solid) -> R) -> Result<R, CoreError> {
    HAND_SOLID.with(|cell| {
        let mut cached = cell.borrow_mut();
        let reuse = matches!(&*cached, Some((t, s)) if t.as_slice() == triangles && s.mesh.vertices().len() == vertices.len());
        if reuse {
            let (_, solid) = cached.as_mut().expect("checked");
            solid.set_world_vertices(vertices)?;
        } else {
            *cached = Some((triangles.to_vec(), Solid::from_world(vertices, triangles)?));
        }
        Ok(f(&cached.as_ref().expect("set").1))
    })
}

/// The metrics of one frame: hand `vertices` (world) with its `triangles` and named
/// `fingerpads` (vertex ids) against `object`.
pub fn hand_object(
    vertices: &[Vector3<f64>],
    triangles: &[[u32; 3]],
    fingerpads: &BTreeMap<String, Vec<u32>>,
    object: &Solid,
    cfg: &MetricsConfig,
) -> Result<HandObjectMetrics, CoreError> {
    let band = cfg.contact_threshold_m.max(0.001) * 2.0;
    let sd = signed_distances(object, vertices, band);
    let penetration = sd.iter().copied().fold(0.0f64, |m, d| m.max(-d));
    let touching = sd.iter().filter(|d| **d <= cfg.contact_threshold_m).count();
    // The overlap lies around the hand vertices inside the object ([`overlap_box`]).
    let volume = if penetration > 0.0 {
        let (lo, hi) = overlap_box(vertices, &sd, cfg.voxel_pitch_m);
        with_hand_solid(vertices, triangles, |hand| intersection_volume_in(hand, object, cfg.voxel_pitch_m, lo, hi))?
    } else {
        0.0
    };
    let mut fingerpad_distance_m = BTreeMap::new();
    let mut fingerpads_in_contact = Vec::new();
    for (name, ids) in fingerpads {
        let mut d = ids.iter().filter_map(|&i| sd.get(i as usize)).copied().fold(f64::INFINITY, f64::min);
        if d >= band {
            // Beyond the band the distances are lower bounds: the exact minimum for the report.
            let pts: Vec<Vector3<f64>> = ids.iter().filter_map(|&i| vertices.get(i as usize).copied()).collect();
            d = nearest(object, &pts).map_or(f64::INFINITY, |(_, h)| h.distance);
        }
        if d.is_finite() {
            if d <= cfg.contact_threshold_m {
                fingerpads_in_contact.push(name.clone());
            }
            fingerpad_distance_m.insert(name.clone(), d);
        }
    }
    Ok(HandObjectMetrics {
        penetration_depth_m: penetration,
        intersection_volume_m3: volume,
        contact_ratio: touching as f64 / vertices.len().max(1) as f64,
        in_contact: touching > 0,
        fingerpad_distance_m,
        fingerpads_in_contact,
        object_watertight: object.watertight(),
    })
}

#[cfg(test)]
mod tests;
