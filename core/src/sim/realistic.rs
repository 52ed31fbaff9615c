use super::*;
use crate::hand::open::open_hand_cached;
use hoiprior_schemas::Side;

/// The benchmark's grasp: the open default hand round a standing can (r 3 cm, h 12 cm).
/// Pressing 1 mm in, it holds the can against gravity along the can's axis (friction only);
/// stopped 4 mm short, the can slides out. Both hand colliders agree.
#[test]
fn sim_open_hand_power_grasp_holds_a_can_and_a_loose_one_does_not() {
    let hand = open_hand_cached(Side::Right);
    let labels = skinned_parts(hand);
    let cfg = SimConfig::default();
    for (squeeze, holds) in [(0.001, true), (-0.004, false)] {
        let g = grasp_fixture::can_grasp(hand, 0.03, 0.12, squeeze);
        assert!(g.touching >= 4, "{}", g.touching);
        let obj = SimObject::new(&g.can, cfg.max_convex_hulls).unwrap();
        let mesh = simulate_with(&obj, &SimHand::mesh(&g.hand).unwrap(), &g.world_from_can, &cfg).unwrap();
        let pieces = SimHand::convex_pieces(&g.hand, Some(&labels), HAND_CELL_M).unwrap();
        assert!(pieces.pieces() > 100, "{pieces:?}");
        let fast = simulate_with(&obj, &pieces, &g.world_from_can, &cfg).unwrap();
        for r in [&mesh, &fast] {
            assert_eq!(r.success, holds, "squeeze {squeeze}: {r:?}");
            if holds {
                assert!(r.displacement_m < 0.01, "{r:?}");
            } else {
                assert!(r.displacement_m > 0.08, "{r:?}");
            }
        }
    }
}

/// The same power grasp, pressing 1 mm in, under the strict protocol: held against gravity along
/// the can's axis (GraspTTA's test) and toward the palm, it lets the can slide out toward the
/// wrist (−x) and sideways: the fingers stop at first touch and do not wrap past its middle.
#[test]
fn sim_strict_rejects_the_power_grasp_that_holds_only_along_the_can_axis() {
    let hand = open_hand_cached(Side::Right);
    let labels = skinned_parts(hand);
    let g = grasp_fixture::can_grasp(hand, 0.03, 0.12, 0.001);
    let tta = simulate_grasp(&g.hand, &labels, &g.can, &g.world_from_can, &SimConfig::default()).unwrap();
    assert!(tta.success, "{tta:?}");
    let r = simulate_grasp_strict(&g.hand, &labels, &g.can, &g.world_from_can, &SimConfig::strict()).unwrap();
    assert!(!r.holds && r.failed_directions.contains(&1), "{r:?}");
    assert!(r.displacements_m[1] > 0.1 && r.displacements_m[0] < 0.01, "{r:?}");
}
