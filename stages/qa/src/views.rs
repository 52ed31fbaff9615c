//! The rendered views of one grasp at the transition: the object, see-through, and the hand
//! coloured where it touches (within the contact band outside the object) and where it
//! penetrates (by depth), from the named views of [`render::VIEW_NAMES`].

use crate::{GraspFigures, QaError, render};
use nalgebra::{Point3, Vector3};
use std::path::Path;

/// The object's colour in the views.
pub const OBJECT_COLOR: [u8; 3] = [96, 150, 220];
/// The object is drawn see-through, so the hand's contacts behind it show.
pub const OBJECT_OPACITY: f64 = 0.45;
/// The hand's colour where it neither touches nor penetrates.
pub const HAND_COLOR: [u8; 3] = [232, 178, 140];

/// Render `n` views of `gf` at `size`² pixels into `dir` as `<stem>-<k>.png`; returns per view
/// its file name relative to `dir`'s parent and its name.
pub fn write_views(
    gf: &GraspFigures,
    band_m: f64,
    n: usize,
    size: usize,
    dir: &Path,
    stem: &str,
) -> Result<Vec<(String, String)>, QaError> {
    let (hv, ht) = &gf.hand_world;
    let (ov, ot) = &gf.object_world;
    let all: Vec<&Vector3<f64>> = hv.iter().chain(ov.iter()).collect();
    let centre = all.iter().fold(Vector3::zeros(), |a, v| a + **v) / all.len().max(1) as f64;
    let radius = all.iter().map(|v| (**v - centre).norm()).fold(0.0, f64::max);
    let hand_colors = render::contact_colors(ht, &gf.hand_signed_distance_m, band_m, HAND_COLOR);
    let items = [
        render::Item { vertices: ov, triangles: ot, color: OBJECT_COLOR, triangle_colors: None, opacity: OBJECT_OPACITY },
        render::Item { vertices: hv, triangles: ht, color: HAND_COLOR, triangle_colors: Some(&hand_colors), opacity: 1.0 },
    ];
    let mut out = Vec::new();
    for (k, (name, view)) in render::views_around(Point3::from(centre), radius, n).iter().enumerate() {
        let png = render::png(&render::render(&items, view, size, size), size, size)
            .map_err(|reason| QaError::File { path: dir.into(), reason })?;
        let file_name = format!("{stem}-{k}.png");
        let file = dir.join(&file_name);
        hoiprior_datasets::write_atomic(&file, &png).map_err(|e| QaError::File { path: file.clone(), reason: e.to_string() })?;
        let rel = dir.file_name().map(|d| format!("{}/{file_name}", d.to_string_lossy())).unwrap_or(file_name);
        out.push((rel, name.to_string()));
    }
    Ok(out)
}
