//! SVG charts: histograms and per-frame timelines, for the QA report and the generators'
//! training curves. Hand-written rather than with plotters, which lays out text through a font
//! backend even for SVG (ttf / ab_glyph and the system's fonts).

use std::fmt::Write as _;

pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// A number with a few significant digits (`–` when not finite).
pub fn fmt_num(v: f64) -> String {
    if !v.is_finite() {
        "–".into()
    } else if v == 0.0 {
        "0".into()
    } else if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

/// A histogram of `values` (20 bins) titled `title`, x axis labelled `unit`; an optional
/// threshold drawn as a red line.
pub fn histogram(title: &str, unit: &str, values: &[f64], threshold: Option<f64>) -> String {
    let (w, h, ml, mb, mt) = (420.0, 220.0, 40.0, 34.0, 26.0);
    let mut s = format!("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" role=\"img\">");
    let _ = write!(
        s,
        "<text x=\"{}\" y=\"16\" font-size=\"13\" text-anchor=\"middle\" font-family=\"sans-serif\">{}</text>",
        w / 2.0,
        esc(title)
    );
    let vals: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if vals.is_empty() {
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{}\" font-size=\"12\" text-anchor=\"middle\" font-family=\"sans-serif\">no values</text></svg>",
            w / 2.0,
            h / 2.0
        );
        return s;
    }
    let mut lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
    let mut hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if let Some(t) = threshold {
        lo = lo.min(t);
        hi = hi.max(t);
    }
    if hi - lo < 1e-12 {
        hi = lo + 1.0;
    }
    let bins = 20usize;
    let mut counts = vec![0usize; bins];
    for v in &vals {
        let b = (((v - lo) / (hi - lo)) * bins as f64).floor() as usize;
        counts[b.min(bins - 1)] += 1;
    }
    let maxc = *counts.iter().max().unwrap_or(&1) as f64;
    let (pw, ph) = (w - ml - 26.0, h - mb - mt);
    let bw = pw / bins as f64;
    for (i, c) in counts.iter().enumerate() {
        let bh = ph * *c as f64 / maxc;
        let _ = write!(
            s,
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#4c78a8\"><title>{}</title></rect>",
            ml + i as f64 * bw + 0.5,
            mt + ph - bh,
            (bw - 1.0).max(0.5),
            bh,
            c
        );
    }
    let _ = write!(s, "<line x1=\"{ml}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"#333\"/>", mt + ph, ml + pw, mt + ph);
    let _ = write!(s, "<line x1=\"{ml}\" y1=\"{mt}\" x2=\"{ml}\" y2=\"{}\" stroke=\"#333\"/>", mt + ph);
    for (x, v) in [(ml, lo), (ml + pw / 2.0, (lo + hi) / 2.0), (ml + pw, hi)] {
        let _ = write!(
            s,
            "<text x=\"{x:.1}\" y=\"{}\" font-size=\"11\" text-anchor=\"middle\" font-family=\"sans-serif\">{}</text>",
            mt + ph + 14.0,
            fmt_num(v)
        );
    }
    let _ = write!(
        s,
        "<text x=\"{}\" y=\"{}\" font-size=\"11\" text-anchor=\"middle\" font-family=\"sans-serif\">{}</text>",
        ml + pw / 2.0,
        h - 4.0,
        esc(unit)
    );
    let _ = write!(
        s,
        "<text x=\"{}\" y=\"{}\" font-size=\"11\" text-anchor=\"end\" font-family=\"sans-serif\">{}</text>",
        ml - 4.0,
        mt + 10.0,
        maxc as usize
    );
    if let Some(t) = threshold {
        let x = ml + pw * (t - lo) / (hi - lo);
        let _ = write!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{mt}\" x2=\"{x:.1}\" y2=\"{}\" stroke=\"#d62728\" stroke-dasharray=\"4 3\"><title>threshold {}</title></line>",
            mt + ph,
            fmt_num(t)
        );
    }
    s.push_str("</svg>");
    s
}

