//! Transition-detection throughput (frames per second, single core) on a long generated track,
//! both modes, against a baseline measured in the same run: one pass that reads every keypoint
//! and confidence of both hands once (summing them), the floor of any detector over the
//! episode model.
//!
//! A frame is one episode frame with both hands (hand-track frames/s is twice the figure).
//!
//! Run: `cargo bench -p hoiprior-transitions --bench transitions [-- EPISODES]` (default 200
//! synthetic episodes of about 150 frames, concatenated: 30 000 frames, 16.7 min at 30 Hz).
//! Prints a table and one JSON line.

use hoiprior_core::stage::Collect;
use hoiprior_core::stage::{Reporter, Stage};
use hoiprior_datasets::synth::{SynthConfig, generate};
use hoiprior_schemas::{Episode, HandFrame};
use hoiprior_transitions::{Config, Error, Input, Output, Transitions};

/// The stage through its contract.
fn run(cfg: &Config, input: &Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, Error> {
    Transitions::run(cfg, &mut { *input }, reporter)
}
use std::hint::black_box;
use std::time::{Duration, Instant};

fn median_time(reps: usize, mut f: impl FnMut()) -> Duration {
    f();
    let mut v: Vec<Duration> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    v.sort();
    v[v.len() / 2]
}

fn floor_pass(ep: &Episode) -> f64 {
    let mut s = 0.0;
    for hand in [&ep.left, &ep.right] {
        for f in hand.iter() {
            for (p, c) in f.keypoints.iter().zip(&f.confidence) {
                if let Some(p) = p {
                    s += p[0] + p[1] + p[2];
                }
                s += *c as f64;
            }
        }
    }
    s
}

fn main() {
    let episodes: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(200);
    let cfg = SynthConfig { render: false, ..Default::default() };
    let mut ep = generate(0, 0, &cfg).loaded.episode;
    for i in 1..episodes {
        let next = generate(0, i, &cfg).loaded.episode;
        let t0 = ep.timestamps_ns.last().copied().unwrap_or(0) + 33_333_333;
        let shift = |f: &HandFrame| HandFrame { timestamp_ns: f.timestamp_ns + t0, ..f.clone() };
        ep.left.extend(next.left.iter().map(shift));
        ep.right.extend(next.right.iter().map(shift));
        ep.timestamps_ns.extend(next.timestamps_ns.iter().map(|t| t + t0));
    }
    let n = ep.len();
    let reps = 9;
    let floor = median_time(reps, || {
        black_box(floor_pass(black_box(&ep)));
    });
    let input = Input::from_episode(&ep);
    let mut rows = Vec::new();
    // The third row skips the hand-shape step (every candidate is rejected on motion first):
    // the difference to `default` is what the finger-closure evidence costs.
    let rows_cfg = [
        ("default", Config::default()),
        ("paper", Config::paper()),
        ("default, no hand shape", Config { min_score: 1.0, ..Config::default() }),
    ];
    for (name, c) in rows_cfg {
        let mut found = 0;
        let t = median_time(reps, || {
            let out = run(&c, black_box(&input), &mut Collect::default()).expect("run");
            found = out.hands.values().map(|h| h.transitions.len()).sum();
        });
        rows.push((name, t, found));
    }
    let fps = |t: Duration| n as f64 / t.as_secs_f64();
    println!("transitions throughput, {n} frames ({episodes} episodes), one core, median of {reps}");
    println!("{:<22} {:>10} {:>14} {:>10} {:>12}", "pass", "ms", "frames/s", "× floor", "transitions");
    println!("{:<22} {:>10.2} {:>14.0} {:>10.2} {:>12}", "floor (read keypoints)", floor.as_secs_f64() * 1e3, fps(floor), 1.0, "-");
    for (name, t, found) in &rows {
        println!(
            "{:<22} {:>10.2} {:>14.0} {:>10.2} {:>12}",
            name,
            t.as_secs_f64() * 1e3,
            fps(*t),
            t.as_secs_f64() / floor.as_secs_f64(),
            found
        );
    }
    let json = serde_json::json!({
        "frames": n,
        "floor_frames_per_s": fps(floor),
        "default_frames_per_s": fps(rows[0].1),
        "paper_frames_per_s": fps(rows[1].1),
        "default_over_floor": rows[0].1.as_secs_f64() / floor.as_secs_f64(),
    });
    println!("{json}");
}
