use super::*;

pub(super) fn cuboid(lo: [f64; 3], hi: [f64; 3]) -> TriMesh {
    TriMesh::cuboid(lo, hi)
}

fn transformed(m: &TriMesh, iso: &Isometry3<f64>) -> TriMesh {
    TriMesh { vertices: m.vertices.iter().map(|v| (iso * Point3::from(*v)).coords.into()).collect(), triangles: m.triangles.clone() }
}

pub(super) fn merge(meshes: &[TriMesh]) -> TriMesh {
    let mut out = TriMesh::default();
    for m in meshes {
        let o = out.vertices.len() as u32;
        out.vertices.extend(&m.vertices);
        out.triangles.extend(m.triangles.iter().map(|t| t.map(|i| i + o)));
    }
    out
}

/// A closed mesh of the zero set of `f` (marching tetrahedra, pitch `h`).
fn sdf_mesh(f: impl Fn(&Vector3<f64>) -> f64, lo: [f64; 3], hi: [f64; 3], h: f64) -> TriMesh {
    let (v, triangles) = crate::mesh::marching_tetrahedra(f, Vector3::from(lo), Vector3::from(hi), h);
    TriMesh { vertices: v.iter().map(|p| [p.x, p.y, p.z]).collect(), triangles }
}

/// An L-shaped block (two boxes, 6 × 2 × 2 cm and 2 × 2 × 4 cm more): not convex.
fn l_block() -> TriMesh {
    let f = |p: &Vector3<f64>| {
        let a = crate::sdf::rounded_box(p, &Vector3::new(0.0, 0.0, -0.02), &Vector3::new(0.03, 0.01, 0.01), 0.0);
        let b = crate::sdf::rounded_box(p, &Vector3::new(-0.02, 0.0, 0.01), &Vector3::new(0.01, 0.01, 0.02), 0.0);
        a.min(b)
    };
    sdf_mesh(f, [-0.04, -0.02, -0.04], [0.04, 0.02, 0.04], 0.0025)
}

fn free_fall(cfg: &SimConfig) -> f64 {
    // rapier integrates with 4 substeps (semi-implicit Euler each): g h² N (N + 1) / 2.
    let n = (4 * cfg.steps) as f64;
    let h = cfg.timestep_s / 4.0;
    9.81 * h * h * n * (n + 1.0) / 2.0
}

#[test]
fn sim_object_resting_in_a_closed_cup_stays() {
    // 4 cm cube in a cup of 5 mm plates: bottom 0.2 mm below it, walls 1 mm away.
    let cfg = SimConfig::default();
    let cube = cuboid([-0.02; 3], [0.02; 3]);
    let (g, t) = (0.0202, 0.005);
    let cup = merge(&[
        cuboid([-0.03, -0.03, -g - t], [0.03, 0.03, -g]),
        cuboid([-0.021 - t, -0.03, -g], [-0.021, 0.03, 0.03]),
        cuboid([0.021, -0.03, -g], [0.021 + t, 0.03, 0.03]),
        cuboid([-0.021, -0.021 - t, -g], [0.021, -0.021, 0.03]),
        cuboid([-0.021, 0.021, -g], [0.021, 0.021 + t, 0.03]),
    ]);
    let pose = Isometry3::translation(0.3, -0.2, 1.0);
    let r = simulate(&transformed(&cup, &pose), &cube, &pose, &cfg).unwrap();
    assert!(r.displacement_m < 0.001, "{r:?}");
    assert!(r.success);
    assert_eq!((r.steps, r.hulls), (35, 1));
}

#[test]
fn sim_squeezing_pinch_holds_and_frictionless_one_does_not() {
    // Two 1 cm fingertips press 1 mm into the sides of a 4 cm cube.
    let cube = cuboid([-0.02; 3], [0.02; 3]);
    let w = 0.019;
    let pads = merge(&[cuboid([-w - 0.01, -0.005, -0.005], [-w, 0.005, 0.005]), cuboid([w, -0.005, -0.005], [w + 0.01, 0.005, 0.005])]);
    let obj = SimObject::new(&cube, 16).unwrap();
    let held = simulate_with(&obj, &SimHand::mesh(&pads).unwrap(), &Isometry3::identity(), &SimConfig::default()).unwrap();
    assert!(held.displacement_m < 0.001 && held.success, "{held:?}");
    let cfg = SimConfig { friction: 0.0, ..Default::default() };
    let slips = simulate_with(&obj, &SimHand::mesh(&pads).unwrap(), &Isometry3::identity(), &cfg).unwrap();
    assert!(slips.displacement_m > 0.05 && !slips.success, "{slips:?}");
}

