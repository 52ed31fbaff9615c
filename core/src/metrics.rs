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
/// object mesh again and again (align, propagate, export, QA, the generators' validation), and
/// building parry's structure (duplicate merging, pseudo-normals, the BVH, the watertightness
/// check) takes 20–200 ms for a synthetic object of 29k–222k triangles; placing a built one
/// at another pose costs one pass over its vertices. A hit is an equal mesh, compared in full
/// (no hash is trusted), so the solid is the one a fresh build gives.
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
/// object holds the centre). The align benchmark times 1, 8, 64 and 216 in one run: 64 and 216
/// were fastest, 3.4× faster than the octree down to single voxels; big fully inside blocks
/// still count whole.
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
mod tests {
    use super::*;
    use crate::mesh::marching_tetrahedra;
    use crate::sdf;

    fn solid_of(f: impl Fn(&Vector3<f64>) -> f64, lo: [f64; 3], hi: [f64; 3], pitch: f64, at: Vector3<f64>) -> Solid {
        let (v, t) = marching_tetrahedra(f, Vector3::from(lo), Vector3::from(hi), pitch);
        let mesh = TriMesh { vertices: v.iter().map(|p| [p.x, p.y, p.z]).collect(), triangles: t };
        Solid::new(&mesh, Isometry3::translation(at.x, at.y, at.z)).unwrap()
    }

    fn ball(r: f64, at: Vector3<f64>) -> Solid {
        solid_of(|p| sdf::sphere(p, &Vector3::zeros(), r), [-r - 0.01; 3], [r + 0.01; 3], 0.002, at)
    }

    fn cube(half: f64, at: Vector3<f64>) -> Solid {
        solid_of(|p| sdf::rounded_box(p, &Vector3::zeros(), &Vector3::repeat(half), 1e-4), [-half - 0.01; 3], [half + 0.01; 3], 0.002, at)
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        /// `nearest` finds the point a full projection of every point finds, inside or out,
        /// and `query_band_bound`'s lower bound holds.
        #[test]
        fn nearest_matches_every_point_projected(
            centre in proptest::array::uniform3(-0.03f64..0.03),
            spread in 0.001f64..0.04,
            offsets in proptest::collection::vec(proptest::array::uniform3(-1.0f64..1.0), 1..24),
        ) {
            let object = cube(0.02, Vector3::zeros());
            let points: Vec<Vector3<f64>> = offsets.iter().map(|o| Vector3::from(centre) + Vector3::from(*o) * spread).collect();
            let (i, h) = nearest(&object, &points).unwrap();
            let brute = points.iter().map(|p| object.query(p).distance).fold(f64::INFINITY, f64::min);
            proptest::prop_assert!((h.distance - brute).abs() < 1e-6, "nearest {} (point {i}) against {brute}", h.distance);
            for p in &points {
                let exact = object.query(p).distance;
                match query_band_bound(&object, p, 0.005) {
                    Ok(h) => proptest::prop_assert!((h.distance - exact).abs() < 1e-6),
                    Err(lb) => proptest::prop_assert!(exact > 0.005 - 1e-6 && lb <= exact + 1e-6, "bound {lb} over {exact}"),
                }
            }
        }

        /// `signed_distances`, which skips the queries its recent bounds decide, gives exactly
        /// the value of a `query_band` of every point, on a walk of neighbouring points (as a
        /// mesh's consecutive vertices are) in and around a cube and far from it.
        #[test]
        fn signed_distances_match_a_query_of_every_point(
            start in proptest::array::uniform3(-0.06f64..0.06),
            step in 0.0005f64..0.01,
            moves in proptest::collection::vec(proptest::array::uniform3(-1.0f64..1.0), 1..200),
            band in 0.002f64..0.02,
        ) {
            let object = cube(0.02, Vector3::zeros());
            let mut p = Vector3::from(start);
            let points: Vec<Vector3<f64>> = moves.iter().map(|m| { p += Vector3::from(*m) * step; p }).collect();
            let fast = signed_distances(&object, &points, band);
            for (q, f) in points.iter().zip(&fast) {
                let each = query_band(&object, q, band).map_or(band, |h| h.distance);
                proptest::prop_assert_eq!(*f, each, "at {:?}", q);
            }
        }

        /// `RecentBounds::proves_above` answers as the bounds do, with more points recorded
        /// than are kept (the oldest replaced).
        #[test]
        fn recent_bounds_prove_what_their_bounds_give(
            records in proptest::collection::vec((proptest::array::uniform3(-0.05f64..0.05), -0.02f64..0.05), 1..40),
            probes in proptest::collection::vec(proptest::array::uniform3(-0.05f64..0.05), 1..20),
            x in -0.01f64..0.03,
        ) {
            let mut recent = RecentBounds::default();
            for (p, lo) in &records {
                recent.record(Vector3::from(*p), *lo, f64::INFINITY);
            }
            for p in &probes {
                let p = Vector3::from(*p);
                let lo = recent.bounds(&p).0;
                if (lo - x).abs() > 1e-12 {
                    proptest::prop_assert_eq!(recent.proves_above(&p, x), lo > x);
                }
            }
        }
    }

