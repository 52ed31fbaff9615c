//! Where a stage gets pixels: the [`FrameSource`] trait and its implementations for the
//! canonical MCAP recording (embedded PNG images and depth), EgoDex (MP4 beside the HDF5,
//! decoded with `ffmpeg`) and memory (tests, generated episodes). This is the I/O edge of the
//! stage; [`crate::run`] only sees the trait.

use crate::LiftError;
use crate::image::{self, Depth, Rgb};
use hoiprior_datasets::mcap_io::McapEpisode;
use hoiprior_schemas::{SourceKind, topics};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Per-frame pixels of one episode's camera.
pub trait FrameSource {
    /// Human description (`mcap:PATH`, `video:PATH`) for messages.
    fn describe(&self) -> String;
    /// Whether the source has a recorded depth channel.
    fn has_depth(&self) -> bool;
    /// Pixel size of the frames where the source knows it (a video's own size, which the
    /// EgoDex HDF5 does not record).
    fn size(&self) -> Option<(usize, usize)> {
        None
    }
    /// Called once with every frame the stage will read, so sources can decode in one pass.
    fn prepare(&mut self, _frames: &[usize]) -> Result<(), LiftError> {
        Ok(())
    }
    /// RGB of `frame`; `None` when the frame has no image.
    fn rgb(&mut self, frame: usize) -> Result<Option<Rgb>, LiftError>;
    /// Recorded metric depth of `frame`; `None` when there is none.
    fn depth(&mut self, frame: usize) -> Result<Option<Depth>, LiftError>;
}

/// Frames held in memory.
#[derive(Debug, Clone, Default)]
pub struct MemoryFrames {
    pub rgb: Vec<Option<Rgb>>,
    pub depth: Vec<Option<Depth>>,
}

impl FrameSource for MemoryFrames {
    fn describe(&self) -> String {
        "memory".into()
    }
    fn has_depth(&self) -> bool {
        self.depth.iter().any(Option::is_some)
    }
    fn rgb(&mut self, frame: usize) -> Result<Option<Rgb>, LiftError> {
        Ok(self.rgb.get(frame).cloned().flatten())
    }
    fn depth(&mut self, frame: usize) -> Result<Option<Depth>, LiftError> {
        Ok(self.depth.get(frame).cloned().flatten())
    }
}

/// Embedded images of a canonical recording (`/camera/image`, `/camera/depth`).
#[derive(Debug)]
pub struct McapFrames {
    rec: McapEpisode,
    timestamps: Vec<i64>,
    has_depth: bool,
    rgb: BTreeMap<usize, Option<Rgb>>,
    depth: BTreeMap<usize, Option<Depth>>,
}

impl McapFrames {
    pub fn open(path: &Path, timestamps: Vec<i64>) -> Result<Self, LiftError> {
        let rec = McapEpisode::open(path).map_err(LiftError::Dataset)?;
        let t0 = timestamps.first().copied().unwrap_or(0);
        let has_depth = !rec.images_between(topics::CAMERA_DEPTH, t0, t0.saturating_add(1)).map_err(LiftError::Dataset)?.is_empty();
        Ok(McapFrames { rec, timestamps, has_depth, rgb: BTreeMap::new(), depth: BTreeMap::new() })
    }

    fn read(&self, topic: &str, frame: usize) -> Result<Option<Vec<u8>>, LiftError> {
        let Some(&t) = self.timestamps.get(frame) else { return Ok(None) };
        Ok(self.rec.images_between(topic, t, t.saturating_add(1)).map_err(LiftError::Dataset)?.into_iter().next().map(|(_, b)| b))
    }
}