#[test]
fn sim_without_contact_the_object_falls_freely() {
    let cfg = SimConfig::default();
    let far = cuboid([1.0; 3], [1.1; 3]);
    let r = simulate(&far, &l_block(), &Isometry3::translation(0.0, 0.0, 0.5), &cfg).unwrap();
    // 0.10506 m: rapier's 4 substeps a step; 0.5 g t² = 0.10432 m; one Euler step a step
    // (pybullet) 0.10729 m.
    let expected = free_fall(&cfg);
    assert!((r.displacement_m - expected).abs() < 1e-4, "{} vs {expected}", r.displacement_m);
    let t = cfg.steps as f64 * cfg.timestep_s;
    assert!((r.displacement_m - 0.5 * 9.81 * t * t).abs() < 1e-3);
    assert!(!r.success);
    let (lo, hi) = (r.final_world_from_object.translation.vector, Vector3::new(0.0, 0.0, 0.5 - expected));
    assert!((lo - hi).norm() < 1e-4 && r.final_world_from_object.rotation.angle() < 1e-6, "{r:?}");
}

#[test]
fn sim_object_on_tilted_fingers_slides_when_friction_is_below_the_slope() {
    // A 4 × 4 × 2 cm block lies across two straight fingers (1.5 cm wide, 16 cm long, 3 cm
    // apart) tilted 40° about y. It slides iff μ < tan 40° = 0.84: with μ = 0.2 it accelerates
    // at g (sin θ − μ cos θ) = 0.49 g along the slope, half the free-fall distance (5.1 cm;
    // rapier gives it within 0.1 %, the test allows 3 %):
    // clearly above the 3 cm threshold, clearly below free fall (the fingers carry it).
    // With the default μ = 3 it stays. A stable-looking two-finger support that is not.
    let theta = 40f64.to_radians();
    let tilt = Isometry3::rotation(Vector3::y() * -theta);
    let finger = |y: f64| cuboid([-0.12, y - 0.0075, -0.015], [0.04, y + 0.0075, 0.0]);
    let fingers = transformed(&merge(&[finger(-0.015), finger(0.015)]), &tilt);
    let block = cuboid([-0.02, -0.02, 0.0], [0.02, 0.02, 0.02]);
    let pose = tilt * Isometry3::translation(0.0, 0.0, 0.0001);
    let obj = SimObject::new(&block, 16).unwrap();
    let cfg = SimConfig { friction: 0.2, ..Default::default() };
    let r = simulate_with(&obj, &SimHand::mesh(&fingers).unwrap(), &pose, &cfg).unwrap();
    let expected = free_fall(&cfg) * (theta.sin() - 0.2 * theta.cos());
    assert!((r.displacement_m - expected).abs() < 0.03 * expected, "{} vs {expected}", r.displacement_m);
    assert!(r.displacement_m > cfg.success_threshold_m + 0.01 && !r.success);
    // It moved down the slope (−x of the tilted frame), not straight down.
    let moved = r.final_world_from_object.translation.vector - pose.translation.vector;
    let slope = tilt.rotation * -Vector3::x();
    assert!(moved.normalize().dot(&slope) > 0.99, "{moved:?}");
    let stays = simulate_with(&obj, &SimHand::mesh(&fingers).unwrap(), &pose, &SimConfig::default()).unwrap();
    assert!(stays.displacement_m < 0.002 && stays.success, "{stays:?}");
}