    /// Solids of an equal mesh share one query structure and answer at their own poses; a mesh
    /// that differs in one vertex, or an open one, gets its own (with its own watertightness).
    #[test]
    fn solids_of_one_mesh_share_their_structure_and_keep_their_poses() {
        let (v, t) = marching_tetrahedra(|p| sdf::sphere(p, &Vector3::zeros(), 0.03), Vector3::repeat(-0.04), Vector3::repeat(0.04), 0.004);
        let mesh = TriMesh { vertices: v.iter().map(|p| [p.x, p.y, p.z]).collect(), triangles: t };
        let here = Solid::new(&mesh, Isometry3::identity()).unwrap();
        let pose = Isometry3::new(Vector3::new(0.1, -0.2, 0.05), Vector3::new(0.3, -0.1, 0.7));
        let there = Solid::new(&mesh, pose).unwrap();
        assert!(Arc::ptr_eq(&here.mesh, &there.mesh));
        assert!(here.watertight() && there.watertight());
        for k in 0..30 {
            let p = Vector3::new(0.004 * k as f64 - 0.06, 0.01, -0.005);
            let (a, b) = (here.query(&p), there.query(&(pose * Point3::from(p)).coords));
            assert!((a.distance - b.distance).abs() < 1e-9, "{k}: {} vs {}", a.distance, b.distance);
        }
        let (lo, hi) = there.bbox();
        let moved: Vec<Vector3<f64>> = mesh.vertices.iter().map(|v| (pose * Point3::from(Vector3::from(*v))).coords).collect();
        assert!(moved.iter().all(|v| (0..3).all(|i| v[i] >= lo[i] - 1e-12 && v[i] <= hi[i] + 1e-12)));
        // One vertex moved outwards: another structure, another answer near it.
        let mut other = mesh.clone();
        let far = other.vertices.iter().enumerate().max_by(|a, b| a.1[0].total_cmp(&b.1[0])).map(|(i, _)| i).unwrap();
        other.vertices[far][0] += 0.01;
        let bumped = Solid::new(&other, Isometry3::identity()).unwrap();
        assert!(!Arc::ptr_eq(&here.mesh, &bumped.mesh));
        let probe = Vector3::new(other.vertices[far][0] - 0.002, other.vertices[far][1], other.vertices[far][2]);
        assert!(bumped.query(&probe).distance < 0.0 && here.query(&probe).distance > 0.0);
        // An open mesh (one triangle gone) is not closed, cached or not.
        let mut open = mesh.clone();
        open.triangles.pop();
        for _ in 0..2 {
            assert!(!Solid::new(&open, Isometry3::identity()).unwrap().watertight());
        }
        assert!(Solid::new(&mesh, Isometry3::identity()).unwrap().watertight());
    }

