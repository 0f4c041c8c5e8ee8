//! Small SVG line plots: axes with rounded ticks, one polyline per series, a legend.

use std::fmt::Write as _;

/// One line of a plot.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points (x, y).
    pub points: Vec<(f64, f64)>,
}

const COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
];

/// Round tick step of about `span / 5`.
pub(crate) fn tick_step(span: f64) -> f64 {
    if !(span > 0.0 && span.is_finite()) {
        return 1.0;
    }
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let m = raw / mag;
    mag * if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    }
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-300 {
        let pad = if lo.abs() > 0.0 { 0.1 * lo.abs() } else { 1.0 };
        return (lo - pad, hi + pad);
    }
    (lo, hi)
}

fn fmt_tick(v: f64, step: f64) -> String {
    if v.abs() < 1e-12 * step {
        return "0".into();
    }
    if step >= 1.0 && v.abs() < 1e6 {
        format!("{v:.0}")
    } else if step >= 1e-3 && v.abs() < 1e6 {
        let digits = (-step.log10().floor()) as usize;
        format!("{v:.digits$}")
    } else {
        format!("{v:.1e}")
    }
}

/// One line with error bars (points x, y, half-width of the bar).
pub struct ErrorSeries<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points (x, y, error): the bar spans y - error .. y + error.
    pub points: Vec<(f64, f64, f64)>,
}

struct Line<'a> {
    label: &'a str,
    pts: Vec<(f64, f64)>,
    err: Option<Vec<f64>>,
}

/// An SVG document of the series against a shared x axis.
pub fn line_plot(title: &str, x_label: &str, y_label: &str, series: &[Series]) -> String {
    let lines: Vec<Line> = series
        .iter()
        .map(|s| Line {
            label: s.label,
            pts: s.points.clone(),
            err: None,
        })
        .collect();
    render(title, x_label, y_label, &lines)
}

/// Lines with markers and error bars (a mean and its spread against a condition).
pub fn error_plot(title: &str, x_label: &str, y_label: &str, series: &[ErrorSeries]) -> String {
    let lines: Vec<Line> = series
        .iter()
        .map(|s| Line {
            label: s.label,
            pts: s.points.iter().map(|p| (p.0, p.1)).collect(),
            err: Some(s.points.iter().map(|p| p.2).collect()),
        })
        .collect();
    render(title, x_label, y_label, &lines)
}

/// A plot's page and axes: the SVG size, the margins around the plot area and the data
/// ranges rounded out to whole tick steps.
pub(crate) struct Frame {
    w: f64,
    h: f64,
    ml: f64,
    mr: f64,
    mt: f64,
    mb: f64,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    sx: f64,
    sy: f64,
}

impl Frame {
    /// A `size` (w, h) page with `margins` (left, right, top, bottom) around the data ranges
    /// `x` and `y`, each rounded out to its tick step.
    pub(crate) fn new(size: (f64, f64), margins: [f64; 4], x: (f64, f64), y: (f64, f64)) -> Self {
        let (sx, sy) = (tick_step(x.1 - x.0), tick_step(y.1 - y.0));
        Frame {
            w: size.0,
            h: size.1,
            ml: margins[0],
            mr: margins[1],
            mt: margins[2],
            mb: margins[3],
            x0: (x.0 / sx).floor() * sx,
            x1: (x.1 / sx).ceil() * sx,
            y0: (y.0 / sy).floor() * sy,
            y1: (y.1 / sy).ceil() * sy,
            sx,
            sy,
        }
    }

    /// Page x of data x.
    pub(crate) fn px(&self, x: f64) -> f64 {
        self.ml + (x - self.x0) / (self.x1 - self.x0) * (self.w - self.ml - self.mr)
    }

    /// Page y of data y.
    pub(crate) fn py(&self, y: f64) -> f64 {
        self.h - self.mb - (y - self.y0) / (self.y1 - self.y0) * (self.h - self.mt - self.mb)
    }

    /// Lowest and highest x, then y, of the axes (whole ticks).
    pub(crate) fn limits(&self) -> (f64, f64, f64, f64) {
        (self.x0, self.x1, self.y0, self.y1)
    }

    /// Left, right, bottom and top of the plot area on the page.
    pub(crate) fn area(&self) -> (f64, f64, f64, f64) {
        (self.ml, self.w - self.mr, self.h - self.mb, self.mt)
    }

