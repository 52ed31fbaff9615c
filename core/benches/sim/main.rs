//! Simulation-displacement benchmark, single core: the open default hand (21 688 triangles) in
//! power grasps round a can (a convex cylinder, 960 triangles) and round a mug (the same
//! cylinder with a handle: concave, a marching-tetrahedra mesh, decomposed), default protocol
//! (35 steps of 1/240 s, friction 3, 1 kg). Four grasps: the digits pressing 0.5, 1 and 1.5 mm
//! into the can (they hold) and stopping 4 mm short (it slides out).
//!
//! Reported, as medians: the object's preparation (hull or decomposition, once per object), the
//! hand collider's build (once per grasp) and the whole grasp (hand build + simulation), for both
//! hand colliders: convex pieces ([`SimHand::convex_pieces`], split by bone) and the triangle
//! mesh ([`SimHand::mesh`]).
//!
//! Also the strict protocol ([`SimConfig::strict`]: six gravity directions, 240 steps each) on
//! the same grasps with the convex-piece hand, and its cost against the GraspTTA protocol's.
//!
//! Run: `cargo bench -p hoiprior-core --bench sim --profile dev`. Prints a table and one JSON line.

use hoiprior_core::hand::open::open_hand;
use hoiprior_core::hand::{HandModel, HandPose, SkinnedHand};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::sim::{
    HAND_CELL_M, SimConfig, SimHand, SimObject, SimResult, StrictResult, simulate_strict_with, simulate_with, skinned_parts,
};
use hoiprior_schemas::Side;
use nalgebra::{Isometry3, Translation3, Vector3};
use std::time::Instant;

mod grasp;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median seconds of `reps` runs of `f`, and its last result.
fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut times = Vec::with_capacity(reps);
    let mut last = None;
    for _ in 0..reps {
        let t = Instant::now();
        let r = f();
        times.push(t.elapsed().as_secs_f64());
        last = Some(r);
    }
    (median(times), last.expect("reps > 0"))
}

/// The can with a handle (a torus ring on its side), closed mesh at `pitch`.
fn mug(radius: f64, height: f64, pitch: f64) -> TriMesh {
    let f = |p: &Vector3<f64>| {
        let body = hoiprior_core::sdf::z_cylinder(p, 0.0, 0.0, radius, -height / 2.0, height / 2.0);
        let handle = hoiprior_core::sdf::torus(p, &Vector3::new(-radius, 0.0, 0.0), &Vector3::x(), &Vector3::z(), 0.025, 0.006);
        body.min(handle)
    };
    let lo = Vector3::new(-radius - 0.04, -radius - 0.01, -height / 2.0 - 0.01);
    let hi = Vector3::new(radius + 0.01, radius + 0.01, height / 2.0 + 0.01);
    let (v, triangles) = hoiprior_core::mesh::marching_tetrahedra(f, lo, hi, pitch);
    TriMesh { vertices: v.iter().map(|p| [p.x, p.y, p.z]).collect(), triangles }
}

struct Row {
    object: &'static str,
    triangles: usize,
    hulls: usize,
    prepare_s: f64,
    pieces_s: f64,
    mesh_s: f64,
    pieces: Vec<SimResult>,
    mesh: Vec<SimResult>,
    /// Strict protocol, convex-piece hand: median seconds per grasp (hand build included) and
    /// the results.
    strict_s: f64,
    strict: Vec<StrictResult>,
}

fn verdicts(rs: &[SimResult]) -> String {
    rs.iter().map(|r| format!("{:.2}{}", r.displacement_m * 100.0, if r.success { "" } else { "✗" })).collect::<Vec<_>>().join(" ")
}

