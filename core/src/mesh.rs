//! Triangle meshes: import (glTF binary, OBJ, PLY ascii), export (OBJ, PLY ascii),
//! duplicate-vertex merging, watertightness and bounding boxes.
//!
//! glTF parsing is the `gltf` crate's; OBJ/PLY are a few lines each for the subset we write
//! (triangles, positions only), so no extra dependency is pulled for them.

use crate::CoreError;
use nalgebra::{Matrix4, Point3, Vector3};
use std::collections::HashMap;
use std::fmt::Write as _;

/// An indexed triangle mesh, metres, in the object's own frame.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct TriMesh {
    pub vertices: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

fn mesh_err(format: &'static str, reason: impl Into<String>) -> CoreError {
    CoreError::Mesh { format, reason: reason.into() }
}

impl TriMesh {
    /// The closed, outward-oriented box `[lo, hi]` (8 vertices, 12 triangles).
    pub fn cuboid(lo: [f64; 3], hi: [f64; 3]) -> TriMesh {
        let corner = |i: usize| [[lo[0], hi[0]][i & 1], [lo[1], hi[1]][(i >> 1) & 1], [lo[2], hi[2]][(i >> 2) & 1]];
        let triangles = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        TriMesh { vertices: (0..8).map(corner).collect(), triangles }
    }

    /// Axis-aligned bounding box `(min, max)`; `None` for an empty mesh.
    pub fn bbox(&self) -> Option<([f64; 3], [f64; 3])> {
        let first = *self.vertices.first()?;
        let mut lo = first;
        let mut hi = first;
        for v in &self.vertices {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        Some((lo, hi))
    }

    /// Merge vertices closer than `tol` (grid-quantized), drop degenerate triangles.
    pub fn merged(&self, tol: f64) -> TriMesh {
        let mut index: HashMap<[i64; 3], u32> = HashMap::new();
        let mut vertices = Vec::new();
        let mut remap = Vec::with_capacity(self.vertices.len());
        for v in &self.vertices {
            let key = [(v[0] / tol).round() as i64, (v[1] / tol).round() as i64, (v[2] / tol).round() as i64];
            let id = *index.entry(key).or_insert_with(|| {
                vertices.push(*v);
                (vertices.len() - 1) as u32
            });
            remap.push(id);
        }
        let triangles = self
            .triangles
            .iter()
            .map(|t| [remap[t[0] as usize], remap[t[1] as usize], remap[t[2] as usize]])
            .filter(|t| t[0] != t[1] && t[1] != t[2] && t[0] != t[2])
            .collect();
        TriMesh { vertices, triangles }
    }

    /// Whether every undirected edge is shared by exactly two triangles (closed 2-manifold
    /// edges). Call on a [`TriMesh::merged`] mesh: texture seams duplicate vertices.
    pub fn is_watertight(&self) -> bool {
        if self.triangles.is_empty() {
            return false;
        }
        let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &self.triangles {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                *edges.entry((a.min(b), a.max(b))).or_default() += 1;
            }
        }
        edges.values().all(|&c| c == 2)
    }

