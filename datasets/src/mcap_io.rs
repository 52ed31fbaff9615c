//! The canonical recording: one episode per MCAP file (zstd chunks, JSON messages).
//!
//! Channels (see [`hoiprior_schemas::topics`]): `/hands/left`, `/hands/right`
//! (`hoiprior.HandFrame`, one message per frame and hand, also when the hand is missing, so the
//! frame timeline survives), `/tf` (`foxglove.FrameTransform`: `world` → `camera/<id>` and
//! `world` → `object/<uid>`), `/camera/frames` (`hoiprior.CameraFrame`), `/camera/calibration`
//! (`foxglove.CameraCalibration`), `/scene` (`foxglove.SceneUpdate` with the glb meshes, for
//! viewing). The [`EpisodeMeta`] is the MCAP metadata record `hoiprior.episode`; meshes are
//! attachments `mesh/<uid>.<ext>`. Every message's log time is its frame's timestamp.
//!
//! [`McapEpisode`] reads through the summary's chunk index: opening reads only the summary and the
//! metadata record; [`McapEpisode::frames_between`] decompresses only the chunks that overlap the
//! requested time range, one at a time.

use crate::error::{DatasetError, Result};
use crate::{LoadedEpisode, MeshBlob};
use base64::Engine as _;
use hoiprior_schemas::foxglove::{self, FrameTransform, Time};
use hoiprior_schemas::{CameraFrame, Episode, EpisodeMeta, FrameRef, HandFrame, Pose, SCHEMA_VERSION, Side, topics};
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Chunk size: small enough that reading one frame decompresses little.
const CHUNK_SIZE: u64 = 256 * 1024;

fn mcap_err(path: &Path, e: impl ToString) -> DatasetError {
    DatasetError::corrupt(path, "MCAP", e)
}

fn camera_frame_id(id: &str) -> String {
    format!("camera/{id}")
}

fn object_frame_id(uid: &str) -> String {
    format!("object/{uid}")
}

/// Name of the attachment holding a mesh.
pub fn mesh_attachment_name(uid: &str, format: &str) -> String {
    format!("{}{uid}.{format}", topics::MESH_ATTACHMENT_PREFIX)
}

