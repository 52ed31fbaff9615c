//! The stage on generated episodes (`hoiprior_datasets::synth`, exact truth) and on edited
//! copies of them: 60 Hz, absent hands, back-to-back grasps, glitches in the dwell, NaNs,
//! dropouts, short episodes, and the F1 bar of the issue on 50 episodes.

use hoiprior_core::stage::Collect;
use hoiprior_core::stage::{Reporter, Stage};
use hoiprior_datasets::synth::{SynthConfig, SynthEpisode, generate};
use hoiprior_schemas::stage::Severity;
use hoiprior_schemas::{Episode, HandFrame, Side};
use hoiprior_transitions::eval::{HandTruth, Summary, match_hand};
use hoiprior_transitions::{Config, Error, Input, Output, TransitionMode, Transitions, config_from_json};

/// The stage through its contract.
fn run(cfg: &Config, input: &Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, Error> {
    Transitions::run(cfg, &mut { *input }, reporter)
}

fn synth(seed: u64, index: usize, fps: f64) -> SynthEpisode {
    let frames = (5.0 * fps) as usize;
    generate(seed, index, &SynthConfig { render: false, fps, frames, ..Default::default() })
}

fn detect(ep: &Episode, cfg: &Config) -> (Output, Collect) {
    let mut rep = Collect::default();
    let out = run(cfg, &Input::from_episode(ep), &mut rep).expect("run");
    (out, rep)
}

fn frames_of(out: &Output, side: Side) -> Vec<usize> {
    out.hands[&side].transitions.iter().map(|t| t.frame).collect()
}

fn truth_of(ep: &SynthEpisode, side: Side) -> HandTruth {
    let t = &ep.truth;
    let s = side.as_str();
    HandTruth {
        transitions: t.transitions[s].clone(),
        dwells: t.dwells[s].clone(),
        releases: t.releases[s].clone(),
        pauses: t.pauses[s].clone(),
        glitches: t.glitch_frames[s].clone(),
    }
}

/// The right hand's transition is found within 5 frames or inside the dwell.
fn assert_found(ep: &SynthEpisode, out: &Output) {
    let m = match_hand(&frames_of(out, Side::Right), &truth_of(ep, Side::Right), 5, out.fps);
    assert_eq!(
        (m.counts.true_positives, m.counts.false_positives),
        (1, 0),
        "{}: truth {:?} dwell {:?}, detected {:?}",
        ep.truth.id,
        ep.truth.transitions["right"],
        ep.truth.dwells["right"],
        frames_of(out, Side::Right)
    );
}

#[test]
fn f1_on_fifty_episodes_beats_the_bar_and_the_paper_heuristic() {
    let mut default = Summary::default();
    let mut paper = Summary::default();
    for i in 0..50 {
        let ep = synth(11, i, 30.0);
        for (cfg, sum) in [(Config::default(), &mut default), (Config::paper(), &mut paper)] {
            let (out, _) = detect(&ep.loaded.episode, &cfg);
            for side in Side::BOTH {
                sum.add(&match_hand(&frames_of(&out, side), &truth_of(&ep, side), 5, out.fps));
            }
        }
    }
    assert!(default.f1 >= 0.95, "default F1 {:.3}: {default:?}", default.f1);
    assert!(default.f1 > paper.f1, "default {:.3} must beat paper {:.3}", default.f1, paper.f1);
    // The paper's heuristic fires on releases and pauses: the failure the default mode fixes.
    assert!(paper.false_positives_by_kind.get("release").copied().unwrap_or(0) > 0, "{paper:?}");
    assert_eq!(default.false_positives_by_kind.get("release"), None, "{default:?}");
    assert_eq!(default.false_positives_by_kind.get("pause"), None, "{default:?}");
}

#[test]
fn sixty_hertz_behaves_like_thirty() {
    for i in 0..6 {
        let ep = synth(5, i, 60.0);
        let (out, _) = detect(&ep.loaded.episode, &Config::default());
        assert!((out.fps - 60.0).abs() < 1e-6);
        assert_found(&ep, &out);
        assert!(frames_of(&out, Side::Left).is_empty(), "{}: the distractor hand never grasps", ep.truth.id);
    }
}

#[test]
fn a_hand_absent_for_the_whole_episode_is_reported_not_an_error() {
    let mut ep = synth(3, 0, 30.0);
    let e = &mut ep.loaded.episode;
    for f in &mut e.left {
        *f = HandFrame::missing(f.timestamp_ns, Side::Left);
    }
    let (out, rep) = detect(e, &Config::default());
    assert!(out.hands[&Side::Left].transitions.is_empty());
    assert_eq!(out.hands[&Side::Left].stats.tracked_frames, 0);
    assert!(rep.0.iter().any(|w| w.code == "hand_absent" && w.hand == Some(Side::Left)), "{:?}", rep.0);
    assert_found(&ep, &out);
    // An episode without any hand frames at all (empty track) too.
    let mut e2 = ep.loaded.episode.clone();
    e2.left.clear();
    let (out, _) = detect(&e2, &Config::default());
    assert!(out.hands[&Side::Left].transitions.is_empty());
}

#[test]
fn a_hand_that_never_grasps_has_no_transitions() {
    for i in 0..10 {
        let ep = synth(8, i, 30.0);
        let (out, _) = detect(&ep.loaded.episode, &Config::default());
        // The left hand reaches into the air, pauses open, and returns.
        assert!(frames_of(&out, Side::Left).is_empty(), "{}: {:?}", ep.truth.id, out.hands[&Side::Left].transitions);
        let rejected = &out.hands[&Side::Left].rejected;
        assert!(rejected.iter().any(|r| r.reason == "fingers_open"), "the pause is a candidate rejected for open fingers: {rejected:?}");
    }
}

#[test]
fn back_to_back_grasps_are_both_found() {
    let a = synth(21, 0, 30.0);
    let b = synth(21, 1, 30.0);
    let mut ep = a.loaded.episode.clone();
    let n = ep.len();
    let dt = ep.timestamps_ns[1] - ep.timestamps_ns[0];
    let t0 = ep.timestamps_ns[n - 1] + dt;
    let shift = |f: &HandFrame, k: usize| HandFrame { timestamp_ns: t0 + k as i64 * dt, ..f.clone() };
    ep.right.extend(b.loaded.episode.right.iter().enumerate().map(|(k, f)| shift(f, k)));
    ep.left.extend(b.loaded.episode.left.iter().enumerate().map(|(k, f)| shift(f, k)));
    ep.timestamps_ns.extend((0..b.loaded.episode.len()).map(|k| t0 + k as i64 * dt));
    let truth = HandTruth {
        transitions: vec![a.truth.transitions["right"][0], n + b.truth.transitions["right"][0]],
        dwells: vec![a.truth.dwells["right"][0], b.truth.dwells["right"][0].map(|f| f + n)],
        ..Default::default()
    };
    let (out, _) = detect(&ep, &Config::default());
    let m = match_hand(&frames_of(&out, Side::Right), &truth, 5, out.fps);
    assert_eq!(m.counts.true_positives, 2, "truth {:?}, detected {:?}", truth.transitions, frames_of(&out, Side::Right));
    assert_eq!(m.counts.false_positives, 0);
}

#[test]
fn a_glitch_during_the_dwell_neither_creates_nor_hides_the_event() {
    for i in 0..6 {
        let mut ep = synth(4, i, 30.0);
        let [touch, end] = ep.truth.dwells["right"][0];
        let mid = (touch + end) / 2;
        for f in mid - 1..=mid + 1 {
            for p in ep.loaded.episode.right[f].keypoints.iter_mut().flatten() {
                p[1] += 0.06;
                p[2] -= 0.04;
            }
        }
        let (out, rep) = detect(&ep.loaded.episode, &Config::default());
        assert_found(&ep, &out);
        assert!(out.hands[&Side::Right].stats.glitch_frames >= 3, "the three dwell frames are rejected");
        assert!(rep.0.iter().any(|w| w.code == "glitch_rejected" && w.severity == Severity::Info));
    }
}

#[test]
fn a_finger_glitch_with_low_confidence_is_ignored() {
    let mut ep = synth(4, 2, 30.0);
    let [touch, end] = ep.truth.dwells["right"][0];
    // Fingertips fly off for the whole dwell, but the tracker said it was unsure.
    for f in touch..=end {
        let hf = &mut ep.loaded.episode.right[f];
        for k in [4, 8, 12, 16, 20] {
            if let Some(p) = hf.keypoints[k].as_mut() {
                p[0] += 0.2;
            }
            hf.confidence[k] = 0.05;
        }
    }
    let (out, _) = detect(&ep.loaded.episode, &Config::default());
    assert_found(&ep, &out);
}

#[test]
fn nan_frames_are_missing_values_not_poison() {
    let mut ep = synth(6, 1, 30.0);
    let tr = ep.truth.transitions["right"][0];
    // Whole NaN frames during the carry, and NaN joints during the dwell.
    for f in tr + 10..tr + 13 {
        for p in ep.loaded.episode.right[f].keypoints.iter_mut().flatten() {
            *p = [f64::NAN; 3];
        }
    }
    for f in tr - 4..tr {
        ep.loaded.episode.right[f].keypoints[12] = Some([f64::NAN, 0.0, 0.0]);
    }
    let (out, _) = detect(&ep.loaded.episode, &Config::default());
    assert_found(&ep, &out);
    let t = &out.hands[&Side::Right].transitions[0];
    assert!(t.score.is_finite() && t.features.speed_mps.is_finite() && t.features.curl_change_deg.is_some_and(f64::is_finite));
    assert!(out.hands[&Side::Right].stats.bridged_frames >= 3);
}

#[test]
fn a_long_dropout_is_reported_and_not_interpolated() {
    let mut ep = synth(6, 2, 30.0);
    let tr = ep.truth.transitions["right"][0];
    // 1.2 s without the right hand, covering the grasp.
    for f in tr - 20..tr + 16 {
        let t = ep.loaded.episode.right[f].timestamp_ns;
        ep.loaded.episode.right[f] = HandFrame::missing(t, Side::Right);
    }
    let (out, rep) = detect(&ep.loaded.episode, &Config::default());
    let w = rep.0.iter().find(|w| w.code == "gap_not_bridged").expect("the gap is reported");
    assert_eq!((w.hand, w.frame, w.severity), (Some(Side::Right), Some(tr - 20), Severity::Warning));
    assert!(out.hands[&Side::Right].stats.unbridged_frames >= 36);
    assert!(
        out.hands[&Side::Right].transitions.iter().all(|t| t.frame < tr - 20 || t.frame >= tr + 16),
        "nothing is detected inside the gap"
    );
}

#[test]
fn an_episode_shorter_than_the_window_is_handled() {
    let ep = synth(2, 0, 30.0);
    let tr = ep.truth.transitions["right"][0];
    for (lo, hi) in [(tr - 10, tr + 10), (0, 3), (5, 6)] {
        let mut e = ep.loaded.episode.clone();
        e.timestamps_ns = e.timestamps_ns[lo..hi].to_vec();
        e.left = e.left[lo..hi].to_vec();
        e.right = e.right[lo..hi].to_vec();
        let (out, rep) = detect(&e, &Config::default());
        assert!(rep.0.iter().any(|w| w.code == "short_episode"), "{lo}..{hi}: {:?}", rep.0);
        for h in out.hands.values() {
            assert!(h.transitions.iter().all(|t| t.frame < hi - lo && t.score.is_finite()));
        }
    }
    // A single frame has no frame rate from timestamps: the meta fps is used.
    let mut e = ep.loaded.episode.clone();
    e.timestamps_ns.truncate(1);
    e.left.truncate(1);
    e.right.truncate(1);
    let (out, _) = detect(&e, &Config::default());
    assert_eq!(out.fps, 30.0);
}

#[test]
fn paper_mode_reports_the_speed_minimum_and_fires_on_releases() {
    let ep = synth(1, 0, 30.0);
    let (out, _) = detect(&ep.loaded.episode, &Config::paper());
    assert_eq!(out.mode, TransitionMode::Paper);
    let det = frames_of(&out, Side::Right);
    let rel = ep.truth.releases["right"][0];
    assert!(det.iter().any(|&f| f.abs_diff(rel) <= 30), "the release is a speed minimum with a turn: {det:?} (release {rel})");
}

#[test]
fn outputs_are_deterministic_and_keys_track_config_and_input() {
    let ep = synth(9, 3, 30.0);
    let (a, _) = detect(&ep.loaded.episode, &Config::default());
    let (b, _) = detect(&ep.loaded.episode, &Config::default());
    assert_eq!(a, b);
    let input = Input::from_episode(&ep.loaded.episode);
    let k = hoiprior_transitions::run_key_of_digest(&Config::default(), &input.digest());
    assert_eq!(k, hoiprior_transitions::run_key_of_digest(&Config::default(), &input.digest()));
    assert_ne!(k, hoiprior_transitions::run_key_of_digest(&Config::paper(), &input.digest()));
    let mut e2 = ep.loaded.episode.clone();
    e2.right[10].keypoints[3] = Some([0.0, 0.0, 0.0]);
    assert_ne!(k, hoiprior_transitions::run_key_of_digest(&Config::default(), &Input::from_episode(&e2).digest()));
}

#[test]
fn bad_config_and_bad_input_are_clear_errors() {
    let ep = synth(9, 0, 30.0);
    let bad = Config { smoothing_sigma_s: -1.0, ..Config::default() };
    let e = run(&bad, &Input::from_episode(&ep.loaded.episode), &mut Collect::default()).unwrap_err();
    assert!(e.to_string().contains("smoothing_sigma_s"), "{e}");
    let e = config_from_json(r#"{"local_window": 2.0}"#).unwrap_err();
    assert!(e.to_string().contains("local_window"), "{e}");
    let c = config_from_json(r#"{"mode": "paper", "local_window_s": 2.0}"#).unwrap();
    assert_eq!((c.mode, c.local_window_s), (TransitionMode::Paper, 2.0));
    let mut e2 = ep.loaded.episode.clone();
    e2.right.pop();
    let e = run(&Config::default(), &Input::from_episode(&e2), &mut Collect::default()).unwrap_err();
    assert!(e.to_string().contains("right hand has"), "{e}");
}

#[test]
fn the_plot_is_an_svg_with_both_hands_and_the_transition() {
    let ep = synth(9, 1, 30.0);
    let (out, _) = detect(&ep.loaded.episode, &Config { keep_series: true, ..Config::default() });
    let svg = hoiprior_transitions::plot::svg(&out, "test").unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("left hand: speed") && svg.contains("right hand: aperture"));
    let tr = out.hands[&Side::Right].transitions[0].frame;
    assert!(svg.contains(&format!("grasp f{tr}")), "the transition is labelled");
}

#[test]
fn noisier_tracks_raise_the_closure_needed_and_keep_f1_high() {
    let mut sum = Summary::default();
    let (mut quiet, mut noisy) = (0.0, 0.0);
    for i in 0..30 {
        let cfg = SynthConfig { render: false, jitter: 0.004, ..Default::default() };
        let ep = generate(1, i, &cfg);
        let (out, _) = detect(&ep.loaded.episode, &Config::default());
        noisy += out.hands[&Side::Right].stats.curl_noise_deg.unwrap();
        for side in Side::BOTH {
            sum.add(&match_hand(&frames_of(&out, side), &truth_of(&ep, side), 5, out.fps));
        }
        let (q, _) = detect(&synth(1, i, 30.0).loaded.episode, &Config::default());
        quiet += q.hands[&Side::Right].stats.curl_noise_deg.unwrap();
    }
    assert!(noisy > 1.5 * quiet, "the noise estimate follows the jitter: {noisy} vs {quiet}");
    assert!(sum.f1 >= 0.93, "F1 at 4 mm jitter {:.3}: {sum:?}", sum.f1);
}

#[test]
fn interleaved_near_duplicate_frames_use_the_mean_rate_and_warn() {
    // Pairs of frames 90 µs apart every 33 ms, like HOT3D's Aria sample.
    let ep = synth(2, 1, 60.0);
    let mut e = ep.loaded.episode.clone();
    let t: Vec<i64> = (0..e.len()).map(|i| (i / 2) as i64 * 33_333_333 + (i % 2) as i64 * 90_000).collect();
    e.timestamps_ns = t.clone();
    for (side, hand) in [(Side::Left, &mut e.left), (Side::Right, &mut e.right)] {
        for (f, h) in hand.iter_mut().enumerate() {
            h.timestamp_ns = t[f];
            assert_eq!(h.side, side);
        }
    }
    let (out, rep) = detect(&e, &Config::default());
    assert!((out.fps - 60.0).abs() < 0.5, "fps {}", out.fps);
    assert!(rep.0.iter().any(|w| w.code == "irregular_timestamps"));
}
