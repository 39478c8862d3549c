//! `occ-server experiment map` as a process, on the tiny preset (two cells of the facing panel,
//! UDMP, one seed: the valve where the scene has it, run from where the vehicle is, and 0.6 m
//! across, which repositions): it exits 0, prints the table per cell and the goal line, and writes
//! the outputs the docs name, with a run per cell whose path keeps its clearance from the panel.
#![allow(clippy::unwrap_used)]

use occ_server::experiment::map::summary::MapSummary;
use occ_server::experiment::map::MapRecord;
use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn the_map_cli_runs_a_tiny_grid_and_writes_its_outputs() {
    let _beside = crate::common::beside();
    let out = std::env::temp_dir().join(format!("udmp-map-tiny-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let started = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_occ-server"))
        .args([
            "experiment",
            "map",
            "--preset",
            "tiny",
            "--quiet",
            "--note",
            "test",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("the binary runs");
    let took = started.elapsed();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    eprintln!("{stdout}took {took:?}");
    // Recording the demonstrations and two runs of 42-66 s simulated time: 3.0 s on 2026-12-22
    // (8 s beside a two-thread map run). Like the latency experiment's tests this checks no speed (the
    // time is simulated); the bound only turns a hang into a failure.
    assert!(took < Duration::from_secs(300), "took {took:?}");
    assert!(stdout.contains("goal (UDMP"), "{stdout}");
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with("skill ")).count(),
        2 + 1,
        "two cells and one total: {stdout}"
    );
    for f in ["summary.json", "runs.json", "runs.csv", "map.svg"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let runs: Vec<MapRecord> =
        serde_json::from_slice(&std::fs::read(out.join("runs.json")).unwrap()).unwrap();
    assert_eq!(runs.len(), 2);
    assert!(!runs[0].repositions && runs[1].repositions, "{runs:?}");
    for r in &runs {
        let c = r
            .clearance_m
            .unwrap_or_else(|| panic!("conflict: {:?}", r.conflict));
        assert!((0.01..1.0).contains(&c), "{c}");
        assert!(r.final_position_error_m.is_finite());
    }
    let summary: MapSummary =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary.cells.len(), 2);
    assert_eq!(summary.totals.len(), 1);
    let svg = std::fs::read_to_string(out.join("map.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("UDMP") && svg.contains(">test</text>"));
    assert_eq!(
        svg.matches("<rect x=").count(),
        2 + 3,
        "two stripes and the legend"
    );
    let _ = std::fs::remove_dir_all(&out);
}
