//! The map's results: one row per cell (its seeds pooled), one total per site and method, the
//! issue's goal, the table printed per cell, and the CSV of every run.

use super::grid::{Cell, Grid, Site};
use super::{MapRecord, MapSweep};
use crate::experiment::report::{median, Mode};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// The issue's goal: at least this share of UDMP's runs over the grid succeed ...
pub const GOAL_SUCCESS: f64 = 0.95;
/// ... with the final grasp error under this (m).
pub const GOAL_ERROR_M: f64 = 0.01;

/// One cell, its seeds pooled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellRow {
    #[serde(flatten)]
    pub cell: Cell,
    pub mode: Mode,
    pub runs: usize,
    pub successes: usize,
    pub median_time_s: Option<f64>,
    /// The largest final grasp error of the cell's runs (m).
    pub max_final_error_m: f64,
    /// The median of the skill's own error when its motion ended (m).
    pub median_motion_end_error_m: Option<f64>,
    /// The planned path's clearance (m); `None` when it conflicts.
    pub clearance_m: Option<f64>,
    pub repositions: bool,
    pub panel_contacts: u32,
}

/// One site and method over the whole grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Total {
    pub site: Site,
    pub mode: Mode,
    pub runs: usize,
    pub success_rate: f64,
    /// Share of runs that succeeded with a final error under [`GOAL_ERROR_M`].
    pub within_goal_rate: f64,
    pub median_time_s: Option<f64>,
    pub max_final_error_m: f64,
    pub median_motion_end_error_m: Option<f64>,
    /// The least path clearance over the grid (m); `None` when every path conflicts.
    pub min_clearance_m: Option<f64>,
    pub conflicts: usize,
    pub panel_contacts: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSummary {
    pub grid: Grid,
    pub seeds: u64,
    pub current: String,
    pub cells: Vec<CellRow>,
    pub totals: Vec<Total>,
    /// UDMP over every site: share of runs that succeeded within the goal's error.
    pub udmp_within_goal_rate: Option<f64>,
    pub goal_met: Option<bool>,
}

fn same_cell(a: &Cell, b: &Cell) -> bool {
    a.site == b.site && a.across_m == b.across_m && a.up_m == b.up_m && a.angle_deg == b.angle_deg
}

fn within_goal(r: &MapRecord) -> bool {
    r.success && r.final_position_error_m < GOAL_ERROR_M
}

fn rate(part: usize, of: usize) -> f64 {
    if of == 0 {
        0.0
    } else {
        part as f64 / of as f64
    }
}

fn total(site: Site, mode: Mode, runs: &[&MapRecord]) -> Total {
    let times: Vec<f64> = runs.iter().filter_map(|r| r.time_s).collect();
    Total {
        site,
        mode,
        runs: runs.len(),
        success_rate: rate(runs.iter().filter(|r| r.success).count(), runs.len()),
        within_goal_rate: rate(runs.iter().filter(|r| within_goal(r)).count(), runs.len()),
        median_time_s: median(&times),
        max_final_error_m: runs
            .iter()
            .map(|r| r.final_position_error_m)
            .fold(0.0, f64::max),
        median_motion_end_error_m: median(
            &runs
                .iter()
                .filter_map(|r| r.motion_end_error_m)
                .collect::<Vec<_>>(),
        ),
        min_clearance_m: runs
            .iter()
            .filter_map(|r| r.clearance_m)
            .min_by(f64::total_cmp),
        conflicts: runs.iter().filter(|r| r.conflict.is_some()).count(),
        panel_contacts: runs.iter().map(|r| r.panel_contacts).sum(),
    }
}

pub fn summarise(sweep: &MapSweep, runs: &[MapRecord]) -> MapSummary {
    let mut cells = Vec::new();
    for &mode in &sweep.methods {
        for cell in sweep.grid.cells() {
            let of: Vec<&MapRecord> = runs
                .iter()
                .filter(|r| r.mode == mode && same_cell(&r.cell, &cell))
                .collect();
            let Some(first) = of.first() else { continue };
            let times: Vec<f64> = of.iter().filter_map(|r| r.time_s).collect();
            cells.push(CellRow {
                cell,
                mode,
                runs: of.len(),
                successes: of.iter().filter(|r| r.success).count(),
                median_time_s: median(&times),
                max_final_error_m: of
                    .iter()
                    .map(|r| r.final_position_error_m)
                    .fold(0.0, f64::max),
                median_motion_end_error_m: median(
                    &of.iter()
                        .filter_map(|r| r.motion_end_error_m)
                        .collect::<Vec<_>>(),
                ),
                clearance_m: first.clearance_m,
                repositions: first.repositions,
                panel_contacts: of.iter().map(|r| r.panel_contacts).sum(),
            });
        }
    }
    let mut totals = Vec::new();
    for &mode in &sweep.methods {
        for &site in &sweep.grid.sites {
            let of: Vec<&MapRecord> = runs
                .iter()
                .filter(|r| r.mode == mode && r.cell.site == site)
                .collect();
            if !of.is_empty() {
                totals.push(total(site, mode, &of));
            }
        }
    }
    let udmp: Vec<&MapRecord> = runs.iter().filter(|r| r.mode == Mode::Skill).collect();
    let udmp_rate = (!udmp.is_empty())
        .then(|| rate(udmp.iter().filter(|r| within_goal(r)).count(), udmp.len()));
    MapSummary {
        grid: sweep.grid.clone(),
        seeds: sweep.seeds,
        current: sweep.current.clone(),
        cells,
        totals,
        udmp_within_goal_rate: udmp_rate,
        goal_met: udmp_rate.map(|r| r >= GOAL_SUCCESS),
    }
}

