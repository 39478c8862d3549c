//! The map as SVG: one heat map per site and method (sites in rows, methods in columns). In each,
//! a square per valve position on the panel's face (across, up) split into one stripe per angle
//! about the stem; a stripe's colour is its success rate, its number the largest final grasp
//! error (mm); a path that conflicts with the panel is outlined in black.

use super::grid::Site;
use super::summary::{CellRow, MapSummary};
use crate::experiment::report::Mode;
use std::fmt::Write as _;

const STRIPE_W: f64 = 30.0;
const ROW_H: f64 = 44.0;
const GAP: f64 = 6.0;
const MARGIN_L: f64 = 58.0;
const MARGIN_T: f64 = 48.0;
const PANEL_GAP: f64 = 40.0;

/// Red (0) through yellow to green (1).
fn colour(rate: f64) -> String {
    let r = rate.clamp(0.0, 1.0);
    let (a, b, t) = if r < 0.5 {
        ((215.0, 48.0, 39.0), (254.0, 224.0, 139.0), r / 0.5)
    } else {
        ((254.0, 224.0, 139.0), (26.0, 152.0, 80.0), (r - 0.5) / 0.5)
    };
    let mix = |x: f64, y: f64| (x + (y - x) * t).round() as u8;
    format!(
        "#{:02x}{:02x}{:02x}",
        mix(a.0, b.0),
        mix(a.1, b.1),
        mix(a.2, b.2)
    )
}

fn method_name(m: Mode) -> &'static str {
    match m {
        Mode::Skill => "UDMP",
        Mode::SkillDmp => "DMP baseline [12]",
        Mode::Teleop => "teleoperation",
        Mode::TeleopPredictive => "teleoperation, predictive display",
    }
}

fn site_name(s: Site) -> &'static str {
    match s {
        Site::Facing => "panel facing the start",
        Site::Turned => "panel turned 90 deg (vehicle turns and transits)",
    }
}