fn fox_calibration(c: &hoiprior_schemas::CameraCalibration, t0: i64) -> foxglove::CameraCalibration {
    use hoiprior_schemas::CameraModelKind as K;
    let (model, d) = match c.model {
        K::Pinhole => {
            let mut d = c.distortion.clone();
            d.resize(d.len().max(5), 0.0);
            ("plumb_bob".to_string(), d)
        }
        // Foxglove has no FISHEYE624: its radial part is the Kannala–Brandt polynomial.
        K::Fisheye624 | K::FisheyeRadTanThinPrism => ("kannala_brandt".to_string(), c.distortion.iter().take(4).copied().collect()),
    };
    foxglove::CameraCalibration {
        timestamp: Time::from_ns(t0),
        frame_id: camera_frame_id(&c.id),
        width: c.width,
        height: c.height,
        distortion_model: model,
        d,
        k: [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

struct Channels {
    ids: BTreeMap<&'static str, u16>,
    seq: u32,
}

impl Channels {
    fn write<W: Write + Seek, T: serde::Serialize>(
        &mut self,
        w: &mut mcap::Writer<W>,
        topic: &str,
        t: i64,
        msg: &T,
    ) -> mcap::McapResult<()> {
        let data = serde_json::to_vec(msg).expect("records serialize");
        self.seq += 1;
        let header =
            mcap::records::MessageHeader { channel_id: self.ids[topic], sequence: self.seq, log_time: t as u64, publish_time: t as u64 };
        w.write_to_known_channel(&header, &data)
    }
}

/// Encoded images of one frame (PNG bytes), written next to the frame's other messages.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameImages {
    pub rgb_png: Vec<u8>,
    /// 16-bit PNG, millimetres.
    pub depth_png: Vec<u8>,
    /// 8-bit PNG of instance ids.
    pub mask_png: Vec<u8>,
}

/// Write an episode (and its meshes as attachments) as a canonical MCAP recording.
/// `path` is only used in error messages.
pub fn write_episode<W: Write + Seek>(loaded: &LoadedEpisode, out: W, path: &Path) -> Result<()> {
    write_episode_with_images(loaded, &[], out, path)
}

/// [`write_episode`] plus per-frame images (`images[i]` for frame `i`; may be shorter).
pub fn write_episode_with_images<W: Write + Seek>(loaded: &LoadedEpisode, images: &[FrameImages], out: W, path: &Path) -> Result<()> {
    let ep = &loaded.episode;
    crate::validate::check_timestamps(path, "timestamps_ns", &ep.timestamps_ns)?;
    let err = |e: mcap::McapError| mcap_err(path, e);
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(CHUNK_SIZE))
        .profile("")
        .library(format!("hoiprior {}", env!("CARGO_PKG_VERSION")))
        .create(out)
        .map_err(err)?;
    let plan: [(&'static str, &'static str); 9] = [
        (topics::HAND_LEFT, "hoiprior.HandFrame"),
        (topics::HAND_RIGHT, "hoiprior.HandFrame"),
        (topics::TF, "foxglove.FrameTransform"),
        (topics::CAMERA_FRAMES, "hoiprior.CameraFrame"),
        (topics::CAMERA_CALIBRATION, "foxglove.CameraCalibration"),
        (topics::SCENE, "foxglove.SceneUpdate"),
        (topics::CAMERA_IMAGE, "foxglove.CompressedImage"),
        (topics::CAMERA_DEPTH, "foxglove.CompressedImage"),
        (topics::CAMERA_MASK, "foxglove.CompressedImage"),
    ];
    let mut ids = BTreeMap::new();
    let mut schema_ids: BTreeMap<&str, u16> = BTreeMap::new();
    let chan_meta = BTreeMap::from([("hoiprior.schema_version".to_string(), SCHEMA_VERSION.to_string())]);
    for (topic, schema) in plan {
        let sid = match schema_ids.get(schema) {
            Some(&s) => s,
            None => {
                let cs = hoiprior_schemas::channel_schema(schema).expect("every channel has a schema");
                let s = w.add_schema(schema, "jsonschema", &serde_json::to_vec(&cs.schema).expect("schema serializes")).map_err(err)?;
                schema_ids.insert(schema, s);
                s
            }
        };
        ids.insert(topic, w.add_channel(sid, topic, "json", &chan_meta).map_err(err)?);
    }
    let mut ch = Channels { ids, seq: 0 };

    // Metadata: the episode meta with mesh references pointing into this file.
    let mut meta = ep.meta.clone();
    for o in &mut meta.objects {
        if let Some(m) = &mut o.mesh
            && loaded.meshes.iter().any(|b| b.uid == o.uid)
        {
            m.uri = format!("attachment:{}", mesh_attachment_name(&o.uid, &m.format));
        }
    }
    let meta_json = serde_json::to_string(&meta).expect("meta serializes");
    w.write_metadata(&mcap::records::Metadata {
        name: topics::META_RECORD.to_string(),
        metadata: BTreeMap::from([("schema_version".to_string(), SCHEMA_VERSION.to_string()), ("episode_meta".to_string(), meta_json)]),
    })
    .map_err(err)?;

    let t0 = ep.timestamps_ns.first().copied().unwrap_or(0);
    for c in &meta.cameras {
        ch.write(&mut w, topics::CAMERA_CALIBRATION, t0, &fox_calibration(c, t0)).map_err(err)?;
    }
    let b64 = base64::engine::general_purpose::STANDARD;
    let models: Vec<foxglove::SceneEntity> = loaded
        .meshes
        .iter()
        .filter(|m| m.format == "glb")
        .map(|m| foxglove::SceneEntity {
            timestamp: Time::from_ns(t0),
            frame_id: object_frame_id(&m.uid),
            id: m.uid.clone(),
            frame_locked: true,
            models: vec![foxglove::ModelPrimitive {
                pose: foxglove::FoxPose {
                    position: foxglove::Vector3 { x: 0.0, y: 0.0, z: 0.0 },
                    orientation: foxglove::Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 },
                },
                scale: foxglove::Vector3 { x: 1.0, y: 1.0, z: 1.0 },
                color: foxglove::Color { r: 0.8, g: 0.8, b: 0.8, a: 1.0 },
                override_color: false,
                url: String::new(),
                media_type: "model/gltf-binary".into(),
                data: b64.encode(&m.bytes),
            }],
        })
        .collect();
    if !models.is_empty() {
        ch.write(&mut w, topics::SCENE, t0, &foxglove::SceneUpdate { entities: models }).map_err(err)?;
    }

    let cam_id = meta.cameras.first().map(|c| c.id.clone()).unwrap_or_else(|| "main".into());
    for (i, &t) in ep.timestamps_ns.iter().enumerate() {
        ch.write(&mut w, topics::HAND_LEFT, t, &ep.left[i]).map_err(err)?;
        ch.write(&mut w, topics::HAND_RIGHT, t, &ep.right[i]).map_err(err)?;
        if let Some(Some(p)) = ep.camera_poses.get(i) {
            ch.write(&mut w, topics::TF, t, &FrameTransform::from_pose(t, "world", &camera_frame_id(&cam_id), p)).map_err(err)?;
        }
        for (uid, poses) in &ep.object_poses {
            if let Some(Some(p)) = poses.get(i) {
                ch.write(&mut w, topics::TF, t, &FrameTransform::from_pose(t, "world", &object_frame_id(uid), p)).map_err(err)?;
            }
        }
        if let Some(img) = images.get(i) {
            let frame_id = camera_frame_id(&cam_id);
            for (topic, bytes) in
                [(topics::CAMERA_IMAGE, &img.rgb_png), (topics::CAMERA_DEPTH, &img.depth_png), (topics::CAMERA_MASK, &img.mask_png)]
            {
                let msg = foxglove::CompressedImage {
                    timestamp: Time::from_ns(t),
                    frame_id: frame_id.clone(),
                    data: b64.encode(bytes),
                    format: "png".into(),
                };
                ch.write(&mut w, topic, t, &msg).map_err(err)?;
            }
            let cf = CameraFrame {
                timestamp_ns: t,
                camera_id: cam_id.clone(),
                image: Some(FrameRef::Channel { topic: topics::CAMERA_IMAGE.into(), log_time_ns: t }),
                depth: Some(FrameRef::Channel { topic: topics::CAMERA_DEPTH.into(), log_time_ns: t }),
            };
            ch.write(&mut w, topics::CAMERA_FRAMES, t, &cf).map_err(err)?;
        } else if let Some(Some(cf)) = ep.camera_frames.get(i) {
            ch.write(&mut w, topics::CAMERA_FRAMES, t, cf).map_err(err)?;
        }
    }
    for m in &loaded.meshes {
        let media = match m.format.as_str() {
            "glb" => "model/gltf-binary",
            "ply" => "application/x-ply",
            _ => "text/plain",
        };
        w.attach(&mcap::Attachment {
            log_time: t0 as u64,
            create_time: t0 as u64,
            name: mesh_attachment_name(&m.uid, &m.format),
            media_type: media.into(),
            data: std::borrow::Cow::Borrowed(&m.bytes),
        })
        .map_err(err)?;
    }
    w.finish().map_err(err)?;
    Ok(())
}