fn main() {
    let cfg = SimConfig::default();
    let t = Instant::now();
    let hand = open_hand(Side::Right);
    let hand_model_s = t.elapsed().as_secs_f64();
    let labels = skinned_parts(&hand);
    let (radius, height) = (0.03, 0.12);
    let squeezes = [0.0005, 0.001, 0.0015, -0.004];
    let grasps: Vec<grasp::CanGrasp> = squeezes.iter().map(|&s| grasp::can_grasp(&hand, radius, height, s)).collect();
    let mug = mug(radius, height, 0.005);
    let reps_pieces = 7;

    // Hand colliders alone.
    let (pieces_build_s, sample) =
        time(reps_pieces, || SimHand::convex_pieces(&grasps[0].hand, Some(&labels), HAND_CELL_M).expect("pieces"));
    let (mesh_build_s, _) = time(3, || SimHand::mesh(&grasps[0].hand).expect("mesh"));

    let mut rows = Vec::new();
    for (name, mesh) in [("can", &grasps[0].can), ("mug", &mug)] {
        let (prepare_s, obj) = time(3, || SimObject::new(mesh, cfg.max_convex_hulls).expect("object"));
        let (mut pieces_t, mut mesh_t, mut pieces, mut meshes) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut strict_t, mut strict) = (Vec::new(), Vec::new());
        for g in &grasps {
            for rep in 0..3 {
                let t = Instant::now();
                let h = SimHand::convex_pieces(&g.hand, Some(&labels), HAND_CELL_M).expect("pieces");
                let r = simulate_strict_with(&obj, &h, &g.world_from_can, &SimConfig::strict()).expect("strict");
                strict_t.push(t.elapsed().as_secs_f64());
                if rep == 0 {
                    strict.push(r);
                }
            }
            for rep in 0..reps_pieces {
                let t = Instant::now();
                let h = SimHand::convex_pieces(&g.hand, Some(&labels), HAND_CELL_M).expect("pieces");
                let r = simulate_with(&obj, &h, &g.world_from_can, &cfg).expect("simulate");
                pieces_t.push(t.elapsed().as_secs_f64());
                if rep == 0 {
                    pieces.push(r);
                }
            }
            let t = Instant::now();
            let h = SimHand::mesh(&g.hand).expect("mesh");
            meshes.push(simulate_with(&obj, &h, &g.world_from_can, &cfg).expect("simulate"));
            mesh_t.push(t.elapsed().as_secs_f64());
        }
        rows.push(Row {
            object: name,
            triangles: mesh.triangles.len(),
            hulls: obj.hulls(),
            prepare_s,
            pieces_s: median(pieces_t),
            mesh_s: median(mesh_t),
            pieces,
            mesh: meshes,
            strict_s: median(strict_t),
            strict,
        });
    }

    println!(
        "open default hand ({} triangles; model built in {:.2} s), {} power grasps (squeeze {:?} mm), {} steps of 1/{:.0} s, friction {}, one core, medians",
        grasps[0].hand.triangles.len(),
        hand_model_s,
        grasps.len(),
        squeezes.map(|s| s * 1e3),
        cfg.steps,
        1.0 / cfg.timestep_s,
        cfg.friction
    );
    println!("digits touching per grasp: {:?}", grasps.iter().map(|g| g.touching).collect::<Vec<_>>());
    println!(
        "hand collider build alone: convex pieces ({} pieces, {:.1} cm cells) {:.1} ms, triangle mesh {:.1} ms",
        sample.pieces(),
        HAND_CELL_M * 100.0,
        pieces_build_s * 1e3,
        mesh_build_s * 1e3
    );
    println!(
        "{:<6} {:>9} {:>6} {:>14} {:>15} {:>15}  displacement (cm; ✗ not held): pieces | mesh",
        "object", "triangles", "hulls", "prepare (ms)", "pieces (ms/g)", "mesh (ms/g)"
    );
    for r in &rows {
        println!(
            "{:<6} {:>9} {:>6} {:>14.1} {:>15.1} {:>15.0}  {} | {}",
            r.object,
            r.triangles,
            r.hulls,
            r.prepare_s * 1e3,
            r.pieces_s * 1e3,
            r.mesh_s * 1e3,
            verdicts(&r.pieces),
            verdicts(&r.mesh)
        );
    }
    println!(
        "strict protocol (μ {}, {} steps, 6 gravity directions), convex-piece hand:",
        SimConfig::strict().friction,
        SimConfig::strict().steps
    );
    for r in &rows {
        let dirs = r
            .strict
            .iter()
            .map(|s| {
                format!(
                    "{}{}",
                    if s.holds { "held" } else { "fails" },
                    if s.holds { String::new() } else { format!("{:?}", s.failed_directions) }
                )
            })
            .collect::<Vec<_>>()
            .join(" ");
        println!("{:<6} {:>8.1} ms/grasp ({:.1}× the GraspTTA protocol)  {dirs}", r.object, r.strict_s * 1e3, r.strict_s / r.pieces_s);
    }
    // What the strict protocol costs on a grasp that holds throughout (contacts in all 6 × 240
    // steps): the benchmark's held can grasp (1 mm) held for 240 steps under −z gravity, six
    // times, hand build included once, against the GraspTTA protocol's grasp.
    let can = SimObject::new(&grasps[1].can, cfg.max_convex_hulls).expect("object");
    let long = SimConfig { steps: SimConfig::strict().steps, ..cfg.clone() };
    let (held_s, held) = time(3, || {
        let h = SimHand::convex_pieces(&grasps[1].hand, Some(&labels), HAND_CELL_M).expect("pieces");
        let mut last = None;
        for _ in 0..6 {
            last = Some(simulate_with(&can, &h, &grasps[1].world_from_can, &long).expect("simulate"));
        }
        last.expect("six runs")
    });
    let (tta_s, _) = time(reps_pieces, || {
        let h = SimHand::convex_pieces(&grasps[1].hand, Some(&labels), HAND_CELL_M).expect("pieces");
        simulate_with(&can, &h, &grasps[1].world_from_can, &cfg).expect("simulate")
    });
    println!(
        "strict-protocol cost on a grasp that holds throughout (can, 1 mm, 6 × {} steps, held: {}): {:.0} ms/grasp, {:.1}× the GraspTTA protocol's {:.1} ms",
        long.steps,
        held.success,
        held_s * 1e3,
        held_s / tta_s,
        tta_s * 1e3
    );
    let agree = rows.iter().all(|r| r.pieces.iter().zip(&r.mesh).all(|(a, b)| a.success == b.success));
    println!("verdicts of the two hand colliders agree: {agree}");
    println!(
        "{{\"bench\":\"sim\",\"can_prepare_ms\":{:.3},\"can_pieces_ms\":{:.2},\"can_mesh_ms\":{:.1},\"mug_triangles\":{},\"mug_hulls\":{},\"mug_prepare_ms\":{:.1},\"mug_pieces_ms\":{:.2},\"mug_mesh_ms\":{:.1},\"hand_pieces_build_ms\":{:.2},\"hand_mesh_build_ms\":{:.2},\"verdicts_agree\":{agree},\"can_strict_ms\":{:.1},\"mug_strict_ms\":{:.1},\"strict_held_ms\":{:.1},\"strict_held_ratio\":{:.1}}}",
        rows[0].prepare_s * 1e3,
        rows[0].pieces_s * 1e3,
        rows[0].mesh_s * 1e3,
        rows[1].triangles,
        rows[1].hulls,
        rows[1].prepare_s * 1e3,
        rows[1].pieces_s * 1e3,
        rows[1].mesh_s * 1e3,
        pieces_build_s * 1e3,
        mesh_build_s * 1e3,
        rows[0].strict_s * 1e3,
        rows[1].strict_s * 1e3,
        held_s * 1e3,
        held_s / tta_s,
    );
}
