//! Small self-contained charts (line series on linear or logarithmic axes), enough for
//! transfer-function and error plots: written as SVG, and rendered from that SVG to PNG
//! with `resvg` (pure Rust) using the system's fonts.
//!
//! ```
//! use femor_cli::plot::{Chart, Series};
//! let chart = Chart {
//!     title: "error".into(), x_label: "f [Hz]".into(), y_label: "e".into(),
//!     log_x: false, log_y: true,
//!     series: vec![Series { name: "modal".into(), points: vec![(1.0, 1e-3), (2.0, 1e-2)], markers: false }],
//! };
//! assert!(chart.to_svg().starts_with("<svg"));
//! ```

use std::fmt::Write;

use anyhow::{anyhow, Result};

/// One line of a chart.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    /// draw markers instead of a line
    pub markers: bool,
}

/// A chart with axes, ticks, a legend and one or more series.
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    pub series: Vec<Series>,
}

const COLORS: [&str; 8] = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

impl Chart {
    /// The chart as an SVG document (800 × 500).
    pub fn to_svg(&self) -> String {
        let (w, h) = (800.0, 500.0);
        let (l, r, t, b) = (80.0, 200.0, 40.0, 60.0);
        let tx = |x: f64| if self.log_x { x.log10() } else { x };
        let ty = |y: f64| if self.log_y { y.log10() } else { y };
        let ok = |x: f64, y: f64| x.is_finite() && y.is_finite() && (!self.log_x || x > 0.0) && (!self.log_y || y > 0.0);
        let pts: Vec<(f64, f64)> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().copied())
            .filter(|&(x, y)| ok(x, y))
            .map(|(x, y)| (tx(x), ty(y)))
            .collect();
        let (mut x0, mut x1, mut y0, mut y1) =
            pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY), |a, p| {
                (a.0.min(p.0), a.1.max(p.0), a.2.min(p.1), a.3.max(p.1))
            });
        if pts.is_empty() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        if y1 <= y0 {
            y1 = y0 + 1.0;
        }
        if self.log_y {
            y0 = y0.floor();
            y1 = y1.ceil();
        }
        let pw = w - l - r;
        let ph = h - t - b;
        let sx = |x: f64| l + (x - x0) / (x1 - x0) * pw;
        let sy = |y: f64| t + ph - (y - y0) / (y1 - y0) * ph;
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
        let _ =
            writeln!(s, r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>"#, l + pw / 2.0, esc(&self.title));
        let _ = writeln!(s, r##"<rect x="{l}" y="{t}" width="{pw}" height="{ph}" fill="none" stroke="#333"/>"##);
        // ticks
        let ticks = |a: f64, b: f64, log: bool| -> Vec<f64> {
            if log {
                let (lo, hi) = (a.floor() as i64, b.ceil() as i64);
                let step = ((hi - lo) as f64 / 8.0).ceil().max(1.0) as i64;
                (lo..=hi).step_by(step as usize).map(|e| e as f64).filter(|&e| e >= a - 1e-9 && e <= b + 1e-9).collect()
            } else {
                let raw = (b - a) / 6.0;
                let mag = 10f64.powf(raw.log10().floor());
                let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|&st| st >= raw).unwrap_or(10.0 * mag);
                let first = (a / step).ceil() * step;
                (0..20).map(|i| first + i as f64 * step).filter(|&v| v <= b + 1e-9 * step).collect()
            }
        };
        let label = |v: f64, log: bool| if log { format!("1e{}", v as i64) } else { format!("{}", (v * 1e6).round() / 1e6) };
        for xv in ticks(x0, x1, self.log_x) {
            let x = sx(xv);
            let _ = writeln!(s, r##"<line x1="{x}" y1="{t}" x2="{x}" y2="{}" stroke="#ddd"/>"##, t + ph);
            let _ = writeln!(s, r#"<text x="{x}" y="{}" text-anchor="middle">{}</text>"#, t + ph + 18.0, label(xv, self.log_x));
        }
        for yv in ticks(y0, y1, self.log_y) {
            let y = sy(yv);
            let _ = writeln!(s, r##"<line x1="{l}" y1="{y}" x2="{}" y2="{y}" stroke="#ddd"/>"##, l + pw);
            let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="end">{}</text>"#, l - 6.0, y + 4.0, label(yv, self.log_y));
        }
        let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#, l + pw / 2.0, h - 15.0, esc(&self.x_label));
        let _ = writeln!(
            s,
            r#"<text x="18" y="{}" text-anchor="middle" transform="rotate(-90 18 {})">{}</text>"#,
            t + ph / 2.0,
            t + ph / 2.0,
            esc(&self.y_label)
        );
        for (i, se) in self.series.iter().enumerate() {
            let c = COLORS[i % COLORS.len()];
            let p: Vec<(f64, f64)> =
                se.points.iter().copied().filter(|&(x, y)| ok(x, y)).map(|(x, y)| (sx(tx(x)), sy(ty(y)))).collect();
            if se.markers {
                for (x, y) in &p {
                    let _ = writeln!(s, r#"<circle cx="{x:.2}" cy="{y:.2}" r="3.5" fill="{c}"/>"#);
                }
            } else if !p.is_empty() {
                let d: Vec<String> = p.iter().map(|(x, y)| format!("{x:.2},{y:.2}")).collect();
                let _ = writeln!(s, r#"<polyline fill="none" stroke="{c}" stroke-width="1.5" points="{}"/>"#, d.join(" "));
            }
            let ly = t + 10.0 + 18.0 * i as f64;
            let _ = writeln!(s, r#"<rect x="{}" y="{}" width="14" height="4" fill="{c}"/>"#, l + pw + 12.0, ly - 4.0);
            let _ = writeln!(s, r#"<text x="{}" y="{}">{}</text>"#, l + pw + 32.0, ly + 1.0, esc(&se.name));
        }
        s.push_str("</svg>\n");
        s
    }
}

/// Renders an SVG document (as written by [`Chart::to_svg`]) to PNG bytes at `scale` × its
/// size. Text needs a system font: the generic `sans-serif` family is mapped to the first
/// installed sans face (DejaVu Sans on Debian); with no font at all this is an error rather
/// than a picture without labels.
pub fn svg_to_png(svg: &str, scale: f32) -> Result<Vec<u8>> {
    use resvg::{tiny_skia, usvg};
    let mut opt = usvg::Options::default();
    let db = opt.fontdb_mut();
    db.load_system_fonts();
    let family = {
        let names: Vec<&str> = db.faces().flat_map(|f| f.families.iter().map(|(n, _)| n.as_str())).collect();
        ["DejaVu Sans", "Liberation Sans", "Noto Sans", "FreeSans"]
            .iter()
            .find(|want| names.contains(want))
            .map(|s| s.to_string())
            .or_else(|| names.iter().find(|n| n.contains("Sans")).or(names.first()).map(|s| s.to_string()))
    };
    let Some(family) = family else {
        return Err(anyhow!(
            "PNG plot: no system font found for the labels (install fonts-dejavu-core; the SVG plots need none)"
        ));
    };
    db.set_sans_serif_family(family);
    let tree = usvg::Tree::from_str(svg, &opt).map_err(|e| anyhow!("PNG plot: the SVG does not parse: {e}"))?;
    let size = tree.size();
    let (w, h) = ((size.width() * scale).ceil() as u32, (size.height() * scale).ceil() as u32);
    let mut pixmap = tiny_skia::Pixmap::new(w, h).ok_or_else(|| anyhow!("PNG plot: cannot allocate {w} × {h} pixels"))?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(&tree, tiny_skia::Transform::from_scale(scale, scale), &mut pixmap.as_mut());
    pixmap.encode_png().map_err(|e| anyhow!("PNG plot: encoding failed: {e}"))
}

impl Chart {
    /// The chart as PNG bytes (1600 × 1000 pixels: the SVG at twice its size).
    pub fn to_png(&self) -> Result<Vec<u8>> {
        svg_to_png(&self.to_svg(), 2.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn svg_has_every_series() {
        let c = Chart {
            title: "t".into(),
            x_label: "f".into(),
            y_label: "e".into(),
            log_x: false,
            log_y: true,
            series: vec![
                Series { name: "a<b".into(), points: vec![(1.0, 1e-3), (2.0, 1e-1)], markers: false },
                Series { name: "c".into(), points: vec![(1.0, 0.0), (2.0, 1.0)], markers: true },
            ],
        };
        let s = c.to_svg();
        assert!(s.starts_with("<svg") && s.contains("a&lt;b") && s.contains("<polyline") && s.matches("<circle").count() == 1);
    }

    #[test]
    fn png_has_the_svg_size_and_ink_for_lines_and_labels() {
        let chart = Chart {
            title: "transfer function".into(),
            x_label: "frequency [Hz]".into(),
            y_label: "|G|".into(),
            log_x: false,
            log_y: true,
            series: vec![Series {
                name: "full".into(),
                points: (1..50).map(|i| (i as f64, 1.0 / i as f64)).collect(),
                markers: false,
            }],
        };
        let png = chart.to_png().unwrap();
        assert_eq!(&png[1..4], b"PNG");
        // IHDR: width and height, big-endian, at bytes 16..24
        let w = u32::from_be_bytes(png[16..20].try_into().unwrap());
        let h = u32::from_be_bytes(png[20..24].try_into().unwrap());
        assert_eq!((w, h), (1600, 1000));
        // the same picture without text must differ: the labels were rendered with a font
        let bare = svg_to_png(&chart.to_svg().replace("<text", "<text visibility=\"hidden\""), 2.0).unwrap();
        assert_ne!(png, bare, "labels left no pixels");
    }
}
