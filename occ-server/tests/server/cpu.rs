//! CPU time from /proc: one process's (`/proc/<pid>/stat`) and the whole machine's (`/proc/stat`).
//! Used by the timing tests (`common::MachineLoad`) and by the server bench, which includes this
//! file (`benches/server_load.rs`); each uses part of it.
#![allow(dead_code)]

/// Clock ticks per second of /proc's counters (`getconf CLK_TCK`; 100, Linux's USER_HZ, when that
/// cannot be asked).
pub fn clock_ticks_per_second() -> f64 {
    std::process::Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or(100.0)
}

/// utime + stime of a process (`"self"` or a pid), in clock ticks (`/proc/<pid>/stat` fields 14
/// and 15); None when it cannot be read.
pub fn process_ticks(pid: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may contain spaces: count after the last ')'.
    let rest = &text[text.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// Clock ticks all CPUs spent busy since boot: /proc/stat's first line, everything but idle and
/// iowait. None when it cannot be read.
pub fn machine_busy_ticks() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let cpu: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .filter_map(|v| v.parse().ok())
        .collect();
    // user nice system idle iowait irq softirq steal
    Some([0, 1, 2, 5, 6, 7].iter().filter_map(|&i| cpu.get(i)).sum())
}
