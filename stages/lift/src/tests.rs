use super::*;
use crate::geometry::Plane;
use crate::object::depths::consistency_filter;
use crate::object::masks::{erode_at_depth_edges, fill_flat_object};
use crate::provider::ObservedView;
use nalgebra::Vector3;

fn k() -> Pinhole {
    Pinhole { width: 40, height: 30, fx: 40.0, fy: 40.0, cx: 20.0, cy: 15.0 }
}

/// Silhouette pixels next to background depth are dropped; pixels next to a depth hole
/// are not.
#[test]
fn erosion_takes_the_silhouette_next_to_depth_not_next_to_holes() {
    let k = k();
    let mut depth = image::Depth { width: k.width, height: k.height, data: vec![1.0; k.width * k.height] };
    let mut mask = vec![0u8; k.width * k.height];
    for v in 10..20 {
        for u in 10..20 {
            mask[v * k.width + u] = 1;
        }
    }
    // A hole in the depth to the object's left.
    for v in 0..k.height {
        for u in 0..10 {
            depth.data[v * k.width + u] = 0.0;
        }
    }
    erode_at_depth_edges(&mut mask, &depth, 2);
    let at = |u: usize, v: usize| mask[v * k.width + u];
    assert_eq!(at(10, 15), 1, "next to the hole: kept");
    assert_eq!(at(12, 12), 1, "two pixels in from the top: kept");
    assert_eq!(at(12, 11), 0, "one pixel in from the top: dropped");
    assert_eq!(at(18, 15), 0, "next to the right edge: dropped");
    assert_eq!(at(17, 15), 1);
    assert_eq!(mask.iter().filter(|m| **m == 1).count(), 6 * 8);
}

/// A view from the identity pose, 1 m depth everywhere, with the mask on rows 10–19 and
/// `cols`, whose depth there is `depth_at(u, n)` (`n` counts the mask's pixels row by row).
fn masked_view(k: &Pinhole, cols: std::ops::Range<usize>, mut depth_at: impl FnMut(usize, usize) -> f32) -> ObservedView {
    let mut depth = image::Depth { width: k.width, height: k.height, data: vec![1.0; k.width * k.height] };
    let mut mask = vec![0u8; k.width * k.height];
    let mut n = 0;
    for v in 10..20 {
        for u in cols.clone() {
            mask[v * k.width + u] = 1;
            depth.data[v * k.width + u] = depth_at(u, n);
            n += 1;
        }
    }
    ObservedView { frame: 0, world_from_camera: Isometry3::identity(), depth, mask }
}

/// A flat object's mask pixels without depth get the plane's depth at the object's median
/// height; a tall object's are left alone.
#[test]
fn holes_in_a_flat_objects_mask_get_the_planes_depth() {
    let k = k();
    // The left half measured `top` above the plane (the camera looks along +z at a plane
    // 1 m away whose normal points back at it), the right half a hole.
    let view = |top: f32| masked_view(&k, 10..30, |u, _| if u < 20 { 1.0 - top } else { 0.0 });
    let plane = Plane { n: -Vector3::z(), d: 1.0 };
    let mut flat = [view(0.004)];
    fill_flat_object(&k, &mut flat, &plane, 0.006);
    let z = flat[0].depth.data[15 * k.width + 25] as f64;
    assert!((z - 0.996).abs() < 1e-4, "hole filled at the median height: depth {z}");
    assert_eq!(flat[0].depth.data[5 * k.width + 5], 1.0, "outside the mask: untouched");
    let mut tall = [view(0.05)];
    fill_flat_object(&k, &mut tall, &plane, 0.006);
    assert_eq!(tall[0].depth.data[15 * k.width + 25], 0.0, "a tall object's hole stays a hole");
}

/// A thin handle: few measured pixels, a third of them on a raised edge (so the 80th
/// percentile is not low), most of the mask holes; the median is low, so it is filled.
#[test]
fn a_mask_mostly_of_holes_with_a_low_median_is_flat() {
    let k = k();
    let view = |measured: usize| masked_view(&k, 10..30, |_, n| if n < measured { if n % 3 == 0 { 0.98 } else { 0.996 } } else { 0.0 });
    let plane = Plane { n: -Vector3::z(), d: 1.0 };
    let mut thin = [view(30)];
    fill_flat_object(&k, &mut thin, &plane, 0.006);
    let z = thin[0].depth.data[19 * k.width + 29] as f64;
    assert!((z - 0.996).abs() < 1e-4, "170 holes for 30 measured: filled, depth {z}");
    let mut half = [view(100)];
    fill_flat_object(&k, &mut half, &plane, 0.006);
    assert_eq!(half[0].depth.data[19 * k.width + 29], 0.0, "as many holes as measured, raised p80: left alone");
}

/// Holes take the height measured near them: beside a part measured 10 mm up (a handle),
/// 10 mm; beside one measured 4 mm up (a blade), 4 mm.
#[test]
fn a_flat_objects_holes_take_the_height_measured_near_them() {
    // 2.5 mm pixels at the plane 1 m away.
    let k = Pinhole { fx: 400.0, fy: 400.0, ..k() };
    // Measured columns 0–4 at 4 mm, 35–39 at 10 mm; holes between.
    let mut views = [masked_view(&k, 0..40, |u, _| match u {
        0..5 => 0.996,
        35..40 => 0.99,
        _ => 0.0,
    })];
    let plane = Plane { n: -Vector3::z(), d: 1.0 };
    fill_flat_object(&k, &mut views, &plane, 0.012);
    let z = |u: usize| views[0].depth.data[15 * k.width + u] as f64;
    assert!((z(6) - 0.996).abs() < 1e-4, "next to the blade: depth {}", z(6));
    assert!((z(33) - 0.99).abs() < 1e-4, "next to the handle: depth {}", z(33));
}

/// A pixel the other frames see past is dropped with a free-space ratio, kept without.
#[test]
fn the_consistency_filter_drops_points_the_other_frames_see_past() {
    let k = k();
    let frames = |float: bool| -> Vec<(usize, Isometry3<f64>, image::Depth)> {
        (0..6)
            .map(|i| {
                let pose = Isometry3::translation(0.01 * i as f64, 0.0, 0.0);
                let mut d = image::Depth { width: k.width, height: k.height, data: vec![1.0; k.width * k.height] };
                // Frame 0 and 1 see a speck floating at 0.5 m in the middle; the others see
                // the wall at 1 m behind it.
                if float && i < 2 {
                    for v in 14..17 {
                        for u in 19..22 {
                            d.data[v * k.width + u] = 0.5;
                        }
                    }
                }
                (i, pose, d)
            })
            .collect()
    };
    let mut with = frames(true);
    consistency_filter(&k, &mut with, 1, 0.005, 1.0);
    assert_eq!(with[0].2.data[15 * k.width + 20], 0.0, "seen past by 4, seen by 1: dropped");
    assert!(with[3].2.data[15 * k.width + 20] > 0.0, "the wall is kept");
    let mut without = frames(true);
    consistency_filter(&k, &mut without, 1, 0.005, 0.0);
    assert_eq!(without[0].2.data[15 * k.width + 20], 0.5, "no visibility test: kept");
}
