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
                        if (p - Vector3::new(0.02, 0.0, 0.0)).norm() < 0.03 && p.x.abs() < 0.02 && p.y.abs() < 0.02 && p.z.abs() < 0.02 {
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
