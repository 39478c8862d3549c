//! The latency experiment started from the API (`POST /api/v1/experiments/latency`): one run at a
//! time, in the background on its own OS threads (the sweep is CPU-bound and must not occupy the
//! async runtime), writing into the data folder's `experiments/latency/`, with a progress count the
//! API reports while it runs.

use super::report::SummaryRow;
use super::{latency, LatencyOptions, Sweep, Tally};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// Seeds per cell the API accepts (the full preset at 20 seeds is already hours of CPU).
pub const MAX_SEEDS: u64 = 20;

/// Why a run could not be started.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StartError {
    #[error("a latency experiment is already running ({done} of {runs} runs done)")]
    Busy { done: usize, runs: usize },
    #[error("{0}")]
    Invalid(String),
}

/// What the API shows of a run in progress.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Progress {
    pub preset: String,
    pub seeds: u64,
    /// Runs in the sweep, and how many are done.
    pub runs: usize,
    pub done: usize,
    /// Seconds since it started.
    pub elapsed_s: f64,
    /// Unix time it started (s).
    pub started_unix_s: f64,
    /// summary.json's rows of the runs done so far (a cell's `runs` counts its seeds done).
    pub rows: Vec<SummaryRow>,
}

/// How the last run started from the API ended, when it did not write a result.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Failure {
    pub preset: String,
    pub error: String,
}

struct Running {
    preset: String,
    seeds: u64,
    runs: usize,
    tally: Arc<Tally>,
    started: Instant,
    started_unix_s: f64,
}

#[derive(Default)]
struct State {
    running: Option<Running>,
    last_failure: Option<Failure>,
}

/// The one-at-a-time runner. Cheap to share (`Arc`).
pub struct LatencyJobs {
    out: PathBuf,
    threads: usize,
    state: Mutex<State>,
}

impl LatencyJobs {
    /// Results go to `out` (the server passes `DATA/experiments/latency`); `threads` worker threads.
    pub fn new(out: PathBuf, threads: usize) -> Self {
        Self {
            out,
            threads: threads.max(1),
            state: Mutex::new(State::default()),
        }
    }

    /// Where the results are written.
    pub fn out_dir(&self) -> &std::path::Path {
        &self.out
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic inside the lock leaves plain data behind; keep serving it.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Starts `preset` (quick | full) with `seeds` per cell (the preset's when `None`) in the
    /// background. Refused while another run is going.
    pub fn start(
        self: &Arc<Self>,
        preset: &str,
        seeds: Option<u64>,
    ) -> Result<Progress, StartError> {
        let mut sweep = Sweep::preset(preset).map_err(|e| StartError::Invalid(e.to_string()))?;
        if let Some(n) = seeds {
            if !(1..=MAX_SEEDS).contains(&n) {
                return Err(StartError::Invalid(format!(
                    "seeds must be within 1..={MAX_SEEDS}, got {n}"
                )));
            }
            sweep.seeds = n;
        }
        let mut st = self.lock();
        if let Some(r) = &st.running {
            return Err(StartError::Busy {
                done: r.tally.done(),
                runs: r.runs,
            });
        }
        let tally = Arc::new(Tally::default());
        let running = Running {
            preset: preset.to_string(),
            seeds: sweep.seeds,
            runs: sweep.runs().len(),
            tally: tally.clone(),
            started: Instant::now(),
            started_unix_s: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
        };
        let progress = progress_of(&running);
        st.running = Some(running);
        drop(st);

        let opts = LatencyOptions {
            sweep,
            out: self.out.clone(),
            threads: self.threads,
            progress: false,
            mcap: None,
            tally: Some(tally),
        };
        let jobs = Arc::clone(self);
        let preset = preset.to_string();
        let spawned = std::thread::Builder::new()
            .name("latency-experiment".into())
            .spawn(move || {
                let outcome = latency(&opts);
                let mut st = jobs.lock();
                st.running = None;
                st.last_failure = match outcome {
                    Ok(_) => None,
                    Err(e) => {
                        tracing::warn!("latency experiment ({preset}) failed: {e:#}");
                        Some(Failure {
                            preset,
                            error: format!("{e:#}"),
                        })
                    }
                };
            });
        if let Err(e) = spawned {
            let mut st = self.lock();
            st.running = None;
            return Err(StartError::Invalid(format!(
                "cannot start the experiment thread: {e}"
            )));
        }
        Ok(progress)
    }

    /// The run in progress, if any, and how the last one failed, if it did.
    pub fn status(&self) -> (Option<Progress>, Option<Failure>) {
        let st = self.lock();
        (
            st.running.as_ref().map(progress_of),
            st.last_failure.clone(),
        )
    }
}

fn progress_of(r: &Running) -> Progress {
    Progress {
        preset: r.preset.clone(),
        seeds: r.seeds,
        runs: r.runs,
        done: r.tally.done(),
        rows: r.tally.partial().rows,
        elapsed_s: r.started.elapsed().as_secs_f64(),
        started_unix_s: r.started_unix_s,
    }
}
