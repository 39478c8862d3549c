//! The latency experiment: direct teleoperation against autonomous skills across injected delay
//! (docs/experiment.md). `harness` runs one run on one simulated clock, `report` is the output contract and the
//! table of runs, `plot` draws the SVG figures, `progress` the terminal bar, `recording` the MCAP of
//! one run, `simlink` the link model carrying payloads, `job` the one-at-a-time background run the
//! API starts. `map` is the second experiment: where on the panel the skill works.

pub mod cli;
pub mod fixture;
pub mod harness;
pub mod job;
pub mod map;
pub mod operator;
pub mod plot;
pub mod progress;
pub mod recording;
pub mod report;
pub mod simlink;
pub mod vehicle;

use anyhow::{Context, Result};
use report::{Condition, Mode, RunRecord, Summary, Upload};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The sweep to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    pub modes: Vec<Mode>,
    pub delays_s: Vec<f64>,
    pub bandwidths_bps: Vec<f64>,
    pub losses: Vec<f64>,
    pub currents: Vec<String>,
    pub seeds: u64,
    /// Also run UDMP skills whose upload is part of the task (their first use), on every cell.
    pub first_use: bool,
}

impl Sweep {
    /// For CI: the skill and both teleoperation modes at 0 and 1 s one-way delay, a good link,
    /// the default current, 3 seeds.
    pub fn quick() -> Self {
        Self {
            modes: vec![Mode::Skill, Mode::Teleop, Mode::TeleopPredictive],
            delays_s: vec![0.0, 1.0],
            bandwidths_bps: vec![1e6],
            losses: vec![0.0],
            currents: vec!["moderate".into()],
            seeds: 3,
            first_use: false,
        }
    }

