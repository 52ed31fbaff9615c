//! The episode page's timeline: one panel per series stacked over a shared frame axis, each
//! with its own labelled value axis (name and unit above it, the bottom and top of its range
//! as ticks), and the grasp window, transition and release marked across every panel.
//!
//! One panel per series instead of one plot with every line scaled to its own maximum: a
//! reader sees each series' value and unit on its own axis (penetration in cm, speed in m/s)
//! instead of a shape normalised away.

use hoiprior_core::charts::{esc, fmt_num};
use std::fmt::Write as _;

/// One series of a timeline: its axis label (name with the unit, e.g. `penetration (cm)`),
/// its line colour and its per-frame values (non-finite values leave a gap).
#[derive(Debug, Clone, Copy)]
pub struct Lane<'a> {
    pub label: &'a str,
    pub color: &'a str,
    pub values: &'a [f64],
}

const WIDTH: f64 = 760.0;
/// Left margin: room for the value ticks.
const LEFT: f64 = 64.0;
const RIGHT: f64 = 16.0;
const TITLE: f64 = 24.0;
/// Height of one panel's plot area and the gap above it (its axis label).
const PANEL: f64 = 64.0;
const GAP: f64 = 22.0;
/// Below the last panel: marker labels and the frame axis label.
const BOTTOM: f64 = 40.0;

/// The value range a lane is drawn over: from min(0, smallest) to its largest finite value
/// (a flat or empty series gets a range of 1 above its value so the line sits at the bottom).
pub fn lane_range(values: &[f64]) -> (f64, f64) {
    let finite = values.iter().copied().filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let lo = lo.min(0.0);
    if hi - lo < 1e-12 { (lo, lo + 1.0) } else { (lo, hi) }
}