fn mm(m: f64) -> String {
    format!("{:.1}", 1e3 * m)
}

/// The table printed per cell, then the totals.
pub fn table(s: &MapSummary) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<9} {:<6} {:>6} {:>5} {:>5}  {:>7} {:>8} {:>9} {:>11} {:>8}",
        "method",
        "site",
        "across",
        "up",
        "deg",
        "success",
        "time s",
        "error mm",
        "clearance mm",
        "contacts"
    );
    for c in &s.cells {
        let _ = writeln!(
            out,
            "{:<9} {:<6} {:>+6.2} {:>+5.2} {:>+5.0}  {:>3}/{:<3} {:>8} {:>9} {:>10} {:>12}{} {:>8}",
            c.mode.as_str(),
            c.cell.site.as_str(),
            c.cell.across_m,
            c.cell.up_m,
            c.cell.angle_deg,
            c.successes,
            c.runs,
            c.median_time_s.map_or("-".into(), |t| format!("{t:.1}")),
            mm(c.max_final_error_m),
            c.median_motion_end_error_m.map_or("-".into(), mm),
            c.clearance_m.map_or("conflict".into(), mm),
            if c.repositions { "r" } else { " " },
            c.panel_contacts
        );
    }
    let _ = writeln!(
        out,
        "(error: the cell's largest final grasp error; motion: the median of the skill's own error when its motion ended; r: the vehicle repositions)"
    );
    for t in &s.totals {
        let _ = writeln!(
            out,
            "{:<9} {:<6} runs {:>3}  success {:>5.1} %  within 1 cm {:>5.1} %  median time {}  max error {} mm  motion-end error {} mm  min clearance {}  conflicts {}  contacts {}",
            t.mode.as_str(),
            t.site.as_str(),
            t.runs,
            100.0 * t.success_rate,
            100.0 * t.within_goal_rate,
            t.median_time_s.map_or("-".into(), |v| format!("{v:.1} s")),
            mm(t.max_final_error_m),
            t.median_motion_end_error_m.map_or("-".into(), mm),
            t.min_clearance_m.map_or("-".into(), |v| format!("{} mm", mm(v))),
            t.conflicts,
            t.panel_contacts
        );
    }
    if let (Some(r), Some(met)) = (s.udmp_within_goal_rate, s.goal_met) {
        let _ = writeln!(
            out,
            "goal (UDMP >= {:.0} % success under 1 cm over the grid): {:.1} %, {}",
            100.0 * GOAL_SUCCESS,
            100.0 * r,
            if met { "met" } else { "missed" }
        );
    }
    out
}

/// Every run as CSV.
pub fn runs_csv(runs: &[MapRecord]) -> String {
    let mut out = String::from(
        "mode,site,across_m,up_m,angle_deg,seed,success,time_s,final_position_error_m,final_orientation_error_deg,motion_end_error_m,repositions,clearance_m,panel_contacts,wall_s,conflict,failure\n",
    );
    let quote = |s: &Option<String>| {
        s.as_ref()
            .map_or(String::new(), |t| format!("\"{}\"", t.replace('"', "'")))
    };
    for r in runs {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{:.6},{:.4},{},{},{},{},{:.2},{},{}",
            r.mode.as_str(),
            r.cell.site.as_str(),
            r.cell.across_m,
            r.cell.up_m,
            r.cell.angle_deg,
            r.seed,
            r.success,
            r.time_s.map_or(String::new(), |t| format!("{t:.3}")),
            r.final_position_error_m,
            r.final_orientation_error_deg,
            r.motion_end_error_m
                .map_or(String::new(), |e| format!("{e:.6}")),
            r.repositions,
            r.clearance_m.map_or(String::new(), |c| format!("{c:.4}")),
            r.panel_contacts,
            r.wall_s,
            quote(&r.conflict),
            quote(&r.failure)
        );
    }
    out
}
