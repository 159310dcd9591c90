//! Plain SVG plots without a plotting dependency: a canvas, "nice" ticks
//! and a framed plot area, shared by `curvhop analyze` and the paper report.

use std::fmt::Write as _;

/// A minimal SVG canvas.
pub struct Svg {
    /// The SVG elements written so far.
    pub body: String,
    width: f64,
    height: f64,
}

impl Svg {
    /// A blank canvas of `width` × `height` px.
    pub fn new(width: f64, height: f64) -> Self {
        Self {
            body: String::new(),
            width,
            height,
        }
    }

    /// A line segment.
    pub fn line(&mut self, x1: f64, y1: f64, x2: f64, y2: f64, style: &str) {
        let _ = writeln!(
            self.body,
            r#"<line x1="{x1:.2}" y1="{y1:.2}" x2="{x2:.2}" y2="{y2:.2}" style="{style}"/>"#
        );
    }

    /// A filled rectangle.
    pub fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: &str) {
        let _ = writeln!(
            self.body,
            r#"<rect x="{x:.2}" y="{y:.2}" width="{w:.2}" height="{h:.2}" fill="{fill}"/>"#
        );
    }

    /// A polygon.
    pub fn polygon(&mut self, points: &[(f64, f64)], style: &str) {
        let p: Vec<String> = points
            .iter()
            .map(|(x, y)| format!("{x:.2},{y:.2}"))
            .collect();
        let _ = writeln!(
            self.body,
            r#"<polygon points="{}" style="{style}"/>"#,
            p.join(" ")
        );
    }

    /// An open polyline.
    pub fn polyline(&mut self, points: &[(f64, f64)], style: &str) {
        let p: Vec<String> = points
            .iter()
            .map(|(x, y)| format!("{x:.2},{y:.2}"))
            .collect();
        let _ = writeln!(
            self.body,
            r#"<polyline points="{}" style="fill:none;{style}"/>"#,
            p.join(" ")
        );
    }

    /// A circle.
    pub fn circle(&mut self, x: f64, y: f64, r: f64, style: &str) {
        let _ = writeln!(
            self.body,
            r#"<circle cx="{x:.2}" cy="{y:.2}" r="{r:.2}" style="{style}"/>"#
        );
    }

    /// Text at (x, y), escaped.
    pub fn text(&mut self, x: f64, y: f64, anchor: &str, size: f64, text: &str) {
        let escaped = text
            .replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;");
        let _ = writeln!(
            self.body,
            r#"<text x="{x:.2}" y="{y:.2}" text-anchor="{anchor}" font-family="sans-serif" font-size="{size}">{escaped}</text>"#
        );
    }

    /// The complete SVG document.
    pub fn finish(self) -> String {
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n{}</svg>\n",
            self.body,
            w = self.width,
            h = self.height
        )
    }
}

/// At most this many ticks on an axis (the steps chosen give at most 7).
const MAX_TICKS: usize = 12;

/// "Nice" tick values covering [low, high]; none for a non-finite range.
pub fn ticks(low: f64, high: f64) -> Vec<f64> {
    if !(low.is_finite() && high.is_finite()) {
        return Vec::new();
    }
    let span = (high - low).abs().max(1e-12);
    let raw = span / 5.0;
    let magnitude = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * magnitude)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * magnitude);
    let first = (low / step).ceil() * step;
    let mut out: Vec<f64> = Vec::new();
    // Counted, not added up: far from zero a step can be below the rounding
    // of the values (all ticks the same number), which must still end.
    for k in 0..MAX_TICKS {
        let t = first + k as f64 * step;
        if t > high + 1e-9 * span {
            break;
        }
        let t = if t.abs() < 1e-12 * span { 0.0 } else { t };
        if out.last() != Some(&t) {
            out.push(t);
        }
    }
    out
}

/// A plot frame: data ranges mapped onto a rectangle, with axes and labels.
pub struct Frame {
    /// Data range along x.
    pub x: (f64, f64),
    /// Data range along y.
    pub y: (f64, f64),
    /// Left edge of the plot area (px).
    pub left: f64,
    /// Top edge of the plot area (px).
    pub top: f64,
    /// Width of the plot area (px).
    pub width: f64,
    /// Height of the plot area (px).
    pub height: f64,
}

impl Frame {
    /// The x pixel of data value `x`.
    pub fn px(&self, x: f64) -> f64 {
        self.left + (x - self.x.0) / (self.x.1 - self.x.0) * self.width
    }

    /// The y pixel of data value `y`.
    pub fn py(&self, y: f64) -> f64 {
        self.top + self.height - (y - self.y.0) / (self.y.1 - self.y.0) * self.height
    }

    /// Axes with ticks, grid lines, labels and a title.
    pub fn axes(&self, svg: &mut Svg, xlabel: &str, ylabel: &str, title: &str) {
        let axis = "stroke:black;stroke-width:1";
        let bottom = self.top + self.height;
        svg.line(self.left, bottom, self.left + self.width, bottom, axis);
        svg.line(self.left, self.top, self.left, bottom, axis);
        for t in ticks(self.x.0, self.x.1) {
            let x = self.px(t);
            svg.line(x, bottom, x, bottom + 5.0, axis);
            svg.text(x, bottom + 18.0, "middle", 11.0, &format_tick(t));
        }
        for t in ticks(self.y.0, self.y.1) {
            let y = self.py(t);
            svg.line(self.left - 5.0, y, self.left, y, axis);
            svg.line(
                self.left,
                y,
                self.left + self.width,
                y,
                "stroke:#ddd;stroke-width:0.5",
            );
            svg.text(self.left - 8.0, y + 4.0, "end", 11.0, &format_tick(t));
        }
        svg.text(
            self.left + self.width / 2.0,
            bottom + 38.0,
            "middle",
            13.0,
            xlabel,
        );
        let _ = writeln!(
            svg.body,
            r#"<text x="18" y="{:.2}" text-anchor="middle" font-family="sans-serif" font-size="13" transform="rotate(-90 18 {:.2})">{ylabel}</text>"#,
            self.top + self.height / 2.0,
            self.top + self.height / 2.0
        );
        svg.text(
            self.left + self.width / 2.0,
            self.top - 12.0,
            "middle",
            14.0,
            title,
        );
    }
}

/// A tick label: integers plain, others with up to three decimals.
pub fn format_tick(t: f64) -> String {
    if t == t.round() && t.abs() < 1e6 {
        format!("{t:.0}")
    } else {
        let s = format!("{t:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_nice_and_bounded_far_from_zero() {
        assert_eq!(ticks(0.0, 10.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        // Regression test of a search_dir fuzz finding: energies near 1e20
        // with a span of 1 made the added-up ticks stand still and grow
        // without bound (out of memory in `analyze`).
        let far = ticks(1e20, 1e20 + 1.0);
        assert!(!far.is_empty() && far.len() <= MAX_TICKS, "{far:?}");
        assert!(ticks(f64::NAN, 1.0).is_empty());
        assert!(ticks(0.0, f64::INFINITY).is_empty());
    }
}
