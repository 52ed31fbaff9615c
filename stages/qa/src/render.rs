//! A small software rasterizer: triangle meshes, flat Lambert shading, a z-buffer, PNG out.
//! Hand-written because the report needs two or three 320-pixel views of a few thousand
//! triangles per grasp, offline and headless: Open3D's offscreen renderer needs a GPU or
//! Mesa's Vulkan drivers, and a few hundred lines here have no such dependency.

use nalgebra::{Point3, Vector3};

/// A mesh to draw in world coordinates with its colour, or one colour per triangle
/// (`triangle_colors[t]` for `triangles[t]`; triangles past its end take `color`).
/// `opacity` below 1 draws it see-through: after every opaque item, only the triangles facing
/// the eye (an outward-oriented mesh's near side), blended over what lies behind them, so what
/// it covers (the hand where it touches the object) stays visible.
#[derive(Debug, Clone, Copy)]
pub struct Item<'a> {
    pub vertices: &'a [Vector3<f64>],
    pub triangles: &'a [[u32; 3]],
    pub color: [u8; 3],
    pub triangle_colors: Option<&'a [[u8; 3]]>,
    pub opacity: f64,
}

/// A perspective camera looking from `eye` at `target`, z up.
#[derive(Debug, Clone, Copy)]
pub struct View {
    pub eye: Point3<f64>,
    pub target: Point3<f64>,
    pub fov_deg: f64,
}

/// The report's views, in order: name and direction from the scene's centre to the eye
/// (world frame, z up; "front" looks along +y, from −y).
pub const VIEW_NAMES: [(&str, [f64; 3]); 4] = [
    ("front-right, from above (+x −y +z)", [1.0, -1.0, 0.7]),
    ("front-left, from above (−x −y +z)", [-1.0, -1.0, 0.5]),
    ("top (+z)", [0.15, -0.35, 1.0]),
    ("back (+y)", [0.0, 1.0, 0.3]),
];

/// The first `n` (1–4) of [`VIEW_NAMES`] of a scene bounded by the sphere (`centre`,
/// `radius`), each with its name, far enough to see the whole sphere.
pub fn views_around(centre: Point3<f64>, radius: f64, n: usize) -> Vec<(&'static str, View)> {
    let fov_deg = 40.0f64;
    let dist = radius.max(1e-3) / (fov_deg.to_radians() / 2.0).sin() * 1.05;
    VIEW_NAMES
        .iter()
        .take(n.max(1))
        .map(|(name, d)| (*name, View { eye: centre + Vector3::from(*d).normalize() * dist, target: centre, fov_deg }))
        .collect()
}

/// Colour of a hand vertex in contact: outside the object within the contact band.
pub const CONTACT_COLOR: [u8; 3] = [40, 170, 90];
/// Colour of a hand vertex just inside the object; deeper ones shade towards
/// [`DEEP_COLOR`], reached at [`DEEP_M`].
pub const SHALLOW_COLOR: [u8; 3] = [255, 200, 0];
pub const DEEP_COLOR: [u8; 3] = [190, 0, 20];
/// Penetration depth (m) drawn in [`DEEP_COLOR`] and beyond: 5 mm, past the 1–3 mm squeeze
/// band of a real grasp.
pub const DEEP_M: f64 = 0.005;

/// The colour of a hand vertex at signed distance `sd` (m, negative inside) from the object:
/// inside by depth from [`SHALLOW_COLOR`] to [`DEEP_COLOR`], closer than `band` outside
/// [`CONTACT_COLOR`], otherwise `None` (the hand's own colour).
pub fn contact_color(sd: f64, band: f64) -> Option<[u8; 3]> {
    if !sd.is_finite() {
        return None;
    }
    if sd < 0.0 {
        let t = (-sd / DEEP_M).clamp(0.0, 1.0);
        return Some(std::array::from_fn(|i| {
            (SHALLOW_COLOR[i] as f64 + t * (DEEP_COLOR[i] as f64 - SHALLOW_COLOR[i] as f64)).round() as u8
        }));
    }
    // Strictly inside the band: signed distances read exactly `band` for vertices beyond it.
    (sd < band).then_some(CONTACT_COLOR)
}