    #[test]
    fn the_default_octree_counts_like_brute_force_on_a_self_intersecting_hand() {
        // The flexed open hand intersects itself at its bent joints: its pseudo-normal sign is
        // then not that of one solid away from the surface, and block tests that trust the
        // centre's distance for a whole block undercount. The octree down to single voxels
        // does (measured: 13.6 against 15.75 cm³ at flex 0.9); the default, which counts
        // blocks of up to 64 voxels voxel by voxel, matches the voxel-by-voxel count.
        let h = crate::hand::open::open_hand_cached(hoiprior_schemas::Side::Right);
        use crate::hand::HandModel;
        let mut undercounted = 0;
        for flex in [0.6, 0.9] {
            let pose = crate::hand::HandPose {
                global: Vector3::zeros(),
                translation: Vector3::zeros(),
                articulation: vec![flex; h.num_articulation()],
            };
            let v = h.vertices(&pose);
            let c = v.iter().sum::<Vector3<f64>>() / v.len() as f64;
            let hand = Solid::from_world(&v, h.faces()).unwrap();
            for dz in [0.0, 0.02] {
                let object = ball(0.03, c + Vector3::new(0.0, 0.0, dz));
                let sd = signed_distances(&object, &v, 0.01);
                let (lo, hi) = overlap_box(&v, &sd, 0.005);
                let brute = intersection_volume_blocks(&hand, &object, 0.005, lo, hi, u64::MAX);
                assert_eq!(intersection_volume_in(&hand, &object, 0.005, lo, hi), brute, "flex {flex}, dz {dz}");
                undercounted += usize::from(intersection_volume_blocks(&hand, &object, 0.005, lo, hi, 1) < brute);
            }
        }
        assert!(undercounted > 0, "the single-voxel octree should show the self-intersection");
    }

    #[test]
    fn a_refitted_solid_answers_like_a_fresh_one() {
        // A ball meshed once, then deformed (stretched, bent, moved) as a posed hand would be:
        // the refitted solid and one built from scratch on the same vertices give the same
        // signed distances and containment everywhere.
        let (v, t) = marching_tetrahedra(|p| p.norm() - 0.03, Vector3::repeat(-0.035), Vector3::repeat(0.035), 0.004);
        let bend = |p: &Vector3<f64>, k: f64| Vector3::new(1.3 * p.x + 0.1, p.y + k * p.x * p.x, p.z - 0.02);
        let mut refit = Solid::from_world(&v, &t).unwrap();
        for k in [2.0, 8.0] {
            let moved: Vec<Vector3<f64>> = v.iter().map(|p| bend(p, k)).collect();
            refit.set_world_vertices(&moved).unwrap();
            let fresh = Solid::from_world(&moved, &t).unwrap();
            assert_eq!(refit.bbox(), fresh.bbox());
            let mut inside = 0;
            for i in 0..12 {
                for j in 0..12 {
                    for l in 0..12 {
                        let p = Vector3::new(0.05, 0.0, -0.02) + Vector3::new(i as f64 - 5.5, j as f64 - 5.5, l as f64 - 5.5) * 0.0075;
                        let (a, b) = (refit.query(&p), fresh.query(&p));
                        assert!((a.distance - b.distance).abs() < 1e-6, "{p:?}: {} vs {}", a.distance, b.distance);
                        assert_eq!(refit.contains(&p), fresh.contains(&p), "{p:?}");
                        inside += usize::from(fresh.contains(&p));
                    }
                }
            }
            assert!(inside > 100, "the grid crosses the solid ({inside} inside)");
        }
        // Another vertex count is refused.
        assert!(refit.set_world_vertices(&v[..10]).is_err());
        // Through the cache: the metrics of two poses equal those of fresh solids.
        let object = ball(0.02, Vector3::new(0.1, 0.0, -0.02));
        for k in [2.0, 8.0, 2.0] {
            let moved: Vec<Vector3<f64>> = v.iter().map(|p| bend(p, k)).collect();
            let cached = with_hand_solid(&moved, &t, |h| intersection_volume(h, &object, 0.003)).unwrap();
            let fresh = intersection_volume(&Solid::from_world(&moved, &t).unwrap(), &object, 0.003);
            assert_eq!(cached, fresh);
            assert!(fresh > 0.0);
        }
    }

