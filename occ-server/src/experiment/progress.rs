//! A terminal progress bar for long sweeps: redrawn in place on a terminal, a line every 10% when
//! the output is a file or a pipe (CI logs), so it never floods a log.

use std::io::{IsTerminal, Write};
use std::time::Instant;

pub struct Progress {
    total: usize,
    done: usize,
    started: Instant,
    terminal: bool,
    last_decile: usize,
    enabled: bool,
}

impl Progress {
    /// `enabled = false` prints nothing (tests, quiet runs).
    pub fn new(total: usize, enabled: bool) -> Self {
        Self {
            total: total.max(1),
            done: 0,
            started: Instant::now(),
            terminal: std::io::stderr().is_terminal(),
            last_decile: 0,
            enabled,
        }
    }

    /// One more unit done; `label` says what finished.
    pub fn advance(&mut self, label: &str) {
        self.done = (self.done + 1).min(self.total);
        if !self.enabled {
            return;
        }
        let line = render(
            self.done,
            self.total,
            self.started.elapsed().as_secs_f64(),
            label,
        );
        let mut err = std::io::stderr().lock();
        if self.terminal {
            let _ = write!(err, "\r{line}\x1b[K");
            if self.done == self.total {
                let _ = writeln!(err);
            }
        } else {
            let decile = self.done * 10 / self.total;
            if decile > self.last_decile || self.done == self.total {
                self.last_decile = decile;
                let _ = writeln!(err, "{line}");
            }
        }
        let _ = err.flush();
    }
}

/// `[#########...........] 45/100  45%  12s elapsed, ~15s left  label`
pub fn render(done: usize, total: usize, elapsed_s: f64, label: &str) -> String {
    const WIDTH: usize = 30;
    let total = total.max(1);
    let filled = done * WIDTH / total;
    let bar: String = "#".repeat(filled) + &".".repeat(WIDTH - filled);
    let left = if done > 0 {
        elapsed_s * (total - done) as f64 / done as f64
    } else {
        f64::NAN
    };
    let left = if left.is_finite() {
        format!(", ~{} left", human(left))
    } else {
        String::new()
    };
    format!(
        "[{bar}] {done}/{total} {:3}%  {} elapsed{left}  {label}",
        done * 100 / total,
        human(elapsed_s)
    )
}

fn human(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    if s >= 60 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{s}s")
    }
}

/// Runs `run` over `specs` on `threads` worker threads (independent runs), the bar advanced with
/// each run's `label`; the outcomes in spec order, so the output does not depend on the thread
/// count. Each outcome names its spec (`what`) when it failed.
pub fn run_parallel<S: Sync, R: Send>(
    specs: &[S],
    threads: usize,
    show: bool,
    label: impl Fn(&S) -> String + Sync,
    what: impl Fn(&S) -> String,
    run: impl Fn(&S) -> anyhow::Result<R> + Sync,
) -> anyhow::Result<Vec<R>> {
    use anyhow::Context;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Mutex;
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<anyhow::Result<R>>>> =
        Mutex::new((0..specs.len()).map(|_| None).collect());
    let bar = Mutex::new(Progress::new(specs.len(), show));
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(spec) = specs.get(i) else { break };
                let outcome = run(spec);
                if let Ok(mut r) = results.lock() {
                    r[i] = Some(outcome);
                }
                if let Ok(mut p) = bar.lock() {
                    p.advance(&label(spec));
                }
            });
        }
    });
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a worker thread panicked"))?;
    results
        .into_iter()
        .zip(specs)
        .map(|(r, spec)| {
            r.unwrap_or_else(|| Err(anyhow::anyhow!("run not done")))
                .with_context(|| what(spec))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bar_fills_in_proportion_and_estimates_the_rest() {
        let line = render(25, 100, 10.0, "skill d=1");
        assert!(
            line.starts_with("[#######......................."),
            "{line}"
        );
        assert!(
            line.contains("25/100  25%")
                && line.contains("10s elapsed, ~30s left")
                && line.ends_with("skill d=1"),
            "{line}"
        );
        assert!(render(100, 100, 125.0, "").contains("2m05s elapsed, ~0s left"));
    }
}
