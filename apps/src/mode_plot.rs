//! Mode shapes of a reduced body drawn on its outer surface: one panel per mode, the
//! deformed surface coloured by displacement magnitude, hidden faces removed by drawing
//! back to front (painter's algorithm) with back faces culled. SVG, and PNG through
//! [`crate::plot::svg_to_png`].
//!
//! ```
//! use femor_cli::mode_plot::ModeView;
//! let positions = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
//! let triangles = vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]];
//! let shape = vec![[0.0, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0]];
//! let v = ModeView { title: "tet".into(), positions, triangles, modes: vec![("mode 1".into(), shape)] };
//! assert!(v.to_svg().contains("<polygon"));
//! ```

use std::fmt::Write;

use femor_io::mesh::{cross, dot, sub};

/// The surface and the shapes to draw on it.
pub struct ModeView {
    pub title: String,
    /// node positions
    pub positions: Vec<[f64; 3]>,
    /// triangles (indices into `positions`), counter-clockwise seen from outside
    pub triangles: Vec<[usize; 3]>,
    /// (label, displacement of each node)
    pub modes: Vec<(String, Vec<[f64; 3]>)>,
}

const PANEL_W: f64 = 480.0;
const PANEL_H: f64 = 300.0;
const COLUMNS: usize = 2;

/// A viridis-like colour for t in [0, 1], darkened by `shade` in [0, 1].
fn colour(t: f64, shade: f64) -> String {
    const STOPS: [[f64; 3]; 5] =
        [[68.0, 1.0, 84.0], [59.0, 82.0, 139.0], [33.0, 145.0, 140.0], [94.0, 201.0, 98.0], [253.0, 231.0, 37.0]];
    let x = t.clamp(0.0, 1.0) * 4.0;
    let i = (x.floor() as usize).min(3);
    let f = x - i as f64;
    let c: Vec<u8> = (0..3).map(|k| ((STOPS[i][k] * (1.0 - f) + STOPS[i + 1][k] * f) * (0.35 + 0.65 * shade)) as u8).collect();
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt().max(f64::MIN_POSITIVE);
    a.map(|x| x / n)
}