/// Write to `path` through a temporary file in the same folder, renamed into place at the end:
/// a crash never leaves a half-written recording under the final name.
pub fn write_episode_file(loaded: &LoadedEpisode, path: &Path) -> Result<()> {
    write_episode_file_with_images(loaded, &[], path)
}

/// [`write_episode_file`] with per-frame images.
pub fn write_episode_file_with_images(loaded: &LoadedEpisode, images: &[FrameImages], path: &Path) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, "create folder", e))?;
    let tmp = dir.join(format!(".{}.tmp-{}", path.file_name().and_then(|s| s.to_str()).unwrap_or("out"), std::process::id()));
    let result = (|| {
        let f = std::fs::File::create(&tmp).map_err(|e| DatasetError::io(&tmp, "create", e))?;
        let mut buf = std::io::BufWriter::new(f);
        write_episode_with_images(loaded, images, &mut buf, path)?;
        let f = buf.into_inner().map_err(|e| DatasetError::io(&tmp, "write", e.into_error()))?;
        f.sync_all().map_err(|e| DatasetError::io(&tmp, "sync", e))?;
        std::fs::rename(&tmp, path).map_err(|e| DatasetError::io(path, "rename into place", e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// One decoded frame of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct McapFrame {
    pub timestamp_ns: i64,
    pub left: Option<HandFrame>,
    pub right: Option<HandFrame>,
    pub camera_pose: Option<Pose>,
    pub camera_frame: Option<CameraFrame>,
    /// `T_world_from_object` by uid (sorted).
    pub object_poses: BTreeMap<String, Pose>,
}

impl McapFrame {
    /// A frame at `t` with nothing decoded yet.
    pub fn empty(timestamp_ns: i64) -> Self {
        McapFrame { timestamp_ns, left: None, right: None, camera_pose: None, camera_frame: None, object_poses: BTreeMap::new() }
    }
}

/// An opened canonical recording (memory-mapped; frames decoded on demand).
pub struct McapEpisode {
    path: PathBuf,
    mmap: memmap2::Mmap,
    summary: mcap::Summary,
    meta: EpisodeMeta,
    chunks: Vec<mcap::records::ChunkIndex>,
}

impl std::fmt::Debug for McapEpisode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapEpisode").field("path", &self.path).field("id", &self.meta.id).finish()
    }
}

impl McapEpisode {
    /// Open a recording: reads the summary and the episode metadata only.
    pub fn open(path: &Path) -> Result<Self> {
        let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, "open", e))?;
        // SAFETY-free: memmap2's map is `unsafe` only because another process may truncate the
        // file; we read through bounds-checked slices and surface errors.
        let mmap = map_file(&file, path)?;
        if mmap.len() < 8 || &mmap[..8] != mcap::MAGIC {
            return Err(DatasetError::UnknownSource { path: path.into(), reason: "no MCAP magic at the start".into() });
        }
        let summary = mcap::Summary::read(&mmap)
            .map_err(|e| mcap_err(path, e))?
            .ok_or_else(|| mcap_err(path, "no summary section (file truncated or still being written?)"))?;
        let idx = summary
            .metadata_indexes
            .iter()
            .find(|m| m.name == topics::META_RECORD)
            .ok_or_else(|| DatasetError::invalid(path, topics::META_RECORD, "metadata record missing: not a hoiprior recording"))?;
        let rec = mcap::read::metadata(&mmap, idx).map_err(|e| mcap_err(path, e))?;
        let version = rec.metadata.get("schema_version").cloned().unwrap_or_default();
        if version.split('.').next() != SCHEMA_VERSION.split('.').next() {
            return Err(DatasetError::invalid(
                path,
                "schema_version",
                format!("recording has schema {version}, this build reads {SCHEMA_VERSION}"),
            ));
        }
        let json = rec.metadata.get("episode_meta").ok_or_else(|| DatasetError::invalid(path, "episode_meta", "missing"))?;
        let meta: EpisodeMeta = serde_json::from_str(json).map_err(|e| DatasetError::invalid(path, "episode_meta", e.to_string()))?;
        let mut chunks = summary.chunk_indexes.clone();
        chunks.sort_by_key(|c| c.chunk_start_offset);
        Ok(McapEpisode { path: path.into(), mmap, summary, meta, chunks })
    }

    /// The episode metadata.
    pub fn meta(&self) -> &EpisodeMeta {
        &self.meta
    }

    /// Path of the recording.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of frames (from the summary statistics; no message is decoded).
    pub fn frame_count(&self) -> usize {
        let Some(stats) = &self.summary.stats else { return 0 };
        self.summary
            .channels
            .iter()
            .filter(|(_, c)| c.topic == topics::HAND_LEFT)
            .map(|(id, _)| stats.channel_message_counts.get(id).copied().unwrap_or(0) as usize)
            .sum()
    }

    /// Number of chunks in the recording.
    pub fn chunk_count(&self) -> usize {
        self.chunks.len()
    }

    /// Time span `(first, last)` of the frames in ns.
    pub fn time_range(&self) -> Option<(i64, i64)> {
        self.summary.stats.as_ref().map(|s| (s.message_start_time as i64, s.message_end_time as i64))
    }

    /// Stream frames with `start_ns <= t < end_ns`, decompressing only overlapping chunks.
    pub fn frames_between(&self, start_ns: i64, end_ns: i64) -> FrameIter<'_> {
        FrameIter {
            ep: self,
            chunk: 0,
            start: start_ns,
            end: end_ns,
            pending: Vec::new().into_iter(),
            current: None,
            failed: false,
            decoded: 0,
        }
    }

    /// Stream all frames.
    pub fn frames(&self) -> FrameIter<'_> {
        self.frames_between(i64::MIN, i64::MAX)
    }

    /// The frame at exactly `t_ns`, if any.
    pub fn frame_at(&self, t_ns: i64) -> Result<Option<McapFrame>> {
        match self.frames_between(t_ns, t_ns.saturating_add(1)).next() {
            Some(r) => r.map(Some),
            None => Ok(None),
        }
    }

    /// The mesh attachment of object `uid`.
    pub fn mesh(&self, uid: &str) -> Result<Option<MeshBlob>> {
        let prefix = format!("{}{uid}.", topics::MESH_ATTACHMENT_PREFIX);
        let Some(idx) = self.summary.attachment_indexes.iter().find(|a| a.name.starts_with(&prefix)) else { return Ok(None) };
        let a = mcap::read::attachment(&self.mmap, idx).map_err(|e| mcap_err(&self.path, e))?;
        let format = a.name[prefix.len()..].to_string();
        Ok(Some(MeshBlob { uid: uid.to_string(), format, bytes: a.data.into_owned() }))
    }

    /// The embedded images on `topic` (`/camera/image`, `/camera/depth`, `/camera/mask`) with
    /// `start_ns <= t < end_ns`, as `(log_time_ns, encoded bytes)` sorted by time; only chunks
    /// overlapping the range are decompressed.
    pub fn images_between(&self, topic: &str, start_ns: i64, end_ns: i64) -> Result<Vec<(i64, Vec<u8>)>> {
        let b64 = base64::engine::general_purpose::STANDARD;
        let mut out = Vec::new();
        for idx in &self.chunks {
            if (idx.message_end_time as i64) < start_ns || (idx.message_start_time as i64) >= end_ns {
                continue;
            }
            for m in self.summary.stream_chunk(&self.mmap, idx).map_err(|e| mcap_err(&self.path, e))? {
                let m = m.map_err(|e| mcap_err(&self.path, e))?;
                let t = m.log_time as i64;
                if m.channel.topic != topic || t < start_ns || t >= end_ns {
                    continue;
                }
                let img: foxglove::CompressedImage = serde_json::from_slice(&m.data)
                    .map_err(|e| DatasetError::invalid(&self.path, topic, format!("bad image message at t={t}: {e}")))?;
                let bytes = b64
                    .decode(img.data.as_bytes())
                    .map_err(|e| DatasetError::invalid(&self.path, topic, format!("image at t={t} is not base64: {e}")))?;
                out.push((t, bytes));
            }
        }
        out.sort_by_key(|(t, _)| *t);
        Ok(out)
    }

    /// Decode the whole recording into memory (what `hoi convert` and the Python API use).
    pub fn load(&self) -> Result<LoadedEpisode> {
        let mut ep = Episode {
            meta: self.meta.clone(),
            timestamps_ns: Vec::new(),
            left: Vec::new(),
            right: Vec::new(),
            camera_poses: Vec::new(),
            camera_frames: Vec::new(),
            object_poses: self.meta.objects.iter().map(|o| (o.uid.clone(), Vec::new())).collect(),
        };
        for f in self.frames() {
            let f = f?;
            let t = f.timestamp_ns;
            ep.timestamps_ns.push(t);
            ep.left.push(f.left.unwrap_or_else(|| HandFrame::missing(t, Side::Left)));
            ep.right.push(f.right.unwrap_or_else(|| HandFrame::missing(t, Side::Right)));
            ep.camera_poses.push(f.camera_pose);
            ep.camera_frames.push(f.camera_frame);
            for (uid, track) in ep.object_poses.iter_mut() {
                track.push(f.object_poses.get(uid).copied());
            }
        }
        let mut meshes = Vec::new();
        for o in &self.meta.objects {
            if let Some(m) = self.mesh(&o.uid)? {
                meshes.push(m);
            }
        }
        Ok(LoadedEpisode { episode: ep, meshes })
    }
}

