//! Images in memory (row-major, tightly packed) and their decoding: PNG (8-bit RGB/grey,
//! 16-bit depth in millimetres) with the `png` crate, video frames with the `ffmpeg` command
//! (Debian's package, the same decoder OpenCV's `VideoCapture` wraps).

use crate::LiftError;
use std::path::Path;

/// An RGB8 image.
#[derive(Debug, Clone, PartialEq)]
pub struct Rgb {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl Rgb {
    /// Luma in [0, 1] (Rec. 601 weights).
    pub fn gray(&self) -> Vec<f32> {
        self.data.chunks_exact(3).map(|p| (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0).collect()
    }

    /// HSV value in [0, 1]: the largest channel of each pixel.
    pub fn value(&self) -> Vec<f32> {
        self.data.chunks_exact(3).map(|p| p[0].max(p[1]).max(p[2]) as f32 / 255.0).collect()
    }
}

/// Metric depth along the camera z axis (m); 0 where unknown.
#[derive(Debug, Clone, PartialEq)]
pub struct Depth {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Depth {
    pub fn at(&self, u: usize, v: usize) -> f32 {
        self.data[v * self.width + u]
    }
    /// Valid (positive, finite) pixels.
    pub fn valid(&self) -> usize {
        self.data.iter().filter(|d| d.is_finite() && **d > 0.0).count()
    }
}

fn decode_png(bytes: &[u8], what: &str, path: &Path) -> Result<(png::OutputInfo, Vec<u8>), LiftError> {
    let bad = |e: String| LiftError::Frames { path: path.into(), reason: format!("{what}: {e}") };
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::IDENTITY);
    let mut reader = dec.read_info().map_err(|e| bad(e.to_string()))?;
    let mut buf = vec![0; reader.output_buffer_size().ok_or_else(|| bad("image too large".into()))?];
    let info = reader.next_frame(&mut buf).map_err(|e| bad(e.to_string()))?;
    buf.truncate(info.buffer_size());
    Ok((info, buf))
}

/// Decode an 8-bit RGB (or grey, expanded) PNG.
pub fn rgb_from_png(bytes: &[u8], path: &Path) -> Result<Rgb, LiftError> {
    let (info, buf) = decode_png(bytes, "RGB image", path)?;
    let (w, h) = (info.width as usize, info.height as usize);
    let data = match (info.color_type, info.bit_depth) {
        (png::ColorType::Rgb, png::BitDepth::Eight) => buf,
        (png::ColorType::Rgba, png::BitDepth::Eight) => buf.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        (png::ColorType::Grayscale, png::BitDepth::Eight) => buf.iter().flat_map(|&g| [g, g, g]).collect(),
        (c, d) => return Err(LiftError::Frames { path: path.into(), reason: format!("RGB image: unsupported PNG {c:?} {d:?}") }),
    };
    Ok(Rgb { width: w, height: h, data })
}

/// Decode a 16-bit PNG of depth in millimetres (0 = no depth).
pub fn depth_from_png_mm(bytes: &[u8], path: &Path) -> Result<Depth, LiftError> {
    let (info, buf) = decode_png(bytes, "depth image", path)?;
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Sixteen {
        return Err(LiftError::Frames {
            path: path.into(),
            reason: format!("depth image: expected 16-bit grey PNG (mm), got {:?} {:?}", info.color_type, info.bit_depth),
        });
    }
    let data = buf.chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]]) as f32 / 1000.0).collect();
    Ok(Depth { width: info.width as usize, height: info.height as usize, data })
}

/// Decode a single-channel 8-bit PNG (instance masks).
pub fn gray8_from_png(bytes: &[u8], path: &Path) -> Result<(usize, usize, Vec<u8>), LiftError> {
    let (info, buf) = decode_png(bytes, "mask image", path)?;
    if info.color_type != png::ColorType::Grayscale || info.bit_depth != png::BitDepth::Eight {
        return Err(LiftError::Frames { path: path.into(), reason: "mask image: expected 8-bit grey PNG".into() });
    }
    Ok((info.width as usize, info.height as usize, buf))
}

/// Decode frames `first..=last` of a video to RGB with `ffmpeg` (only that range is kept).
pub fn decode_video(path: &Path, width: usize, height: usize, first: usize, last: usize) -> Result<Vec<Rgb>, LiftError> {
    let filter = format!("select='between(n\\,{first}\\,{last})'");
    let out = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(path)
        .args(["-vf", &filter, "-vsync", "0", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", &format!("{width}x{height}"), "-"])
        .stdin(std::process::Stdio::null())
        .output()
        .map_err(|e| LiftError::Frames {
            path: path.into(),
            reason: format!("cannot run `ffmpeg` to decode the video ({e}); install Debian's ffmpeg package"),
        })?;
    if !out.status.success() {
        let msg = String::from_utf8_lossy(&out.stderr);
        return Err(LiftError::Frames { path: path.into(), reason: format!("ffmpeg could not decode the video: {}", msg.trim()) });
    }
    let size = width * height * 3;
    let frames: Vec<Rgb> = out.stdout.chunks_exact(size).map(|c| Rgb { width, height, data: c.to_vec() }).collect();
    if frames.len() < last + 1 - first {
        return Err(LiftError::Frames {
            path: path.into(),
            reason: format!("video has only {} frames in {first}..={last} (the episode has more frames than the video)", frames.len()),
        });
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The value channel keeps a saturated colour's contrast, which luma dilutes.
    #[test]
    fn value_keeps_the_contrast_of_a_saturated_colour() {
        // Two red pixels of different brightness, and a grey one.
        let img = Rgb { width: 3, height: 1, data: vec![200, 20, 20, 100, 10, 10, 90, 90, 90] };
        let v = img.value();
        let l = img.gray();
        assert!((v[0] - 200.0 / 255.0).abs() < 1e-6 && (v[1] - 100.0 / 255.0).abs() < 1e-6);
        assert!((v[2] - l[2]).abs() < 1e-6, "grey: value and luma agree");
        assert!((v[0] - v[1]) > 2.5 * (l[0] - l[1]), "red: value contrast {} against luma {}", v[0] - v[1], l[0] - l[1]);
    }
}
