//! A small SVG line-plot writer: stacked panels of line series with axes,
//! ticks, labels, shaded spans and a legend. Self-contained (no fonts or
//! system libraries needed), deterministic output, viewable in any browser
//! and on code-hosting pages. The legend sits above the axes, so it never
//! covers a curve; a series that varies by less than a millionth of its
//! value is drawn as the constant it is (no ticks like `0.50000000005`).

use std::fmt::Write as _;

/// Colours cycled through by series without an explicit colour.
const PALETTE: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
];

/// One line.
#[derive(Debug, Clone)]
pub(crate) struct Series {
    pub(crate) label: String,
    pub(crate) x: Vec<f64>,
    pub(crate) y: Vec<f64>,
    pub(crate) dashed: bool,
    pub(crate) color: Option<&'static str>,
}

impl Series {
    pub(crate) fn new(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            dashed: false,
            color: None,
        }
    }
    pub(crate) fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }
    pub(crate) fn color(mut self, c: &'static str) -> Self {
        self.color = Some(c);
        self
    }
}

/// A shaded x interval (e.g. a perturbation window), drawn behind the
/// curves; a labelled one gets a legend entry (one per label and panel).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Span {
    pub(crate) from: f64,
    pub(crate) to: f64,
    pub(crate) label: String,
    pub(crate) color: &'static str,
}

impl Span {
    /// A grey span without a legend entry.
    pub(crate) fn new(from: f64, to: f64) -> Self {
        Self::labelled(from, to, "", "#000")
    }
    /// A span in `color` with a legend entry `label`.
    pub(crate) fn labelled(
        from: f64,
        to: f64,
        label: impl Into<String>,
        color: &'static str,
    ) -> Self {
        Self {
            from,
            to,
            label: label.into(),
            color,
        }
    }
}

/// One set of axes.
#[derive(Debug, Clone, Default)]
pub(crate) struct Panel {
    pub(crate) title: String,
    pub(crate) xlabel: String,
    pub(crate) ylabel: String,
    pub(crate) series: Vec<Series>,
    /// Shaded x intervals (e.g. a perturbation window).
    pub(crate) spans: Vec<Span>,
    /// Keep x and y on the same scale (phase portraits).
    pub(crate) equal_aspect: bool,
}

impl Panel {
    pub(crate) fn new(title: impl Into<String>, xlabel: &str, ylabel: &str) -> Self {
        Self {
            title: title.into(),
            xlabel: xlabel.into(),
            ylabel: ylabel.into(),
            ..Self::default()
        }
    }
    pub(crate) fn with(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }
}

/// Renders panels in a grid of `columns` columns as an SVG document.
pub(crate) fn render(title: &str, panels: &[Panel], columns: usize) -> String {
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns);
    let (pw, ph) = (520.0, 260.0);
    let (w, h) = (pw * columns as f64, 40.0 + ph * rows as f64);
    let mut out = String::new();
    let _ = write!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, Arial, sans-serif" font-size="12">"#
    );
    let _ = write!(out, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = write!(
        out,
        r#"<text x="{}" y="24" text-anchor="middle" font-size="16" font-weight="bold">{}</text>"#,
        w / 2.0,
        escape(title)
    );
    for (i, p) in panels.iter().enumerate() {
        let ox = (i % columns) as f64 * pw;
        let oy = 40.0 + (i / columns) as f64 * ph;
        panel(&mut out, p, ox, oy, pw, ph);
    }
    out.push_str("</svg>\n");
    out
}

/// One legend entry: a line (series) or a swatch (span).
struct Entry<'a> {
    label: &'a str,
    color: &'a str,
    dashed: bool,
    swatch: bool,
}

/// Width of an entry in the legend row, px (about 7 px per character at
/// 12 px).
fn entry_width(e: &Entry<'_>) -> f64 {
    24.0 + 7.0 * e.label.chars().count() as f64 + 14.0
}

/// The legend entries of a panel: labelled series, then one per distinct
/// span label.
fn entries(p: &Panel) -> Vec<Entry<'_>> {
    let mut v: Vec<Entry<'_>> = Vec::new();
    for (k, s) in p.series.iter().enumerate() {
        if !s.label.is_empty() {
            v.push(Entry {
                label: &s.label,
                color: s.color.unwrap_or(PALETTE[k % PALETTE.len()]),
                dashed: s.dashed,
                swatch: false,
            });
        }
    }
    for sp in &p.spans {
        if !sp.label.is_empty() && !v.iter().any(|e| e.swatch && e.label == sp.label) {
            v.push(Entry {
                label: &sp.label,
                color: sp.color,
                dashed: false,
                swatch: true,
            });
        }
    }
    v
}

