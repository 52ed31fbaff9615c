//! Time per episode by step (frames, depth, mask, fusion, meshing) and peak memory of the `lift`
//! stage on generated episodes, for the three default paths: recorded depth + TSDF, recorded
//! depth + catalog registration, and multi-view stereo from RGB + poses + TSDF. For scale, the
//! same run times the floor every path pays: decoding the fused frames' PNGs.
//!
//! Run: `cargo bench -p hoiprior-lift --bench lift [-- EPISODES]` (default 3 episodes of seed 7,
//! 320×240). Prints a table and one JSON line per path. Peak memory is the process's resident
//! high-water mark (`VmHWM`), reset before each path.

use hoiprior_core::stage::Collect;
use hoiprior_core::stage::{Reporter, Stage};
use hoiprior_datasets::synth::{SynthConfig, SynthEpisode, generate};
use hoiprior_lift::image::{depth_from_png_mm, rgb_from_png};
use hoiprior_lift::source::MemoryFrames;
use hoiprior_lift::{Config, Input, Lift, LiftError, Output, StepTimes};

/// The stage through its contract.
fn run(cfg: &Config, input: &mut Input<'_>, reporter: &mut dyn Reporter) -> Result<Output, LiftError> {
    Lift::run(cfg, input, reporter)
}
use hoiprior_schemas::Side;
use std::path::Path;
use std::time::Instant;

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok()))
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn reset_peak() {
    // Linux: writing 5 to clear_refs resets the high-water mark to the current RSS.
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn frames(ep: &SynthEpisode, depth: bool) -> MemoryFrames {
    let p = Path::new("bench");
    MemoryFrames {
        rgb: ep.images.iter().map(|f| Some(rgb_from_png(&f.rgb_png, p).unwrap())).collect(),
        depth: ep.images.iter().map(|f| if depth { Some(depth_from_png_mm(&f.depth_png, p).unwrap()) } else { None }).collect(),
    }
}

fn main() {
    let n: usize = std::env::args().skip(1).find(|a| !a.starts_with('-')).and_then(|a| a.parse().ok()).unwrap_or(3);
    let eps: Vec<SynthEpisode> = (0..n).map(|i| generate(7, i + 3, &SynthConfig::default())).collect();
    // Floor: decode the PNGs of 10 frames (what every path reads).
    let t = Instant::now();
    for ep in &eps {
        for f in ep.images.iter().take(10) {
            std::hint::black_box(rgb_from_png(&f.rgb_png, Path::new("bench")).unwrap());
            std::hint::black_box(depth_from_png_mm(&f.depth_png, Path::new("bench")).unwrap());
        }
    }
    let floor = t.elapsed().as_secs_f64() / n as f64;
    println!(
        "lift benchmark: {n} episodes (320×240, 10 fused frames); floor (decode 10 RGB + depth PNGs) {:.1} ms/episode",
        1000.0 * floor
    );
    println!(
        "{:<22} {:>9} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>10}",
        "path", "total s", "depth", "mask", "fusion", "meshing", "x floor", "peak MiB", "objects"
    );
    for (name, depth, mesh) in [("channel+tsdf", true, "tsdf"), ("channel+catalog", true, "catalog"), ("mvs+tsdf", false, "tsdf")] {
        reset_peak();
        let mut times = StepTimes::default();
        let mut total = 0.0;
        let mut lifted = 0;
        for ep in &eps {
            let mut fr = frames(ep, depth);
            let catalog =
                if mesh == "catalog" { hoiprior_lift::files::catalog(&ep.loaded, Path::new("memory")).unwrap() } else { Vec::new() };
            let mut input = Input {
                episode: &ep.loaded.episode,
                frames: &mut fr,
                transitions: vec![(Side::Right, ep.truth.transitions["right"][0])],
                catalog,
            };
            let cfg = Config { mesh: mesh.into(), ..Config::default() };
            let t = Instant::now();
            if let Ok(out) = run(&cfg, &mut input, &mut Collect::default()) {
                lifted += out.objects.len();
                let s = out.times;
                times.depth_s += s.depth_s;
                times.mask_s += s.mask_s;
                times.fusion_s += s.fusion_s;
                times.meshing_s += s.meshing_s;
            }
            total += t.elapsed().as_secs_f64();
        }
        let per = |v: f64| v / n as f64;
        let peak = peak_rss_mib();
        println!(
            "{:<22} {:>9.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>9.0} {:>9.0} {:>10}",
            name,
            per(total),
            per(times.depth_s),
            per(times.mask_s),
            per(times.fusion_s),
            per(times.meshing_s),
            per(total) / floor,
            peak,
            format!("{lifted}/{n}")
        );
        println!(
            "{{\"path\":\"{name}\",\"episodes\":{n},\"total_s\":{:.4},\"depth_s\":{:.4},\"mask_s\":{:.4},\"fusion_s\":{:.4},\"meshing_s\":{:.4},\"floor_s\":{floor:.5},\"peak_rss_mib\":{peak:.1}}}",
            per(total),
            per(times.depth_s),
            per(times.mask_s),
            per(times.fusion_s),
            per(times.meshing_s)
        );
    }
}
