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
fn tick_step(span: f64) -> f64 {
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

fn render(title: &str, x_label: &str, y_label: &str, series: &[Line]) -> String {
    let (w, h) = (720.0, 420.0);
    let (ml, mr, mt, mb) = (80.0, 20.0, 40.0, 60.0);
    let (x0, x1) = range(series.iter().flat_map(|s| s.pts.iter().map(|p| p.0)));
    let (y0, y1) = range(series.iter().flat_map(|s| {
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
    let (sx, sy) = (tick_step(x1 - x0), tick_step(y1 - y0));
    let (x0, x1) = ((x0 / sx).floor() * sx, (x1 / sx).ceil() * sx);
    let (y0, y1) = ((y0 / sy).floor() * sy, (y1 / sy).ceil() * sy);
    let px = |x: f64| ml + (x - x0) / (x1 - x0) * (w - ml - mr);
    let py = |y: f64| h - mb - (y - y0) / (y1 - y0) * (h - mt - mb);
    let mut s = String::new();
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
    // Grid and ticks.
    let mut x = x0;
    while x <= x1 + 0.5 * sx {
        let gx = px(x);
        let _ = writeln!(
            s,
            "<line x1=\"{gx:.1}\" y1=\"{mt}\" x2=\"{gx:.1}\" y2=\"{:.1}\" stroke=\"#ddd\"/><text x=\"{gx:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>",
            h - mb,
            h - mb + 16.0,
            fmt_tick(x, sx)
        );
        x += sx;
    }
    let mut y = y0;
    while y <= y1 + 0.5 * sy {
        let gy = py(y);
        let _ = writeln!(
            s,
            "<line x1=\"{ml}\" y1=\"{gy:.1}\" x2=\"{:.1}\" y2=\"{gy:.1}\" stroke=\"#ddd\"/><text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            w - mr,
            ml - 6.0,
            gy + 4.0,
            fmt_tick(y, sy)
        );
        y += sy;
    }
    let _ = writeln!(
        s,
        "<rect x=\"{ml}\" y=\"{mt}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"none\" stroke=\"black\"/>",
        w - ml - mr,
        h - mt - mb
    );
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

fn escape(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round() {
        assert_eq!(tick_step(10.0), 2.0);
        assert_eq!(tick_step(0.37), 0.05);
        assert_eq!(tick_step(1234.0), 200.0);
    }
}
