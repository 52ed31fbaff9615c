//! Ray-cast rendering of synthetic scenes: RGB, metric depth and instance masks, one ray per
//! pixel through an OpenCV pinhole camera, cast with parry against the scene meshes (objects,
//! posed hands) and an analytic table top. Flat Lambertian shading, one directional light.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::math::Vector as PVec;
use parry3d::query::{Ray, RayCast};
use parry3d::shape::TriMesh as PMesh;

/// Instance ids in the masks.
pub const MASK_BACKGROUND: u8 = 0;
pub const MASK_TABLE: u8 = 1;
/// Objects are `MASK_OBJECT0 + index`.
pub const MASK_OBJECT0: u8 = 10;
pub const MASK_LEFT_HAND: u8 = 100;
pub const MASK_RIGHT_HAND: u8 = 101;

/// A mesh in the scene: parry mesh in its own frame, its bounding sphere, pose, id, colour.
pub struct SceneMesh {
    mesh: PMesh,
    center: Vector3<f64>,
    radius: f64,
    pub world_from_mesh: Isometry3<f64>,
    pub instance: u8,
    pub color: [f64; 3],
}

impl std::fmt::Debug for SceneMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneMesh").field("instance", &self.instance).finish()
    }
}

impl SceneMesh {
    /// Build from vertices (mesh frame, metres) and triangles; `None` for a degenerate mesh.
    pub fn new(
        vertices: &[[f64; 3]],
        triangles: &[[u32; 3]],
        world_from_mesh: Isometry3<f64>,
        instance: u8,
        color: [f64; 3],
    ) -> Option<Self> {
        let verts: Vec<PVec> = vertices.iter().map(|v| PVec::new(v[0] as f32, v[1] as f32, v[2] as f32)).collect();
        let mesh = PMesh::new(verts, triangles.to_vec()).ok()?;
        let n = vertices.len().max(1) as f64;
        let center = vertices.iter().fold(Vector3::zeros(), |a, v| a + Vector3::from(*v)) / n;
        let radius = vertices.iter().map(|v| (Vector3::from(*v) - center).norm()).fold(0.0, f64::max);
        Some(SceneMesh { mesh, center, radius, world_from_mesh, instance, color })
    }

    /// Distance along the world ray `origin + t dir` (unit `dir`) to the mesh, with the world
    /// normal.
    /// Returns the distance, the world normal and the hit point in the mesh frame.
    fn cast(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, max_t: f64) -> Option<(f64, Vector3<f64>, Vector3<f64>)> {
        // Bounding-sphere test first: most rays miss most meshes.
        let c = self.world_from_mesh * Point3::from(self.center);
        let oc = c.coords - origin;
        let along = oc.dot(dir);
        if oc.norm_squared() - along * along > self.radius * self.radius || along + self.radius < 0.0 {
            return None;
        }
        let inv = self.world_from_mesh.inverse();
        let o = inv * Point3::from(*origin);
        let d = inv.rotation * dir;
        let ray = Ray::new(PVec::new(o.x as f32, o.y as f32, o.z as f32), PVec::new(d.x as f32, d.y as f32, d.z as f32));
        let hit = self.mesh.cast_local_ray_and_get_normal(&ray, max_t as f32, true)?;
        let n = self.world_from_mesh.rotation * Vector3::new(hit.normal.x as f64, hit.normal.y as f64, hit.normal.z as f64);
        let t = hit.time_of_impact as f64;
        Some((t, n, o.coords + d * t))
    }
}

/// Pinhole intrinsics (pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// One rendered frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    pub width: u32,
    pub height: u32,
    /// Row-major RGB8.
    pub rgb: Vec<u8>,
    /// Row-major depth along the camera z axis (m); 0 where nothing is hit.
    pub depth: Vec<f32>,
    /// Row-major instance ids ([`MASK_TABLE`], [`MASK_OBJECT0`] + i, hands).
    pub mask: Vec<u8>,
}

/// The table top: a rectangle at height `z` (world), `[x0, x1] × [y0, y1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table {
    pub z: f64,
    pub x: [f64; 2],
    pub y: [f64; 2],
}

/// A ray hit: distance along the unit ray, world normal, instance id, colour, texture point
/// (mesh frame for meshes, world for the table), whether the surface is textured.
type Hit = (f64, Vector3<f64>, u8, [f64; 3], Vector3<f64>, bool);

