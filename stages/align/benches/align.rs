//! Alignment time per grasp (single core) against a first-order baseline of the ContactOpt
//! kind in the same run, and metrics throughput.
//!
//! * Alignment: generated grasps (seed 3, no pixels), the object moved by a seeded offset of up
//!   to 3 cm, the open hand fitted by IK to the tracked keypoints. [`align_grasp`] (choice of
//!   fingerpads, pre-alignment, Levenberg–Marquardt) is timed whole. The baseline is Adam
//!   (lr 1 mm for the offset and the wrist translation, 0.01 rad otherwise, β 0.9 / 0.999) on
//!   the same cost with the same attracted fingerpads, from the same start (zero offset, the IK
//!   pose), run three ways: until it reaches the solver's final cost or for 250 iterations as
//!   ContactOpt does (the cost it reached is reported; also with the learning rates scaled by
//!   0.25–4); run on until it reaches that cost (the fastest scale per grasp: time to equal
//!   cost); and against LM alone from the same start, without its search and pre-alignment.
//!   The first two count the baseline's set-up (building its problem), as LM's time counts LM's.
//! * Metrics: penetration + interpenetration volume (5 mm voxels) + contact for a 778-vertex
//!   hand (the synthetic MANO-topology hand) against a ~10k-triangle object, per frame.
//!
//! Run: `cargo bench -p hoiprior-align --bench align [-- GRASPS]` (default 12).

use hoiprior_align::eval::perturbed_grasp;
use hoiprior_core::contact::solve::Problem;
use hoiprior_core::contact::{Config, align_grasp, coarse_offset, coarse_offset_reference};
use hoiprior_core::hand::mano::{ManoOptions, mano_hand, synthetic_data};
use hoiprior_core::hand::open::open_hand_cached;
use hoiprior_core::hand::{HandModel, HandPose};
use hoiprior_core::mesh::{TriMesh, marching_tetrahedra};
use hoiprior_core::metrics::{MetricsConfig, Solid, hand_object};
use hoiprior_schemas::Side;
use nalgebra::{DVector, Vector3};
use std::time::Instant;

/// Adam from `start` until the cost is at most `target` or for `max_iter` iterations; the
/// learning rates (1 mm for the offset and the wrist translation, 0.01 rad otherwise) are
/// multiplied by `lr_scale`. Returns the iterations made and the cost reached.
fn adam(problem: &Problem<'_>, start: DVector<f64>, target: f64, max_iter: usize, lr_scale: f64) -> (usize, f64) {
    let n = start.len();
    let mut z = start;
    let (mut m, mut v): (DVector<f64>, DVector<f64>) = (DVector::zeros(n), DVector::zeros(n));
    // z = [offset (3), global rotation (3), wrist translation (3), articulation].
    let lr: Vec<f64> = (0..n).map(|i| lr_scale * if i < 3 || (6..9).contains(&i) { 1e-3 } else { 1e-2 }).collect();
    let (b1, b2, eps): (f64, f64, f64) = (0.9, 0.999, 1e-12);
    let mut cost = problem.cost(&z);
    for it in 1..=max_iter {
        let (g, c) = problem.gradient(&z);
        cost = c;
        if cost <= target {
            return (it - 1, cost);
        }
        for i in 0..n {
            m[i] = b1 * m[i] + (1.0 - b1) * g[i];
            v[i] = b2 * v[i] + (1.0 - b2) * g[i] * g[i];
            let mh = m[i] / (1.0 - b1.powi(it as i32));
            let vh = v[i] / (1.0 - b2.powi(it as i32));
            z[i] -= lr[i] * mh / (vh.sqrt() + eps);
        }
    }
    cost = cost.min(problem.cost(&z));
    (max_iter, cost)
}

/// Adam run on from `start` to `target` at each of [`LR_SCALES`] (at most
/// [`EQUAL_COST_ITERATIONS`] each): the fastest scale that reaches it, as (seconds, iterations,
/// scale); `None` when none does.
fn adam_to_cost(problem: &Problem<'_>, start: &DVector<f64>, target: f64) -> Option<(f64, usize, f64)> {
    let mut fastest: Option<(f64, usize, f64)> = None;
    for &scale in &LR_SCALES {
        let t0 = Instant::now();
        let (its, c) = adam(problem, start.clone(), target, EQUAL_COST_ITERATIONS, scale);
        let secs = t0.elapsed().as_secs_f64();
        if c <= target && fastest.is_none_or(|f| secs < f.0) {
            fastest = Some((secs, its, scale));
        }
    }
    fastest
}