    /// Enclosed volume (m³) by the divergence theorem: positive for a closed mesh with outward
    /// normals.
    pub fn signed_volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| Vector3::from(self.vertices[i as usize]));
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum()
    }

    /// Check indices and values.
    pub fn validate(&self, format: &'static str) -> Result<(), CoreError> {
        let n = self.vertices.len() as u32;
        if let Some(t) = self.triangles.iter().find(|t| t.iter().any(|&i| i >= n)) {
            return Err(mesh_err(format, format!("triangle {t:?} indexes past {n} vertices")));
        }
        if self.vertices.iter().any(|v| v.iter().any(|c| !c.is_finite())) {
            return Err(mesh_err(format, "vertex with NaN or infinite coordinate"));
        }
        Ok(())
    }

    /// Parse `bytes` in `format` (`glb`, `ply` or `obj`, case-insensitive).
    pub fn from_format(format: &str, bytes: &[u8]) -> Result<TriMesh, CoreError> {
        let text = || String::from_utf8_lossy(bytes).into_owned();
        match format.to_ascii_lowercase().as_str() {
            "glb" => TriMesh::from_glb(bytes),
            "ply" => TriMesh::from_ply(&text()),
            "obj" => TriMesh::from_obj(&text()),
            other => Err(CoreError::Mesh { format: "mesh", reason: format!("unsupported format {other:?} (glb, ply, obj)") }),
        }
    }

    /// Import a glTF binary (`.glb`): every triangle primitive of the default scene, with node
    /// transforms applied.
    pub fn from_glb(bytes: &[u8]) -> Result<TriMesh, CoreError> {
        // Geometry only: texture and material extensions (KHR_texture_transform, ...) are irrelevant,
        // so skip the validation that rejects files requiring extensions we do not model.
        let gltf = gltf::Gltf::from_slice_without_validation(bytes).map_err(|e| mesh_err("glb", e.to_string()))?;
        let blob = gltf.blob.as_deref();
        let doc = &gltf.document;
        let mut out = TriMesh::default();
        let scene = doc.default_scene().or_else(|| doc.scenes().next());
        let roots: Vec<gltf::Node> = match scene {
            Some(s) => s.nodes().collect(),
            None => doc.nodes().collect(),
        };
        let mut stack: Vec<(gltf::Node, Matrix4<f64>)> = roots.into_iter().map(|n| (n, Matrix4::identity())).collect();
        while let Some((node, parent)) = stack.pop() {
            let local = Matrix4::from_fn(|r, c| node.transform().matrix()[c][r] as f64);
            let world = parent * local;
            if let Some(mesh) = node.mesh() {
                for prim in mesh.primitives() {
                    if prim.mode() != gltf::mesh::Mode::Triangles {
                        continue;
                    }
                    let reader = prim.reader(|b| match b.source() {
                        gltf::buffer::Source::Bin => blob,
                        gltf::buffer::Source::Uri(_) => None,
                    });
                    let positions: Vec<[f32; 3]> = reader
                        .read_positions()
                        .ok_or_else(|| mesh_err("glb", "primitive without POSITION (or external buffer)"))?
                        .collect();
                    let base = out.vertices.len() as u32;
                    for p in &positions {
                        let q = world.transform_point(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                        out.vertices.push([q.x, q.y, q.z]);
                    }
                    let indices: Vec<u32> = match reader.read_indices() {
                        Some(ix) => ix.into_u32().collect(),
                        None => (0..positions.len() as u32).collect(),
                    };
                    if !indices.len().is_multiple_of(3) {
                        return Err(mesh_err("glb", format!("{} indices is not a multiple of 3", indices.len())));
                    }
                    let flip = world.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
                    for t in indices.chunks_exact(3) {
                        let tri = if flip { [t[0], t[2], t[1]] } else { [t[0], t[1], t[2]] };
                        out.triangles.push(tri.map(|i| i + base));
                    }
                }
            }
            for child in node.children() {
                stack.push((child, world));
            }
        }
        if out.triangles.is_empty() {
            return Err(mesh_err("glb", "no triangle primitives"));
        }
        out.validate("glb")?;
        Ok(out)
    }

    /// Export as Wavefront OBJ text.
    pub fn to_obj(&self) -> String {
        let mut s = String::with_capacity(self.vertices.len() * 40);
        for v in &self.vertices {
            let _ = writeln!(s, "v {} {} {}", v[0], v[1], v[2]);
        }
        for t in &self.triangles {
            let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        s
    }

    /// Import Wavefront OBJ (positions and faces; polygons are fanned into triangles).
    pub fn from_obj(text: &str) -> Result<TriMesh, CoreError> {
        let mut m = TriMesh::default();
        for (ln, line) in text.lines().enumerate() {
            let mut it = line.split_whitespace();
            match it.next() {
                Some("v") => {
                    let c: Result<Vec<f64>, _> = it.take(3).map(str::parse).collect();
                    match c {
                        Ok(c) if c.len() == 3 => m.vertices.push([c[0], c[1], c[2]]),
                        _ => return Err(mesh_err("obj", format!("line {}: bad vertex", ln + 1))),
                    }
                }
                Some("f") => {
                    let mut idx = Vec::new();
                    for tok in it {
                        let first = tok.split('/').next().unwrap_or("");
                        let i: i64 = first.parse().map_err(|_| mesh_err("obj", format!("line {}: bad face index `{tok}`", ln + 1)))?;
                        let i = if i < 0 { m.vertices.len() as i64 + i } else { i - 1 };
                        if i < 0 {
                            return Err(mesh_err("obj", format!("line {}: face index out of range", ln + 1)));
                        }
                        idx.push(i as u32);
                    }
                    if idx.len() < 3 {
                        return Err(mesh_err("obj", format!("line {}: face with fewer than 3 vertices", ln + 1)));
                    }
                    for k in 1..idx.len() - 1 {
                        m.triangles.push([idx[0], idx[k], idx[k + 1]]);
                    }
                }
                _ => {}
            }
        }
        m.validate("obj")?;
        Ok(m)
    }

    /// Export as ASCII PLY.
    pub fn to_ply(&self) -> String {
        let mut s = format!(
            "ply\nformat ascii 1.0\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
            self.vertices.len(),
            self.triangles.len()
        );
        for v in &self.vertices {
            let _ = writeln!(s, "{} {} {}", v[0], v[1], v[2]);
        }
        for t in &self.triangles {
            let _ = writeln!(s, "3 {} {} {}", t[0], t[1], t[2]);
        }
        s
    }

    /// Import ASCII PLY with `x y z` vertex properties first and triangle/polygon faces.
    pub fn from_ply(text: &str) -> Result<TriMesh, CoreError> {
        let mut lines = text.lines();
        if lines.next().map(str::trim) != Some("ply") {
            return Err(mesh_err("ply", "missing `ply` magic"));
        }
        let (mut nv, mut nf, mut ascii) = (0usize, 0usize, false);
        for line in lines.by_ref() {
            let t: Vec<&str> = line.split_whitespace().collect();
            match t.as_slice() {
                ["format", "ascii", ..] => ascii = true,
                ["element", "vertex", n] => nv = n.parse().map_err(|_| mesh_err("ply", "bad vertex count"))?,
                ["element", "face", n] => nf = n.parse().map_err(|_| mesh_err("ply", "bad face count"))?,
                ["end_header"] => break,
                _ => {}
            }
        }
        if !ascii {
            return Err(mesh_err("ply", "only ASCII PLY is supported"));
        }
        let mut m = TriMesh::default();
        for i in 0..nv {
            let l = lines.next().ok_or_else(|| mesh_err("ply", format!("truncated at vertex {i}")))?;
            let c: Vec<f64> = l
                .split_whitespace()
                .take(3)
                .map(str::parse)
                .collect::<Result<_, _>>()
                .map_err(|_| mesh_err("ply", format!("bad vertex {i}")))?;
            if c.len() != 3 {
                return Err(mesh_err("ply", format!("vertex {i} has {} coordinates", c.len())));
            }
            m.vertices.push([c[0], c[1], c[2]]);
        }
        for i in 0..nf {
            let l = lines.next().ok_or_else(|| mesh_err("ply", format!("truncated at face {i}")))?;
            let c: Vec<u32> =
                l.split_whitespace().map(str::parse).collect::<Result<_, _>>().map_err(|_| mesh_err("ply", format!("bad face {i}")))?;
            if c.is_empty() || c.len() != c[0] as usize + 1 || c[0] < 3 {
                return Err(mesh_err("ply", format!("bad face {i}")));
            }
            for k in 2..c.len() - 1 {
                m.triangles.push([c[1], c[k], c[k + 1]]);
            }
        }
        m.validate("ply")?;
        Ok(m)
    }
}

/// Marching tetrahedra over the signed distance `f` (negative inside) on a grid of pitch `h`
/// covering `[lo, hi]`; returns the vertices and triangles of a closed, 2-manifold, consistently
/// oriented surface (normals toward positive `f`) when the surface stays inside the box. Kuhn
/// decomposition (6 tetrahedra along the cube diagonal) keeps neighbouring cubes consistent; the
/// classic marching-cubes table would leave holes in ambiguous cases.
pub fn marching_tetrahedra(
    f: impl Fn(&Vector3<f64>) -> f64,
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    h: f64,
) -> (Vec<Vector3<f64>>, Vec<[u32; 3]>) {
    let n = ((hi - lo) / h).map(|v| v.ceil() as usize + 1);
    let idx = |i: usize, j: usize, k: usize| (k * (n.y + 1) + j) * (n.x + 1) + i;
    let pos = |i: usize, j: usize, k: usize| lo + Vector3::new(i as f64, j as f64, k as f64) * h;
    let mut val = vec![0.0; (n.x + 1) * (n.y + 1) * (n.z + 1)];
    for k in 0..=n.z {
        for j in 0..=n.y {
            for i in 0..=n.x {
                let v = f(&pos(i, j, k));
                // Never exactly zero: keeps every crossing strictly inside an edge.
                val[idx(i, j, k)] = if v.abs() < 1e-12 { 1e-12 } else { v };
            }
        }
    }
    let mut verts = Vec::new();
    let mut tris = Vec::new();
    let mut edge_vertex: HashMap<(usize, usize), u32> = HashMap::new();
    let corner = |c: usize| ((c & 1), (c >> 1) & 1, (c >> 2) & 1);
    // Kuhn decomposition along the 0–7 diagonal: consistent across neighbouring cubes.
    const TETS: [[usize; 4]; 6] = [[0, 1, 3, 7], [0, 1, 5, 7], [0, 2, 3, 7], [0, 2, 6, 7], [0, 4, 5, 7], [0, 4, 6, 7]];
    for k in 0..n.z {
        for j in 0..n.y {
            for i in 0..n.x {
                let gid = |c: usize| {
                    let (a, b, d) = corner(c);
                    idx(i + a, j + b, k + d)
                };
                let gpos = |c: usize| {
                    let (a, b, d) = corner(c);
                    pos(i + a, j + b, k + d)
                };
                for t in TETS {
                    let ids = t.map(gid);
                    let inside: Vec<usize> = (0..4).filter(|&q| val[ids[q]] < 0.0).collect();
                    if inside.is_empty() || inside.len() == 4 {
                        continue;
                    }
                    let outside: Vec<usize> = (0..4).filter(|&q| val[ids[q]] >= 0.0).collect();
                    let mut ev = |a: usize, b: usize| -> u32 {
                        let (ga, gb) = (ids[a], ids[b]);
                        let key = (ga.min(gb), ga.max(gb));
                        *edge_vertex.entry(key).or_insert_with(|| {
                            let (fa, fb) = (val[ga], val[gb]);
                            let s = fa / (fa - fb);
                            verts.push(gpos(t[a]) + (gpos(t[b]) - gpos(t[a])) * s);
                            (verts.len() - 1) as u32
                        })
                    };
                    let ci: Vector3<f64> = inside.iter().map(|&q| gpos(t[q])).sum::<Vector3<f64>>() / inside.len() as f64;
                    let co: Vector3<f64> = outside.iter().map(|&q| gpos(t[q])).sum::<Vector3<f64>>() / outside.len() as f64;
                    let mut new = Vec::new();
                    match inside.len() {
                        1 | 3 => {
                            let (single, others) =
                                if inside.len() == 1 { (inside[0], outside.clone()) } else { (outside[0], inside.clone()) };
                            new.push([ev(single, others[0]), ev(single, others[1]), ev(single, others[2])]);
                        }
                        _ => {
                            let (a, b) = (inside[0], inside[1]);
                            let (c, d) = (outside[0], outside[1]);
                            let (ac, ad, bd, bc) = (ev(a, c), ev(a, d), ev(b, d), ev(b, c));
                            new.push([ac, ad, bd]);
                            new.push([ac, bd, bc]);
                        }
                    }
                    for mut tri in new {
                        let [p0, p1, p2] = tri.map(|v| verts[v as usize]);
                        if (p1 - p0).cross(&(p2 - p0)).dot(&(co - ci)) < 0.0 {
                            tri.swap(1, 2);
                        }
                        tris.push(tri);
                    }
                }
            }
        }
    }
    (verts, tris)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> TriMesh {
        TriMesh::cuboid([0.0; 3], [1.0; 3])
    }

    #[test]
    fn cube_is_watertight_and_round_trips() {
        let c = cube();
        assert!(c.is_watertight());
        assert_eq!(TriMesh::from_obj(&c.to_obj()).unwrap(), c);
        assert_eq!(TriMesh::from_ply(&c.to_ply()).unwrap(), c);
        assert_eq!(c.bbox().unwrap(), ([0.0; 3], [1.0; 3]));
    }

    #[test]
    fn open_mesh_is_not_watertight_and_seams_merge() {
        let mut c = cube();
        c.triangles.pop();
        assert!(!c.is_watertight());
        // Split every triangle into its own vertices (a texture-seam-like layout).
        let full = cube();
        let mut split = TriMesh::default();
        for t in &full.triangles {
            let b = split.vertices.len() as u32;
            for &i in t {
                split.vertices.push(full.vertices[i as usize]);
            }
            split.triangles.push([b, b + 1, b + 2]);
        }
        assert!(!split.is_watertight());
        assert!(split.merged(1e-7).is_watertight());
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(TriMesh::from_obj("v 0 0 0\nf 1 2 3\n").is_err());
        assert!(TriMesh::from_ply("ply\nformat binary_little_endian 1.0\nend_header\n").is_err());
        assert!(TriMesh::from_glb(b"not a glb").is_err());
    }
}
