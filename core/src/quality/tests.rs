use super::*;
use crate::mesh::TriMesh;
use nalgebra::{Isometry3, Rotation3};

fn contact(point: [f64; 3], normal: [f64; 3]) -> Contact {
    Contact { point: Vector3::from(point), normal: Vector3::from(normal).normalize(), depth_m: 0.0, part: 0 }
}

/// Exact ε by enumerating every hyperplane through six wrenches and keeping the facets (all
/// wrenches on one side): the reference the fast search is checked against.
fn brute_force(w: &[Vector6<f64>]) -> f64 {
    let n = w.len();
    let mut best = f64::INFINITY;
    let mut any = false;
    let mut idx = [0usize; 6];
    fn rec(start: usize, depth: usize, n: usize, idx: &mut [usize; 6], f: &mut dyn FnMut(&[usize; 6])) {
        if depth == 6 {
            f(idx);
            return;
        }
        for i in start..n {
            idx[depth] = i;
            rec(i + 1, depth + 1, n, idx, f);
        }
    }
    rec(0, 0, n, &mut idx, &mut |s| {
        let Some(u) = hyperplane(s.map(|k| &w[k])) else { return };
        let mut e = u.dot(&w[s[0]]);
        let above = w.iter().filter(|x| x.dot(&u) > e + 1e-9).count();
        let below = w.iter().filter(|x| x.dot(&u) < e - 1e-9).count();
        if above > 0 && below > 0 {
            return;
        }
        if above > 0 {
            e = -e;
        }
        any = true;
        best = best.min(e);
    });
    if !any { 0.0 } else { best.max(0.0) }
}

fn sphere_point(rng: &mut Lcg) -> Vector3<f64> {
    Vector3::new(rng.gauss(1.0), rng.gauss(1.0), rng.gauss(1.0)).normalize()
}

#[test]
fn fewer_than_three_point_contacts_are_not_force_closure() {
    let cfg = QualityConfig::default();
    let c = Vector3::zeros();
    assert_eq!(epsilon(&[], &c, 0.05, &cfg), 0.0);
    assert_eq!(epsilon(&[contact([0.05, 0.0, 0.0], [1.0, 0.0, 0.0])], &c, 0.05, &cfg), 0.0);
    // Two antipodal hard-finger contacts cannot resist a torque about the line between them.
    let pinch = [contact([0.05, 0.0, 0.0], [1.0, 0.0, 0.0]), contact([-0.05, 0.0, 0.0], [-1.0, 0.0, 0.0])];
    assert!(epsilon(&pinch, &c, 0.05, &cfg) < 1e-9);
}

#[test]
fn contacts_on_one_side_are_not_force_closure_and_opposing_ones_are() {
    let cfg = QualityConfig::default();
    let c = Vector3::zeros();
    let one_side: Vec<Contact> = (0..4)
        .map(|k| {
            let a = k as f64 * 0.3;
            contact([0.05 * a.cos(), 0.05 * a.sin(), 0.0], [a.cos(), a.sin(), 0.0])
        })
        .collect();
    assert_eq!(epsilon(&one_side, &c, 0.05, &cfg), 0.0);
    let tripod: Vec<Contact> = (0..3)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 3.0;
            contact([0.05 * a.cos(), 0.05 * a.sin(), 0.0], [a.cos(), a.sin(), 0.0])
        })
        .collect();
    let e = epsilon(&tripod, &c, 0.05, &cfg);
    assert!(e > 0.01, "a tripod round a ball is force closure, ε = {e}");
    // Friction is what holds it: without friction three point contacts never close.
    let frictionless = QualityConfig { friction: 0.0, ..cfg };
    assert_eq!(epsilon(&tripod, &c, 0.05, &frictionless), 0.0);
}