/// The SVG of the map; `note` (date, commit, machine) goes under it.
pub fn map_svg(s: &MapSummary, note: &str) -> String {
    let g = &s.grid;
    let mut modes: Vec<Mode> = s.cells.iter().map(|c| c.mode).collect();
    modes.dedup();
    let n_angles = g.angles_deg.len().max(1) as f64;
    let cell_w = n_angles * STRIPE_W + GAP;
    let panel_w = MARGIN_L + g.across_m.len() as f64 * cell_w;
    let panel_h = MARGIN_T + g.up_m.len() as f64 * (ROW_H + GAP) + 30.0;
    let width = PANEL_GAP + modes.len().max(1) as f64 * (panel_w + PANEL_GAP);
    let height = 40.0 + g.sites.len() as f64 * panel_h + 70.0;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif" font-size="11">"#
    );
    let _ = writeln!(out, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(
        out,
        r#"<text x="{:.0}" y="22" font-size="15" text-anchor="middle">Where the skill works: success per valve pose ({} seeds per stripe, {} current, direct link)</text>"#,
        width / 2.0,
        s.seeds,
        s.current
    );
    for (si, site) in g.sites.iter().enumerate() {
        for (mi, mode) in modes.iter().enumerate() {
            let x0 = PANEL_GAP + mi as f64 * (panel_w + PANEL_GAP);
            let y0 = 40.0 + si as f64 * panel_h;
            let total = s.totals.iter().find(|t| t.site == *site && t.mode == *mode);
            let _ = writeln!(
                out,
                r#"<text x="{:.0}" y="{:.0}" font-size="13" font-weight="bold">{}, {}: {}</text>"#,
                x0,
                y0 + 16.0,
                method_name(*mode),
                site_name(*site),
                total.map_or(String::new(), |t| format!(
                    "{:.0} % success",
                    100.0 * t.success_rate
                ))
            );
            for (ui, up) in g.up_m.iter().rev().enumerate() {
                let y = y0 + MARGIN_T + ui as f64 * (ROW_H + GAP);
                let _ = writeln!(
                    out,
                    r#"<text x="{:.0}" y="{:.0}" text-anchor="end">up {up:+.1} m</text>"#,
                    x0 + MARGIN_L - 6.0,
                    y + ROW_H / 2.0 + 4.0
                );
                for (ai, across) in g.across_m.iter().enumerate() {
                    let cx = x0 + MARGIN_L + ai as f64 * cell_w;
                    for (ki, angle) in g.angles_deg.iter().enumerate() {
                        let row: Option<&CellRow> = s.cells.iter().find(|c| {
                            c.mode == *mode
                                && c.cell.site == *site
                                && c.cell.across_m == *across
                                && c.cell.up_m == *up
                                && c.cell.angle_deg == *angle
                        });
                        let x = cx + ki as f64 * STRIPE_W;
                        let Some(row) = row else { continue };
                        let rate = row.successes as f64 / row.runs.max(1) as f64;
                        let stroke = if row.clearance_m.is_none() {
                            r#" stroke="black" stroke-width="2""#
                        } else {
                            r#" stroke="white" stroke-width="1""#
                        };
                        let _ = writeln!(
                            out,
                            r#"<rect x="{x:.1}" y="{y:.1}" width="{STRIPE_W}" height="{ROW_H}" fill="{}"{stroke}><title>{} {} across {across:+} m up {up:+} m {angle:+} deg: {}/{} succeeded, max error {:.1} mm, clearance {}</title></rect>"#,
                            colour(rate),
                            method_name(*mode),
                            site.as_str(),
                            row.successes,
                            row.runs,
                            1e3 * row.max_final_error_m,
                            row.clearance_m
                                .map_or("conflict".into(), |c| format!("{:.0} mm", 1e3 * c))
                        );
                        let _ = writeln!(
                            out,
                            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="9">{:.1}</text>"#,
                            x + STRIPE_W / 2.0,
                            y + ROW_H / 2.0 + 3.0,
                            1e3 * row.max_final_error_m
                        );
                    }
                }
            }
            let yb = y0 + MARGIN_T + g.up_m.len() as f64 * (ROW_H + GAP) + 12.0;
            for (ai, across) in g.across_m.iter().enumerate() {
                let cx = x0 + MARGIN_L + ai as f64 * cell_w + (cell_w - GAP) / 2.0;
                let _ = writeln!(
                    out,
                    r#"<text x="{cx:.1}" y="{yb:.1}" text-anchor="middle">across {across:+.1} m</text>"#
                );
            }
        }
    }
    let angles: Vec<String> = g.angles_deg.iter().map(|a| format!("{a:+.0}")).collect();
    let yl = height - 52.0;
    let _ = writeln!(
        out,
        r#"<text x="{PANEL_GAP}" y="{yl:.0}">Each square: one valve position on the panel's face; its stripes, left to right: the valve turned {} deg about its stem. Number: the largest final grasp error (mm). Black outline: the planned path conflicts with the panel.</text>"#,
        angles.join(", ")
    );
    for (i, rate) in [0.0, 0.5, 1.0].iter().enumerate() {
        let x = PANEL_GAP + i as f64 * 110.0;
        let _ = writeln!(
            out,
            r#"<rect x="{x:.0}" y="{:.0}" width="16" height="12" fill="{}"/><text x="{:.0}" y="{:.0}">{:.0} % success</text>"#,
            yl + 10.0,
            colour(*rate),
            x + 20.0,
            yl + 20.0,
            100.0 * rate
        );
    }
    if !note.is_empty() {
        let _ = writeln!(
            out,
            r##"<text x="{PANEL_GAP}" y="{:.0}" font-size="10" fill="#555">{}</text>"##,
            height - 10.0,
            note.replace('&', "&amp;").replace('<', "&lt;")
        );
    }
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_run_from_red_to_green() {
        assert_eq!(colour(0.0), "#d73027");
        assert_eq!(colour(1.0), "#1a9850");
        assert_eq!(colour(0.5), "#fee08b");
    }
}