/// Per-triangle colours of a hand mesh from its vertices' signed distances `sd` to the object:
/// each triangle takes the colour of its deepest vertex ([`contact_color`]), `base` where none
/// is in contact.
pub fn contact_colors(triangles: &[[u32; 3]], sd: &[f64], band: f64, base: [u8; 3]) -> Vec<[u8; 3]> {
    triangles
        .iter()
        .map(|t| {
            let deepest = t.iter().filter_map(|&i| sd.get(i as usize).copied()).fold(f64::INFINITY, f64::min);
            contact_color(deepest, band).unwrap_or(base)
        })
        .collect()
}

/// Render `items` from `view` into a `w`×`h` RGB image (row-major).
pub fn render(items: &[Item<'_>], view: &View, w: usize, h: usize) -> Vec<u8> {
    let fwd = (view.target - view.eye).normalize();
    let up0 = if fwd.z.abs() > 0.99 { Vector3::y() } else { Vector3::z() };
    let right = fwd.cross(&up0).normalize();
    let up = right.cross(&fwd);
    let f = 1.0 / (view.fov_deg.to_radians() / 2.0).tan();
    let aspect = w as f64 / h as f64;
    let mut img = vec![0u8; w * h * 3];
    for px in img.chunks_mut(3) {
        px.copy_from_slice(&[238, 240, 244]);
    }
    let mut depth = vec![f64::INFINITY; w * h];
    // Camera-space point → (pixel x, pixel y, depth).
    let project = |p: &Vector3<f64>| {
        let d = p - view.eye.coords;
        let (x, y, z) = (d.dot(&right), d.dot(&up), d.dot(&fwd));
        if z <= 1e-4 {
            return None;
        }
        let sx = (x * f / (z * aspect) + 1.0) * 0.5 * w as f64;
        let sy = (1.0 - y * f / z) * 0.5 * h as f64;
        Some((sx, sy, z))
    };
    let opaque = |it: &&Item<'_>| it.opacity >= 1.0;
    for item in items.iter().filter(opaque).chain(items.iter().filter(|it| !opaque(it))) {
        let alpha = item.opacity.clamp(0.0, 1.0);
        for (ti, t) in item.triangles.iter().enumerate() {
            let [a, b, c] = t.map(|i| item.vertices.get(i as usize).copied());
            let (Some(a), Some(b), Some(c)) = (a, b, c) else { continue };
            let n = (b - a).cross(&(c - a));
            if n.norm() < 1e-18 || (alpha < 1.0 && n.dot(&(view.eye.coords - a)) <= 0.0) {
                continue;
            }
            // Two-sided Lambert with the light at the eye, plus ambient.
            let shade = 0.35 + 0.65 * n.normalize().dot(&-fwd).abs();
            let base = item.triangle_colors.and_then(|c| c.get(ti)).copied().unwrap_or(item.color);
            let col = base.map(|v| (v as f64 * shade).min(255.0) as u8);
            let (Some(pa), Some(pb), Some(pc)) = (project(&a), project(&b), project(&c)) else { continue };
            let (x0, x1) = (pa.0.min(pb.0).min(pc.0).floor().max(0.0), pa.0.max(pb.0).max(pc.0).ceil().min(w as f64 - 1.0));
            let (y0, y1) = (pa.1.min(pb.1).min(pc.1).floor().max(0.0), pa.1.max(pb.1).max(pc.1).ceil().min(h as f64 - 1.0));
            if x0 > x1 || y0 > y1 {
                continue;
            }
            let area = (pb.0 - pa.0) * (pc.1 - pa.1) - (pc.0 - pa.0) * (pb.1 - pa.1);
            if area.abs() < 1e-12 {
                continue;
            }
            for y in y0 as usize..=y1 as usize {
                for x in x0 as usize..=x1 as usize {
                    let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                    let w0 = ((pb.0 - px) * (pc.1 - py) - (pc.0 - px) * (pb.1 - py)) / area;
                    let w1 = ((pc.0 - px) * (pa.1 - py) - (pa.0 - px) * (pc.1 - py)) / area;
                    let w2 = 1.0 - w0 - w1;
                    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                        continue;
                    }
                    // Perspective-correct depth.
                    let z = 1.0 / (w0 / pa.2 + w1 / pb.2 + w2 / pc.2);
                    let i = y * w + x;
                    if z < depth[i] {
                        let px = &mut img[i * 3..i * 3 + 3];
                        if alpha < 1.0 {
                            for (p, c) in px.iter_mut().zip(col) {
                                *p = (alpha * c as f64 + (1.0 - alpha) * *p as f64).round() as u8;
                            }
                        } else {
                            depth[i] = z;
                            px.copy_from_slice(&col);
                        }
                    }
                }
            }
        }
    }
    img
}

