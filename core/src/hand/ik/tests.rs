use super::*;

#[test]
fn block_solver_matches_dense() {
    // Arrow matrix: 6 global + two 3-blocks.
    let n = 12;
    let mut h = DMatrix::zeros(n, n);
    let mut rng = crate::rng::Lcg::new(3);
    let mut r = || rng.centered();
    let m = DMatrix::from_fn(n, n, |_, _| r());
    let full = &m * m.transpose() + DMatrix::identity(n, n);
    for i in 0..n {
        for j in 0..n {
            let bi = if i < 6 {
                0
            } else if i < 9 {
                1
            } else {
                2
            };
            let bj = if j < 6 {
                0
            } else if j < 9 {
                1
            } else {
                2
            };
            if bi == 0 || bj == 0 || bi == bj {
                h[(i, j)] = full[(i, j)];
            }
        }
    }
    let g = DVector::from_fn(n, |_, _| r());
    let blocks = articulation_blocks(&h);
    assert_eq!(blocks.len(), 2);
    let a = solve_damped(&h, &g, 0.1, &blocks).unwrap();
    let b = solve_damped(&h, &g, 0.1, &[]).unwrap();
    assert!((a - b).norm() < 1e-10);
}
use crate::hand::open::open_hand;
use hoiprior_schemas::Side;

fn truth_pose(i: usize) -> HandPose {
    let s = i as f64 * 0.05;
    let art: Vec<f64> = (0..45)
        .map(|k| if k % 3 == 1 && k < 36 { 0.3 + 0.5 * (s + k as f64).sin().abs() } else { 0.05 * (s * 2.0 + k as f64).cos() })
        .collect();
    HandPose {
        global: Vector3::new(1.2 + 0.1 * s, -2.0, 0.7),
        translation: Vector3::new(0.3 + 0.01 * i as f64, -0.1, 0.9),
        articulation: art,
    }
}

#[test]
fn recovers_noise_free_keypoints_from_any_orientation() {
    let h = open_hand(Side::Right);
    for g in [Vector3::new(0.0, 0.0, 0.0), Vector3::new(2.5, 0.3, -1.0), Vector3::new(-1.0, 2.9, 0.2)] {
        let mut pose = truth_pose(3);
        pose.global = g;
        let k = h.keypoints(&pose);
        let r = fit(&h, &IkTargets::full(&k), &IkConfig::default());
        assert!(r.mean_error < 1e-3, "global {g:?}: mean error {} m", r.mean_error);
    }
}

#[test]
fn noisy_keypoints_fit_within_3mm() {
    let h = open_hand(Side::Left);
    let truth = truth_pose(5);
    let k = h.keypoints(&truth);
    let mut rng = crate::rng::Lcg::new(12345);
    let mut noise = || rng.gauss(0.002);
    let noisy = k.map(|p| p + Vector3::new(noise(), noise(), noise()));
    let r = fit(&h, &IkTargets::full(&noisy), &IkConfig::default());
    let fitted = h.keypoints(&r.pose);
    let err = fitted.iter().zip(&k).map(|(a, b)| (a - b).norm()).sum::<f64>() / 21.0;
    assert!(err < 0.003, "error to truth {err}");
}

#[test]
fn sequence_survives_a_three_frame_glitch() {
    let h = open_hand(Side::Right);
    let truths: Vec<HandPose> = (0..40).map(truth_pose).collect();
    let mut frames: Vec<IkTargets> = truths.iter().map(|p| IkTargets::full(&h.keypoints(p))).collect();
    for f in frames.iter_mut().skip(20).take(3) {
        for k in f.keypoints.iter_mut().flatten() {
            *k += Vector3::new(0.05, 0.0, 0.0);
        }
    }
    let fits = fit_sequence(&h, &frames, 30.0, &IkConfig::default());
    for (i, (f, t)) in fits.iter().zip(&truths).enumerate() {
        let fitted = h.keypoints(&f.as_ref().unwrap().pose);
        let truth = h.keypoints(t);
        let err = fitted.iter().zip(&truth).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
        assert!(err < 0.01, "frame {i}: max error {err}");
    }
}

#[test]
fn fast_finger_closure_is_not_a_glitch() {
    // All fingers curl from open to a fist (1.3 rad per joint) in 0.3 s (9 frames at 30 Hz,
    // smoothstep profile) while the hand moves at 0.6 m/s.
    let h = open_hand(Side::Right);
    let frames: Vec<IkTargets> = (0..30)
        .map(|i| {
            let u = ((i as f64 - 12.0) / 9.0).clamp(0.0, 1.0);
            let c = u * u * (3.0 - 2.0 * u);
            let art: Vec<f64> = (0..45).map(|k| if k % 3 == 1 { 1.3 * c } else { 0.0 }).collect();
            let pose =
                HandPose { global: Vector3::new(0.0, 0.3, 0.0), translation: Vector3::new(0.02 * i as f64, 0.0, 1.0), articulation: art };
            IkTargets::full(&h.keypoints(&pose))
        })
        .collect();
    let kept = reject_glitches(&frames, 5, 0.02);
    let dropped: usize = kept.iter().map(|c| c.iter().filter(|&&v| v == 0.0).count()).sum();
    assert_eq!(dropped, 0, "a fast but smooth closure must not be rejected");
}

#[test]
fn numeric_baseline_reaches_the_same_error() {
    let h = open_hand(Side::Right);
    let k = h.keypoints(&truth_pose(2));
    let a = fit(&h, &IkTargets::full(&k), &IkConfig::default());
    let n = fit(&h, &IkTargets::full(&k), &IkConfig { jacobian: JacobianMode::Numeric, ..Default::default() });
    assert!(a.mean_error < 1e-3 && n.mean_error < 1e-3);
}
