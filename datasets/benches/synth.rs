//! Synthetic-episode throughput: rendering frames/s at 320×240 and whole episodes per minute,
//! against the episode script alone (scene, grasp synthesis, tracks; no rendering) measured in
//! the same run. One core.
//!
//! Run: `cargo bench -p hoiprior-datasets --bench synth`.

use hoiprior_datasets::synth::{SynthConfig, generate};
use std::time::Instant;

fn main() {
    let episodes = 3;
    let frames = 150;
    let base = SynthConfig { frames, render: false, ..Default::default() };
    let full = SynthConfig { frames, ..Default::default() };
    let t = Instant::now();
    for i in 0..episodes {
        std::hint::black_box(generate(11, i, &base));
    }
    let script = t.elapsed().as_secs_f64() / episodes as f64;
    let t = Instant::now();
    let mut bytes = 0usize;
    for i in 0..episodes {
        let e = generate(11, i, &full);
        bytes += e.images.iter().map(|f| f.rgb_png.len() + f.depth_png.len() + f.mask_png.len()).sum::<usize>();
    }
    let whole = t.elapsed().as_secs_f64() / episodes as f64;
    let render = whole - script;
    println!("synthetic episodes: {frames} frames at 320×240, {episodes} episodes, one core");
    println!("{:<46} {:>12}", "", "s / episode");
    println!("{:<46} {:>12.3}", "baseline: episode script (no rendering)", script);
    println!("{:<46} {:>12.3}", "with rendering (RGB, depth, mask + PNG)", whole);
    println!(
        "rendering: {:.1} frames/s; {:.1} episodes/min; {:.1}× the script's time; {:.0} kB of PNG per frame",
        frames as f64 / render,
        60.0 / whole,
        whole / script,
        bytes as f64 / (episodes * frames) as f64 / 1024.0
    );
    println!(
        "{{\"bench\":\"synth\",\"script_s\":{script:.4},\"episode_s\":{whole:.4},\"render_fps\":{:.2},\"episodes_per_min\":{:.2},\"ratio\":{:.2}}}",
        frames as f64 / render,
        60.0 / whole,
        whole / script
    );
}
