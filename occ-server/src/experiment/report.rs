//! The experiment's results: one record per run, grouped into cells, summarised exactly as the
//! contracts' `summary.json` says, and written as a table (CSV and JSON) of every run.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// How the task is flown.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Mode {
    /// One "execute learned skill at target" command; the skill learned by UDMP.
    #[serde(rename = "skill")]
    Skill,
    /// The same with the DMP baseline ([12]: GMM-GMR over the forcing term).
    #[serde(rename = "skill-dmp")]
    SkillDmp,
    /// Direct teleoperation by the simulated operator through the master device.
    #[serde(rename = "teleop")]
    Teleop,
    /// The same operator with a predictive display: the ghost of the arm where the input already
    /// sent puts it (`shared::models::predict`, computed by the ground core).
    #[serde(rename = "teleop-predictive")]
    TeleopPredictive,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Skill => "skill",
            Mode::SkillDmp => "skill-dmp",
            Mode::Teleop => "teleop",
            Mode::TeleopPredictive => "teleop-predictive",
        }
    }

    /// Whether the simulated operator flies the task through the master device.
    pub fn is_teleop(self) -> bool {
        matches!(self, Mode::Teleop | Mode::TeleopPredictive)
    }

    /// Every mode, in the order of the outputs (new modes last, so that the runs of the others
    /// keep their order and seeds).
    pub const ALL: [Mode; 4] = [
        Mode::Skill,
        Mode::SkillDmp,
        Mode::Teleop,
        Mode::TeleopPredictive,
    ];

    /// The mode of its name in the outputs.
    pub fn parse(name: &str) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.as_str() == name)
    }
}

/// When a skill run uploads its skill.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Upload {
    /// Before the task (setup, not counted): the vehicle already holds the skill.
    #[serde(rename = "before task")]
    BeforeTask,
    /// Inside the task: its execute is the skill's first use, and pays the upload.
    #[serde(rename = "in task")]
    InTask,
}

impl Upload {
    pub fn as_str(self) -> &'static str {
        match self {
            Upload::BeforeTask => "before task",
            Upload::InTask => "in task",
        }
    }
}

/// The conditions of one cell of the sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Condition {
    pub mode: Mode,
    /// One-way propagation delay, both directions (s).
    pub delay_s: f64,
    /// Downlink bandwidth (bit/s); the uplink's is in the run's link settings.
    pub bandwidth_bps: f64,
    /// Random loss probability per message, both directions.
    pub loss: f64,
    /// Name of the current profile (e.g. "moderate", "strong").
    pub current: String,
    /// When the skill is uploaded (skill modes only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upload: Option<Upload>,
}

impl Condition {
    /// A key that orders and groups cells: (mode, upload, delay, bandwidth, loss, current).
    fn key(&self) -> CellKey {
        (
            self.mode,
            self.upload,
            self.delay_s.to_bits(),
            self.bandwidth_bps.to_bits(),
            self.loss.to_bits(),
            self.current.clone(),
        )
    }
}

type CellKey = (Mode, Option<Upload>, u64, u64, u64, String);

/// Everything measured in one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    #[serde(flatten)]
    pub condition: Condition,
    pub seed: u64,
    /// Gripper closed on the handle within tolerance when the run ended (ground truth).
    pub success: bool,
    /// From the start of the run until the ground side learned the task was done (s); None when it
    /// never did.
    pub completion_time_s: Option<f64>,
    /// Jaw-to-handle grasp pose error at the end of the run (ground truth).
    pub final_position_error_m: f64,
    pub final_orientation_error_deg: f64,
    /// A skill's own error: jaws to the commanded target on the tick its motion (the DMP) reached
    /// its duration, before terminal servoing closed the rest. This, not the final error, tells the
    /// learning methods apart. None in teleoperation and when the motion never ended.
    #[serde(default)]
    pub motion_end_position_error_m: Option<f64>,
    #[serde(default)]
    pub motion_end_orientation_error_deg: Option<f64>,
    /// Operator input messages sent: device samples in teleoperation, commands (with retransmissions)
    /// for a skill.
    pub operator_inputs: u64,
    /// Aimed hand movements the simulated operator made (teleoperation only).
    pub operator_moves: u32,
    pub uplink_bytes: u64,
    pub downlink_bytes: u64,
    pub uplink_messages: u64,
    pub downlink_messages: u64,
    /// Contact events between vehicle or arm and the panel (the handle excluded).
    pub panel_contacts: u32,
    /// Simulated time the run lasted (s).
    pub sim_time_s: f64,
    /// Why the run failed, in words.
    pub failure: Option<String>,
}

