//! A figure: axes, layers of shapes in data coordinates, a legend; written as SVG.
//!
//! The SVG is plain SVG 1.1 (no scripts, no fonts beyond a generic family), so browsers and
//! `resvg` draw it the same. Every layer is a `<g class="layer" data-layer="…">`, every item
//! of a layer one element (`<path>` for regions and lines, `<circle>` for markers) carrying its
//! `data-*` attributes (for sets their time `data-t="t0 t1"`), so a test or a script can count
//! and read them. The root element records the data ranges and the plot area
//! (`data-x-range`, `data-y-range`, `data-plot-area="left top width height"`) so pixel
//! coordinates can be mapped back; pixel coordinates are written with three decimals
//! (≤ 0.0005 px of rounding).

use std::fmt::Write as _;

use super::project::{Rect, Region};

/// An sRGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Color(pub u8, pub u8, pub u8);

impl Color {
    pub const BLACK: Color = Color(0, 0, 0);
    pub const GREY: Color = Color(150, 150, 150);
    pub const BLUE: Color = Color(31, 119, 180);
    pub const ORANGE: Color = Color(255, 127, 14);
    pub const GREEN: Color = Color(44, 160, 44);
    pub const RED: Color = Color(214, 39, 40);
    pub const PURPLE: Color = Color(148, 103, 189);

    fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }

    /// The viridis colour map at `s ∈ [0, 1]` (piecewise linear through nine of its
    /// colours): time runs from dark blue to yellow.
    pub fn viridis(s: f64) -> Color {
        const STOPS: [(u8, u8, u8); 9] = [
            (68, 1, 84),
            (71, 44, 122),
            (59, 81, 139),
            (44, 113, 142),
            (33, 144, 141),
            (39, 173, 129),
            (92, 200, 99),
            (170, 220, 50),
            (253, 231, 37),
        ];
        let s = if s.is_finite() {
            s.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let x = s * (STOPS.len() - 1) as f64;
        let i = (x.floor() as usize).min(STOPS.len() - 2);
        let f = x - i as f64;
        let mix = |a: u8, b: u8| (a as f64 + f * (b as f64 - a as f64)).round() as u8;
        let (a, b) = (STOPS[i], STOPS[i + 1]);
        Color(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
    }
}

/// How a layer's items are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Style {
    pub stroke: Option<Color>,
    pub fill: Option<Color>,
    pub fill_opacity: f64,
    pub stroke_width: f64,
    pub dashed: bool,
    /// Marker radius in pixels (for [`Shape::Points`]).
    pub marker: f64,
}

impl Style {
    /// Outlined, not filled.
    pub fn outline(c: Color, width: f64) -> Style {
        Style {
            stroke: Some(c),
            fill: None,
            fill_opacity: 0.0,
            stroke_width: width,
            dashed: false,
            marker: 3.0,
        }
    }

    /// Filled with `opacity`, outlined in the same colour.
    pub fn filled(c: Color, opacity: f64) -> Style {
        Style {
            stroke: Some(c),
            fill: Some(c),
            fill_opacity: opacity,
            stroke_width: 0.6,
            dashed: false,
            marker: 3.0,
        }
    }

    pub fn dashed(mut self) -> Style {
        self.dashed = true;
        self
    }
}

/// What an item draws, in data coordinates.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A union of convex polygons (one `<path>` with one sub-path per polygon).
    Region(Region),
    /// A polyline.
    Line(Vec<[f64; 2]>),
    /// Markers.
    Points(Vec<[f64; 2]>),
}

impl Shape {
    fn bounds(&self) -> Option<Rect> {
        match self {
            Shape::Region(r) => r.bounds(),
            Shape::Line(p) | Shape::Points(p) => Region {
                polygons: vec![p.clone()],
            }
            .bounds(),
        }
    }
}

/// One element of a layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Item {
    pub shape: Shape,
    /// Overrides the layer's colours (time-coloured layers).
    pub color: Option<Color>,
    /// `data-<name>="<value>"` attributes.
    pub data: Vec<(&'static str, String)>,
}

impl Item {
    pub fn new(shape: Shape) -> Item {
        Item {
            shape,
            color: None,
            data: Vec::new(),
        }
    }

    pub fn with(mut self, name: &'static str, value: String) -> Item {
        self.data.push((name, value));
        self
    }
}

