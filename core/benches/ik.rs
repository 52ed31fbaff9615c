//! IK and forward-kinematics benchmark on the open default hand, single core, against the
//! numeric-Jacobian LM baseline (the approach of public MANO IK code) measured in the same run
//! on the same problem: a 300-frame synthetic sequence with 2 mm keypoint noise.
//!
//! Run: `cargo bench -p hoiprior-core --bench ik`. Prints a table and one JSON line.

use hoiprior_core::hand::ik::{IkConfig, IkTargets, JacobianMode, fit, fit_sequence, numeric_jacobian};
use hoiprior_core::hand::open::open_hand;
use hoiprior_core::hand::{HandModel, HandPose};
use hoiprior_schemas::Side;
use nalgebra::Vector3;
use std::time::Instant;

fn truth(i: usize) -> HandPose {
    let s = i as f64 / 30.0;
    let art: Vec<f64> = (0..45)
        .map(|k| if k % 3 == 1 && k < 36 { 0.3 + 0.6 * (1.5 * s + k as f64 * 0.3).sin().abs() } else { 0.05 * (s + k as f64).cos() })
        .collect();
    HandPose {
        global: Vector3::new(1.0 + 0.3 * s.sin(), -1.8, 0.6),
        translation: Vector3::new(0.3 + 0.1 * s, -0.1, 0.9 + 0.05 * s.sin()),
        articulation: art,
    }
}