    #[test]
    fn signed_distance_matches_the_sphere_analytically() {
        let s = ball(0.05, Vector3::new(0.1, 0.2, 0.3));
        assert!(s.watertight());
        for p in [Vector3::new(0.1, 0.2, 0.3), Vector3::new(0.17, 0.2, 0.3), Vector3::new(0.1, 0.24, 0.31), Vector3::new(0.0, 0.0, 0.0)] {
            let want = (p - Vector3::new(0.1, 0.2, 0.3)).norm() - 0.05;
            let h = s.query(&p);
            assert!((h.distance - want).abs() < 0.0015, "{p:?}: {} vs {want}", h.distance);
            assert_eq!(s.contains(&p), want < 0.0);
            if want.abs() > 0.005 && want > -0.04 {
                let radial = (p - Vector3::new(0.1, 0.2, 0.3)).normalize();
                assert!(h.gradient.dot(&radial) > 0.95, "gradient {:?}", h.gradient);
            }
        }
        // The band shortcut agrees with the full query inside and near, bounds it far away.
        let pts: Vec<Vector3<f64>> = (0..50).map(|i| Vector3::new(0.1 + 0.003 * i as f64, 0.2, 0.3)).collect();
        let fast = signed_distances(&s, &pts, 0.01);
        for (p, f) in pts.iter().zip(&fast) {
            let full = s.signed_distance(p);
            if full < 0.01 {
                assert!((full - f).abs() < 1e-9, "{p:?}");
            } else {
                assert!((*f - 0.01).abs() < 1e-9 && full >= 0.01 - 1e-6, "{p:?}: {f} vs {full}");
            }
        }
    }

    /// A sphere of radius 3 cm centred on a face of a 4 cm cube overlaps it in a half ball:
    /// the octree count equals brute force over every voxel, and both approach the analytic
    /// volume (2/3 π r³).
    #[test]
    fn sphere_in_box_volume_matches_brute_force_and_analytic() {
        let b = cube(0.02, Vector3::zeros());
        let s = ball(0.03, Vector3::new(0.02, 0.0, 0.0));
        for pitch in [0.005, 0.002] {
            let v = intersection_volume(&s, &b, pitch);
            let mut brute = 0u64;
            let n = (0.06 / pitch).ceil() as i64;
            for i in -n..n {
                for j in -n..n {
                    for k in -n..n {
                        let p = Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * pitch;
                        if s.contains(&p) && b.contains(&p) {
                            brute += 1;
                        }
                    }
                }
            }
            assert!((v - brute as f64 * pitch.powi(3)).abs() < 1e-12, "pitch {pitch}: {v} vs brute {brute}");
            let (lo, hi) = (Vector3::repeat(-0.1), Vector3::repeat(0.1));
            for direct in [1, 2, 27, 1000, u64::MAX] {
                assert_eq!(intersection_volume_blocks(&s, &b, pitch, lo, hi, direct), v, "pitch {pitch}, blocks of {direct}");
            }
            // Analytic: the half ball clipped by the cube's other faces (|y|, |z| ≤ 2 cm).
            let analytic = {
                let mut c = 0u64;
                let m = 200;
                let h = 0.06 / m as f64;
                for i in 0..m {
                    for j in 0..m {
                        for k in 0..m {
                            let p = Vector3::new(-0.01 + (i as f64 + 0.5) * h, -0.03 + (j as f64 + 0.5) * h, -0.03 + (k as f64 + 0.5) * h);
                            if (p - Vector3::new(0.02, 0.0, 0.0)).norm() < 0.03 && p.x.abs() < 0.02 && p.y.abs() < 0.02 && p.z.abs() < 0.02
                            {
                                c += 1;
                            }
                        }
                    }
                }
                c as f64 * h.powi(3)
            };
            let tol = if pitch > 0.004 { 0.15 } else { 0.05 };
            assert!((v - analytic).abs() < tol * analytic, "pitch {pitch}: {v} vs analytic {analytic}");
        }
        // Disjoint solids: nothing.
        assert_eq!(intersection_volume(&ball(0.01, Vector3::new(0.2, 0.0, 0.0)), &b, 0.005), 0.0);
    }