/// A named group of items with one style and one legend entry.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// Identifier (`data-layer`), kebab-case: `time-interval-sets`, `samples`, ….
    pub id: &'static str,
    /// The legend's text.
    pub label: String,
    pub style: Style,
    pub items: Vec<Item>,
    /// Whether the items count for the axis ranges (the state constraints, often far larger
    /// than the sets, do not; they are clipped to the plot area).
    pub frames_view: bool,
    /// A time-coloured layer: the time range its colours span (shown as a colour bar).
    pub time_range: Option<[f64; 2]>,
}

impl Layer {
    pub fn new(id: &'static str, label: impl Into<String>, style: Style) -> Layer {
        Layer {
            id,
            label: label.into(),
            style,
            items: Vec::new(),
            frames_view: true,
            time_range: None,
        }
    }
}

/// A 2-D figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub layers: Vec<Layer>,
    pub width: u32,
    pub height: u32,
}

/// Margins of the plot area in pixels: left, top, right (the legend), bottom.
const MARGIN: [f64; 4] = [72.0, 36.0, 210.0, 52.0];

impl Figure {
    /// The data ranges: the bounding box of the framing layers' items, 4 % wider on each side
    /// (a degenerate range is widened to ±1 or ±10 %).
    pub fn view(&self) -> Rect {
        let mut b: Option<Rect> = None;
        for layer in self.layers.iter().filter(|l| l.frames_view) {
            for item in &layer.items {
                if let Some(r) = item.shape.bounds() {
                    b = Some(match b {
                        None => r,
                        Some(a) => Rect {
                            x: [a.x[0].min(r.x[0]), a.x[1].max(r.x[1])],
                            y: [a.y[0].min(r.y[0]), a.y[1].max(r.y[1])],
                        },
                    });
                }
            }
        }
        let b = b.unwrap_or(Rect {
            x: [0.0, 1.0],
            y: [0.0, 1.0],
        });
        let widen = |[lo, hi]: [f64; 2]| {
            let span = hi - lo;
            if span > 1e-12 * lo.abs().max(hi.abs()) && span > 0.0 {
                [lo - 0.04 * span, hi + 0.04 * span]
            } else {
                let m = 0.5 * (lo + hi);
                let d = if m.abs() > 0.0 { 0.1 * m.abs() } else { 1.0 };
                [m - d, m + d]
            }
        };
        Rect {
            x: widen(b.x),
            y: widen(b.y),
        }
    }

    /// The plot area in pixels: `[left, top, width, height]`.
    pub fn plot_area(&self) -> [f64; 4] {
        let w = (self.width as f64 - MARGIN[0] - MARGIN[2]).max(10.0);
        let h = (self.height as f64 - MARGIN[1] - MARGIN[3]).max(10.0);
        [MARGIN[0], MARGIN[1], w, h]
    }

