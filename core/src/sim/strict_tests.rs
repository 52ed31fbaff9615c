use super::tests::{cuboid, merge};
use super::*;

/// Two 2 × 2 cm pads on the ±x sides of the 4 cm cube centred at the origin, their faces at
/// `±(0.02 − squeeze)` (a positive `squeeze` presses them in).
fn pads(squeeze: f64) -> TriMesh {
    let w = 0.02 - squeeze;
    merge(&[cuboid([-w - 0.01, -0.01, -0.01], [-w, 0.01, 0.01]), cuboid([w, -0.01, -0.01], [w + 0.01, 0.01, 0.01])])
}

fn cube() -> TriMesh {
    cuboid([-0.02; 3], [0.02; 3])
}

/// Displacement after `steps` steps of 1/240 s falling freely (rapier's 4 substeps a step).
fn free_fall(steps: usize) -> f64 {
    let n = (4 * steps) as f64;
    let h = 1.0 / 240.0 / 4.0;
    9.81 * h * h * n * (n + 1.0) / 2.0
}

#[test]
fn sim_strict_config_states_the_protocol_and_leaves_the_default_alone() {
    let s = SimConfig::strict();
    assert_eq!((s.steps, s.timestep_s, s.friction, s.object_mass_kg, s.success_threshold_m), (240, 1.0 / 240.0, 0.5, 1.0, 0.03));
    assert!((0.5..=1.0).contains(&STRICT_FRICTION));
    assert!(s.steps as f64 * s.timestep_s >= 1.0);
    for d in STRICT_GRAVITY_DIRECTIONS {
        assert!((d.iter().map(|c| c * c).sum::<f64>().sqrt() - 9.81).abs() < 1e-12);
    }
    let d = SimConfig::default();
    assert_eq!((d.steps, d.timestep_s, d.friction, d.object_mass_kg, d.gravity_m_s2), (35, 1.0 / 240.0, 3.0, 1.0, [0.0, 0.0, -9.81]));
    assert_eq!((d.success_threshold_m, d.max_convex_hulls), (0.03, 16));
}

#[test]
fn sim_strict_squeezing_pinch_holds_in_every_direction() {
    let obj = SimObject::new(&cube(), 16).unwrap();
    for hand in [SimHand::mesh(&pads(0.001)).unwrap(), SimHand::convex_pieces(&pads(0.001), None, HAND_CELL_M).unwrap()] {
        let r = simulate_strict_with(&obj, &hand, &Isometry3::identity(), &SimConfig::strict()).unwrap();
        assert!(r.holds && r.failed_directions.is_empty(), "{r:?}");
        assert!(r.max_displacement_m < 0.005, "{r:?}");
        assert_eq!((r.steps, r.hulls), (240, 1));
    }
}

#[test]
fn sim_strict_open_pinch_fails_where_nothing_holds_the_object() {
    // Pads 5 mm off the sides: along ±x the cube falls 5 mm onto a pad and stops there; along
    // y and z it falls for the whole second (4.9 m free; 4.84 m upward, where rapier's
    // speculative contacts with the pads' edges brake it a little).
    let obj = SimObject::new(&cube(), 16).unwrap();
    let r = simulate_strict_with(&obj, &SimHand::mesh(&pads(-0.005)).unwrap(), &Isometry3::identity(), &SimConfig::strict()).unwrap();
    assert!(!r.holds);
    assert_eq!(r.failed_directions, vec![2, 3, 4, 5], "{r:?}");
    for d in 2..6 {
        assert!(r.displacements_m[d] > 4.5 && r.displacements_m[d] <= free_fall(240) + 1e-3, "{r:?}");
    }
    for d in 0..2 {
        assert!(r.displacements_m[d] > 0.004 && r.displacements_m[d] < 0.01, "{r:?}");
    }
    assert_eq!(r.max_displacement_m, r.displacements_m.iter().copied().fold(0.0, f64::max));
}

#[test]
fn sim_strict_fails_a_grasp_that_only_cradles_the_object_from_below() {
    // A cube resting on a plate: GraspTTA's −z gravity finds it held; the strict protocol does
    // not (it falls off sideways and upward in the other five directions).
    let plate = cuboid([-0.05, -0.05, -0.03], [0.05, 0.05, -0.0199]);
    let pose = Isometry3::translation(0.2, -0.1, 0.8);
    let hand = TriMesh { vertices: plate.vertices.iter().map(|v| [v[0] + 0.2, v[1] - 0.1, v[2] + 0.8]).collect(), ..plate };
    let obj = SimObject::new(&cube(), 16).unwrap();
    let h = SimHand::mesh(&hand).unwrap();
    let tta = simulate_with(&obj, &h, &pose, &SimConfig::default()).unwrap();
    assert!(tta.success && tta.displacement_m < 0.001, "{tta:?}");
    let r = simulate_strict_with(&obj, &h, &pose, &SimConfig::strict()).unwrap();
    assert!(!r.holds, "{r:?}");
    assert_eq!(r.failed_directions, vec![0, 1, 2, 3, 4], "{r:?}");
    assert!(r.displacements_m[5] < 0.001, "{r:?}");
}

