//! `occ-server experiment latency ...`: the clap arguments, kept here so `main.rs` needs one enum
//! variant (`Command::Experiment(ExperimentArgs)`) and one call (`run`).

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
}

#[derive(Debug, Args)]
pub struct LatencyArgs {
    /// quick (CI: skill and teleop at 0 and 1 s, 3 seeds) or full (the sweep, 10 seeds).
    #[arg(long, default_value = "quick")]
    pub preset: String,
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
        Experiment::Latency(a) => {
            let mut sweep = Sweep::preset(&a.preset)?;
            if let Some(n) = a.seeds {
                anyhow::ensure!(n > 0, "--seeds must be at least 1");
                sweep.seeds = n;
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
                    "{:<9} delay {:>4} s  bw {:>9} bit/s  loss {:>4}  {:<8}  runs {:>2}  success {:>5.1} %  median time {}  uplink {:>9.0} B  error {:.1} mm",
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