#[test]
fn sim_decomposes_a_concave_object_into_pieces_that_fill_it() {
    let l = l_block();
    let obj = SimObject::new(&l, 16).unwrap();
    assert!(obj.decomposed() && obj.hulls() > 1 && obj.hulls() <= 16, "{obj:?}");
    // Centre of mass of the two boxes (volumes 2.4e-5 and 1.6e-5 m³).
    let com = (Vector3::new(0.0, 0.0, -0.02) * 2.4 + Vector3::new(-0.02, 0.0, 0.01) * 1.6) / 4.0;
    assert!((obj.local_center_of_mass() - com).norm() < 5e-4, "{:?}", obj.local_center_of_mass());
    // The pieces' volume is the mesh's (malformed hulls once gave one piece 29 % more).
    let (pieces, mesh) = (obj.shape.mass_properties(1.0).mass() as f64, l.signed_volume());
    assert!((pieces - mesh).abs() < 0.02 * mesh, "{pieces} vs {mesh}");
    // The pieces fill the L, not its hull: the empty corner stays empty.
    let inside = |p: [f32; 3]| obj.shape.as_composite_shape().is_some() && obj.shape.contains_point(&Pose::IDENTITY, Vector::from(p));
    assert!(inside([-0.02, 0.0, 0.01]) && inside([0.02, 0.0, -0.02]) && !inside([0.015, 0.0, 0.015]));
    // Frictionless fingertips 1 mm off the flat sides of the upright: it falls past them as
    // if free (the pieces do not stick out of the surface).
    let w = 0.011;
    let pads = merge(&[cuboid([-0.03, -w - 0.01, -0.005], [-0.01, -w, 0.005]), cuboid([-0.03, w, -0.005], [-0.01, w + 0.01, 0.005])]);
    let cfg = SimConfig { friction: 0.0, ..Default::default() };
    let r = simulate_with(&obj, &SimHand::mesh(&pads).unwrap(), &Isometry3::identity(), &cfg).unwrap();
    assert!((r.displacement_m - free_fall(&cfg)).abs() < 1e-3, "{r:?}");
}

#[test]
fn sim_is_deterministic() {
    let cube = cuboid([-0.02; 3], [0.02; 3]);
    let w = 0.0195;
    let pads = merge(&[cuboid([-w - 0.01, -0.005, -0.012], [-w, 0.005, -0.002]), cuboid([w, -0.004, -0.011], [w + 0.01, 0.006, 0.0])]);
    let pose = Isometry3::from_parts(Translation3::new(0.1, 0.2, 0.3), UnitQuaternion::from_euler_angles(0.05, -0.03, 0.4));
    let hand = transformed(&pads, &pose);
    let a = simulate(&hand, &cube, &pose, &SimConfig::default()).unwrap();
    let b = simulate(&hand, &cube, &pose, &SimConfig::default()).unwrap();
    assert_eq!(a, b);
}

#[test]
fn sim_inverted_hand_mesh_is_flipped() {
    // A cube resting on a plate whose triangles face inward: flipped, it still holds the cube.
    let cube = cuboid([-0.02; 3], [0.02; 3]);
    let mut plate = cuboid([-0.05, -0.05, -0.03], [0.05, 0.05, -0.02]);
    for t in &mut plate.triangles {
        t.swap(1, 2);
    }
    assert!(plate.signed_volume() < 0.0);
    let r = simulate(&plate, &cube, &Isometry3::identity(), &SimConfig::default()).unwrap();
    assert!(r.displacement_m < 1e-3, "{r:?}");
}