impl FrameSource for McapFrames {
    fn describe(&self) -> String {
        format!("mcap:{}", self.rec.path().display())
    }
    fn has_depth(&self) -> bool {
        self.has_depth
    }
    fn prepare(&mut self, frames: &[usize]) -> Result<(), LiftError> {
        // One pass over the chunks of the time range instead of one per frame.
        let (Some(&lo), Some(&hi)) = (frames.iter().min(), frames.iter().max()) else { return Ok(()) };
        let (Some(&t0), Some(&t1)) = (self.timestamps.get(lo), self.timestamps.get(hi)) else { return Ok(()) };
        let path = self.rec.path().to_path_buf();
        let by_time: BTreeMap<i64, usize> = frames.iter().filter_map(|&f| self.timestamps.get(f).map(|&t| (t, f))).collect();
        for (t, bytes) in self.rec.images_between(topics::CAMERA_IMAGE, t0, t1 + 1).map_err(LiftError::Dataset)? {
            if let Some(&f) = by_time.get(&t) {
                self.rgb.insert(f, Some(image::rgb_from_png(&bytes, &path)?));
            }
        }
        if self.has_depth {
            for (t, bytes) in self.rec.images_between(topics::CAMERA_DEPTH, t0, t1 + 1).map_err(LiftError::Dataset)? {
                if let Some(&f) = by_time.get(&t) {
                    self.depth.insert(f, Some(image::depth_from_png_mm(&bytes, &path)?));
                }
            }
        }
        Ok(())
    }
    fn rgb(&mut self, frame: usize) -> Result<Option<Rgb>, LiftError> {
        if let Some(img) = self.rgb.get(&frame) {
            return Ok(img.clone());
        }
        let path = self.rec.path().to_path_buf();
        let img = self.read(topics::CAMERA_IMAGE, frame)?.map(|b| image::rgb_from_png(&b, &path)).transpose()?;
        self.rgb.insert(frame, img.clone());
        Ok(img)
    }
    fn depth(&mut self, frame: usize) -> Result<Option<Depth>, LiftError> {
        if !self.has_depth {
            return Ok(None);
        }
        if let Some(d) = self.depth.get(&frame) {
            return Ok(d.clone());
        }
        let path = self.rec.path().to_path_buf();
        let d = self.read(topics::CAMERA_DEPTH, frame)?.map(|b| image::depth_from_png_mm(&b, &path)).transpose()?;
        self.depth.insert(frame, d.clone());
        Ok(d)
    }
}

/// RGB frames of a video file (EgoDex `N.mp4`); no depth.
#[derive(Debug)]
pub struct VideoFrames {
    path: PathBuf,
    width: usize,
    height: usize,
    frames: BTreeMap<usize, Rgb>,
}

impl VideoFrames {
    /// Open `path`; its frame size is read with `ffprobe` (falling back to `width`×`height`).
    pub fn new(path: &Path, width: usize, height: usize) -> Result<Self, LiftError> {
        if !path.exists() {
            return Err(LiftError::Frames { path: path.into(), reason: "video file missing: lift needs pixels".into() });
        }
        let probed = std::process::Command::new("ffprobe")
            .args(["-v", "error", "-select_streams", "v:0", "-show_entries", "stream=width,height", "-of", "csv=p=0:s=x"])
            .arg(path)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| {
                let text = String::from_utf8_lossy(&o.stdout).trim().to_string();
                let (w, h) = text.split_once('x')?;
                Some((w.trim().parse().ok()?, h.trim().parse().ok()?))
            });
        let (width, height) = probed.unwrap_or((width, height));
        Ok(VideoFrames { path: path.into(), width, height, frames: BTreeMap::new() })
    }
}

impl FrameSource for VideoFrames {
    fn describe(&self) -> String {
        format!("video:{}", self.path.display())
    }
    fn size(&self) -> Option<(usize, usize)> {
        Some((self.width, self.height))
    }
    fn has_depth(&self) -> bool {
        false
    }
    fn prepare(&mut self, frames: &[usize]) -> Result<(), LiftError> {
        let (Some(&lo), Some(&hi)) = (frames.iter().min(), frames.iter().max()) else { return Ok(()) };
        let decoded = image::decode_video(&self.path, self.width, self.height, lo, hi)?;
        for &f in frames {
            if let Some(img) = decoded.get(f - lo) {
                self.frames.insert(f, img.clone());
            }
        }
        Ok(())
    }
    fn rgb(&mut self, frame: usize) -> Result<Option<Rgb>, LiftError> {
        if !self.frames.contains_key(&frame) {
            self.prepare(&[frame])?;
        }
        Ok(self.frames.get(&frame).cloned())
    }
    fn depth(&mut self, _frame: usize) -> Result<Option<Depth>, LiftError> {
        Ok(None)
    }
}

/// The pixel source of the episode at `path` (read by `hoiprior_datasets::load_episode`).
pub fn open_frames(path: &Path, episode: &hoiprior_schemas::Episode) -> Result<Box<dyn FrameSource>, LiftError> {
    if path.extension().is_some_and(|e| e == "mcap") {
        return Ok(Box::new(McapFrames::open(path, episode.timestamps_ns.clone())?));
    }
    match episode.meta.source {
        SourceKind::Egodex => {
            let cam = episode.meta.cameras.first().ok_or_else(|| LiftError::Frames { path: path.into(), reason: "no camera".into() })?;
            Ok(Box::new(VideoFrames::new(&path.with_extension("mp4"), cam.width as usize, cam.height as usize)?))
        }
        other => Err(LiftError::Frames {
            path: path.into(),
            reason: format!(
                "{other:?} episodes carry no pixels this stage can read; convert to MCAP with images, or use an EgoDex episode with its MP4"
            ),
        }),
    }
}