#[test]
fn matches_brute_force_facet_enumeration() {
    let mut rng = Lcg::new(7);
    let mut closed = 0;
    for case in 0..40 {
        let k = 3 + case % 2;
        let cfg = QualityConfig { friction: 0.3 + 0.7 * rng.uniform(), cone_edges: if k == 3 { 4 } else { 3 }, ..QualityConfig::default() };
        let contacts: Vec<Contact> = (0..k)
            .map(|_| {
                let p = sphere_point(&mut rng) * 0.04;
                let n = (p.normalize() + Vector3::new(rng.gauss(0.3), rng.gauss(0.3), rng.gauss(0.3))).normalize();
                Contact { point: p, normal: n, depth_m: 0.0, part: 0 }
            })
            .collect();
        let com = Vector3::new(rng.gauss(0.005), rng.gauss(0.005), rng.gauss(0.005));
        let w = wrenches(&contacts, &com, 0.04, &cfg);
        let exact = brute_force(&w);
        let fast = epsilon_of_wrenches(&w);
        assert!((fast - exact).abs() <= 1e-6 + 1e-3 * exact, "case {case}: fast {fast}, exact {exact}");
        closed += usize::from(exact > 0.0);
    }
    // Both outcomes are exercised.
    assert!((8..=32).contains(&closed), "{closed} of 40 sets are force closure");
}

#[test]
fn hand_contacts_group_by_part_and_cell_on_a_box() {
    let cube = TriMesh::cuboid([-0.0275; 3], [0.0275; 3]);
    let solid = Solid::new(&cube, Isometry3::identity()).expect("solid");
    // Two parts pressing on opposite faces, 1 mm deep and 1 mm off, and one far vertex.
    let verts = vec![
        Vector3::new(0.0265, 0.0, 0.0),
        Vector3::new(0.0285, 0.001, 0.0),
        Vector3::new(-0.0285, 0.0, 0.0),
        Vector3::new(0.0, 0.0, 0.2),
    ];
    let parts = [1, 1, 2, 3];
    let cfg = QualityConfig::default();
    let cs = hand_contacts(&solid, &verts, &parts, &cfg);
    assert_eq!(cs.len(), 2, "{cs:?}");
    assert_eq!(cs[0].part, 1);
    assert!((cs[0].depth_m - 0.001).abs() < 1e-6, "deepest vertex of the cell: {:?}", cs[0]);
    assert!((cs[0].normal - Vector3::x()).norm() < 1e-6);
    assert!((cs[0].point.x - 0.0275).abs() < 1e-6);
    assert_eq!(cs[1].part, 2);
    assert!((cs[1].normal + Vector3::x()).norm() < 1e-6);
    assert!((cs[1].depth_m + 0.001).abs() < 1e-6);
}

#[test]
fn a_wrap_of_a_box_is_force_closure_and_a_palm_alone_is_not() {
    let cube = TriMesh::cuboid([-0.03; 3], [0.03; 3]);
    let solid = Solid::new(&cube, Isometry3::identity()).expect("solid");
    let mut verts = Vec::new();
    let mut parts = Vec::new();
    for (i, y) in [-0.02, 0.0, 0.02].iter().enumerate() {
        verts.push(Vector3::new(0.0295, *y, 0.01));
        parts.push(i as u32);
        verts.push(Vector3::new(-0.0295, *y, -0.01));
        parts.push(10 + i as u32);
    }
    let q = grasp_quality(&solid, &Vector3::zeros(), &verts, &parts, &QualityConfig::default());
    assert_eq!(q.contacts.len(), 6);
    assert!(q.epsilon > 0.01, "{}", q.epsilon);
    assert!((q.torque_length_m - 0.03 * 3f64.sqrt()).abs() < 1e-9);
    let palm: Vec<usize> = (0..6).filter(|i| i % 2 == 0).collect();
    let pv: Vec<Vector3<f64>> = palm.iter().map(|&i| verts[i]).collect();
    let pp: Vec<u32> = palm.iter().map(|&i| parts[i]).collect();
    assert_eq!(grasp_quality(&solid, &Vector3::zeros(), &pv, &pp, &QualityConfig::default()).epsilon, 0.0);
}

