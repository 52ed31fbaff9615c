//! Object evidence for the `default` mode: an object moving rigidly with a hand.
//!
//! Where the episode has object poses, a hand *carries* an object over a short window when the
//! object moves (at least `min_object_motion_m`) while its position in the palm's frame (palm
//! centre and orientation from the keypoints) stays put: it changes by at most
//! `max_object_slip_m`, or `max_object_slip_ratio` of the object's own motion (the looser; the
//! palm orientation from tracked keypoints is noisy, and its noise grows with the object's
//! distance from the palm). Runs of carried windows, joined across short breaks, are carry
//! segments; each starts where the hand's manipulation starts. Nothing here needs a mesh, so
//! any source with object poses gets it, and none of it is used without them.

use crate::Config;
use crate::track::{PALM, Shapes, palm_rotation};
use hoiprior_core::frames::iso_from_pose;
use hoiprior_schemas::transitions::{RejectedCandidate, Transition};
use hoiprior_schemas::{HandFrame, Pose, Side};
use nalgebra::{Matrix3, Vector3};
use std::collections::BTreeMap;

/// Object tracks by uid, one pose (`T_world_from_object`) or none per frame.
pub type ObjectTracks = BTreeMap<String, Vec<Option<Pose>>>;

/// A stretch of frames over which one hand carries one object.
#[derive(Debug, Clone, PartialEq)]
pub struct CarrySegment {
    /// The object carried.
    pub object: String,
    /// First frame of the carry (the object starts moving with the hand).
    pub start: usize,
    /// One past the last frame of the carry.
    pub end: usize,
    /// How far the object moves over the segment (m, largest distance from its start).
    pub moved_m: f64,
    /// Largest change of the object's position in the palm frame over one window, as a
    /// fraction of the object's motion over that window.
    pub slip_ratio: f64,
}

/// The palm frame of one frame: centre (mean of wrist and MCPs) and orientation.
fn palm(f: &HandFrame, min_conf: f32) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let mut c = Vector3::zeros();
    for &i in &PALM {
        let p = f.keypoints.get(i).copied().flatten()?;
        if f.confidence.get(i).copied().unwrap_or(1.0) < min_conf {
            return None;
        }
        c += Vector3::from(p);
    }
    Some((c / PALM.len() as f64, palm_rotation(f, min_conf)?))
}

/// The object's position in the palm frame per frame, Gaussian-smoothed (standard deviation
/// `sigma` frames) over each run of frames that have both, so keypoint jitter in the palm
/// orientation averages out; `None` where either is missing.
fn relation(palms: &[Option<(Vector3<f64>, Matrix3<f64>)>], pos: &[Option<Vector3<f64>>], sigma: f64) -> Vec<Option<Vector3<f64>>> {
    let raw: Vec<Option<Vector3<f64>>> =
        palms.iter().zip(pos).map(|(p, o)| Some(p.as_ref()?.1.transpose() * (o.as_ref()? - p.as_ref()?.0))).collect();
    let ok: Vec<bool> = raw.iter().map(Option::is_some).collect();
    let x: Vec<Vector3<f64>> = raw.iter().map(|r| r.unwrap_or_default()).collect();
    let mut out = x.clone();
    let kernel = crate::track::gaussian_kernel(sigma);
    for (lo, hi) in crate::track::segments(&ok) {
        crate::track::smooth_vec3(&x, lo, hi, &kernel, &mut out);
    }
    out.into_iter().zip(ok).map(|(v, k)| k.then_some(v)).collect()
}

/// Whether an object within reach of the palm at frame `from` moves at least
/// `min_object_motion_m` over `from..=to` (any motion, rigid or not: the softer evidence that
/// the hand took something).
pub fn object_moves_near(cfg: &Config, frames: &[HandFrame], objects: &ObjectTracks, from: usize, to: usize) -> bool {
    let Some((c, _)) = frames.get(from).and_then(|f| palm(f, cfg.min_confidence)) else { return true };
    let at = |t: &[Option<Pose>], g: usize| t.get(g).copied().flatten().map(|p| Vector3::from(p.translation));
    objects.values().any(|t| {
        let Some(o0) = at(t, from) else { return false };
        (o0 - c).norm() <= cfg.object_reach_m && (from..=to).filter_map(|g| at(t, g)).any(|o| (o - o0).norm() >= cfg.min_object_motion_m)
    })
}