#[test]
fn sim_convex_piece_hands_match_the_mesh_on_the_simple_scenes() {
    // Boxes only: at a 4 mm cell most patches are flat and get their 1 mm of thickness.
    let cube = cuboid([-0.02; 3], [0.02; 3]);
    let obj = SimObject::new(&cube, 16).unwrap();
    let w = 0.019;
    let pads = merge(&[cuboid([-w - 0.01, -0.005, -0.005], [-w, 0.005, 0.005]), cuboid([w, -0.005, -0.005], [w + 0.01, 0.005, 0.005])]);
    for cell in [0.004, HAND_CELL_M] {
        let hand = SimHand::convex_pieces(&pads, None, cell).unwrap();
        let held = simulate_with(&obj, &hand, &Isometry3::identity(), &SimConfig::default()).unwrap();
        assert!(held.displacement_m < 0.001, "cell {cell}: {held:?}");
    }
    let theta = 40f64.to_radians();
    let tilt = Isometry3::rotation(Vector3::y() * -theta);
    let finger = |y: f64| cuboid([-0.12, y - 0.0075, -0.015], [0.04, y + 0.0075, 0.0]);
    let fingers = transformed(&merge(&[finger(-0.015), finger(0.015)]), &tilt);
    let labels: Vec<u32> = (0..fingers.vertices.len() as u32).map(|v| v / 8).collect();
    let hand = SimHand::convex_pieces(&fingers, Some(&labels), 0.01).unwrap();
    assert!(hand.pieces() > 2);
    let block = SimObject::new(&cuboid([-0.02, -0.02, 0.0], [0.02, 0.02, 0.02]), 16).unwrap();
    let pose = tilt * Isometry3::translation(0.0, 0.0, 0.0001);
    let cfg = SimConfig { friction: 0.2, ..Default::default() };
    let r = simulate_with(&block, &hand, &pose, &cfg).unwrap();
    let expected = free_fall(&cfg) * (theta.sin() - 0.2 * theta.cos());
    assert!((r.displacement_m - expected).abs() < 0.03 * expected, "{} vs {expected}", r.displacement_m);
}

#[test]
fn sim_rejects_bad_inputs() {
    let cube = cuboid([-0.02; 3], [0.02; 3]);
    let hand = cuboid([0.1; 3], [0.2; 3]);
    let id = Isometry3::identity();
    let cfg = SimConfig::default();
    let err = |r: Result<SimResult, CoreError>| match r {
        Err(CoreError::Sim { what, reason }) => format!("{what}: {reason}"),
        other => panic!("expected an error, got {other:?}"),
    };
    assert!(err(simulate(&TriMesh::default(), &cube, &id, &cfg)).starts_with("hand mesh: empty"));
    assert!(err(simulate(&hand, &TriMesh::default(), &id, &cfg)).starts_with("object mesh: empty"));
    let mut nan = cube.clone();
    nan.vertices[3][1] = f64::NAN;
    assert!(err(simulate(&hand, &nan, &id, &cfg)).contains("NaN"));
    assert!(err(simulate(&nan, &cube, &id, &cfg)).starts_with("hand mesh"));
    let mut bad_index = cube.clone();
    bad_index.triangles[0][0] = 99;
    assert!(err(simulate(&hand, &bad_index, &id, &cfg)).contains("indexes past"));
    let flat = TriMesh { vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], triangles: vec![[0, 1, 2]] };
    assert!(err(simulate(&hand, &flat, &id, &cfg)).starts_with("object mesh"));
    let pose = Isometry3::translation(f64::INFINITY, 0.0, 0.0);
    assert!(err(simulate(&hand, &cube, &pose, &cfg)).starts_with("object pose"));
    let hand_err = |r: Result<SimHand, CoreError>| match r {
        Err(CoreError::Sim { what, reason }) => format!("{what}: {reason}"),
        other => panic!("expected an error, got {other:?}"),
    };
    assert!(hand_err(SimHand::convex_pieces(&hand, Some(&[0, 1]), 0.01)).contains("2 labels for 8 vertices"));
    assert!(hand_err(SimHand::convex_pieces(&hand, None, 0.0)).contains("cell size"));
    assert!(hand_err(SimHand::mesh(&TriMesh::default())).starts_with("hand mesh: empty"));
    for bad in [
        SimConfig { timestep_s: 0.0, ..cfg.clone() },
        SimConfig { steps: 0, ..cfg.clone() },
        SimConfig { friction: f64::NAN, ..cfg.clone() },
        SimConfig { object_mass_kg: -1.0, ..cfg.clone() },
        SimConfig { gravity_m_s2: [0.0, 0.0, f64::INFINITY], ..cfg.clone() },
        SimConfig { success_threshold_m: -0.1, ..cfg.clone() },
        SimConfig { max_convex_hulls: 0, ..cfg.clone() },
    ] {
        assert!(err(simulate(&hand, &cube, &id, &bad)).starts_with("config"), "{bad:?}");
    }
}