#[test]
fn a_pressed_pinch_is_force_closure_and_two_point_contacts_are_not() {
    // Two pads pressed 1.5 mm into opposite faces of a box: each pad's patch spans several
    // cells, so together they resist torsion about the line between them.
    let cube = TriMesh::cuboid([-0.02; 3], [0.02; 3]);
    let solid = Solid::new(&cube, Isometry3::identity()).expect("solid");
    let mut verts = Vec::new();
    let mut parts = Vec::new();
    for (part, x) in [(1u32, 0.0185), (2, -0.0185)] {
        for (dy, dz) in [(0.006, 0.006), (0.014, 0.006), (0.006, 0.014), (0.014, 0.014)] {
            verts.push(Vector3::new(x, dy, dz));
            parts.push(part);
        }
    }
    let cfg = QualityConfig::default();
    let q = grasp_quality(&solid, &Vector3::zeros(), &verts, &parts, &cfg);
    assert_eq!(q.contacts.len(), 8);
    assert!(q.epsilon > 0.005, "{}", q.epsilon);
    let coarse = QualityConfig { cell_m: 0.05, ..cfg };
    assert!(grasp_quality(&solid, &Vector3::zeros(), &verts, &parts, &coarse).epsilon < 1e-9);
}

#[test]
fn config_validation_names_the_field() {
    let bad = QualityConfig { cone_edges: 2, ..QualityConfig::default() };
    assert_eq!(bad.validate().unwrap_err().field, "cone_edges");
    let bad = QualityConfig { friction: f64::NAN, ..QualityConfig::default() };
    assert_eq!(bad.validate().unwrap_err().field, "friction");
    assert!(QualityConfig::default().validate().is_ok());
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
    /// ε does not depend on where the grasp is (moving contacts and centre together), hardly on
    /// its orientation, and
    /// does not fall when friction rises (the narrower cones lie inside the wider ones).
    #[test]
    fn invariant_under_rigid_motion_and_monotone_in_friction(
        seed in 0u64..1000,
        angle in -3.0f64..3.0,
        shift in proptest::array::uniform3(-0.5f64..0.5),
    ) {
        let mut rng = Lcg::new(seed);
        let contacts: Vec<Contact> = (0..4)
            .map(|_| {
                let p = sphere_point(&mut rng) * 0.04;
                Contact { point: p, normal: p.normalize(), depth_m: 0.0, part: 0 }
            })
            .collect();
        // Cone tangents are built from the x axis unless a normal is nearly along it.
        proptest::prop_assume!(contacts.iter().all(|c| c.normal.x.abs() < 0.9));
        let cfg = QualityConfig::default();
        let e0 = epsilon(&contacts, &Vector3::zeros(), 0.04, &cfg);
        // About x, the axis the cone tangents are built from: the edges turn with the grasp.
        let r = Rotation3::from_axis_angle(&Vector3::x_axis(), angle);
        let t = Vector3::from(shift);
        let moved: Vec<Contact> = contacts.iter().map(|c| Contact { point: r * c.point + t, normal: r * c.normal, ..c.clone() }).collect();
        let e1 = epsilon(&moved, &t, 0.04, &cfg);
        let shifted: Vec<Contact> = contacts.iter().map(|c| Contact { point: c.point + t, ..c.clone() }).collect();
        let e2 = epsilon(&shifted, &t, 0.04, &cfg);
        proptest::prop_assert!((e0 - e2).abs() <= 1e-6 + 1e-3 * e0, "shifted: {} vs {}", e0, e2);
        // The search is an upper bound, usually within a few per cent at 8 cone edges, but a
        // local minimum can leave it higher: 0.0257 against 0.0339 for seed 452 (decision 0028).
        proptest::prop_assert!((e0 - e1).abs() <= 0.003 + 0.3 * e0, "rotated: {} vs {}", e0, e1);
        let wider = epsilon(&contacts, &Vector3::zeros(), 0.04, &QualityConfig { friction: 0.9, ..cfg });
        proptest::prop_assert!(wider + 1e-6 >= e0, "μ 0.9: {} < μ 0.5: {}", wider, e0);
    }
}