/// Whether the object, once it has moved (`min_object_motion_m` from where it was at `lo`),
/// comes to rest before `hi`: a window over which it moves less than `min_object_motion_m`
/// (or is untracked). An object that never moves in `lo..hi` rests.
fn rests_between(cfg: &Config, track: &[Option<Pose>], lo: usize, hi: usize, w: usize) -> bool {
    let at = |g: usize| track.get(g).copied().flatten().map(|p| Vector3::from(p.translation));
    let Some(o0) = at(lo) else { return true };
    let Some(moved) = (lo..hi).find(|&g| at(g).is_some_and(|o| (o - o0).norm() >= cfg.min_object_motion_m)) else { return true };
    (moved..hi.saturating_sub(w)).any(|g| match (at(g), at(g + w)) {
        (Some(a), Some(b)) => (b - a).norm() < cfg.min_object_motion_m,
        _ => true,
    })
}

/// Whether any object is tracked at a frame of `lo..hi`.
pub fn tracked_between(objects: &ObjectTracks, lo: usize, hi: usize) -> bool {
    objects.values().any(|t| t.get(lo..hi.min(t.len())).is_some_and(|w| w.iter().any(Option::is_some)))
}

/// The carry segments of one hand, sorted by start frame.
pub fn carry_segments(cfg: &Config, frames: &[HandFrame], objects: &ObjectTracks, fps: f64) -> Vec<CarrySegment> {
    let n = frames.len();
    let w = crate::frames_of(cfg.object_window_s, fps);
    if n <= w {
        return Vec::new();
    }
    let palms: Vec<Option<(Vector3<f64>, Matrix3<f64>)>> = frames.iter().map(|f| palm(f, cfg.min_confidence)).collect();
    let join = crate::frames_of(cfg.object_join_s, fps);
    let min_len = crate::frames_of(cfg.object_min_carry_s, fps);
    let mut out = Vec::new();
    for (uid, track) in objects {
        let pos: Vec<Option<Vector3<f64>>> =
            (0..n).map(|f| track.get(f).copied().flatten().map(|p| iso_from_pose(&p).translation.vector)).collect();
        let rel = relation(&palms, &pos, cfg.object_window_s / 2.0 * fps);
        // Per window start: the slip ratio when the hand carries the object over [f, f + w].
        let carried: Vec<Option<f64>> = (0..n - w)
            .map(|f| {
                let (o0, o1) = (pos[f]?, pos[f + w]?);
                let (r0, r1) = (rel[f]?, rel[f + w]?);
                let moved = (o1 - o0).norm();
                if moved < cfg.min_object_motion_m || (o0 - palms[f]?.0).norm() > cfg.object_reach_m {
                    return None;
                }
                let slip = (r1 - r0).norm();
                (slip <= cfg.max_object_slip_m.max(cfg.max_object_slip_ratio * moved)).then_some(slip / moved)
            })
            .collect();
        let mut f = 0;
        let mut current: Option<(usize, usize, f64)> = None;
        let close = |seg: (usize, usize, f64), out: &mut Vec<CarrySegment>| {
            let (start, last, slip_ratio) = seg;
            let end = (last + w + 1).min(n);
            if end - start >= min_len + w {
                let o0 = pos[start].unwrap_or_default();
                // The first window only says the object moves somewhere in it: the carry starts
                // at the window's last frame the object has not yet left (within a tenth of
                // `min_object_motion_m`).
                let still = |g: &usize| pos[*g].is_none_or(|p| (p - o0).norm() <= 0.1 * cfg.min_object_motion_m);
                let start = (start..=(start + w).min(n - 1)).take_while(still).last().unwrap_or(start);
                let moved_m = (start..end).filter_map(|g| pos[g]).map(|p| (p - o0).norm()).fold(0.0, f64::max);
                out.push(CarrySegment { object: uid.clone(), start, end, moved_m, slip_ratio });
            }
        };
        while f < carried.len() {
            if let Some(r) = carried[f] {
                current = match current {
                    Some((s, last, worst)) if f <= last + join => Some((s, f, worst.max(r))),
                    Some(seg) => {
                        close(seg, &mut out);
                        Some((f, f, r))
                    }
                    None => Some((f, f, r)),
                };
            }
            f += 1;
        }
        if let Some(seg) = current {
            close(seg, &mut out);
        }
    }
    out.sort_by(|a, b| (a.start, &a.object).cmp(&(b.start, &b.object)));
    out
}

/// What [`apply`] needs of one hand's detection.
pub(crate) struct Context<'a> {
    pub cfg: &'a Config,
    pub side: Side,
    pub frames: &'a [HandFrame],
    pub ts: &'a [i64],
    pub fps: f64,
    pub smooth: &'a crate::Smoothed<'a>,
    /// The hand's tracked segments (`lo..hi`).
    pub segs: &'a [(usize, usize)],
}

