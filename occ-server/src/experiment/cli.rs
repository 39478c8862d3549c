//! `occ-server experiment latency ...` and `occ-server experiment map ...`: the clap arguments, kept here so `main.rs` needs one enum
//! variant (`Command::Experiment(ExperimentArgs)`) and one call (`run`).

use super::map::{self, MapOptions, MapSweep};
use super::report::Mode;
use super::{latency, LatencyOptions, McapRequest, Sweep};
use anyhow::Result;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    #[command(subcommand)]
    pub which: Experiment,
}

#[derive(Debug, Subcommand)]
pub enum Experiment {
    /// Direct teleoperation against autonomous skills across injected link delay (docs/experiment.md).
    Latency(LatencyArgs),
    /// Where the skill works: success over a grid of valve poses across the panel, two panel
    /// orientations, UDMP and the DMP baseline (docs/experiment.md "Where the skill works").
    Map(MapArgs),
}

#[derive(Debug, Args)]
pub struct MapArgs {
    /// full (the grid: 5 across x 3 up/down x 3 angles, two sites, both methods, 3
    /// seeds) or tiny (two cells, UDMP, one seed: the CLI's test).
    #[arg(long, default_value = "full")]
    pub preset: String,
    /// Output folder: summary.json, runs.csv, runs.json, map.svg.
    #[arg(long)]
    pub out: PathBuf,
    /// Seeds per cell (overrides the preset's).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// Worker threads for independent runs (results do not depend on it).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// A line written under the figure (e.g. the date, commit and machine).
    #[arg(long, default_value = "")]
    pub note: String,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct LatencyArgs {
    /// quick (CI: skill, teleop and teleop-predictive at 0 and 1 s, 3 seeds) or full (the issue's
    /// sweep, 10 seeds).
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// Only these of the preset's modes, comma-separated (skill, skill-dmp, teleop,
    /// teleop-predictive): each run is a function of its cell and seed, so a subset's runs are the
    /// whole sweep's.
    #[arg(long, value_delimiter = ',')]
    pub modes: Option<Vec<String>>,
    /// Output folder: summary.json, runs.csv, runs.json, time_vs_delay.svg, success_vs_delay.svg.
    #[arg(long)]
    pub out: PathBuf,
    /// Seeds per cell (overrides the preset's).
    #[arg(long)]
    pub seeds: Option<u64>,
    /// Worker threads for independent runs (results do not depend on it).
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Also record one run as MCAP: MODE,DELAY,SEED (e.g. teleop,1,0), in the preset's first
    /// bandwidth, loss and current.
    #[arg(long)]
    pub mcap: Option<McapRequest>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs the chosen experiment and prints where its results are.
pub fn run(args: &ExperimentArgs) -> Result<()> {
    match &args.which {
        Experiment::Map(a) => {
            let mut sweep = MapSweep::preset(&a.preset)?;
            if let Some(n) = a.seeds {
                anyhow::ensure!(n > 0, "--seeds must be at least 1");
                sweep.seeds = n;
            }
            let opts = MapOptions {
                sweep,
                out: a.out.clone(),
                threads: a.threads.max(1),
                progress: !a.quiet,
                note: a.note.clone(),
            };
            let summary = map::map(&opts)?;
            print!("{}", map::summary::table(&summary));
            println!("results in {}", a.out.display());
            Ok(())
        }
        Experiment::Latency(a) => {
            let mut sweep = Sweep::preset(&a.preset)?;
            if let Some(n) = a.seeds {
                anyhow::ensure!(n > 0, "--seeds must be at least 1");
                sweep.seeds = n;
            }
            if let Some(names) = &a.modes {
                let mut modes = Vec::new();
                for name in names {
                    let Some(mode) = Mode::parse(name) else {
                        anyhow::bail!(
                            "unknown mode {name:?} (skill, skill-dmp, teleop, teleop-predictive)"
                        );
                    };
                    modes.push(mode);
                }
                sweep.modes.retain(|m| modes.contains(m));
                anyhow::ensure!(
                    !sweep.modes.is_empty(),
                    "--modes names none of the preset's modes"
                );
            }
            let opts = LatencyOptions {
                sweep,
                out: a.out.clone(),
                threads: a.threads.max(1),
                progress: !a.quiet,
                mcap: a.mcap.clone(),
                tally: None,
            };
            let summary = latency(&opts)?;
            for row in &summary.rows {
                println!(
                    "{:<17} delay {:>4} s  bw {:>9} bit/s  loss {:>4}  {:<8}  runs {:>2}  success {:>5.1} %  median time {}  uplink {:>9.0} B  error {:.1} mm",
                    row.mode.as_str(),
                    row.delay_s,
                    row.bandwidth_bps,
                    row.loss,
                    row.current,
                    row.runs,
                    100.0 * row.success_rate,
                    row.median_time_s.map_or("   -   ".to_string(), |t| format!("{t:6.1} s")),
                    row.median_uplink_bytes,
                    1e3 * row.median_final_error_m
                );
            }
            println!("results in {}", a.out.display());
            Ok(())
        }
    }
}