    /// A "hand" made of a small cube pressed 4 mm into a big cube: penetration, contact ratio
    /// and fingerpad contact against hand-computed answers.
    #[test]
    fn frame_metrics_on_a_cube_pressed_into_a_cube() {
        let object = cube(0.05, Vector3::zeros());
        let (v, t) = marching_tetrahedra(
            |p| sdf::rounded_box(p, &Vector3::zeros(), &Vector3::repeat(0.01), 1e-4),
            Vector3::repeat(-0.02),
            Vector3::repeat(0.02),
            0.002,
        );
        // Top of the object at z = 0.05; the hand cube spans z ∈ [0.046, 0.066].
        let verts: Vec<Vector3<f64>> = v.iter().map(|p| p + Vector3::new(0.0, 0.0, 0.056)).collect();
        let bottom: Vec<u32> = (0..verts.len() as u32).filter(|&i| verts[i as usize].z < 0.047).collect();
        let top: Vec<u32> = (0..verts.len() as u32).filter(|&i| verts[i as usize].z > 0.065).collect();
        let pads = BTreeMap::from([("bottom".to_string(), bottom), ("top".to_string(), top)]);
        let m = hand_object(&verts, &t, &pads, &object, &MetricsConfig::default()).unwrap();
        assert!((m.penetration_depth_m - 0.004).abs() < 0.0008, "penetration {}", m.penetration_depth_m);
        assert_eq!(m.fingerpads_in_contact, vec!["bottom".to_string()]);
        assert!((m.fingerpad_distance_m["top"] - 0.016).abs() < 0.001);
        // Beyond the contact band the pad distance is still the exact minimum over its vertices.
        let exact = pads["top"].iter().map(|&i| object.signed_distance(&verts[i as usize])).fold(f64::INFINITY, f64::min);
        assert!((m.fingerpad_distance_m["top"] - exact).abs() < 1e-9, "{} vs {exact}", m.fingerpad_distance_m["top"]);
        // Brute force contact ratio.
        let brute = verts.iter().filter(|p| object.signed_distance(p) <= 0.005).count() as f64 / verts.len() as f64;
        assert!((m.contact_ratio - brute).abs() < 1e-12);
        // Overlap slab 2 cm × 2 cm × 4 mm = 1.6 cm³; at a 2 mm pitch, 10 × 10 × 2 centres.
        let fine = hand_object(&verts, &t, &pads, &object, &MetricsConfig { voxel_pitch_m: 0.002, ..Default::default() }).unwrap();
        assert!((fine.intersection_volume_m3 - 1.6e-6).abs() < 0.5e-6, "volume {}", fine.intersection_volume_m3);
        // Lifted clear: contact at 3 mm, nothing inside.
        let lifted: Vec<Vector3<f64>> = verts.iter().map(|p| p + Vector3::new(0.0, 0.0, 0.007)).collect();
        let m = hand_object(&lifted, &t, &pads, &object, &MetricsConfig::default()).unwrap();
        assert_eq!(m.penetration_depth_m, 0.0);
        assert_eq!(m.intersection_volume_m3, 0.0);
        assert!(m.in_contact && m.fingerpads_in_contact == vec!["bottom".to_string()]);
    }
}