/// Lays the entries out in rows no wider than `width`: (row, x offset).
fn legend_layout(entries: &[Entry<'_>], width: f64) -> Vec<(usize, f64)> {
    let (mut row, mut x) = (0, 0.0);
    entries
        .iter()
        .map(|e| {
            let w = entry_width(e);
            if x > 0.0 && x + w > width {
                row += 1;
                x = 0.0;
            }
            let at = (row, x);
            x += w;
            at
        })
        .collect()
}

fn panel(out: &mut String, p: &Panel, ox: f64, oy: f64, pw: f64, ph: f64) {
    let (left, right, bottom) = (64.0, 16.0, 44.0);
    let legend = entries(p);
    let layout = legend_layout(&legend, pw - left - right);
    let legend_rows = layout.last().map_or(0, |(r, _)| r + 1);
    let top = 28.0 + 15.0 * legend_rows as f64;
    let (x0, y0) = (ox + left, oy + top);
    let (mut aw, mut ah) = (pw - left - right, ph - top - bottom);
    let finite = |v: &&f64| v.is_finite();
    let xs = p.series.iter().flat_map(|s| s.x.iter()).filter(finite);
    let ys = p.series.iter().flat_map(|s| s.y.iter()).filter(finite);
    let (mut xmin, mut xmax) = bounds(xs);
    let (mut ymin, mut ymax) = bounds(ys);
    let pad = 0.05 * (ymax - ymin).max(1e-9);
    ymin -= pad;
    ymax += pad;
    if p.equal_aspect {
        let sx = (xmax - xmin) / aw;
        let sy = (ymax - ymin) / ah;
        let s = sx.max(sy);
        let (cx, cy) = (0.5 * (xmin + xmax), 0.5 * (ymin + ymax));
        xmin = cx - 0.5 * s * aw;
        xmax = cx + 0.5 * s * aw;
        ymin = cy - 0.5 * s * ah;
        ymax = cy + 0.5 * s * ah;
    }
    aw = aw.max(1.0);
    ah = ah.max(1.0);
    let sx = |x: f64| x0 + (x - xmin) / (xmax - xmin) * aw;
    let sy = |y: f64| y0 + ah - (y - ymin) / (ymax - ymin) * ah;
    let _ = write!(
        out,
        r#"<text x="{}" y="{}" text-anchor="middle" font-weight="bold">{}</text>"#,
        x0 + aw / 2.0,
        oy + 18.0,
        escape(&p.title)
    );
    for sp in &p.spans {
        // Clipped to the axes.
        let (a, b) = (sp.from.max(xmin), sp.to.min(xmax));
        if !(a.is_finite() && b.is_finite()) || b <= a {
            continue;
        }
        let opacity = if sp.label.is_empty() { 0.07 } else { 0.18 };
        let _ = write!(
            out,
            r#"<rect x="{:.1}" y="{y0:.1}" width="{:.1}" height="{ah:.1}" fill="{}" fill-opacity="{opacity}"/>"#,
            sx(a),
            (sx(b) - sx(a)).max(0.0),
            sp.color
        );
    }
    let _ = write!(
        out,
        r##"<rect x="{x0:.1}" y="{y0:.1}" width="{aw:.1}" height="{ah:.1}" fill="none" stroke="#444"/>"##
    );
    let xt = ticks(xmin, xmax);
    let xstep = if xt.len() > 1 { xt[1] - xt[0] } else { 1.0 };
    for t in xt {
        let x = sx(t);
        let _ = write!(
            out,
            r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#444"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
            y0 + ah,
            y0 + ah + 4.0,
            y0 + ah + 16.0,
            label(t, xstep)
        );
    }
    let yt = ticks(ymin, ymax);
    let ystep = if yt.len() > 1 { yt[1] - yt[0] } else { 1.0 };
    for t in yt {
        let y = sy(t);
        let _ = write!(
            out,
            r##"<line x1="{:.1}" y1="{y:.1}" x2="{x0:.1}" y2="{y:.1}" stroke="#444"/><line x1="{x0:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
            x0 - 4.0,
            x0 + aw,
            x0 - 6.0,
            y + 4.0,
            label(t, ystep)
        );
    }
    let _ = write!(
        out,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
        x0 + aw / 2.0,
        y0 + ah + 34.0,
        escape(&p.xlabel)
    );
    let _ = write!(
        out,
        r#"<text transform="translate({:.1},{:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
        ox + 16.0,
        y0 + ah / 2.0,
        escape(&p.ylabel)
    );
    for (k, s) in p.series.iter().enumerate() {
        let color = s.color.unwrap_or(PALETTE[k % PALETTE.len()]);
        let mut d = String::new();
        let mut pen_up = true;
        // Thin long series to about two points per horizontal pixel.
        let stride = (s.x.len() / (2 * aw as usize).max(1)).max(1);
        for (x, y) in s.x.iter().zip(&s.y).step_by(stride) {
            if !x.is_finite() || !y.is_finite() {
                pen_up = true;
                continue;
            }
            let _ = write!(
                d,
                "{}{:.1},{:.1}",
                if pen_up { "M" } else { "L" },
                sx(*x),
                sy(*y)
            );
            pen_up = false;
        }
        let dash = if s.dashed {
            r#" stroke-dasharray="5,4""#
        } else {
            ""
        };
        let _ = write!(
            out,
            r#"<path d="{d}" fill="none" stroke="{color}" stroke-width="1.4"{dash}/>"#
        );
    }
    // The legend: between the title and the axes.
    for (e, &(row, dx)) in legend.iter().zip(&layout) {
        let ly = oy + 36.0 + 15.0 * row as f64;
        let lx = x0 + dx;
        if e.swatch {
            let _ = write!(
                out,
                r#"<rect x="{lx:.1}" y="{:.1}" width="18" height="9" fill="{}" fill-opacity="0.35"/>"#,
                ly - 8.0,
                e.color
            );
        } else {
            let dash = if e.dashed {
                r#" stroke-dasharray="5,4""#
            } else {
                ""
            };
            let _ = write!(
                out,
                r#"<line x1="{lx:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="2"{dash}/>"#,
                ly - 4.0,
                lx + 18.0,
                ly - 4.0,
                e.color
            );
        }
        let _ = write!(
            out,
            r#"<text x="{:.1}" y="{ly:.1}">{}</text>"#,
            lx + 22.0,
            escape(e.label)
        );
    }
}

fn bounds<'a>(v: impl Iterator<Item = &'a f64>) -> (f64, f64) {
    let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
        (a.min(x), b.max(x))
    });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    // A variation below a millionth of the value (or 1e-12) is rounding
    // noise: show the constant with a range of ±max(0.5, 10 %) around it.
    if hi - lo <= 1e-6 * lo.abs().max(hi.abs()) || hi - lo < 1e-12 {
        let c = 0.5 * (lo + hi);
        let h = (0.1 * c.abs()).max(0.5);
        return (c - h, c + h);
    }
    (lo, hi)
}