/// Solid value noise in [0, 1] at point `p` (metres): two octaves (2.4 cm and 1 cm cells) of
/// trilinearly interpolated lattice values. Objects and the table carry it as albedo texture,
/// fixed to their surface, so image matching (multi-view stereo) has something to match, as on
/// real printed and wooden surfaces; hands stay plain.
pub fn solid_noise(p: &Vector3<f64>) -> f64 {
    fn lattice(i: i64, j: i64, k: i64) -> f64 {
        let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ (k as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
        h ^= h >> 29;
        h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h ^= h >> 32;
        (h >> 11) as f64 / (1u64 << 53) as f64
    }
    fn octave(p: Vector3<f64>) -> f64 {
        let (fx, fy, fz) = (p.x.floor(), p.y.floor(), p.z.floor());
        let (tx, ty, tz) = (p.x - fx, p.y - fy, p.z - fz);
        let s = |t: f64| t * t * (3.0 - 2.0 * t);
        let (sx, sy, sz) = (s(tx), s(ty), s(tz));
        let (i, j, k) = (fx as i64, fy as i64, fz as i64);
        let mut acc = 0.0;
        for (di, wx) in [(0, 1.0 - sx), (1, sx)] {
            for (dj, wy) in [(0, 1.0 - sy), (1, sy)] {
                for (dk, wz) in [(0, 1.0 - sz), (1, sz)] {
                    acc += wx * wy * wz * lattice(i + di, j + dj, k + dk);
                }
            }
        }
        acc
    }
    0.6 * octave(p / 0.024) + 0.4 * octave(p / 0.01 + Vector3::repeat(17.0))
}

/// Cast the ray of pixel centre (`u`, `v`): the camera-frame ray direction and the nearest hit.
fn cast_pixel(
    world_from_camera: &Isometry3<f64>,
    k: &Intrinsics,
    u: f64,
    v: f64,
    table: &Table,
    meshes: &[&SceneMesh],
) -> (Vector3<f64>, Option<Hit>) {
    let d_cam = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0).normalize();
    let dir = world_from_camera.rotation * d_cam;
    let origin = world_from_camera.translation.vector;
    let mut best: Option<Hit> = None;
    if dir.z.abs() > 1e-9 {
        let t = (table.z - origin.z) / dir.z;
        let p = origin + dir * t;
        if t > 0.0 && (table.x[0]..table.x[1]).contains(&p.x) && (table.y[0]..table.y[1]).contains(&p.y) {
            best = Some((t, Vector3::z(), MASK_TABLE, [0.55, 0.42, 0.3], p, true));
        }
    }
    for m in meshes {
        let max_t = best.map_or(10.0, |b| b.0);
        if let Some((t, n, local)) = m.cast(&origin, &dir, max_t)
            && t < max_t
        {
            let textured = m.instance != MASK_LEFT_HAND && m.instance != MASK_RIGHT_HAND;
            best = Some((t, n, m.instance, m.color, local, textured));
        }
    }
    (d_cam, best)
}

/// Render one frame.
pub fn render(world_from_camera: &Isometry3<f64>, k: &Intrinsics, table: &Table, meshes: &[SceneMesh]) -> Rendered {
    let refs: Vec<&SceneMesh> = meshes.iter().collect();
    render_refs(world_from_camera, k, table, &refs)
}

/// [`render`] over borrowed meshes.
pub fn render_refs(world_from_camera: &Isometry3<f64>, k: &Intrinsics, table: &Table, meshes: &[&SceneMesh]) -> Rendered {
    let (w, h) = (k.width as usize, k.height as usize);
    let light = Vector3::new(0.3, -0.2, 1.0).normalize();
    let mut out =
        Rendered { width: k.width, height: k.height, rgb: vec![0; w * h * 3], depth: vec![0.0; w * h], mask: vec![MASK_BACKGROUND; w * h] };
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let (d_cam, hit) = cast_pixel(world_from_camera, k, u as f64 + 0.5, v as f64 + 0.5, table, meshes);
            let (t, n, inst, color, tex, textured) = match hit {
                Some(hit) => hit,
                None => {
                    out.rgb[3 * i..3 * i + 3].copy_from_slice(&[40, 44, 52]);
                    continue;
                }
            };
            out.depth[i] = (t * d_cam.z) as f32;
            out.mask[i] = inst;
            let albedo = if textured { 0.5 + 0.5 * solid_noise(&tex) } else { 1.0 };
            let shade = (0.35 + 0.65 * n.dot(&light).abs()) * albedo;
            for c in 0..3 {
                out.rgb[3 * i + c] = (255.0 * (color[c] * shade).clamp(0.0, 1.0)) as u8;
            }
        }
    }
    out
}

