//! The picture a person checks first: per hand, wrist speed and finger aperture over time, with
//! the reported transitions (green) and the rejected candidates (grey, labelled by reason).
//! SVG via plotters (its SVG backend writes text as SVG `<text>`, so no fonts are needed).

use crate::{Output, Series};
use hoiprior_schemas::Side;
use plotters::prelude::*;

/// Render the plot as SVG text. Needs [`crate::Config::keep_series`]; hands without a series
/// are drawn empty.
pub fn svg(out: &Output, title: &str) -> Result<String, String> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (1000, 760)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let root = root.titled(title, ("sans-serif", 20)).map_err(|e| e.to_string())?;
        let panels = root.split_evenly((4, 1));
        let mut i = 0;
        for side in Side::BOTH {
            let h = out.hands.get(&side);
            let empty = Series::default();
            let series = h.and_then(|h| h.series.as_ref()).unwrap_or(&empty);
            let n = series.speed.len().max(1);
            let t_end = n as f64 / out.fps;
            let t = |f: usize| f as f64 / out.fps;
            for (k, (label, values, colour)) in
                [("speed (m/s)", &series.speed, &BLUE), ("aperture (/ hand size)", &series.aperture, &MAGENTA)].into_iter().enumerate()
            {
                let area = &panels[i];
                i += 1;
                let ymax = values.iter().copied().filter(|v| v.is_finite()).fold(0.0, f64::max).max(if k == 0 { 0.2 } else { 1.0 }) * 1.1;
                let mut chart = ChartBuilder::on(area)
                    .caption(format!("{} hand: {label}", side.as_str()), ("sans-serif", 14))
                    .margin(6)
                    .x_label_area_size(22)
                    .y_label_area_size(46)
                    .build_cartesian_2d(0.0..t_end, 0.0..ymax)
                    .map_err(|e| e.to_string())?;
                chart.configure_mesh().x_desc("time (s)").light_line_style(WHITE.mix(0.0)).draw().map_err(|e| e.to_string())?;
                // Draw runs of known values as separate lines (gaps stay gaps).
                let mut run: Vec<(f64, f64)> = Vec::new();
                for (f, v) in values.iter().enumerate().chain(std::iter::once((n, &f64::NAN))) {
                    if v.is_finite() {
                        run.push((t(f), *v));
                    } else if !run.is_empty() {
                        chart.draw_series(LineSeries::new(std::mem::take(&mut run), colour)).map_err(|e| e.to_string())?;
                    }
                }
                if let Some(h) = h {
                    for r in &h.rejected {
                        let x = t(r.frame);
                        chart
                            .draw_series(LineSeries::new([(x, 0.0), (x, ymax)], ShapeStyle::from(&BLACK.mix(0.25)).stroke_width(1)))
                            .map_err(|e| e.to_string())?;
                        if k == 0 {
                            chart
                                .draw_series(std::iter::once(Text::new(r.reason.clone(), (x, ymax * 0.92), ("sans-serif", 10))))
                                .map_err(|e| e.to_string())?;
                        }
                    }
                    for tr in &h.transitions {
                        let x = t(tr.frame);
                        chart
                            .draw_series(LineSeries::new([(x, 0.0), (x, ymax)], ShapeStyle::from(&GREEN).stroke_width(3)))
                            .map_err(|e| e.to_string())?;
                        if k == 0 {
                            chart
                                .draw_series(std::iter::once(Text::new(
                                    format!("grasp f{} ({:.2})", tr.frame, tr.score),
                                    (x, ymax * 0.8),
                                    ("sans-serif", 11),
                                )))
                                .map_err(|e| e.to_string())?;
                        }
                    }
                }
            }
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(buf)
}