/// About five round tick values in `[lo, hi]`.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let raw = (hi - lo) / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + 1e-9 * step && out.len() < 20 {
        out.push(if t.abs() < 1e-12 * step { 0.0 } else { t });
        t += step;
    }
    out
}

/// Tick label with as many decimals as the tick step needs.
fn label(v: f64, step: f64) -> String {
    let decimals = (-step.abs().max(1e-300).log10().floor() + 1.0).clamp(0.0, 12.0) as usize;
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        &s
    };
    if s == "-0" { "0".into() } else { s.to_string() }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_a_valid_looking_document() {
        let p = Panel::new("a < b", "t [s]", "y").with(Series::new(
            "y",
            vec![0.0, 1.0, 2.0],
            vec![0.0, 1.0, f64::NAN],
        ));
        let svg = render("T", &[p], 1);
        assert!(svg.starts_with("<svg") && svg.ends_with("</svg>\n"));
        assert!(svg.contains("a &lt; b"));
        assert!(svg.contains("M64.0,"), "{svg}");
        assert!(!svg.contains("NaN"));
    }

    #[test]
    fn a_near_constant_series_gets_round_ticks() {
        let p = Panel::new("E", "t", "E").with(Series::new(
            "",
            vec![0.0, 1.0, 2.0],
            vec![0.5, 0.5 + 1e-10, 0.5 - 1e-10],
        ));
        let svg = render("T", &[p], 1);
        assert!(!svg.contains("0.5000000"), "{svg}");
        assert!(svg.contains(">0.5<"), "{svg}");
    }

    #[test]
    fn the_legend_sits_above_the_axes_and_spans_are_clipped() {
        let mut p = Panel::new("j", "t", "y")
            .with(Series::new("setpoint", vec![0.0, 1.0], vec![0.0, 1.0]))
            .with(Series::new("measured", vec![0.0, 1.0], vec![1.0, 0.0]));
        p.spans
            .push(Span::labelled(-5.0, 0.5, "holding", "#7f7f7f"));
        p.spans.push(Span::labelled(0.6, 0.7, "holding", "#7f7f7f"));
        p.spans
            .push(Span::labelled(9.0, 10.0, "blocked", "#ff7f0e"));
        let svg = render("T", &[p], 1);
        // One legend entry per label, drawn above the top of the axes.
        assert_eq!(svg.matches(">holding<").count(), 1);
        assert_eq!(svg.matches(">blocked<").count(), 1);
        let axes_top = 40.0 + 28.0 + 15.0;
        let legend_y: f64 = svg
            .split(r#"<text x=""#)
            .find(|t| t.contains(">setpoint<"))
            .and_then(|t| t.split(r#"y=""#).nth(1))
            .and_then(|t| t.split('"').next())
            .and_then(|y| y.parse().ok())
            .expect("legend text");
        assert!(
            legend_y < axes_top,
            "legend at {legend_y}, axes from {axes_top}"
        );
        // The span starting left of the axes starts at the axes; the one
        // right of them is not drawn.
        assert!(svg.contains(r##"<rect x="64.0" y="83.0""##), "{svg}");
        assert!(
            !svg.contains(r##"fill="#ff7f0e" fill-opacity="0.18""##),
            "{svg}"
        );
    }

    #[test]
    fn ticks_are_round() {
        assert_eq!(ticks(0.0, 10.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(ticks(-1.0, 1.0), vec![-1.0, -0.5, 0.0, 0.5, 1.0]);
    }
}