/// One row of `summary.json` (contracts: exactly these fields).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SummaryRow {
    pub mode: Mode,
    /// Skill rows: "before task" or "in task" (the first use, which pays the upload).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upload: Option<Upload>,
    pub delay_s: f64,
    pub bandwidth_bps: f64,
    pub loss: f64,
    pub current: String,
    pub runs: usize,
    pub success_rate: f64,
    /// Median completion time of the successful runs; null when none succeeded.
    pub median_time_s: Option<f64>,
    pub median_uplink_bytes: f64,
    pub median_final_error_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub rows: Vec<SummaryRow>,
}

/// The median (mean of the two middle values for an even count); None for no values.
pub fn median(values: &[f64]) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Groups runs into cells and summarises each, in a stable order (mode, delay, bandwidth, loss,
/// current).
pub fn summarise(runs: &[RunRecord]) -> Summary {
    let mut cells: BTreeMap<CellKey, Vec<&RunRecord>> = BTreeMap::new();
    for r in runs {
        cells.entry(r.condition.key()).or_default().push(r);
    }
    let mut rows: Vec<SummaryRow> = cells
        .into_values()
        .map(|cell| {
            let c = &cell[0].condition;
            let n = cell.len();
            let ok: Vec<&&RunRecord> = cell.iter().filter(|r| r.success).collect();
            let times: Vec<f64> = ok.iter().filter_map(|r| r.completion_time_s).collect();
            let up: Vec<f64> = cell.iter().map(|r| r.uplink_bytes as f64).collect();
            let err: Vec<f64> = cell.iter().map(|r| r.final_position_error_m).collect();
            SummaryRow {
                mode: c.mode,
                upload: c.upload,
                delay_s: c.delay_s,
                bandwidth_bps: c.bandwidth_bps,
                loss: c.loss,
                current: c.current.clone(),
                runs: n,
                success_rate: ok.len() as f64 / n as f64,
                median_time_s: median(&times),
                median_uplink_bytes: median(&up).unwrap_or(0.0),
                median_final_error_m: median(&err).unwrap_or(0.0),
            }
        })
        .collect();
    // BTreeMap over f64 bits orders non-negative floats correctly; keep it explicit anyway.
    rows.sort_by(|a, b| {
        (
            a.mode,
            a.upload,
            a.delay_s,
            a.bandwidth_bps,
            a.loss,
            &a.current,
        )
            .partial_cmp(&(
                b.mode,
                b.upload,
                b.delay_s,
                b.bandwidth_bps,
                b.loss,
                &b.current,
            ))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    Summary { rows }
}

const CSV_HEADER: &str =
    "mode,upload,delay_s,bandwidth_bps,loss,current,seed,success,completion_time_s,\
final_position_error_m,final_orientation_error_deg,motion_end_position_error_m,\
motion_end_orientation_error_deg,operator_inputs,operator_moves,uplink_bytes,downlink_bytes,\
uplink_messages,downlink_messages,panel_contacts,sim_time_s,failure";

/// Every run as CSV, one line each, header first.
pub fn runs_csv(runs: &[RunRecord]) -> String {
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for r in runs {
        let c = &r.condition;
        // An absent value is an empty field.
        let optional = |v: Option<f64>, decimals: usize| {
            v.map(|v| format!("{v:.decimals$}")).unwrap_or_default()
        };
        let time = optional(r.completion_time_s, 3);
        // Failure texts are ours; quote them and double any quote, as CSV wants.
        let failure = r
            .failure
            .as_deref()
            .map(|f| format!("\"{}\"", f.replace('"', "\"\"")))
            .unwrap_or_default();
        let motion_pos = optional(r.motion_end_position_error_m, 6);
        let motion_ang = optional(r.motion_end_orientation_error_deg, 4);
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{:.6},{:.4},{},{},{},{},{},{},{},{},{},{:.3},{}",
            c.mode.as_str(),
            c.upload.map_or("", Upload::as_str),
            c.delay_s,
            c.bandwidth_bps,
            c.loss,
            c.current,
            r.seed,
            r.success,
            time,
            r.final_position_error_m,
            r.final_orientation_error_deg,
            motion_pos,
            motion_ang,
            r.operator_inputs,
            r.operator_moves,
            r.uplink_bytes,
            r.downlink_bytes,
            r.uplink_messages,
            r.downlink_messages,
            r.panel_contacts,
            r.sim_time_s,
            failure
        );
    }
    out
}

/// Writes `path` through a temporary file and a rename, so a reader never sees half a file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("out")
    ));
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(mode: Mode, delay: f64, seed: u64, success: bool, time: f64, up: u64) -> RunRecord {
        RunRecord {
            condition: Condition {
                mode,
                delay_s: delay,
                bandwidth_bps: 1e6,
                loss: 0.0,
                current: "moderate".into(),
                upload: (!mode.is_teleop()).then_some(Upload::BeforeTask),
            },
            seed,
            success,
            completion_time_s: success.then_some(time),
            final_position_error_m: if success { 0.004 } else { 0.2 },
            final_orientation_error_deg: 1.0,
            motion_end_position_error_m: None,
            motion_end_orientation_error_deg: None,
            operator_inputs: 1,
            operator_moves: 0,
            uplink_bytes: up,
            downlink_bytes: 10,
            uplink_messages: 1,
            downlink_messages: 1,
            panel_contacts: 0,
            sim_time_s: time,
            failure: (!success).then(|| "timed out, \"stuck\"".into()),
        }
    }

    #[test]
    fn median_of_odd_even_and_empty() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
    }

    #[test]
    fn summary_has_exactly_the_contract_fields_and_groups_by_cell() {
        let runs = vec![
            run(Mode::Teleop, 1.0, 0, true, 20.0, 5000),
            run(Mode::Skill, 0.0, 0, true, 12.0, 900),
            run(Mode::Skill, 0.0, 1, false, 60.0, 1100),
            run(Mode::Skill, 0.0, 2, true, 14.0, 1000),
        ];
        let s = summarise(&runs);
        assert_eq!(s.rows.len(), 2);
        let skill = &s.rows[0];
        assert_eq!(skill.mode, Mode::Skill);
        assert_eq!(skill.runs, 3);
        assert!((skill.success_rate - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(skill.median_time_s, Some(13.0)); // successful runs only
        assert_eq!(skill.median_uplink_bytes, 1000.0);
        assert_eq!(skill.median_final_error_m, 0.004);
        let v = serde_json::to_value(&s).unwrap();
        let row = v["rows"][0].as_object().unwrap();
        let mut keys: Vec<&str> = row.keys().map(String::as_str).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "bandwidth_bps",
                "current",
                "delay_s",
                "loss",
                "median_final_error_m",
                "median_time_s",
                "median_uplink_bytes",
                "mode",
                "runs",
                "success_rate",
                "upload"
            ]
        );
        assert_eq!(v["rows"][0]["mode"], "skill");
        assert_eq!(v["rows"][0]["upload"], "before task");
        // Teleoperation uploads nothing: its rows have the contract's fields only.
        assert_eq!(v["rows"][1]["mode"], "teleop");
        assert_eq!(v["rows"][1].as_object().unwrap().len(), 10);
    }

    #[test]
    fn csv_has_one_line_per_run_and_quotes_failures() {
        let runs = vec![run(Mode::SkillDmp, 3.0, 4, false, 1.0, 7)];
        let csv = runs_csv(&runs);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0].split(',').count(), 22);
        // Outside the quoted failure text the line has exactly the header's 22 fields.
        let unquoted = &lines[1][..lines[1].find('"').unwrap()];
        assert_eq!(unquoted.split(',').count(), 22);
        assert!(
            lines[1].starts_with("skill-dmp,before task,3,1000000,0,moderate,4,false,,"),
            "{}",
            lines[1]
        );
        assert!(
            lines[1].ends_with("\"timed out, \"\"stuck\"\"\""),
            "{}",
            lines[1]
        );
    }
}