impl ModeView {
    /// The view: the body's longest extent runs left to right, seen from 30° above and 35°
    /// around; returns (right, up, towards the viewer).
    fn camera(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in &self.positions {
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let mut axes = [0usize, 1, 2];
        axes.sort_by(|&a, &b| (hi[b] - lo[b]).total_cmp(&(hi[a] - lo[a])));
        let e = |d: usize| std::array::from_fn::<f64, 3, _>(|k| if k == d { 1.0 } else { 0.0 });
        let (long, mid, short) = (e(axes[0]), e(axes[1]), e(axes[2]));
        let (az, el) = (35f64.to_radians(), 30f64.to_radians());
        // the viewer looks along −view; the short axis points up on screen
        let view = unit([0, 1, 2].map(|k| el.cos() * (az.sin() * long[k] + az.cos() * mid[k]) + el.sin() * short[k]));
        let right = unit(cross(short, view));
        let up = cross(view, right);
        (right, up, view)
    }

    /// One panel's polygons, scaled into a PANEL_W × PANEL_H box at (x0, y0).
    fn panel(&self, svg: &mut String, label: &str, shape: &[[f64; 3]], x0: f64, y0: f64) {
        let (right, up, view) = self.camera();
        let size = {
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for p in &self.positions {
                for d in 0..3 {
                    lo[d] = lo[d].min(p[d]);
                    hi[d] = hi[d].max(p[d]);
                }
            }
            (0..3).map(|d| hi[d] - lo[d]).fold(0.0, f64::max)
        };
        let umax = shape.iter().map(|u| dot(*u, *u).sqrt()).fold(0.0, f64::max).max(f64::MIN_POSITIVE);
        // the largest displacement drawn as 8 % of the body's size
        let amp = 0.08 * size / umax;
        let p: Vec<[f64; 3]> = self.positions.iter().zip(shape).map(|(x, u)| [0, 1, 2].map(|k| x[k] + amp * u[k])).collect();
        let xy: Vec<(f64, f64)> = p.iter().map(|q| (dot(*q, right), dot(*q, up))).collect();
        let (mut xl, mut xh, mut yl, mut yh) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in &xy {
            (xl, xh, yl, yh) = (xl.min(x), xh.max(x), yl.min(y), yh.max(y));
        }
        let s = ((PANEL_W - 20.0) / (xh - xl).max(f64::MIN_POSITIVE)).min((PANEL_H - 50.0) / (yh - yl).max(f64::MIN_POSITIVE));
        let (cx, cy) = (x0 + PANEL_W / 2.0, y0 + 30.0 + (PANEL_H - 40.0) / 2.0);
        let screen = |i: usize| (cx + s * (xy[i].0 - (xl + xh) / 2.0), cy - s * (xy[i].1 - (yl + yh) / 2.0));
        let light = unit([0, 1, 2].map(|k| 0.5 * right[k] + 0.6 * up[k] + view[k]));
        let mut faces: Vec<(f64, usize, f64)> = Vec::with_capacity(self.triangles.len());
        for (t, tri) in self.triangles.iter().enumerate() {
            let n = cross(sub(p[tri[1]], p[tri[0]]), sub(p[tri[2]], p[tri[0]]));
            if dot(n, view) <= 0.0 {
                continue; // facing away
            }
            let depth = tri.iter().map(|&i| dot(p[i], view)).sum::<f64>();
            faces.push((depth, t, dot(unit(n), light).max(0.0)));
        }
        faces.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, t, shade) in faces {
            let tri = self.triangles[t];
            let mag = tri.iter().map(|&i| dot(shape[i], shape[i]).sqrt()).sum::<f64>() / (3.0 * umax);
            let pts: Vec<String> = tri
                .iter()
                .map(|&i| {
                    let (x, y) = screen(i);
                    format!("{x:.1},{y:.1}")
                })
                .collect();
            let c = colour(mag, shade);
            let _ = writeln!(svg, r#"<polygon points="{}" fill="{c}" stroke="{c}" stroke-width="0.3"/>"#, pts.join(" "));
        }
        let _ = writeln!(
            svg,
            r#"<text x="{:.1}" y="{:.1}" font-family="DejaVu Sans" font-size="15" text-anchor="middle">{}</text>"#,
            x0 + PANEL_W / 2.0,
            y0 + 22.0,
            label.replace('&', "&amp;").replace('<', "&lt;")
        );
    }

    pub fn to_svg(&self) -> String {
        let rows = self.modes.len().div_ceil(COLUMNS).max(1);
        let cols = self.modes.len().clamp(1, COLUMNS);
        let (w, h) = (PANEL_W * cols as f64, PANEL_H * rows as f64 + 40.0);
        let mut svg = format!(
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">
<rect width="100%" height="100%" fill="white"/>
<text x="{}" y="26" font-family="DejaVu Sans" font-size="18" text-anchor="middle">{}</text>
"#,
            w / 2.0,
            self.title.replace('&', "&amp;").replace('<', "&lt;")
        );
        for (k, (label, shape)) in self.modes.iter().enumerate() {
            self.panel(&mut svg, label, shape, PANEL_W * (k % COLUMNS) as f64, 40.0 + PANEL_H * (k / COLUMNS) as f64);
        }
        svg.push_str("</svg>\n");
        svg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn back_faces_are_culled_and_colours_follow_the_displacement() {
        let positions = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let triangles = vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]];
        let still = vec![[0.0; 3]; 4];
        let v =
            ModeView { title: "t".into(), positions, triangles, modes: vec![("a".into(), still.clone()), ("b".into(), still)] };
        let svg = v.to_svg();
        // a convex body shows at most half its faces from any side: 1 to 3 of 4 per panel
        let drawn = svg.matches("<polygon").count();
        assert!((2..=6).contains(&drawn), "{drawn} faces drawn for two panels");
        assert!(svg.contains(r#"width="960""#), "two panels side by side");
        assert_eq!(colour(0.0, 1.0), "#440154");
        assert_eq!(colour(1.0, 1.0), "#fde725");
    }
}