#[test]
fn sim_strict_is_deterministic_and_matches_single_runs() {
    let obj = SimObject::new(&cube(), 16).unwrap();
    let hand = SimHand::convex_pieces(&pads(0.0005), None, HAND_CELL_M).unwrap();
    let pose = Isometry3::rotation(Vector3::new(0.02, -0.01, 0.03));
    let cfg = SimConfig::strict();
    let a = simulate_strict_with(&obj, &hand, &pose, &cfg).unwrap();
    let b = simulate_strict_with(&obj, &hand, &pose, &cfg).unwrap();
    assert_eq!(a, b);
    // Each direction is one ordinary simulation with gravity turned that way.
    let one = simulate_with(&obj, &hand, &pose, &SimConfig { gravity_m_s2: STRICT_GRAVITY_DIRECTIONS[3], ..cfg.clone() }).unwrap();
    assert_eq!(one.displacement_m, a.displacements_m[3]);
    // The mesh-level entry point gives the same as preparing both sides by hand.
    let labels = vec![0u32; pads(0.0005).vertices.len()];
    let hand = SimHand::convex_pieces(&pads(0.0005), Some(&labels), HAND_CELL_M).unwrap();
    let c = simulate_strict_with(&obj, &hand, &pose, &cfg).unwrap();
    assert_eq!(simulate_grasp_strict(&pads(0.0005), &labels, &cube(), &pose, &cfg).unwrap(), c);
}

#[test]
fn sim_strict_rejects_bad_inputs() {
    let err = |r: Result<StrictResult, CoreError>| match r {
        Err(CoreError::Sim { what, reason }) => format!("{what}: {reason}"),
        other => panic!("expected an error, got {other:?}"),
    };
    let (hand, object) = (pads(0.001), cube());
    let labels = vec![0u32; hand.vertices.len()];
    let id = Isometry3::identity();
    let cfg = SimConfig::strict();
    let zero = SimConfig { gravity_m_s2: [0.0; 3], ..cfg.clone() };
    assert!(err(simulate_grasp_strict(&hand, &labels, &object, &id, &zero)).contains("non-zero magnitude"));
    assert!(err(simulate_grasp_strict(&hand, &labels, &object, &id, &SimConfig { steps: 0, ..cfg.clone() })).starts_with("config: steps"));
    assert!(err(simulate_grasp_strict(&hand, &labels, &object, &id, &SimConfig { friction: -1.0, ..cfg.clone() })).starts_with("config"));
    assert!(err(simulate_grasp_strict(&hand, &labels[1..], &object, &id, &cfg)).contains("labels for"));
    assert!(err(simulate_grasp_strict(&hand, &labels, &TriMesh::default(), &id, &cfg)).starts_with("object mesh: empty"));
    let nan = Isometry3::translation(0.0, f64::NAN, 0.0);
    assert!(err(simulate_grasp_strict(&hand, &labels, &object, &nan, &cfg)).starts_with("object pose"));
}

#[test]
fn sim_pieces_and_mass_properties_are_what_rapier_simulates() {
    let obj = SimObject::new(&cube(), 16).unwrap();
    let pieces = obj.piece_vertices();
    assert_eq!(pieces.len(), 1);
    assert_eq!(pieces[0].len(), 8);
    assert!(pieces[0].iter().all(|p| p.iter().all(|c| (c.abs() - 0.02).abs() < 1e-7)), "{pieces:?}");
    let m = obj.mass_properties(2.0);
    // Solid cube of side a: I = m a² / 6 about each axis.
    let i = 2.0 * 0.04 * 0.04 / 6.0;
    assert!(m.center_of_mass.iter().all(|c| c.abs() < 1e-7), "{m:?}");
    for r in 0..3 {
        assert!((m.principal_inertia[r] - i).abs() < 1e-3 * i, "{m:?}");
        for c in 0..3 {
            assert!((m.inertia[r][c] - if r == c { i } else { 0.0 }).abs() < 1e-3 * i, "{m:?}");
        }
    }
    // The hand's pieces sit where the hand is (world frame), inside its bounding box.
    let offset = Vector3::new(0.3, -0.2, 1.0);
    let p = pads(0.001);
    let moved = TriMesh { vertices: p.vertices.iter().map(|v| [v[0] + offset.x, v[1] + offset.y, v[2] + offset.z]).collect(), ..p };
    let hand = SimHand::convex_pieces(&moved, None, 0.01).unwrap();
    let hv = hand.piece_vertices().unwrap();
    assert_eq!(hv.len(), hand.pieces());
    let (lo, hi) = moved.bbox().unwrap();
    assert!(hv.iter().flatten().all(|v| (0..3).all(|a| v[a] > lo[a] - 1e-6 && v[a] < hi[a] + 1e-6)));
    assert!(SimHand::mesh(&moved).unwrap().piece_vertices().is_none());
    // A decomposed object: pieces in the object frame, within its bounding box.
    let l = merge(&[cuboid([-0.03, -0.01, -0.03], [0.03, 0.01, -0.01]), cuboid([-0.03, -0.01, -0.01], [-0.01, 0.01, 0.03])]);
    let lobj = SimObject::new(&l, 16).unwrap();
    assert_eq!(lobj.piece_vertices().len(), lobj.hulls());
}