fn main() {
    let h = open_hand(Side::Right);
    let n = 300;
    let truths: Vec<HandPose> = (0..n).map(truth).collect();
    let mut rng = hoiprior_core::rng::Lcg::new(7);
    let mut gauss = || rng.gauss(0.002);
    let clean: Vec<_> = truths.iter().map(|p| h.keypoints(p)).collect();
    let frames: Vec<IkTargets> = clean.iter().map(|k| IkTargets::full(&k.map(|p| p + Vector3::new(gauss(), gauss(), gauss())))).collect();
    let err_to_truth = |poses: &[HandPose]| -> f64 {
        poses.iter().zip(&clean).map(|(p, k)| h.keypoints(p).iter().zip(k).map(|(a, b)| (a - b).norm()).sum::<f64>() / 21.0).sum::<f64>()
            / poses.len() as f64
    };

    // Forward kinematics throughput.
    let reps = 20_000;
    let t = Instant::now();
    let mut acc = 0.0;
    for i in 0..reps {
        acc += h.keypoints(&truths[i % n])[8].x;
    }
    let fk_kp = t.elapsed().as_secs_f64() / reps as f64;
    let t = Instant::now();
    for i in 0..2000 {
        acc += h.keypoints_jacobian(&truths[i % n]).1[(0, 0)];
    }
    let fk_jac = t.elapsed().as_secs_f64() / 2000.0;
    let t = Instant::now();
    for i in 0..500 {
        acc += numeric_jacobian(&h, &truths[i % n].to_vec()).1[(0, 0)];
    }
    let num_jac = t.elapsed().as_secs_f64() / 500.0;
    let t = Instant::now();
    for i in 0..200 {
        acc += h.vertices(&truths[i % n])[0].x;
    }
    let fk_mesh = t.elapsed().as_secs_f64() / 200.0;
    std::hint::black_box(acc);

    let run = |mode: JacobianMode, sequence: bool, count: usize| -> (f64, f64, f64) {
        let cfg = IkConfig { jacobian: mode, ..Default::default() };
        let t = Instant::now();
        let (poses, iters): (Vec<HandPose>, Vec<usize>) = if sequence {
            fit_sequence(&h, &frames[..count], 30.0, &cfg)
                .into_iter()
                .map(|r| {
                    let r = r.expect("fit");
                    (r.pose, r.iterations)
                })
                .unzip()
        } else {
            frames[..count]
                .iter()
                .map(|f| {
                    let r = fit(&h, f, &cfg);
                    (r.pose, r.iterations)
                })
                .unzip()
        };
        let per = t.elapsed().as_secs_f64() / count as f64;
        let err = {
            let c = &clean[..count];
            poses.iter().zip(c).map(|(p, k)| h.keypoints(p).iter().zip(k).map(|(a, b)| (a - b).norm()).sum::<f64>() / 21.0).sum::<f64>()
                / count as f64
        };
        (per, err, iters.iter().sum::<usize>() as f64 / count as f64)
    };
    let _ = err_to_truth;
    // Interleaved rounds, minimum time per configuration: robust to other load on the machine
    // (timings of single runs vary by ±30 % here). Errors and iterations are deterministic.
    let rounds = 5;
    let mut best = [(f64::MAX, 0.0, 0.0); 4];
    for _ in 0..rounds {
        for (slot, (mode, seq, count)) in [
            (JacobianMode::Analytic, true, n),
            (JacobianMode::Analytic, false, n),
            (JacobianMode::Numeric, true, 100),
            (JacobianMode::Numeric, false, 100),
        ]
        .into_iter()
        .enumerate()
        {
            let r = run(mode, seq, count);
            if r.0 < best[slot].0 {
                best[slot] = r;
            }
        }
    }
    let [
        (warm_a, warm_a_err, warm_a_it),
        (cold_a, cold_a_err, cold_a_it),
        (warm_n, warm_n_err, warm_n_it),
        (cold_n, cold_n_err, cold_n_it),
    ] = best;
    // Public MANO IK code's approach: numeric Jacobian through the full forward model (posed
    // mesh per evaluation). Slow, so 10 frames, once.
    let (cold_f, cold_f_err, cold_f_it) = run(JacobianMode::NumericFullForward, false, 10);

    println!("open default hand (45 DoF + 6), {n}-frame sequence, 2 mm keypoint noise, one core, best of {rounds} interleaved rounds");
    println!("{:<44} {:>12} {:>12} {:>10}", "", "ms / frame", "error (mm)", "iters");
    for (name, per, err, it) in [
        ("IK warm-started sequence, analytic", warm_a, warm_a_err, warm_a_it),
        ("IK warm-started sequence, numeric (base)", warm_n, warm_n_err, warm_n_it),
        ("IK cold start, analytic", cold_a, cold_a_err, cold_a_it),
        ("IK cold start, numeric (base)", cold_n, cold_n_err, cold_n_it),
        ("IK cold start, numeric, full forward pass", cold_f, cold_f_err, cold_f_it),
    ] {
        println!("{name:<44} {:>12.3} {:>12.2} {:>10.1}", per * 1e3, err * 1e3, it);
    }
    println!("speed-up vs numeric: warm {:.1}×, cold {:.1}×", warm_n / warm_a, cold_n / cold_a);
    println!("speed-up vs numeric through the full forward pass (public MANO IK code): cold {:.0}×", cold_f / cold_a);
    let pr = hoiprior_core::hand::ik::probe_costs(&h, &frames[0], &truths[0], 3000);
    println!(
        "LM parts (µs): jacobian {:.2}, normal equations incl. jacobian {:.2}, block solve {:.2}, cost {:.2}",
        pr[0], pr[1], pr[2], pr[3]
    );
    println!("keypoint Jacobian alone: analytic {:.2} µs, numeric {:.1} µs ({:.0}×)", fk_jac * 1e6, num_jac * 1e6, num_jac / fk_jac);
    println!(
        "forward kinematics: keypoints {:.2} µs ({:.0}/s), keypoints + Jacobian {:.2} µs, full mesh ({} vertices) {:.1} µs",
        fk_kp * 1e6,
        1.0 / fk_kp,
        fk_jac * 1e6,
        h.rest_vertices.len(),
        fk_mesh * 1e6
    );
    println!(
        "{{\"bench\":\"ik\",\"warm_ms\":{:.4},\"cold_ms\":{:.4},\"warm_numeric_ms\":{:.4},\"cold_numeric_ms\":{:.4},\"warm_speedup\":{:.2},\"cold_full_forward_speedup\":{:.1},\"cold_speedup\":{:.2},\"warm_err_mm\":{:.3},\"warm_numeric_err_mm\":{:.3},\"fk_keypoints_us\":{:.3},\"fk_jacobian_us\":{:.3},\"fk_mesh_us\":{:.1},\"jacobian_speedup\":{:.1}}}",
        warm_a * 1e3,
        cold_a * 1e3,
        warm_n * 1e3,
        cold_n * 1e3,
        warm_n / warm_a,
        cold_f / cold_a,
        cold_n / cold_a,
        warm_a_err * 1e3,
        warm_n_err * 1e3,
        fk_kp * 1e6,
        fk_jac * 1e6,
        fk_mesh * 1e6,
        num_jac / fk_jac
    );
}