    /// The figure as an SVG document.
    pub fn to_svg(&self) -> String {
        let view = self.view();
        let [left, top, w, h] = self.plot_area();
        let px = |p: [f64; 2]| -> [f64; 2] {
            [
                left + (p[0] - view.x[0]) / (view.x[1] - view.x[0]) * w,
                top + (view.y[1] - p[1]) / (view.y[1] - view.y[0]) * h,
            ]
        };
        let mut s = String::with_capacity(64 * 1024);
        let _ = write!(
            s,
            r##"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="DejaVu Sans, Arial, sans-serif" font-size="12" data-x-range="{} {}" data-y-range="{} {}" data-plot-area="{left} {top} {w} {h}">"##,
            view.x[0],
            view.x[1],
            view.y[0],
            view.y[1],
            W = self.width,
            H = self.height,
        );
        let _ = write!(s, "<title>{}</title>", escape(&self.title));
        let _ = write!(
            s,
            r##"<defs><clipPath id="plot-area"><rect x="{left}" y="{top}" width="{w}" height="{h}"/></clipPath>"##
        );
        s.push_str(r##"<linearGradient id="time-colors" x1="0" y1="1" x2="0" y2="0">"##);
        for k in 0..=8 {
            let f = k as f64 / 8.0;
            let _ = write!(
                s,
                r##"<stop offset="{f}" stop-color="{}"/>"##,
                Color::viridis(f).hex()
            );
        }
        s.push_str("</linearGradient></defs>");
        let _ = write!(
            s,
            r##"<rect width="{}" height="{}" fill="#ffffff"/>"##,
            self.width, self.height
        );
        self.write_grid(&mut s, &view, [left, top, w, h]);
        s.push_str(r##"<g clip-path="url(#plot-area)">"##);
        for layer in &self.layers {
            let _ = write!(
                s,
                r##"<g class="layer" data-layer="{}" data-items="{}">"##,
                layer.id,
                layer.items.len()
            );
            for item in &layer.items {
                write_item(&mut s, layer, item, &px);
            }
            s.push_str("</g>");
        }
        s.push_str("</g>");
        let _ = write!(
            s,
            r##"<rect x="{left}" y="{top}" width="{w}" height="{h}" fill="none" stroke="#333333" stroke-width="1"/>"##
        );
        let _ = write!(
            s,
            r##"<text x="{}" y="{}" text-anchor="middle" font-size="14">{}</text>"##,
            left + w / 2.0,
            top + h + 40.0,
            escape(&self.x_label)
        );
        let _ = write!(
            s,
            r##"<text x="{x}" y="{y}" text-anchor="middle" font-size="14" transform="rotate(-90 {x} {y})">{}</text>"##,
            escape(&self.y_label),
            x = 18.0,
            y = top + h / 2.0,
        );
        let _ = write!(
            s,
            r##"<text x="{}" y="22" text-anchor="middle" font-size="14">{}</text>"##,
            left + w / 2.0,
            escape(&self.title)
        );
        self.write_legend(&mut s, left + w + 16.0, top);
        s.push_str("</svg>\n");
        s
    }

    fn write_grid(&self, s: &mut String, view: &Rect, [left, top, w, h]: [f64; 4]) {
        s.push_str(r##"<g class="grid" stroke="#e6e6e6" stroke-width="1">"##);
        let mut labels = String::new();
        for t in ticks(view.x) {
            let x = left + (t - view.x[0]) / (view.x[1] - view.x[0]) * w;
            let _ = write!(
                s,
                r##"<line x1="{x:.3}" y1="{top}" x2="{x:.3}" y2="{}"/>"##,
                top + h
            );
            let _ = write!(
                labels,
                r##"<text x="{x:.3}" y="{}" text-anchor="middle">{}</text>"##,
                top + h + 16.0,
                tick_label(t)
            );
        }
        for t in ticks(view.y) {
            let y = top + (view.y[1] - t) / (view.y[1] - view.y[0]) * h;
            let _ = write!(
                s,
                r##"<line x1="{left}" y1="{y:.3}" x2="{}" y2="{y:.3}"/>"##,
                left + w
            );
            let _ = write!(
                labels,
                r##"<text x="{}" y="{:.3}" text-anchor="end">{}</text>"##,
                left - 6.0,
                y + 4.0,
                tick_label(t)
            );
        }
        s.push_str("</g>");
        let _ = write!(s, r##"<g class="ticks" fill="#333333">{labels}</g>"##);
    }

    fn write_legend(&self, s: &mut String, x: f64, mut y: f64) {
        s.push_str(r##"<g class="legend">"##);
        for layer in self.layers.iter().filter(|l| !l.label.is_empty()) {
            // A faint fill (meant to stack) is shown at a readable strength.
            let st = Style {
                fill_opacity: layer.style.fill_opacity.max(0.3),
                ..layer.style
            };
            if let Some([t0, t1]) = layer.time_range {
                let _ = write!(
                    s,
                    r##"<rect x="{x}" y="{y}" width="14" height="44" fill="url(#time-colors)" fill-opacity="{}" stroke="#333333" stroke-width="0.5"/>"##,
                    st.fill_opacity.max(0.6)
                );
                let _ = write!(
                    s,
                    r##"<text x="{}" y="{}">{}</text><text x="{}" y="{}" fill="#555555">t = {} (bottom)</text><text x="{}" y="{}" fill="#555555">to t = {} (top)</text>"##,
                    x + 20.0,
                    y + 12.0,
                    escape(&layer.label),
                    x + 20.0,
                    y + 28.0,
                    tick_label(t0),
                    x + 20.0,
                    y + 43.0,
                    tick_label(t1)
                );
                y += 58.0;
                continue;
            }
            let swatch = match layer.items.first().map(|i| &i.shape) {
                Some(Shape::Line(_)) => format!(
                    r##"<line x1="{x}" y1="{}" x2="{}" y2="{}"{}/>"##,
                    y + 6.0,
                    x + 14.0,
                    y + 6.0,
                    paint(&st, None, false)
                ),
                Some(Shape::Points(_)) => format!(
                    r##"<circle cx="{}" cy="{}" r="{}"{}/>"##,
                    x + 7.0,
                    y + 6.0,
                    st.marker,
                    paint(&st, None, true)
                ),
                _ => format!(
                    r##"<rect x="{x}" y="{y}" width="14" height="12"{}/>"##,
                    paint(&st, None, true)
                ),
            };
            s.push_str(&swatch);
            let _ = write!(
                s,
                r##"<text x="{}" y="{}">{}</text>"##,
                x + 20.0,
                y + 11.0,
                escape(&layer.label)
            );
            y += 20.0;
        }
        s.push_str("</g>");
    }
}

/// Fill and stroke attributes of a style (with a colour override).
fn paint(st: &Style, color: Option<Color>, filled: bool) -> String {
    let mut out = String::new();
    let stroke = color.or(st.stroke).filter(|_| st.stroke.is_some());
    match stroke {
        Some(c) => {
            let _ = write!(
                out,
                r##" stroke="{}" stroke-width="{}" stroke-linejoin="round""##,
                c.hex(),
                st.stroke_width
            );
            if st.dashed {
                out.push_str(r##" stroke-dasharray="6 4""##);
            }
        }
        None => out.push_str(r##" stroke="none""##),
    }
    let fill = color.or(st.fill).filter(|_| st.fill.is_some() && filled);
    match fill {
        Some(c) => {
            let _ = write!(
                out,
                r##" fill="{}" fill-opacity="{}""##,
                c.hex(),
                st.fill_opacity
            );
        }
        None => out.push_str(r##" fill="none""##),
    }
    out
}

fn write_item(s: &mut String, layer: &Layer, item: &Item, px: &impl Fn([f64; 2]) -> [f64; 2]) {
    let data: String = item
        .data
        .iter()
        .map(|(k, v)| format!(r##" data-{k}="{}""##, escape(v)))
        .collect();
    let st = &layer.style;
    match &item.shape {
        Shape::Region(region) => {
            let mut d = String::new();
            for poly in &region.polygons {
                for (k, p) in poly.iter().enumerate() {
                    let [x, y] = px(*p);
                    let _ = write!(d, "{}{x:.3} {y:.3} ", if k == 0 { "M" } else { "L" });
                }
                if poly.len() > 2 {
                    d.push_str("Z ");
                } else if poly.len() == 1 {
                    // A point: a zero-length segment, drawn by its round cap.
                    d.push_str("l0 0 ");
                }
            }
            let _ = write!(
                s,
                r##"<path class="set" d="{}"{} stroke-linecap="round"{data}/>"##,
                d.trim_end(),
                paint(st, item.color, true)
            );
        }
        Shape::Line(points) => {
            let mut d = String::new();
            for (k, p) in points.iter().enumerate() {
                let [x, y] = px(*p);
                let _ = write!(d, "{}{x:.3} {y:.3} ", if k == 0 { "M" } else { "L" });
            }
            let _ = write!(
                s,
                r##"<path class="line" d="{}"{}{data}/>"##,
                d.trim_end(),
                paint(st, item.color, false)
            );
        }
        Shape::Points(points) => {
            let _ = write!(s, r##"<g class="points"{data}>"##);
            for p in points {
                let [x, y] = px(*p);
                let _ = write!(
                    s,
                    r##"<circle cx="{x:.3}" cy="{y:.3}" r="{}"{}/>"##,
                    st.marker,
                    paint(st, item.color, true)
                );
            }
            s.push_str("</g>");
        }
    }
}

/// Tick positions: multiples of 1, 2 or 5 × 10^k, about six over the range.
pub fn ticks([lo, hi]: [f64; 2]) -> Vec<f64> {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return Vec::new();
    }
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

fn tick_label(t: f64) -> String {
    if t == 0.0 {
        return "0".into();
    }
    let a = t.abs();
    if (1e-3..1e5).contains(&a) {
        let s = format!("{t:.6}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{t:.2e}")
    }
}

/// XML text escaping.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_numbers_inside_the_range() {
        assert_eq!(
            ticks([0.0, 1.0]),
            vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]
        );
        assert_eq!(ticks([-3.0, 9.0]), vec![-2.0, 0.0, 2.0, 4.0, 6.0, 8.0]);
        assert!(ticks([1.0, 1.0]).is_empty());
        assert_eq!(tick_label(0.30000000000000004), "0.3");
        assert_eq!(tick_label(2.5e-5), "2.50e-5");
    }

    #[test]
    fn viridis_runs_from_purple_to_yellow() {
        assert_eq!(Color::viridis(0.0), Color(68, 1, 84));
        assert_eq!(Color::viridis(1.0), Color(253, 231, 37));
        assert_eq!(Color::viridis(f64::NAN), Color(68, 1, 84));
    }

    #[test]
    fn text_is_escaped() {
        assert_eq!(escape(r#"a<b & "c">"#), "a&lt;b &amp; &quot;c&quot;&gt;");
    }
}