/// The timeline as an inline SVG: `lanes` stacked top to bottom over frames `0..n` (n the
/// longest lane), `markers` (frame, label) as dashed vertical lines through every panel.
/// Each panel is a `<g data-lane="LABEL">` holding its axis, its tick labels and its line.
pub fn svg(title: &str, lanes: &[Lane<'_>], markers: &[(usize, String)]) -> String {
    let n = lanes.iter().map(|l| l.values.len()).max().unwrap_or(0).max(2);
    let pw = WIDTH - LEFT - RIGHT;
    let height = TITLE + lanes.len().max(1) as f64 * (GAP + PANEL) + BOTTOM;
    let x_of = |i: usize| LEFT + pw * i as f64 / (n - 1) as f64;
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{height}\" viewBox=\"0 0 {WIDTH} {height}\" role=\"img\" font-family=\"sans-serif\">"
    );
    let _ = write!(s, "<text x=\"{}\" y=\"16\" font-size=\"13\" text-anchor=\"middle\">{}</text>", WIDTH / 2.0, esc(title));
    for (k, lane) in lanes.iter().enumerate() {
        let top = TITLE + k as f64 * (GAP + PANEL) + GAP;
        let bottom = top + PANEL;
        let (lo, hi) = lane_range(lane.values);
        let y_of = |v: f64| bottom - PANEL * ((v - lo) / (hi - lo)).clamp(0.0, 1.0);
        let _ = write!(s, "<g data-lane=\"{}\">", esc(lane.label));
        let _ = write!(
            s,
            "<text x=\"{LEFT}\" y=\"{:.1}\" font-size=\"11\" fill=\"{}\" data-axis-label=\"y\">{}</text>",
            top - 6.0,
            lane.color,
            esc(lane.label)
        );
        // The value axis with its two ticks, and the panel's baseline.
        let _ = write!(s, "<line x1=\"{LEFT}\" y1=\"{top:.1}\" x2=\"{LEFT}\" y2=\"{bottom:.1}\" stroke=\"#333\"/>");
        let _ = write!(s, "<line x1=\"{LEFT}\" y1=\"{bottom:.1}\" x2=\"{:.1}\" y2=\"{bottom:.1}\" stroke=\"#bbb\"/>", LEFT + pw);
        for v in [lo, hi] {
            let y = y_of(v);
            let _ = write!(s, "<line x1=\"{:.1}\" y1=\"{y:.1}\" x2=\"{LEFT}\" y2=\"{y:.1}\" stroke=\"#333\"/>", LEFT - 4.0);
            let _ = write!(
                s,
                "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"10\" text-anchor=\"end\" data-tick=\"{}\">{}</text>",
                LEFT - 6.0,
                y + 3.5,
                fmt_num(v),
                fmt_num(v)
            );
        }
        let mut path = String::new();
        let mut pen_down = false;
        for (i, v) in lane.values.iter().enumerate() {
            if !v.is_finite() {
                pen_down = false;
                continue;
            }
            let _ = write!(path, "{}{:.1},{:.1} ", if pen_down { "L" } else { "M" }, x_of(i), y_of(*v));
            pen_down = true;
        }
        let _ = write!(s, "<path d=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.5\"/></g>", path.trim_end(), lane.color);
    }
    let plot_bottom = height - BOTTOM;
    for (f, label) in markers {
        let x = x_of((*f).min(n - 1));
        let _ = write!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{TITLE}\" x2=\"{x:.1}\" y2=\"{plot_bottom:.1}\" stroke=\"#555\" stroke-dasharray=\"3 3\"/>"
        );
        let _ = write!(
            s,
            "<text x=\"{x:.1}\" y=\"{:.1}\" font-size=\"10\" text-anchor=\"middle\">{} ({f})</text>",
            plot_bottom + 12.0,
            esc(label)
        );
    }
    let _ = write!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" text-anchor=\"middle\" data-axis-label=\"x\">frame (0–{})</text></svg>",
        LEFT + pw / 2.0,
        height - 6.0,
        n - 1
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_lane_has_its_own_labelled_axis_with_its_range() {
        let speed = [0.0, 0.4, 1.2, 0.2];
        let pen = [0.0, 0.0, 0.25, f64::NAN];
        let t = svg(
            "timeline <grasp>",
            &[
                Lane { label: "wrist speed (m/s)", color: "#1f77b4", values: &speed },
                Lane { label: "penetration (cm)", color: "#d62728", values: &pen },
            ],
            &[(2, "transition".into())],
        );
        assert!(t.starts_with("<svg") && t.ends_with("</svg>") && t.contains("timeline &lt;grasp&gt;"));
        assert_eq!(t.matches("data-axis-label=\"y\"").count(), 2, "one value axis label per lane");
        assert!(t.contains(">wrist speed (m/s)</text>") && t.contains(">penetration (cm)</text>"));
        // Each lane's ticks show its own range, not a shared or normalised one.
        assert!(t.contains("data-tick=\"1.20\"") && t.contains("data-tick=\"0.250\""), "{t}");
        assert_eq!(t.matches("data-tick=").count(), 4);
        assert!(t.contains("data-axis-label=\"x\">frame (0–3)"));
        assert!(t.contains("transition (2)"));
        // The gap at the NaN: the penetration line has three points, in one stroke.
        let pen_lane = t.split("data-lane=\"penetration (cm)\"").nth(1).unwrap();
        let path = pen_lane.split("<path d=\"").nth(1).unwrap().split('"').next().unwrap();
        assert_eq!((path.matches('M').count(), path.matches('L').count()), (1, 2), "{path}");
    }

    #[test]
    fn ranges_start_at_zero_and_survive_flat_series() {
        assert_eq!(lane_range(&[2.0, 3.0]), (0.0, 3.0));
        assert_eq!(lane_range(&[-1.0, 3.0]), (-1.0, 3.0));
        assert_eq!(lane_range(&[0.0, 0.0]), (0.0, 1.0));
        assert_eq!(lane_range(&[f64::NAN]), (0.0, 1.0));
    }
}