    /// The opening tag, a white page and the title.
    pub(crate) fn open(&self, s: &mut String, title: &str) {
        let (w, h) = (self.w, self.h);
        let _ = writeln!(
            s,
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"12\">"
        );
        let _ = writeln!(s, "<rect width=\"{w}\" height=\"{h}\" fill=\"white\"/>");
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"24\" text-anchor=\"middle\" font-size=\"15\">{}</text>",
            w / 2.0,
            escape(title)
        );
    }

    /// Grid lines with their tick labels (`tick(value, step)`), and the plot area's frame.
    pub(crate) fn grid(&self, s: &mut String, tick: impl Fn(f64, f64) -> String) {
        let (w, h, ml, mr, mt, mb) = (self.w, self.h, self.ml, self.mr, self.mt, self.mb);
        // At most MAX_GRID_LINES a side: a step lost against the axis' magnitude (values
        // near f64::MAX) would otherwise never reach its end.
        let mut x = self.x0;
        let mut lines = 0;
        while x <= self.x1 + 0.5 * self.sx && lines < MAX_GRID_LINES {
            lines += 1;
            let gx = self.px(x);
            let _ = writeln!(
                s,
                "<line x1=\"{gx:.1}\" y1=\"{mt}\" x2=\"{gx:.1}\" y2=\"{:.1}\" stroke=\"#ddd\"/><text x=\"{gx:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
                h - mb,
                h - mb + 16.0,
                tick(x, self.sx)
            );
            x += self.sx;
        }
        let mut y = self.y0;
        let mut lines = 0;
        while y <= self.y1 + 0.5 * self.sy && lines < MAX_GRID_LINES {
            lines += 1;
            let gy = self.py(y);
            let _ = writeln!(
                s,
                "<line x1=\"{ml}\" y1=\"{gy:.1}\" x2=\"{:.1}\" y2=\"{gy:.1}\" stroke=\"#ddd\"/><text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
                w - mr,
                ml - 6.0,
                gy + 4.0,
                tick(y, self.sy)
            );
            y += self.sy;
        }
        let _ = writeln!(
            s,
            "<rect x=\"{ml}\" y=\"{mt}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"none\" stroke=\"black\"/>",
            w - ml - mr,
            h - mt - mb
        );
    }

    /// The axis labels: x centred under the plot area, y turned along its left side.
    pub(crate) fn labels(&self, s: &mut String, x_label: &str, y_label: &str) {
        let (w, h, ml, mr, mt, mb) = (self.w, self.h, self.ml, self.mr, self.mt, self.mb);
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
            (ml + w - mr) / 2.0,
            h - 16.0,
            escape(x_label)
        );
        let _ = writeln!(
            s,
            "<text x=\"18\" y=\"{:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 18 {:.1})\">{}</text>",
            (mt + h - mb) / 2.0,
            (mt + h - mb) / 2.0,
            escape(y_label)
        );
    }
}

/// An SVG document of the series against a shared x axis.
fn render(title: &str, x_label: &str, y_label: &str, series: &[Line]) -> String {
    let x = range(series.iter().flat_map(|s| s.pts.iter().map(|p| p.0)));
    let y = range(series.iter().flat_map(|s| {
        s.pts.iter().enumerate().flat_map(move |(k, p)| {
            let e = s
                .err
                .as_ref()
                .map(|e| e[k])
                .filter(|e| e.is_finite())
                .unwrap_or(0.0);
            [p.1 - e, p.1 + e]
        })
    }));
    let f = Frame::new((720.0, 420.0), [80.0, 20.0, 40.0, 60.0], x, y);
    let (px, py) = (|x: f64| f.px(x), |y: f64| f.py(y));
    let (ml, _, _, mt) = f.area();
    let mut s = String::new();
    f.open(&mut s, title);
    f.grid(&mut s, fmt_tick);
    f.labels(&mut s, x_label, y_label);
    for (k, ser) in series.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        let pts: Vec<String> = ser
            .pts
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|p| format!("{:.1},{:.1}", px(p.0), py(p.1)))
            .collect();
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"{c}\" stroke-width=\"1.5\" points=\"{}\"/>",
            pts.join(" ")
        );
        if let Some(err) = &ser.err {
            for (p, e) in ser.pts.iter().zip(err) {
                if !(p.0.is_finite() && p.1.is_finite()) {
                    continue;
                }
                let (gx, gy) = (px(p.0), py(p.1));
                let _ = writeln!(
                    s,
                    "<circle cx=\"{gx:.1}\" cy=\"{gy:.1}\" r=\"3\" fill=\"{c}\"/>"
                );
                if e.is_finite() && *e > 0.0 {
                    let (a, b) = (py(p.1 - e), py(p.1 + e));
                    let _ = writeln!(
                        s,
                        "<path d=\"M{gx:.1},{a:.1}V{b:.1}M{:.1},{a:.1}h8M{:.1},{b:.1}h8\" stroke=\"{c}\" fill=\"none\"/>",
                        gx - 4.0,
                        gx - 4.0
                    );
                }
            }
        }
        let ly = mt + 16.0 + 16.0 * k as f64;
        let _ = writeln!(
            s,
            "<line x1=\"{:.1}\" y1=\"{ly:.1}\" x2=\"{:.1}\" y2=\"{ly:.1}\" stroke=\"{c}\" stroke-width=\"2\"/><text x=\"{:.1}\" y=\"{:.1}\">{}</text>",
            ml + 10.0,
            ml + 30.0,
            ml + 36.0,
            ly + 4.0,
            escape(ser.label)
        );
    }
    s.push_str("</svg>\n");
    s
}

/// Text made safe for SVG.
pub(crate) fn escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Grid lines an axis draws at most.
const MAX_GRID_LINES: usize = 200;

#[cfg(test)]
mod tests {
    use super::*;

    /// Bug: a plot of values near f64::MAX (a measured draft of 1.75e308 N passes the
    /// parser) got a range that overflowed, a fallback tick step of 1, and a grid loop whose
    /// `x += 1` never moved x: the loop's report never got written. The grid stops after
    /// MAX_GRID_LINES lines.
    #[test]
    fn a_plot_of_values_near_the_largest_float_ends() {
        let huge = Series {
            label: "measured",
            points: vec![(0.05, 1.75e308), (0.1, -1.75e308), (0.15, 1.0)],
        };
        let svg = line_plot("draft", "depth [m]", "draft [N]", &[huge]);
        assert!(svg.ends_with("</svg>\n") || svg.trim_end().ends_with("</svg>"));
        assert!(svg.matches("<line").count() <= 2 * MAX_GRID_LINES + 50);
    }

    #[test]
    fn ticks_are_round() {
        assert_eq!(tick_step(10.0), 2.0);
        assert_eq!(tick_step(0.37), 0.05);
        assert_eq!(tick_step(1234.0), 200.0);
    }
}