    /// The full sweep: delay 0, 0.1, 0.3, 1, 3 s; downlink from acoustic-modem rates to 10 Mbit/s;
    /// loss 0 and 2 %; two current strengths; ten seeds per cell.
    pub fn full() -> Self {
        Self {
            modes: Mode::ALL.to_vec(),
            delays_s: vec![0.0, 0.1, 0.3, 1.0, 3.0],
            bandwidths_bps: vec![1e4, 1e6, 1e7],
            losses: vec![0.0, 0.02],
            currents: vec!["moderate".into(), "strong".into()],
            seeds: 10,
            first_use: true,
        }
    }

    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "quick" => Ok(Self::quick()),
            "full" => Ok(Self::full()),
            other => anyhow::bail!("unknown preset {other:?} (quick, full)"),
        }
    }

    /// Every run, in a fixed order (mode, upload, delay, bandwidth, loss, current, seed).
    pub fn runs(&self) -> Vec<harness::RunSpec> {
        let mut out = Vec::new();
        let cells = self.modes.iter().flat_map(|&mode| {
            let uploads = match mode {
                Mode::Teleop | Mode::TeleopPredictive => vec![None],
                Mode::Skill if self.first_use => {
                    vec![Some(Upload::BeforeTask), Some(Upload::InTask)]
                }
                Mode::Skill | Mode::SkillDmp => vec![Some(Upload::BeforeTask)],
            };
            uploads.into_iter().map(move |upload| (mode, upload))
        });
        for (mode, upload) in cells {
            for &delay_s in &self.delays_s {
                for &bandwidth_bps in &self.bandwidths_bps {
                    for &loss in &self.losses {
                        for current in &self.currents {
                            for seed in 0..self.seeds {
                                out.push(harness::RunSpec {
                                    condition: Condition {
                                        mode,
                                        delay_s,
                                        bandwidth_bps,
                                        loss,
                                        current: current.clone(),
                                        upload,
                                    },
                                    seed,
                                    record: false,
                                });
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

/// How long a run may take, relative to the others: teleoperation up to its task limit (which
/// grows with the delay), a skill about its execute and a round trip. Only the order the workers
/// take runs in follows it.
fn expected_cost(spec: &harness::RunSpec) -> f64 {
    let c = &spec.condition;
    if c.mode.is_teleop() {
        harness::max_task_s(c.delay_s)
    } else {
        20.0 + 4.0 * c.delay_s
    }
}

/// The order workers take `specs` in: the longest expected first, so no long run is left to one
/// worker at the end while the others are idle (ties keep the spec order).
fn longest_first(specs: &[harness::RunSpec]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..specs.len()).collect();
    order.sort_by(|&a, &b| expected_cost(&specs[b]).total_cmp(&expected_cost(&specs[a])));
    order
}

/// Runs `specs` on `threads` worker threads (independent runs, longest expected first; results in
/// spec order, so the output does not depend on the thread count or the order they ran in).
/// `tally`, when given, keeps each finished run (for the API's progress and partial results).
pub fn run_all(
    fixture: &harness::Fixture,
    specs: &[harness::RunSpec],
    threads: usize,
    show_progress: bool,
    tally: Option<&Tally>,
) -> Result<Vec<RunRecord>> {
    let order = longest_first(specs);
    let warmups = vehicle::Warmups::for_runs(specs);
    let queued: Vec<&harness::RunSpec> = order.iter().map(|&i| &specs[i]).collect();
    let done = progress::run_parallel(
        &queued,
        threads,
        show_progress,
        |spec| {
            format!(
                "{} d={}s bw={} loss={} {} seed {}",
                spec.condition.mode.as_str(),
                spec.condition.delay_s,
                spec.condition.bandwidth_bps,
                spec.condition.loss,
                spec.condition.current,
                spec.seed
            )
        },
        |spec| format!("run {:?} seed {}", spec.condition, spec.seed),
        |spec| {
            let outcome = harness::run_sharing(fixture, spec, &warmups).map(|(r, _)| r);
            if let (Some(t), Ok(record)) = (tally, &outcome) {
                t.add(record.clone());
            }
            outcome
        },
    )?;
    let mut in_spec_order: Vec<Option<RunRecord>> = (0..specs.len()).map(|_| None).collect();
    for (&i, record) in order.iter().zip(done) {
        in_spec_order[i] = Some(record);
    }
    in_spec_order
        .into_iter()
        .map(|r| r.context("a run of the sweep was not done"))
        .collect()
}

/// The x categories (delays) of the plots and the per-mode series of one statistic, pooled over the
/// other conditions.
fn series_by_mode(
    runs: &[RunRecord],
    delays: &[f64],
    stat: impl Fn(&[&RunRecord]) -> Option<f64>,
) -> Vec<plot::Series> {
    // A skill's first use (its upload in the task) is a series of its own, never pooled with
    // the runs whose vehicle already held the skill.
    let mut modes: Vec<(Mode, Option<Upload>)> = runs
        .iter()
        .map(|r| (r.condition.mode, r.condition.upload))
        .collect();
    modes.sort();
    modes.dedup();
    modes
        .into_iter()
        .map(|(mode, upload)| plot::Series {
            name: match upload {
                Some(Upload::InTask) => format!("{}, first use", mode.as_str()),
                _ => mode.as_str().to_string(),
            },
            values: delays
                .iter()
                .map(|&d| {
                    let cell: Vec<&RunRecord> = runs
                        .iter()
                        .filter(|r| {
                            r.condition.mode == mode
                                && r.condition.upload == upload
                                && r.condition.delay_s == d
                        })
                        .collect();
                    if cell.is_empty() {
                        None
                    } else {
                        stat(&cell)
                    }
                })
                .collect(),
        })
        .collect()
}

/// The two figures of the experiment as SVG: (time_vs_delay, success_vs_delay).
pub fn figures(runs: &[RunRecord]) -> (String, String) {
    let mut delays: Vec<f64> = runs.iter().map(|r| r.condition.delay_s).collect();
    delays.sort_by(f64::total_cmp);
    delays.dedup();
    let categories: Vec<String> = delays.iter().map(|d| format!("{d}")).collect();
    let pooled = {
        let cells: std::collections::BTreeSet<String> = runs
            .iter()
            .map(|r| {
                format!(
                    "{}/{}/{}",
                    r.condition.bandwidth_bps, r.condition.loss, r.condition.current
                )
            })
            .collect();
        if cells.len() > 1 {
            " (all link and current conditions pooled)"
        } else {
            ""
        }
    };
    let time = plot::LinePlot {
        title: format!("Completion time vs delay{pooled}"),
        x_label: "one-way delay (s)".into(),
        y_label: "median completion time of successful runs (s)".into(),
        x_categories: categories.clone(),
        series: series_by_mode(runs, &delays, |cell| {
            let t: Vec<f64> = cell
                .iter()
                .filter(|r| r.success)
                .filter_map(|r| r.completion_time_s)
                .collect();
            report::median(&t)
        }),
        y_range: None,
    };
    let success = plot::LinePlot {
        title: format!("Success vs delay{pooled}"),
        x_label: "one-way delay (s)".into(),
        y_label: "success rate".into(),
        x_categories: categories,
        series: series_by_mode(runs, &delays, |cell| {
            Some(cell.iter().filter(|r| r.success).count() as f64 / cell.len() as f64)
        }),
        y_range: Some((0.0, 1.0)),
    };
    (time.to_svg(), success.to_svg())
}

/// Writes summary.json, runs.csv, runs.json and the two SVG figures into `out`.
pub fn write_outputs(out: &Path, runs: &[RunRecord]) -> Result<Summary> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let summary = report::summarise(runs);
    let w = |name: &str, bytes: &[u8]| -> Result<()> {
        let path = out.join(name);
        report::write_atomic(&path, bytes).with_context(|| format!("writing {}", path.display()))
    };
    w("summary.json", &serde_json::to_vec_pretty(&summary)?)?;
    w("runs.json", &serde_json::to_vec_pretty(runs)?)?;
    w("runs.csv", report::runs_csv(runs).as_bytes())?;
    let (time, success) = figures(runs);
    w("time_vs_delay.svg", time.as_bytes())?;
    w("success_vs_delay.svg", success.as_bytes())?;
    Ok(summary)
}

/// `--mcap MODE,DELAY,SEED`: which single run to record.
#[derive(Debug, Clone, PartialEq)]
pub struct McapRequest {
    pub mode: Mode,
    pub delay_s: f64,
    pub seed: u64,
}

impl std::str::FromStr for McapRequest {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        let parts: Vec<&str> = s.split(',').collect();
        let [mode, delay, seed] = parts.as_slice() else {
            anyhow::bail!("expected MODE,DELAY,SEED (e.g. teleop,1,0), got {s:?}");
        };
        let Some(mode) = Mode::parse(mode) else {
            anyhow::bail!("unknown mode {mode:?} (skill, skill-dmp, teleop, teleop-predictive)");
        };
        let delay_s: f64 = delay
            .parse()
            .map_err(|_| anyhow::anyhow!("delay {delay:?} is not a number"))?;
        let seed: u64 = seed
            .parse()
            .map_err(|_| anyhow::anyhow!("seed {seed:?} is not a whole number"))?;
        anyhow::ensure!(
            delay_s.is_finite() && delay_s >= 0.0,
            "delay must be a non-negative number of seconds, got {delay_s}"
        );
        Ok(Self {
            mode,
            delay_s,
            seed,
        })
    }
}

/// Options of `occ-server experiment latency`.
#[derive(Debug, Clone)]
pub struct LatencyOptions {
    pub sweep: Sweep,
    pub out: PathBuf,
    pub threads: usize,
    pub progress: bool,
    pub mcap: Option<McapRequest>,
    /// Keeps the finished runs while the sweep goes (the API's progress); `None` from the terminal.
    pub tally: Option<Arc<Tally>>,
}

/// What a sweep has finished so far, for whoever watches it while it runs.
#[derive(Debug, Default)]
pub struct Tally {
    finished: Mutex<Vec<RunRecord>>,
}

impl Tally {
    fn add(&self, record: RunRecord) {
        self.lock().push(record);
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<RunRecord>> {
        // Plain data: a panic elsewhere leaves it whole.
        self.finished.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Runs finished so far.
    pub fn done(&self) -> usize {
        self.lock().len()
    }

    /// The summary of the runs finished so far, one row per cell that has any (`runs` says how
    /// many of its seeds are in).
    pub fn partial(&self) -> Summary {
        report::summarise(&self.lock())
    }
}

/// The whole command: build the fixture, run the sweep, write the outputs (and the MCAP asked for).
pub fn latency(opts: &LatencyOptions) -> Result<Summary> {
    let fixture = fixture::build(&opts.sweep.modes)
        .context("preparing the experiment (demonstrations and skills)")?;
    let specs = opts.sweep.runs();
    let runs = run_all(
        &fixture,
        &specs,
        opts.threads,
        opts.progress,
        opts.tally.as_deref(),
    )?;
    let summary = write_outputs(&opts.out, &runs)?;
    if let Some(req) = &opts.mcap {
        let c = &opts.sweep;
        let spec = harness::RunSpec {
            condition: Condition {
                mode: req.mode,
                delay_s: req.delay_s,
                bandwidth_bps: c.bandwidths_bps.first().copied().unwrap_or(1e6),
                loss: c.losses.first().copied().unwrap_or(0.0),
                current: c
                    .currents
                    .first()
                    .cloned()
                    .unwrap_or_else(|| "moderate".into()),
                upload: (!req.mode.is_teleop()).then_some(Upload::BeforeTask),
            },
            seed: req.seed,
            record: true,
        };
        let fixture = if fixture.skills.contains_key(&req.mode) || req.mode.is_teleop() {
            fixture
        } else {
            fixture::build(&[req.mode])?
        };
        let (record, trace) = harness::run(&fixture, &spec)?;
        let path = opts.out.join(format!(
            "run-{}-{}-{}.mcap",
            req.mode.as_str(),
            req.delay_s,
            req.seed
        ));
        let file =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        recording::write_mcap(
            std::io::BufWriter::new(file),
            &record,
            &trace.unwrap_or_default(),
        )?;
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_have_the_issues_cells() {
        let q = Sweep::quick();
        // Skill, teleop and teleop-predictive at 0 and 1 s, 3 seeds.
        assert_eq!(q.runs().len(), 3 * 2 * 3);
        let f = Sweep::full();
        assert_eq!(f.delays_s, [0.0, 0.1, 0.3, 1.0, 3.0]);
        // Four modes, and UDMP's first use (upload in the task) on every cell.
        assert_eq!(f.runs().len(), 5 * 5 * 3 * 2 * 2 * 10);
        assert!(Sweep::preset("medium").is_err());
    }

    #[test]
    fn the_longest_runs_go_first_and_every_run_once() {
        let specs = Sweep::full().runs();
        let order = longest_first(&specs);
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..specs.len()).collect::<Vec<_>>());
        let first = &specs[order[0]].condition;
        assert!(first.mode.is_teleop() && first.delay_s == 3.0, "{first:?}");
        let costs: Vec<f64> = order.iter().map(|&i| expected_cost(&specs[i])).collect();
        assert!(costs.windows(2).all(|w| w[0] >= w[1]));
        let last = &specs[*order.last().unwrap()].condition;
        assert!(!last.mode.is_teleop() && last.delay_s == 0.0, "{last:?}");
    }

    #[test]
    fn mcap_request_parses_and_rejects_bad_input() {
        let r: McapRequest = "teleop,1,4".parse().unwrap();
        assert_eq!(
            r,
            McapRequest {
                mode: Mode::Teleop,
                delay_s: 1.0,
                seed: 4
            }
        );
        assert!("teleop,1"
            .parse::<McapRequest>()
            .unwrap_err()
            .to_string()
            .contains("MODE,DELAY,SEED"));
        assert!("walk,1,0"
            .parse::<McapRequest>()
            .unwrap_err()
            .to_string()
            .contains("unknown mode"));
        assert!("skill,-1,0".parse::<McapRequest>().is_err());
    }
}