/// One line of a timeline.
#[derive(Debug, Clone)]
pub struct Series<'a> {
    pub name: &'a str,
    pub color: &'a str,
    pub values: &'a [f64],
}

/// Per-frame series on a shared frame axis (each scaled to its own range, named with its
/// maximum), with vertical markers (frame, label).
pub fn timeline(title: &str, series: &[Series<'_>], markers: &[(usize, String)]) -> String {
    let (w, h, ml, mb, mt) = (760.0, 240.0, 40.0, 30.0, 40.0);
    let n = series.iter().map(|s| s.values.len()).max().unwrap_or(0).max(2);
    let (pw, ph) = (w - ml - 16.0, h - mb - mt);
    let mut s = format!("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" role=\"img\">");
    let _ = write!(
        s,
        "<text x=\"{}\" y=\"16\" font-size=\"13\" text-anchor=\"middle\" font-family=\"sans-serif\">{}</text>",
        w / 2.0,
        esc(title)
    );
    let x_of = |i: usize| ml + pw * i as f64 / (n - 1) as f64;
    for (k, se) in series.iter().enumerate() {
        let vals: Vec<f64> = se.values.iter().copied().filter(|v| v.is_finite()).collect();
        let hi = vals.iter().copied().fold(0.0f64, f64::max).max(1e-12);
        let mut path = String::new();
        let mut pen_down = false;
        for (i, v) in se.values.iter().enumerate() {
            if !v.is_finite() {
                pen_down = false;
                continue;
            }
            let y = mt + ph - ph * (v / hi).clamp(0.0, 1.0);
            let _ = write!(path, "{}{:.1},{:.1} ", if pen_down { "L" } else { "M" }, x_of(i), y);
            pen_down = true;
        }
        let _ = write!(s, "<path d=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.5\"/>", path.trim_end(), se.color);
        let _ = write!(
            s,
            "<text x=\"{:.1}\" y=\"32\" font-size=\"11\" fill=\"{}\" font-family=\"sans-serif\">{} (max {})</text>",
            ml + k as f64 * 175.0,
            se.color,
            esc(se.name),
            fmt_num(hi)
        );
    }
    for (f, label) in markers {
        let x = x_of((*f).min(n - 1));
        let _ = write!(s, "<line x1=\"{x:.1}\" y1=\"{mt}\" x2=\"{x:.1}\" y2=\"{}\" stroke=\"#555\" stroke-dasharray=\"3 3\"/>", mt + ph);
        let _ = write!(
            s,
            "<text x=\"{x:.1}\" y=\"{}\" font-size=\"10\" text-anchor=\"middle\" font-family=\"sans-serif\">{}</text>",
            mt + ph + 12.0,
            esc(label)
        );
    }
    let _ = write!(s, "<line x1=\"{ml}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"#333\"/>", mt + ph, ml + pw, mt + ph);
    let _ = write!(
        s,
        "<text x=\"{}\" y=\"{}\" font-size=\"11\" text-anchor=\"middle\" font-family=\"sans-serif\">frame (0–{})</text>",
        ml + pw / 2.0,
        h - 4.0,
        n - 1
    );
    s.push_str("</svg>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn charts_are_svg_with_the_data() {
        let h = histogram("pen <cm>", "cm", &[0.1, 0.2, 0.2, f64::NAN], Some(0.5));
        assert!(h.starts_with("<svg") && h.ends_with("</svg>") && h.contains("pen &lt;cm&gt;") && h.contains("#d62728"));
        assert_eq!(h.matches("<rect").count(), 20);
        let t = timeline("t", &[Series { name: "speed", color: "#000", values: &[0.0, 1.0, 2.0] }], &[(1, "transition".into())]);
        assert!(t.contains("transition") && t.contains("M40.0"));
    }
}
