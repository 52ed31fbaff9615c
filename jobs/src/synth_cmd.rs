//! `hoi synth`: synthetic episodes with ground truth, as canonical MCAP or in the EgoDex layout.

use crate::render::Render;
use anyhow::{Context, Result, bail};
use hoiprior_datasets::mcap_io;
use indicatif::ProgressBar;
use std::io::IsTerminal;
use std::path::Path;

/// What `hoi synth` generates.
#[derive(Debug, Clone, Copy)]
pub struct SynthOpts {
    pub episodes: usize,
    pub seed: u64,
    pub frames: usize,
    pub fps: f64,
    pub render: bool,
    pub jitter_m: f64,
}

/// `--size-range LO,HI`.
pub fn parse_size_range(text: &str) -> Result<[f64; 2]> {
    let range = text
        .split_once(',')
        .and_then(|(a, b)| Some([a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?]))
        .with_context(|| format!("--size-range {text:?}: expected LO,HI, e.g. 0.95,1.25"))?;
    if let Some(reason) = hoiprior_datasets::synth::check_size_range(range) {
        bail!("--size-range {text:?}: {reason}");
    }
    Ok(range)
}

/// `hoi synth`: write `o.episodes` episodes and their truth into `out`.
pub fn synth(out: &Path, o: &SynthOpts, size_range: [f64; 2], size: &str, format: &str, mistake: Option<&str>) -> Result<Synthesized> {
    let (episodes, seed) = (o.episodes, o.seed);
    if !(o.fps.is_finite() && o.fps > 0.0) {
        bail!("--fps {}: expected a positive frame rate", o.fps);
    }
    if !(o.jitter_m.is_finite() && o.jitter_m >= 0.0) {
        bail!("--jitter-mm {}: expected a non-negative number", o.jitter_m * 1000.0);
    }
    if format == "egodex" && !o.render {
        bail!("--format egodex writes the MP4 from rendered frames: drop --no-render");
    }
    use hoiprior_datasets::egodex_export::Mistake;
    if format != "mcap" && format != "egodex" {
        bail!("--format {format:?}: expected mcap or egodex");
    }
    let mistake = match mistake {
        None => None,
        Some("mm") => Some(Mistake::Millimetres),
        Some("frame") => Some(Mistake::ZUpAsYUp),
        Some(other) => bail!("--mistake {other:?}: expected mm or frame"),
    };
    if mistake.is_some() && format != "egodex" {
        bail!("--mistake needs --format egodex");
    }
    let (w, h) = size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
        .filter(|(w, h)| *w > 0 && *h > 0)
        .with_context(|| format!("--size {size:?}: expected WxH, e.g. 320x240"))?;
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let cfg = hoiprior_datasets::synth::SynthConfig {
        frames: o.frames,
        fps: o.fps,
        width: w,
        height: h,
        render: o.render,
        jitter: o.jitter_m,
        size_range,
        ..Default::default()
    };
    let pb = if std::io::stderr().is_terminal() { ProgressBar::new(episodes as u64) } else { ProgressBar::hidden() };
    let mut written = Vec::with_capacity(episodes);
    for i in 0..episodes {
        let ep = hoiprior_datasets::synth::generate(seed, i, &cfg);
        let id = ep.truth.id.clone();
        let (dir, stem) = if format == "egodex" {
            // EgoDex layout: task folder `synthetic`, episodes numbered.
            let dir = out.join("synthetic");
            std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
            hoiprior_datasets::egodex_export::write_hdf5_with(&ep.loaded.episode, &dir.join(format!("{i}.hdf5")), mistake)?;
            let frames: Vec<Vec<u8>> = ep.images.iter().map(|f| f.rgb_png.clone()).collect();
            hoiprior_datasets::egodex_export::write_mp4(&frames, cfg.fps, &dir.join(format!("{i}.mp4")))?;
            (dir, i.to_string())
        } else {
            mcap_io::write_episode_file_with_images(&ep.loaded, &ep.images, &out.join(format!("{id}.mcap")))?;
            (out.to_path_buf(), id.clone())
        };
        let truth = dir.join(format!("{stem}.truth.json"));
        hoiprior_datasets::write_atomic(&truth, &serde_json::to_vec_pretty(&ep.truth).expect("truth serializes"))?;
        written.push(SynthEpisode {
            id,
            frames: ep.loaded.episode.len(),
            instruction: ep.truth.instruction.clone(),
            intent: ep.truth.intent.clone(),
            style: ep.truth.style.clone(),
            region: ep.truth.region.clone(),
            transition_frame: ep.truth.transitions["right"][0],
        });
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(Synthesized { episodes: written })
}

/// One generated episode: its id, length, script and true transition.
#[derive(Debug, serde::Serialize)]
pub struct SynthEpisode {
    pub id: String,
    pub frames: usize,
    pub instruction: String,
    pub intent: String,
    pub style: String,
    pub region: String,
    /// The right hand's first true transition frame.
    pub transition_frame: usize,
}

/// What `hoi synth` wrote.
#[derive(Debug, serde::Serialize)]
pub struct Synthesized {
    pub episodes: Vec<SynthEpisode>,
}

impl Render for Synthesized {
    fn text(&self) {
        for e in &self.episodes {
            println!(
                "{}: {} frames, {} ({}, {} grasp of the {}), transition frame {}",
                e.id, e.frames, e.instruction, e.intent, e.style, e.region, e.transition_frame
            );
        }
    }
}