/// Per-grasp (Adam, LM) times of the grasps where Adam reached LM's cost: mean Adam ms, mean LM
/// ms and the speed-up (ratio of the sums).
fn summarise(pairs: &[(f64, f64)]) -> (f64, f64, f64) {
    let (a, l) = pairs.iter().fold((0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1));
    let k = pairs.len().max(1) as f64;
    (1e3 * a / k, 1e3 * l / k, a / l.max(1e-12))
}

/// Multipliers of Adam's learning rates tried (1: the documented rates).
const LR_SCALES: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];
/// Adam's iterations at most when run on to LM's cost.
const EQUAL_COST_ITERATIONS: usize = 10_000;

fn main() {
    let n: usize = std::env::args().skip(1).find(|a| !a.starts_with('-')).and_then(|a| a.parse().ok()).unwrap_or(12);
    let cfg: Config = std::env::var("ALIGN_CONFIG").ok().map(|s| hoiprior_align::config_from_json(&s).unwrap()).unwrap_or_default();
    let hand = open_hand_cached(Side::Right);
    let (mut t_lm, mut t_adam, mut lm_costs, mut adam_costs, mut reached, mut adam_iters) = (0.0, 0.0, 0.0, 0.0, 0, 0);
    let (mut t_search, mut t_reference, mut same) = (0.0, 0.0, 0);
    let mut phases = [0.0; 4];
    // Per learning-rate scale: summed cost after 250 iterations, grasps where it reached LM's.
    let mut sweep = vec![(0.0, 0usize); LR_SCALES.len()];
    // Grasps where Adam reached LM's cost: (Adam's time to it, LM's time); and those where not.
    let (mut equal, mut equal_missed): (Vec<(f64, f64)>, usize) = (Vec::new(), 0);
    let (mut optimisers, mut optimisers_missed): (Vec<(f64, f64)>, usize) = (Vec::new(), 0);
    for i in 0..n {
        let (ik, kind, object) = perturbed_grasp(&cfg, hand, 3, i, 0.03);
        let t0 = Instant::now();
        let r = align_grasp(&cfg, hand, &ik, &object, None).unwrap();
        let total = t0.elapsed().as_secs_f64();
        let lm = r.solve_seconds;
        // The same cost for the baseline: the solver's problem with its attracted fingerpads.
        // Building it (posing the hand, choosing the penetration candidates) is the baseline's
        // set-up, as LM's own set-up is part of LM's time: it is added to Adam's end-to-end
        // times (not to the optimisers-alone measure, where neither counts it).
        let t1 = Instant::now();
        let mut problem = Problem::new(&cfg, hand, &ik, &object, None);
        problem.translation_only = false;
        problem.attract(&r.attracted);
        let adam_setup = t1.elapsed().as_secs_f64();
        if i == 0 {
            let z = problem.start(Vector3::zeros());
            let t1 = Instant::now();
            for _ in 0..20 {
                std::hint::black_box(problem.gradient(&z));
            }
            let tg = t1.elapsed().as_secs_f64() / 20.0;
            let t1 = Instant::now();
            for _ in 0..20 {
                std::hint::black_box(problem.cost(&z));
            }
            let tc = t1.elapsed().as_secs_f64() / 20.0;
            let t1 = Instant::now();
            for _ in 0..20 {
                std::hint::black_box(hand.vertices(&ik));
            }
            let tv = t1.elapsed().as_secs_f64() / 20.0;
            println!(
                "problem size: {} hand vertices, {} object triangles, {} penetration candidates, {} unknowns; one gradient {:.2} ms, one cost {:.2} ms, posing the hand {:.2} ms",
                hand.vertices(&ik).len(),
                kind.mesh().triangles.len(),
                problem.candidates.len(),
                problem.num_unknowns(),
                1e3 * tg,
                1e3 * tc,
                1e3 * tv
            );
        }
        // The coarse offset search against its reference (every query made), same run.
        let t1 = Instant::now();
        let found = coarse_offset(&cfg, &problem, Vector3::zeros());
        t_search += t1.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let (_, reference) = coarse_offset_reference(&cfg, &problem, Vector3::zeros());
        t_reference += t1.elapsed().as_secs_f64();
        same += usize::from(found == reference);
        let start = problem.start(Vector3::zeros());
        let t0 = Instant::now();
        let (it, c) = adam(&problem, start.clone(), r.cost_after, 250, 1.0);
        let ad = t0.elapsed().as_secs_f64() + adam_setup;
        // Adam's learning rates scaled, 250 iterations each (×1 is the run just timed).
        for (k, &scale) in LR_SCALES.iter().enumerate() {
            let c250 = if scale == 1.0 { c } else { adam(&problem, start.clone(), r.cost_after, 250, scale).1 };
            sweep[k].0 += c250;
            sweep[k].1 += usize::from(c250 <= r.cost_after);
        }
        // Time to equal cost: Adam run on until it reaches LM's cost, the fastest scale.
        let fastest = adam_to_cost(&problem, &start, r.cost_after);
        // The optimisers alone: LM and Adam from the same start (zero offset, the IK pose) on
        // the same cost; Adam run on to LM's cost from there, the fastest learning rate.
        let t1 = Instant::now();
        let own = problem.solve(start.clone());
        let t_own = t1.elapsed().as_secs_f64();
        let own_fastest = adam_to_cost(&problem, &start, own.cost).map(|f| f.0);
        match own_fastest {
            Some(te) => optimisers.push((te, t_own)),
            None => optimisers_missed += 1,
        }
        println!(
            "  optimisers alone from the same start: LM {:.2} ms ({} its, cost {:.3e}), Adam to that cost {}",
            1e3 * t_own,
            own.iterations,
            own.cost,
            own_fastest.map_or("not reached".to_string(), |te| format!("{:.1} ms", 1e3 * te))
        );
        match fastest {
            Some((te, its, scale)) => {
                let te = te + adam_setup;
                equal.push((te, lm));
                println!("  Adam to LM's cost: {:.1} ms ({its} iterations, learning rates ×{scale})", 1e3 * te);
            }
            None => {
                equal_missed += 1;
                println!("  Adam to LM's cost: not reached in {EQUAL_COST_ITERATIONS} iterations at any learning rate");
            }
        }
        println!(
            "grasp {i:2} {:9}: LM {:7.1} ms ({:.1} ms with the before/after metrics) cost {:.3e} ({} its) | Adam {:8.1} ms cost {:.3e} ({} its){}",
            kind.name(),
            1e3 * lm,
            1e3 * total,
            r.cost_after,
            r.iterations,
            1e3 * ad,
            c,
            it,
            if c <= r.cost_after { "" } else { " (did not reach LM's cost)" }
        );
        t_lm += lm;
        for (p, v) in phases.iter_mut().zip([r.timing.setup, r.timing.search, r.timing.prealign, r.timing.solve]) {
            *p += v;
        }
        t_adam += ad;
        lm_costs += r.cost_after;
        adam_costs += c;
        adam_iters += it;
        reached += usize::from(c <= r.cost_after);
    }
    let nf = n as f64;
    println!(
        "alignment: LM {:.1} ms per grasp (mean cost {:.3e}); Adam baseline {:.1} ms per grasp (mean cost {:.3e}, {:.0} iterations, reached LM's cost on {reached} of {n}); speed-up {:.1}×",
        1e3 * t_lm / nf,
        lm_costs / nf,
        1e3 * t_adam / nf,
        adam_costs / nf,
        adam_iters as f64 / nf,
        t_adam / t_lm
    );
    let mut line = String::from("  Adam's learning rates scaled, 250 iterations: mean cost (reached LM's cost)");
    for (k, scale) in LR_SCALES.iter().enumerate() {
        line += &format!(" ×{scale}: {:.3e} ({} of {n});", sweep[k].0 / nf, sweep[k].1);
    }
    println!("{line}");
    let (equal_adam, equal_lm, equal_speedup) = summarise(&equal);
    println!(
        "  at equal cost (Adam run on to LM's cost, the fastest learning rate per grasp): Adam {equal_adam:.1} ms against LM {equal_lm:.1} ms per grasp on the {} grasps it reached, speed-up {equal_speedup:.1}×; not reached in {EQUAL_COST_ITERATIONS} iterations on {equal_missed}",
        equal.len(),
    );
    let (own_adam, own_lm, own_speedup) = summarise(&optimisers);
    println!(
        "  the optimisers alone (same start, same cost, Adam run on to LM's cost): Adam {own_adam:.1} ms against LM {own_lm:.2} ms on the {} grasps it reached, speed-up {own_speedup:.1}×; not reached on {optimisers_missed}",
        optimisers.len(),
    );
    println!(
        "  LM's parts per grasp: set-up {:.2} ms, coarse search {:.2} ms, pre-alignment and fingerpad choice {:.2} ms, full solve {:.2} ms",
        1e3 * phases[0] / nf,
        1e3 * phases[1] / nf,
        1e3 * phases[2] / nf,
        1e3 * phases[3] / nf
    );
    println!(
        "coarse offset search: {:.2} ms per grasp, its reference with every query made {:.2} ms ({:.1}x); the same offset on {same} of {n}",
        1e3 * t_search / nf,
        1e3 * t_reference / nf,
        t_reference / t_search
    );
    println!(
        "{{\"bench\":\"align\",\"grasps\":{n},\"lm_ms\":{:.3},\"adam_ms\":{:.3},\"lm_cost\":{:.6e},\"adam_cost\":{:.6e},\"adam_reached\":{reached},\"speedup\":{:.2},\"equal_cost_speedup\":{equal_speedup:.2},\"equal_cost_missed\":{equal_missed},\"optimiser_speedup\":{own_speedup:.2}}}",
        1e3 * t_lm / nf,
        1e3 * t_adam / nf,
        lm_costs / nf,
        adam_costs / nf,
        t_adam / t_lm
    );

    // Metrics throughput: a 778-vertex hand around a ~10k-triangle ball.
    let mano = mano_hand(&synthetic_data(1), Side::Right, &ManoOptions::default()).unwrap();
    let pose = HandPose { global: Vector3::zeros(), translation: Vector3::zeros(), articulation: vec![0.3; mano.num_articulation()] };
    let verts = mano.vertices(&pose);
    let pads = mano.fingerpads().clone();
    // A 3 cm ball (~10k triangles) against the palm side, 3 mm deep into the hand: the ball
    // centre is moved along z from the hand's centroid until the deepest vertex is at −3 mm.
    let r = 0.03;
    let centroid = verts.iter().sum::<Vector3<f64>>() / verts.len() as f64;
    let depth = |c: &Vector3<f64>| verts.iter().map(|v| r - (v - c).norm()).fold(f64::NEG_INFINITY, f64::max);
    let (mut lo, mut hi) = (0.0, 0.3);
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if depth(&(centroid + Vector3::z() * mid)) > 0.003 { lo = mid } else { hi = mid }
    }
    let c = centroid + Vector3::z() * hi;
    let (v, tri) = marching_tetrahedra(|p| (p - c).norm() - r, c - Vector3::repeat(r + 0.005), c + Vector3::repeat(r + 0.005), 0.0032);
    let ball = TriMesh { vertices: v.iter().map(|p| [p.x, p.y, p.z]).collect(), triangles: tri };
    let object = Solid::new(&ball, nalgebra::Isometry3::identity()).unwrap();
    let mcfg = MetricsConfig::default();
    let reps = 200;
    // Frames alternate between this pose and a slightly flexed one, so the hand solid cached
    // by `hand_object` is refitted to new vertices every frame, as along a sequence.
    let flexed = mano.vertices(&HandPose { articulation: vec![0.32; mano.num_articulation()], ..pose.clone() });
    let t0 = Instant::now();
    let mut m = None;
    for i in 0..reps {
        let v = if i % 2 == 0 { &flexed } else { &verts };
        m = Some(hand_object(v, mano.faces(), &pads, &object, &mcfg).unwrap());
    }
    let per = t0.elapsed().as_secs_f64() / reps as f64;
    let m = m.unwrap();
    let t0 = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(hoiprior_core::metrics::signed_distances(&object, &verts, 0.01));
    }
    let per_sd = t0.elapsed().as_secs_f64() / reps as f64;
    // Its reference in the same run: a `query_band` of every vertex (what `signed_distances`
    // did before it skipped the queries its recent bounds decide; the same values).
    let reference_sd = |object: &Solid, points: &[Vector3<f64>], band: f64| -> Vec<f64> {
        points.iter().map(|p| hoiprior_core::metrics::query_band(object, p, band).map_or(band, |h| h.distance)).collect()
    };
    let t0 = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(reference_sd(&object, &verts, 0.01));
    }
    let per_sd_reference = t0.elapsed().as_secs_f64() / reps as f64;
    // The same on the open hand (10 842 vertices) at the first bench grasps' IK poses and at
    // their aligned poses (the pipeline's cases: align's before/after, every frame of
    // propagate), against their objects.
    let open_hand = |aligned: bool| -> (f64, f64) {
        let (mut fast, mut each) = (0.0, 0.0);
        for i in 0..4 {
            let (ik, _, object) = perturbed_grasp(&cfg, hand, 3, i, 0.03);
            let v: Vec<Vector3<f64>> = if aligned {
                let r = align_grasp(&cfg, hand, &ik, &object, None).unwrap();
                hand.vertices(&r.pose).iter().map(|p| p - r.offset).collect()
            } else {
                hand.vertices(&ik)
            };
            assert_eq!(hoiprior_core::metrics::signed_distances(&object, &v, 0.01), reference_sd(&object, &v, 0.01));
            let reps = 10;
            let t0 = Instant::now();
            for _ in 0..reps {
                std::hint::black_box(hoiprior_core::metrics::signed_distances(&object, &v, 0.01));
            }
            fast += t0.elapsed().as_secs_f64() / reps as f64 / 4.0;
            let t0 = Instant::now();
            for _ in 0..reps {
                std::hint::black_box(reference_sd(&object, &v, 0.01));
            }
            each += t0.elapsed().as_secs_f64() / reps as f64 / 4.0;
        }
        (fast, each)
    };
    let (ik_sd, ik_reference) = open_hand(false);
    let (aligned_sd, aligned_reference) = open_hand(true);
    println!(
        "  signed distances against a query of every vertex, same run: {:.3} against {:.3} ms ({:.1}x) for the 778-vertex hand; the open hand (bench grasps 0-3) at the IK pose {:.2} against {:.2} ms ({:.1}x), aligned {:.2} against {:.2} ms ({:.1}x)",
        1e3 * per_sd,
        1e3 * per_sd_reference,
        per_sd_reference / per_sd,
        1e3 * ik_sd,
        1e3 * ik_reference,
        ik_reference / ik_sd,
        1e3 * aligned_sd,
        1e3 * aligned_reference,
        aligned_reference / aligned_sd
    );
    let t0 = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(Solid::from_world(&verts, mano.faces()).unwrap());
    }
    let per_build = t0.elapsed().as_secs_f64() / reps as f64;
    let mut refit = Solid::from_world(&verts, mano.faces()).unwrap();
    let t0 = Instant::now();
    for i in 0..reps {
        refit.set_world_vertices(if i % 2 == 0 { &flexed } else { &verts }).unwrap();
        std::hint::black_box(&refit);
    }
    let per_refit = t0.elapsed().as_secs_f64() / reps as f64;
    println!(
        "  of which: signed distances {:.3} ms, refitting the hand solid {:.3} ms (building it anew: {:.3} ms, {:.1}x), the rest (volume) {:.3} ms",
        1e3 * per_sd,
        1e3 * per_refit,
        1e3 * per_build,
        per_build / per_refit,
        1e3 * (per - per_sd - per_refit)
    );
    // The volume's octree against its variants, in this run: blocks of up to N voxels that
    // the block test cannot decide are counted voxel by voxel (N = 1: the octree down to single
    // voxels, how it was before).
    {
        let hand = Solid::from_world(&verts, mano.faces()).unwrap();
        let sd = hoiprior_core::metrics::signed_distances(&object, &verts, 0.01);
        let (lo, hi) = hoiprior_core::metrics::overlap_box(&verts, &sd, mcfg.voxel_pitch_m);
        let mut line = String::from("  volume by block size:");
        for direct in [1u64, 8, 64, 216] {
            let t0 = Instant::now();
            let mut v = 0.0;
            for _ in 0..reps {
                v = hoiprior_core::metrics::intersection_volume_blocks(&hand, &object, mcfg.voxel_pitch_m, lo, hi, direct);
            }
            let per_v = t0.elapsed().as_secs_f64() / reps as f64;
            line += &format!(" {direct}: {:.3} ms ({:.2} cm³);", 1e3 * per_v, 1e6 * v);
        }
        println!("{line}");
    }
    println!(
        "metrics: {} hand vertices, {} object triangles: {:.3} ms per frame (penetration {:.2} cm, volume {:.2} cm³, contact ratio {:.3})",
        verts.len(),
        ball.triangles.len(),
        1e3 * per,
        100.0 * m.penetration_depth_m,
        1e6 * m.intersection_volume_m3,
        m.contact_ratio
    );
    println!(
        "{{\"bench\":\"metrics\",\"hand_vertices\":{},\"object_triangles\":{},\"ms_per_frame\":{:.4}}}",
        verts.len(),
        ball.triangles.len(),
        1e3 * per
    );
}
