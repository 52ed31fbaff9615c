//! Output records of the `transitions` stage (`hoi transitions --json`).

use crate::Side;
use crate::stage::StageWarning;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Which detector produced the transitions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum TransitionMode {
    /// The FlowHOI heuristic: local speed minima in a 1 s window with a direction change (or,
    /// per the supplement, an orientation change) of the wrist.
    Paper,
    /// The paper's candidates, scored by finger closure, approach and carry-away, on tracks
    /// cleaned of glitches and low-confidence joints.
    #[default]
    Default,
}

impl TransitionMode {
    pub fn as_str(self) -> &'static str {
        match self {
            TransitionMode::Paper => "paper",
            TransitionMode::Default => "default",
        }
    }
}

/// The features that decided one candidate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TransitionFeatures {
    /// Smoothed wrist (palm-centre) speed at the frame (m/s).
    pub speed_mps: f64,
    /// Angle between the wrist motion before and after the frame (degrees).
    pub direction_change_deg: f64,
    /// Palm rotation across the frame (degrees).
    pub orientation_change_deg: f64,
    /// Relative finger closure across the frame: (aperture before − aperture after) / aperture
    /// before; positive when the fingers close, negative when they open. `null` where the
    /// hand shape was not examined (`paper` mode, or a candidate already rejected on motion).
    pub aperture_change: Option<f64>,
    /// Change of finger curl (mean joint bend, degrees) across the frame, averaged over the two
    /// digits that close most: positive when the fingers close, negative when they open.
    /// Decides `default` mode; `null` where not examined (as `aperture_change`).
    pub curl_change_deg: Option<f64>,
    /// The curl change this candidate needed (`min_curl_deg`, raised on noisy tracks to
    /// `curl_noise_factor` × the expected noise of the change); `null` where not examined.
    pub curl_threshold_deg: Option<f64>,
    /// Fastest wrist speed in the window before the frame (m/s): the approach.
    pub approach_speed_mps: f64,
    /// Largest wrist displacement from the frame in the window after it (m): the carry-away.
    pub carry_m: f64,
}

/// One detected grasp-to-manipulation transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Transition {
    pub hand: Side,
    /// 0-based frame index into the episode.
    pub frame: usize,
    pub timestamp_ns: i64,
    /// Confidence in [0, 1].
    pub score: f64,
    pub features: TransitionFeatures,
}

/// A candidate (speed minimum) that was not reported, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RejectedCandidate {
    pub hand: Side,
    pub frame: usize,
    pub score: f64,
    /// `no_direction_change`, `too_fast`, `fingers_open`, `fingers_opening`, `no_carry`, `no_approach`.
    pub reason: String,
    pub features: TransitionFeatures,
}

/// Per-hand track statistics from the detector's clean-up.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TrackStats {
    pub frames: usize,
    /// Frames with a usable palm (enough confident keypoints).
    pub tracked_frames: usize,
    /// Frames rejected as glitches (wild jumps off the local median).
    pub glitch_frames: usize,
    /// Missing frames filled across short gaps.
    pub bridged_frames: usize,
    /// Missing frames in gaps too long to bridge.
    pub unbridged_frames: usize,
    /// `default`: per-frame noise of a digit's curl (degrees), estimated from the track.
    #[serde(default)]
    pub curl_noise_deg: Option<f64>,
}

/// What `hoi transitions --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TransitionsReport {
    pub schema_version: String,
    pub episode: String,
    pub mode: TransitionMode,
    /// Frame rate the detector used (from the timestamps).
    pub fps: f64,
    /// Every reported transition, sorted by frame, then hand.
    pub transitions: Vec<Transition>,
    pub rejected: Vec<RejectedCandidate>,
    pub stats: std::collections::BTreeMap<Side, TrackStats>,
    pub warnings: Vec<StageWarning>,
    /// SHA-256 of the stage name, version, config and input track (incremental reprocessing key).
    pub run_key: String,
}