/// An RGB image as PNG bytes.
pub fn png(rgb: &[u8], w: usize, h: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().map_err(|e| e.to_string())?;
        wr.write_image_data(rgb).map_err(|e| e.to_string())?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_triangle_in_front_is_drawn_and_one_behind_is_hidden() {
        let near = [Vector3::new(-0.1, 0.0, -0.1), Vector3::new(0.1, 0.0, -0.1), Vector3::new(0.0, 0.0, 0.1)];
        let far: Vec<Vector3<f64>> = near.iter().map(|v| v + Vector3::new(0.0, 0.1, 0.0)).collect();
        let tri = [[0u32, 1, 2]];
        let view = View { eye: Point3::new(0.0, -1.0, 0.0), target: Point3::origin(), fov_deg: 40.0 };
        let img = render(
            &[
                Item { vertices: &far, triangles: &tri, color: [0, 0, 255], triangle_colors: None, opacity: 1.0 },
                Item { vertices: &near, triangles: &tri, color: [255, 0, 0], triangle_colors: None, opacity: 1.0 },
            ],
            &view,
            64,
            64,
        );
        // See-through in front: the far triangle shows through, tinted; facing away: not drawn.
        let seen = |near_tri: [[u32; 3]; 1]| {
            let img = render(
                &[
                    Item { vertices: &near, triangles: &near_tri, color: [255, 0, 0], triangle_colors: None, opacity: 0.5 },
                    Item { vertices: &far, triangles: &tri, color: [0, 0, 255], triangle_colors: None, opacity: 1.0 },
                ],
                &view,
                64,
                64,
            );
            img[(32 * 64 + 32) * 3..(32 * 64 + 32) * 3 + 3].to_vec()
        };
        let (front, back) = (seen([[0, 2, 1]]), seen([[0, 1, 2]]));
        let (front, back) = if front[0] > back[0] { (front, back) } else { (back, front) };
        assert!(front[0] > 60 && front[2] > 60, "the far blue triangle shows through the near red one: {front:?}");
        assert!(back[0] == 0 && back[2] > 100, "a see-through triangle facing away is not drawn: {back:?}");
        let centre = &img[(32 * 64 + 32) * 3..(32 * 64 + 32) * 3 + 3];
        assert!(centre[0] > 100 && centre[2] == 0, "the near red triangle covers the centre: {centre:?}");
        assert_eq!(&img[0..3], &[238, 240, 244], "background in the corner");
        assert!(png(&img, 64, 64).unwrap().starts_with(b"\x89PNG"));
    }

    #[test]
    fn contact_and_penetration_have_their_colours() {
        assert_eq!(contact_color(0.001, 0.002), Some(CONTACT_COLOR));
        assert_eq!(contact_color(0.0, 0.002), Some(CONTACT_COLOR));
        assert_eq!(contact_color(0.0021, 0.002), None);
        assert_eq!(contact_color(0.002, 0.002), None, "the band's edge: what signed_distances reads beyond it");
        assert_eq!(contact_color(-1e-9, 0.002), Some(SHALLOW_COLOR));
        assert_eq!(contact_color(-DEEP_M, 0.002), Some(DEEP_COLOR));
        assert_eq!(contact_color(-0.02, 0.002), Some(DEEP_COLOR));
        let mid = contact_color(-DEEP_M / 2.0, 0.002).unwrap();
        assert!(mid[1] < SHALLOW_COLOR[1] && mid[1] > DEEP_COLOR[1], "{mid:?}");
        // A triangle takes its deepest vertex's colour.
        let c = contact_colors(&[[0, 1, 2], [1, 2, 3]], &[0.01, -0.005, 0.001, 0.01], 0.002, [1, 2, 3]);
        assert_eq!(c, vec![DEEP_COLOR, DEEP_COLOR]);
        let c = contact_colors(&[[0, 2, 3], [0, 3, 3]], &[0.01, -0.005, 0.001, 0.01], 0.002, [1, 2, 3]);
        assert_eq!(c, vec![CONTACT_COLOR, [1, 2, 3]]);
        assert_eq!(views_around(Point3::origin(), 0.1, 4).iter().map(|v| v.0).collect::<Vec<_>>(), VIEW_NAMES.map(|v| v.0).to_vec());
    }
}