/// Depth of the pixel centre (`u`, `v`) by one independent ray cast (for tests).
pub fn depth_at(world_from_camera: &Isometry3<f64>, k: &Intrinsics, table: &Table, meshes: &[SceneMesh], u: f64, v: f64) -> Option<f64> {
    let refs: Vec<&SceneMesh> = meshes.iter().collect();
    let (d_cam, hit) = cast_pixel(world_from_camera, k, u, v, table, &refs);
    hit.map(|(t, ..)| t * d_cam.z)
}

/// PNG bytes of an 8-bit image with `channels` 1 or 3.
pub fn png8(width: u32, height: u32, channels: u8, data: &[u8]) -> Vec<u8> {
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, width, height);
        enc.set_color(if channels == 3 { png::ColorType::Rgb } else { png::ColorType::Grayscale });
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().expect("in-memory PNG header");
        w.write_image_data(data).expect("in-memory PNG data");
    }
    buf
}

/// PNG bytes of depth in millimetres, 16-bit (0 = no hit; saturates at 65.535 m).
pub fn png_depth_mm(width: u32, height: u32, depth: &[f32]) -> Vec<u8> {
    let data: Vec<u8> = depth.iter().flat_map(|d| ((d * 1000.0).round().clamp(0.0, 65535.0) as u16).to_be_bytes()).collect();
    let mut buf = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut buf, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Sixteen);
        let mut w = enc.write_header().expect("in-memory PNG header");
        w.write_image_data(&data).expect("in-memory PNG data");
    }
    buf
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects::ObjectKind;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn depth_matches_an_independent_sphere_trace_of_the_object() {
        let k = Intrinsics { width: 64, height: 48, fx: 60.0, fy: 60.0, cx: 32.0, cy: 24.0 };
        // Camera 0.5 m in front of a can, looking along +x (OpenCV: z forward).
        let look = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_2)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2);
        let cam = Isometry3::from_parts(Translation3::new(-0.5, 0.0, 0.06), look);
        let can = ObjectKind::Can.mesh();
        let m = SceneMesh::new(&can.vertices, &can.triangles, Isometry3::identity(), MASK_OBJECT0, [0.8, 0.2, 0.2]).unwrap();
        let table = Table { z: 0.0, x: [-0.3, 0.3], y: [-0.3, 0.3] };
        let r = render(&cam, &k, &table, std::slice::from_ref(&m));
        let mut checked = 0;
        let mut rng = hoiprior_core::rng::Lcg::new(1);
        while checked < 40 {
            let (u, v) = ((rng.uniform() * 64.0) as usize, (rng.uniform() * 48.0) as usize);
            let i = v * 64 + u;
            if r.mask[i] != MASK_OBJECT0 {
                continue;
            }
            // Sphere-trace the exact SDF along the same pixel ray.
            let d_cam = Vector3::new((u as f64 + 0.5 - 32.0) / 60.0, (v as f64 + 0.5 - 24.0) / 60.0, 1.0).normalize();
            let dir = cam.rotation * d_cam;
            let mut t = 0.0;
            for _ in 0..200 {
                let d = ObjectKind::Can.sdf(&(cam.translation.vector + dir * t));
                if d < 1e-6 {
                    break;
                }
                t += d;
            }
            let exact = t * d_cam.z;
            assert!((r.depth[i] as f64 - exact).abs() < 0.003, "pixel ({u}, {v}): rendered {} vs traced {exact}", r.depth[i]);
            assert!(
                (depth_at(&cam, &k, &table, std::slice::from_ref(&m), u as f64 + 0.5, v as f64 + 0.5).unwrap() - r.depth[i] as f64).abs()
                    < 1e-5
            );
            checked += 1;
        }
        assert!(r.mask.contains(&MASK_TABLE));
        let png = png_depth_mm(64, 48, &r.depth);
        assert_eq!(&png[1..4], b"PNG");
    }
}