#[allow(unsafe_code)]
fn map_file(file: &std::fs::File, path: &Path) -> Result<memmap2::Mmap> {
    // SAFETY: the map is read-only; concurrent truncation by another process is the documented
    // hazard of memory maps, and recordings are written once through a temp-file rename.
    unsafe { memmap2::Mmap::map(file) }.map_err(|e| DatasetError::io(path, "memory-map", e))
}

/// Iterator over frames of a recording (see [`McapEpisode::frames_between`]).
pub struct FrameIter<'a> {
    ep: &'a McapEpisode,
    chunk: usize,
    start: i64,
    end: i64,
    pending: std::vec::IntoIter<(i64, Arc<str>, Vec<u8>)>,
    current: Option<McapFrame>,
    failed: bool,
    decoded: usize,
}

impl std::fmt::Debug for FrameIter<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameIter").field("chunk", &self.chunk).finish()
    }
}

impl FrameIter<'_> {
    /// Chunks decompressed so far (reading a short range touches only its chunks).
    pub fn chunks_decoded(&self) -> usize {
        self.decoded
    }

    /// Decompress the next chunk overlapping the range; false when none is left.
    fn load_next_chunk(&mut self) -> Result<bool> {
        while self.chunk < self.ep.chunks.len() {
            let idx = &self.ep.chunks[self.chunk];
            self.chunk += 1;
            if (idx.message_end_time as i64) < self.start || (idx.message_start_time as i64) >= self.end {
                continue;
            }
            self.decoded += 1;
            let mut v = Vec::new();
            for m in self.ep.summary.stream_chunk(&self.ep.mmap, idx).map_err(|e| mcap_err(&self.ep.path, e))? {
                let m = m.map_err(|e| mcap_err(&self.ep.path, e))?;
                let t = m.log_time as i64;
                if t >= self.start && t < self.end {
                    v.push((t, Arc::<str>::from(m.channel.topic.as_str()), m.data.into_owned()));
                }
            }
            self.pending = v.into_iter();
            return Ok(true);
        }
        Ok(false)
    }

    fn apply(&self, frame: &mut McapFrame, topic: &str, data: &[u8]) -> Result<()> {
        let path = &self.ep.path;
        let bad = |e: serde_json::Error| DatasetError::invalid(path, topic, format!("bad message at t={}: {e}", frame.timestamp_ns));
        match topic {
            topics::HAND_LEFT => frame.left = Some(serde_json::from_slice(data).map_err(bad)?),
            topics::HAND_RIGHT => frame.right = Some(serde_json::from_slice(data).map_err(bad)?),
            topics::CAMERA_FRAMES => frame.camera_frame = Some(serde_json::from_slice(data).map_err(bad)?),
            topics::TF => {
                let tf: FrameTransform = serde_json::from_slice(data).map_err(bad)?;
                if let Some(uid) = tf.child_frame_id.strip_prefix("object/") {
                    frame.object_poses.insert(uid.to_string(), tf.pose());
                } else if tf.child_frame_id.starts_with("camera/") {
                    frame.camera_pose = Some(tf.pose());
                }
            }
            _ => {}
        }
        Ok(())
    }
}

impl Iterator for FrameIter<'_> {
    type Item = Result<McapFrame>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            let next = match self.pending.next() {
                Some(m) => Some(m),
                None => match self.load_next_chunk() {
                    Ok(true) => continue,
                    Ok(false) => None,
                    Err(e) => {
                        self.failed = true;
                        return Some(Err(e));
                    }
                },
            };
            let Some((t, topic, data)) = next else {
                return self.current.take().map(Ok);
            };
            // Frame messages only: calibration and scene at t0 do not open a frame by themselves.
            let is_frame_topic = matches!(&*topic, topics::HAND_LEFT | topics::HAND_RIGHT | topics::TF | topics::CAMERA_FRAMES);
            if !is_frame_topic {
                continue;
            }
            let finished = match &self.current {
                Some(c) if c.timestamp_ns != t => self.current.take(),
                _ => None,
            };
            let mut cur_frame = self.current.take().unwrap_or_else(|| McapFrame::empty(t));
            if let Err(e) = self.apply(&mut cur_frame, &topic, &data) {
                self.failed = true;
                return Some(Err(e));
            }
            self.current = Some(cur_frame);
            if let Some(f) = finished {
                return Some(Ok(f));
            }
        }
    }
}
