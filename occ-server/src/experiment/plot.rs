//! Small SVG line plots of our own: categorical x positions with labels (the sweep's delays are
//! 0, 0.1, 0.3, 1, 3 s, which neither a linear nor a log axis shows well), a linear y axis with round
//! ticks, one coloured line with markers per series, and a legend.

use std::fmt::Write as _;

/// One line of the plot: a name for the legend and a y value (or a gap) at each x category.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub values: Vec<Option<f64>>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Label of every x category, left to right.
    pub x_categories: Vec<String>,
    pub series: Vec<Series>,
    /// Fixed y range; None to fit the data (from zero).
    pub y_range: Option<(f64, f64)>,
}

const WIDTH: f64 = 640.0;
const HEIGHT: f64 = 400.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 160.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 60.0;
/// Colour-blind-safe palette (Okabe & Ito 2008).
const COLOURS: [&str; 6] = [
    "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9",
];

/// Round tick step for a span: 1, 2 or 5 times a power of ten, about five ticks.
pub fn nice_step(span: f64) -> f64 {
    if span <= 0.0 || !span.is_finite() {
        return 1.0;
    }
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let m = if norm <= 1.0 {
        1.0
    } else if norm <= 2.0 {
        2.0
    } else if norm <= 5.0 {
        5.0
    } else {
        10.0
    };
    m * mag
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn format_tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    format!("{v:.decimals$}")
}

impl LinePlot {
    /// The y range actually drawn: the fixed one, or zero up to a round value above the data.
    pub fn y_bounds(&self) -> (f64, f64) {
        if let Some(r) = self.y_range {
            return r;
        }
        let max = self
            .series
            .iter()
            .flat_map(|s| s.values.iter().flatten().copied())
            .filter(|v| v.is_finite())
            .fold(0.0_f64, f64::max);
        let top = if max > 0.0 { max * 1.1 } else { 1.0 };
        let step = nice_step(top);
        (0.0, (top / step).ceil() * step)
    }

    pub fn to_svg(&self) -> String {
        let (y0, y1) = self.y_bounds();
        let pw = WIDTH - LEFT - RIGHT;
        let ph = HEIGHT - TOP - BOTTOM;
        let n = self.x_categories.len().max(1);
        let x_of = |i: usize| LEFT + pw * (i as f64 + 0.5) / n as f64;
        let y_of = |v: f64| TOP + ph * (1.0 - ((v - y0) / (y1 - y0)).clamp(0.0, 1.0));
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(
            s,
            r#"<rect width="{WIDTH}" height="{HEIGHT}" fill="white"/>"#
        );
        let _ = writeln!(
            s,
            r#"<text x="{}" y="22" text-anchor="middle" font-size="15" font-weight="bold">{}</text>"#,
            LEFT + pw / 2.0,
            escape(&self.title)
        );
        // Y grid and ticks.
        let step = nice_step(y1 - y0);
        let mut v = y0;
        while v <= y1 + step * 1e-9 {
            let y = y_of(v);
            let _ = writeln!(
                s,
                r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                LEFT + pw,
                LEFT - 6.0,
                y + 4.0,
                format_tick(v, step)
            );
            v += step;
        }
        // X ticks.
        for (i, label) in self.x_categories.iter().enumerate() {
            let x = x_of(i);
            let _ = writeln!(
                s,
                r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#333"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
                TOP + ph,
                TOP + ph + 5.0,
                TOP + ph + 20.0,
                escape(label)
            );
        }
        // Axes and their labels.
        let _ = writeln!(
            s,
            r##"<rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}" fill="none" stroke="#333"/>"##
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            LEFT + pw / 2.0,
            HEIGHT - 15.0,
            escape(&self.x_label)
        );
        let _ = writeln!(
            s,
            r#"<text transform="translate(18 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
            TOP + ph / 2.0,
            escape(&self.y_label)
        );
        // Series: polyline segments between present values, markers at every value.
        for (k, series) in self.series.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let mut segment: Vec<String> = Vec::new();
            let flush = |segment: &mut Vec<String>, s: &mut String| {
                if segment.len() > 1 {
                    let _ = writeln!(
                        s,
                        r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="2"/>"#,
                        segment.join(" ")
                    );
                }
                segment.clear();
            };
            for (i, value) in series.values.iter().enumerate() {
                match value {
                    Some(v) if v.is_finite() => {
                        segment.push(format!("{:.1},{:.1}", x_of(i), y_of(*v)))
                    }
                    _ => flush(&mut segment, &mut s),
                }
            }
            flush(&mut segment, &mut s);
            for (i, value) in series.values.iter().enumerate() {
                if let Some(v) = value.filter(|v| v.is_finite()) {
                    let _ = writeln!(
                        s,
                        r#"<circle cx="{:.1}" cy="{:.1}" r="4" fill="{colour}"><title>{}: {v:.3}</title></circle>"#,
                        x_of(i),
                        y_of(v),
                        escape(&series.name)
                    );
                }
            }
            // Legend entry.
            let ly = TOP + 10.0 + 22.0 * k as f64;
            let lx = LEFT + pw + 15.0;
            let _ = writeln!(
                s,
                r#"<line x1="{lx}" y1="{ly}" x2="{}" y2="{ly}" stroke="{colour}" stroke-width="2"/><circle cx="{}" cy="{ly}" r="4" fill="{colour}"/><text x="{}" y="{}">{}</text>"#,
                lx + 24.0,
                lx + 12.0,
                lx + 30.0,
                ly + 4.0,
                escape(&series.name)
            );
        }
        s.push_str("</svg>\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps_are_one_two_five() {
        assert_eq!(nice_step(10.0), 2.0);
        assert_eq!(nice_step(1.0), 0.2);
        assert_eq!(nice_step(47.0), 10.0);
        assert_eq!(nice_step(0.0), 1.0);
    }

    #[test]
    fn plot_has_axes_legend_and_one_line_per_series() {
        let plot = LinePlot {
            title: "Completion time <vs> delay".into(),
            x_label: "one-way delay (s)".into(),
            y_label: "median time (s)".into(),
            x_categories: vec!["0".into(), "1".into(), "3".into()],
            series: vec![
                Series {
                    name: "skill".into(),
                    values: vec![Some(12.0), Some(14.0), Some(18.0)],
                },
                Series {
                    name: "teleop".into(),
                    values: vec![Some(6.0), None, Some(40.0)],
                },
            ],
            y_range: None,
        };
        let svg = plot.to_svg();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("&lt;vs&gt;"), "title is escaped");
        assert!(
            svg.contains("one-way delay (s)")
                && svg.contains(">skill<")
                && svg.contains(">teleop<")
        );
        // skill: one polyline of 3 points; teleop has a gap, so its two points are not joined.
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert_eq!(svg.matches("<circle").count(), 5 + 2); // markers + legend markers
                                                           // y axis fits the data from zero: 40 * 1.1 = 44 -> step 10 -> top 50.
        assert_eq!(plot.y_bounds(), (0.0, 50.0));
        assert!(svg.contains(">50<"));
    }
}
