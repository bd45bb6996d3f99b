//! Per-azimuth line plots of the back views (PSNR, LPIPS) as standalone SVG: vector figures that the HTML report
//! embeds and a paper can include as they are, with no plotting dependency.

use std::fmt::Write;

/// One line: its label and (azimuth in degrees, value) points.
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points, in azimuth order.
    pub points: Vec<(f32, f64)>,
}

const COLOURS: [&str; 4] = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd"];
const W: f64 = 560.0;
const H: f64 = 320.0;
const LEFT: f64 = 60.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 30.0;
const BOTTOM: f64 = 45.0;

/// An SVG plot of `series` against azimuth, titled `title`, its y axis labelled `y_label`.
pub fn azimuth_plot(title: &str, y_label: &str, series: &[Series]) -> String {
    let all: Vec<(f32, f64)> =
        series.iter().flat_map(|s| s.points.iter().copied()).filter(|p| p.1.is_finite()).collect();
    let (x0, x1) = all.iter().fold((f32::MAX, f32::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = all.iter().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (x0, x1) = if all.is_empty() || x1 <= x0 { (90.0, 270.0) } else { (x0, x1) };
    let pad = ((y1 - y0) * 0.08).max(1e-3);
    let (y0, y1) = if all.is_empty() { (0.0, 1.0) } else { (y0 - pad, y1 + pad) };
    let px = |x: f32| LEFT + (f64::from(x - x0) / f64::from(x1 - x0)) * (W - LEFT - RIGHT);
    let py = |y: f64| TOP + (1.0 - (y - y0) / (y1 - y0)) * (H - TOP - BOTTOM);
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{H}\" viewBox=\"0 0 {W} {H}\" \
         font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{}\" y=\"18\" text-anchor=\"middle\" font-size=\"14\">{}</text>\n",
        W / 2.0,
        escape(title)
    );
    axes(&mut svg, (x0, x1), (y0, y1), &px, &py, y_label);
    for (k, s) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let pts: Vec<String> =
            s.points.iter().filter(|p| p.1.is_finite()).map(|p| format!("{:.1},{:.1}", px(p.0), py(p.1))).collect();
        let _ = writeln!(
            svg,
            "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\" points=\"{}\"/>",
            pts.join(" ")
        );
        for p in s.points.iter().filter(|p| p.1.is_finite()) {
            let _ = writeln!(svg, "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{colour}\"/>", px(p.0), py(p.1));
        }
        let ly = TOP + 16.0 * k as f64 + 8.0;
        let _ = writeln!(
            svg,
            "<line x1=\"{lx}\" y1=\"{ly}\" x2=\"{}\" y2=\"{ly}\" stroke=\"{colour}\" stroke-width=\"2\"/>\
             <text x=\"{}\" y=\"{}\">{}</text>",
            W - RIGHT - 150.0 + 18.0,
            W - RIGHT - 150.0 + 24.0,
            ly + 4.0,
            escape(&s.label),
            lx = W - RIGHT - 150.0
        );
    }
    svg.push_str("</svg>\n");
    svg
}

fn axes(
    svg: &mut String,
    x: (f32, f32),
    y: (f64, f64),
    px: &dyn Fn(f32) -> f64,
    py: &dyn Fn(f64) -> f64,
    y_label: &str,
) {
    let (bottom, right) = (H - BOTTOM, W - RIGHT);
    let _ = writeln!(svg, "<path d=\"M{LEFT},{TOP} V{bottom} H{right}\" fill=\"none\" stroke=\"black\"/>");
    let mut az = (x.0 / 30.0).ceil() * 30.0;
    while az <= x.1 + 1e-3 {
        let _ = writeln!(
            svg,
            "<line x1=\"{0:.1}\" y1=\"{bottom}\" x2=\"{0:.1}\" y2=\"{1}\" stroke=\"black\"/>\
             <text x=\"{0:.1}\" y=\"{2}\" text-anchor=\"middle\">{az:.0}°</text>",
            px(az),
            bottom + 5.0,
            bottom + 18.0
        );
        az += 30.0;
    }
    for i in 0..=4 {
        let v = y.0 + (y.1 - y.0) * f64::from(i) / 4.0;
        let _ = writeln!(
            svg,
            "<line x1=\"{0}\" y1=\"{1:.1}\" x2=\"{LEFT}\" y2=\"{1:.1}\" stroke=\"black\"/>\
             <text x=\"{2}\" y=\"{3:.1}\" text-anchor=\"end\">{4}</text>",
            LEFT - 5.0,
            py(v),
            LEFT - 8.0,
            py(v) + 4.0,
            tick(v, y.1 - y.0)
        );
    }
    let _ = writeln!(
        svg,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">azimuth</text>\
         <text x=\"14\" y=\"{}\" text-anchor=\"middle\" transform=\"rotate(-90 14 {})\">{}</text>",
        (LEFT + right) / 2.0,
        H - 8.0,
        (TOP + bottom) / 2.0,
        (TOP + bottom) / 2.0,
        escape(y_label)
    );
}

fn tick(v: f64, span: f64) -> String {
    if span >= 5.0 {
        format!("{v:.1}")
    } else if span >= 0.05 {
        format!("{v:.3}")
    } else {
        format!("{v:.4}")
    }
}

/// Text safe inside XML and HTML.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}