/// An accepted event: the transition and its stop (`start`, `end` frames).
pub(crate) type Event = (Transition, usize, usize);

/// Object evidence on one hand's accepted events: an event after which the hand carries no
/// object (no carry starting from half a local window before its stop to `carry_window_s`
/// after it, and no object within reach moving at all in that time), while objects are
/// tracked there, is rejected as `no_object_carried`; a carry that no event explains, and that
/// does not continue an earlier carry of the same object or an event of this hand with the
/// object never at rest since, becomes a transition at its first frame (features of the hand
/// there). One grasp, one transition: events closer than half a local window keep the best.
pub(crate) fn apply(
    cx: &Context<'_>,
    objects: &ObjectTracks,
    shapes: &mut Shapes<'_>,
    curl_noise: f64,
    accepted: &mut Vec<Event>,
    rejected: &mut Vec<RejectedCandidate>,
) {
    let cfg = cx.cfg;
    let carries = carry_segments(cfg, cx.frames, objects, cx.fps);
    let after = crate::frames_of(cfg.carry_window_s, cx.fps);
    let half = ((cfg.local_window_s * cx.fps) / 2.0).round() as usize;
    let mut used = vec![false; carries.len()];
    let mut kept: Vec<Event> = Vec::new();
    for (t, a, b) in accepted.drain(..) {
        let mut hit = false;
        for (i, c) in carries.iter().enumerate() {
            if c.start + half >= a && c.start <= b + after {
                used[i] = true;
                hit = true;
            }
        }
        let end = (b + after).min(cx.frames.len().saturating_sub(1));
        if hit || !tracked_between(objects, b, end + 1) || object_moves_near(cfg, cx.frames, objects, b, end) {
            kept.push((t, a, b));
        } else {
            rejected.push(RejectedCandidate {
                hand: cx.side,
                frame: t.frame,
                score: t.score,
                reason: "no_object_carried".into(),
                features: t.features,
            });
        }
    }
    // A carry that starts within a local window of the end of an earlier carry of the same
    // object by this hand continues it (the track lost the rigid relation for a moment).
    let window = crate::frames_of(cfg.local_window_s, cx.fps);
    let w = crate::frames_of(cfg.object_window_s, cx.fps);
    let continues = |i: usize, kept: &[Event]| {
        let c = &carries[i];
        carries[..i].iter().any(|p| p.object == c.object && c.start <= p.end + window)
            || kept.iter().any(|(t, _, _)| t.frame < c.start && !rests_between(cfg, &objects[&c.object], t.frame, c.start, w))
    };
    for (i, c) in carries.iter().enumerate().filter(|(i, _)| !used[*i]) {
        let f = c.start;
        if continues(i, &kept) || kept.iter().any(|(t, _, _)| t.frame.abs_diff(f) <= half) {
            continue;
        }
        let Some(&(lo, hi)) = cx.segs.iter().find(|(lo, hi)| (*lo..*hi).contains(&f) && hi - lo >= 2) else { continue };
        let ev = crate::evaluate(cfg, cx.frames, cx.smooth, shapes, curl_noise, f, lo, hi, cx.fps);
        let score = crate::sigmoid((c.moved_m - cfg.min_carry_m) / 0.01);
        if score >= cfg.min_score {
            kept.push((Transition { hand: cx.side, frame: f, timestamp_ns: cx.ts[f], score, features: ev.features }, f, f));
        }
    }
    kept.sort_by_key(|e| e.0.frame);
    for e in kept {
        match accepted.last_mut() {
            Some(last) if e.1 <= last.2 + half => {
                if e.0.score > last.0.score {
                    *last = e;
                }
            }
            _ => accepted.push(e),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hoiprior_schemas::NUM_KEYPOINTS;

    /// A flat hand (wrist and MCPs in the xy plane) translated by `t`, rotated about z by `yaw`.
    fn hand(t: Vector3<f64>, yaw: f64) -> HandFrame {
        let mut f = HandFrame::missing(0, Side::Right);
        let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let local = |i: usize| -> Vector3<f64> {
            match i {
                0 => Vector3::zeros(),
                5 => Vector3::new(0.09, 0.03, 0.0),
                9 => Vector3::new(0.095, 0.01, 0.0),
                13 => Vector3::new(0.09, -0.01, 0.0),
                17 => Vector3::new(0.08, -0.03, 0.0),
                _ => Vector3::new(0.12, 0.0, -0.02),
            }
        };
        for i in 0..NUM_KEYPOINTS {
            let p = r * local(i) + t;
            f.keypoints[i] = Some([p.x, p.y, p.z]);
            f.confidence[i] = 1.0;
        }
        f
    }

    fn pose(p: Vector3<f64>) -> Option<Pose> {
        Some(Pose { translation: [p.x, p.y, p.z], rotation_wxyz: [1.0, 0.0, 0.0, 0.0] })
    }

    /// 60 frames at 30 Hz: the hand reaches (frames 0–19), holds still (20–29), then lifts
    /// and turns (30–59); the object sits still until frame 30, then moves with the palm
    /// (`attached`) or stays where it is.
    fn scene(attached: bool) -> (Vec<HandFrame>, ObjectTracks) {
        let mut frames = Vec::new();
        let mut obj = Vec::new();
        let grip = Vector3::new(0.13, 0.0, -0.03);
        for f in 0..60 {
            let (t, yaw) = match f {
                0..20 => (Vector3::new(-0.2 + 0.01 * f as f64, 0.0, 0.0), 0.0),
                20..30 => (Vector3::zeros(), 0.0),
                _ => (Vector3::new(0.0, 0.0, 0.01 * (f - 29) as f64), 0.01 * (f - 29) as f64),
            };
            frames.push(hand(t, yaw));
            let r = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
            obj.push(pose(if attached && f >= 30 { r * grip + t } else { grip }));
        }
        (frames, BTreeMap::from([("box".to_string(), obj)]))
    }

    #[test]
    fn an_object_moving_with_the_palm_is_one_carry_from_its_first_motion() {
        let (frames, objects) = scene(true);
        let segs = carry_segments(&Config::default(), &frames, &objects, 30.0);
        assert_eq!(segs.len(), 1, "{segs:?}");
        let s = &segs[0];
        assert_eq!(s.object, "box");
        // The window starting at the last still frame already sees the object move.
        assert!((28..=30).contains(&s.start), "{s:?}");
        assert_eq!(s.end, 60);
        assert!(s.moved_m > 0.25 && s.slip_ratio < 0.05, "{s:?}");
    }

    #[test]
    fn an_object_left_behind_or_far_away_is_not_carried() {
        let (frames, objects) = scene(false);
        assert!(carry_segments(&Config::default(), &frames, &objects, 30.0).is_empty());
        // Moving, but not with the hand: the object slides away along x while the hand lifts.
        let (frames, mut objects) = scene(true);
        for (f, p) in objects.get_mut("box").unwrap().iter_mut().enumerate() {
            if let Some(p) = p {
                p.translation[0] += 0.02 * f.saturating_sub(30) as f64;
            }
        }
        assert!(carry_segments(&Config::default(), &frames, &objects, 30.0).is_empty());
        assert!(tracked_between(&objects, 10, 20) && !tracked_between(&BTreeMap::new(), 0, 60));
    }

    #[test]
    fn an_object_near_the_palm_that_moves_at_all_is_evidence_of_a_take() {
        let cfg = Config::default();
        let (frames, objects) = scene(true);
        assert!(object_moves_near(&cfg, &frames, &objects, 25, 55));
        // Before the lift it has not moved yet; left behind it never does.
        assert!(!object_moves_near(&cfg, &frames, &objects, 5, 29));
        let (frames, left) = scene(false);
        assert!(!object_moves_near(&cfg, &frames, &left, 25, 55));
        // Moving, but out of reach of the palm.
        let mut far = objects.clone();
        for p in far.get_mut("box").unwrap().iter_mut().flatten() {
            p.translation[1] += 2.0 * cfg.object_reach_m;
        }
        assert!(!object_moves_near(&cfg, &frames, &far, 25, 55));
    }

    #[test]
    fn an_object_rests_once_it_stops_moving_or_if_it_never_moved() {
        let cfg = Config::default();
        let w = crate::frames_of(cfg.object_window_s, 30.0);
        let (_, moving) = scene(true);
        let track = &moving["box"];
        // Carried from frame 30 to the end: never at rest after it first moved.
        assert!(!rests_between(&cfg, track, 25, 60, w));
        // Put down at frame 45 and left there.
        let mut put_down = track.clone();
        for f in 46..60 {
            put_down[f] = put_down[45];
        }
        assert!(rests_between(&cfg, &put_down, 25, 60, w));
        assert!(!rests_between(&cfg, &put_down, 25, 46, w));
        let (_, still) = scene(false);
        assert!(rests_between(&cfg, &still["box"], 0, 60, w));
    }
}
