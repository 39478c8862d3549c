//! The latency experiment's CI checks, on the quick preset: at zero delay both modes succeed; at 1 s
//! one-way delay the skill still succeeds within its own zero-delay time plus one round trip plus
//! 10 %; teleoperation's time grows with delay; one seed repeats exactly; the outputs are written as
//! the contracts say. And the README's rule in its hardest cell, which the quick preset leaves out.

use occ_server::experiment::harness::{self, RunSpec};
use occ_server::experiment::report::{Condition, Mode, RunRecord, Upload};
use occ_server::experiment::{fixture, latency, LatencyOptions, McapRequest, Sweep};

fn cell(runs: &[RunRecord], mode: Mode, delay: f64) -> Vec<&RunRecord> {
    runs.iter()
        .filter(|r| r.condition.mode == mode && r.condition.delay_s == delay)
        .collect()
}

fn median_time(cell: &[&RunRecord]) -> f64 {
    let t: Vec<f64> = cell.iter().filter_map(|r| r.completion_time_s).collect();
    occ_server::experiment::report::median(&t).expect("some run succeeded")
}

#[test]
fn quick_preset_meets_the_issue_checks_and_writes_the_contract_outputs() {
    let _beside = crate::common::beside();
    let out = std::env::temp_dir().join(format!("udmp-latency-quick-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let opts = LatencyOptions {
        sweep: Sweep::quick(),
        out: out.clone(),
        threads: 2,
        progress: false,
        mcap: Some(McapRequest {
            mode: Mode::Teleop,
            delay_s: 1.0,
            seed: 0,
        }),
        tally: None,
    };
    let summary = latency(&opts).expect("the quick preset runs");
    let runs: Vec<RunRecord> =
        serde_json::from_slice(&std::fs::read(out.join("runs.json")).expect("runs.json"))
            .expect("runs parse");
    assert_eq!(runs.len(), 18);
    for r in &runs {
        eprintln!(
            "{} d={} seed={} ok={} t={:?} err={:.1}mm/{:.2}deg up={}B inputs={} moves={} fail={:?}",
            r.condition.mode.as_str(),
            r.condition.delay_s,
            r.seed,
            r.success,
            r.completion_time_s,
            r.final_position_error_m * 1e3,
            r.final_orientation_error_deg,
            r.uplink_bytes,
            r.operator_inputs,
            r.operator_moves,
            r.failure
        );
    }
    // A skill's own error when its motion ended is in the record; teleoperation has none.
    for r in &runs {
        let own = r.motion_end_position_error_m;
        match r.condition.mode {
            Mode::Teleop | Mode::TeleopPredictive => {
                assert_eq!(own, None, "{} seed {}", r.condition.mode.as_str(), r.seed)
            }
            _ => assert!(
                own.is_some_and(|e| e.is_finite() && e < 0.05),
                "{} seed {}: motion end error {own:?}",
                r.condition.mode.as_str(),
                r.seed
            ),
        }
    }
    // At zero delay every mode succeeds.
    for mode in [Mode::Skill, Mode::Teleop, Mode::TeleopPredictive] {
        for r in cell(&runs, mode, 0.0) {
            assert!(
                r.success,
                "{} at zero delay, seed {}: {:?}",
                mode.as_str(),
                r.seed,
                r.failure
            );
        }
    }
    // At 1 s one way the skill still succeeds, within its zero-delay time + one round trip + 10 %.
    let skill0 = median_time(&cell(&runs, Mode::Skill, 0.0));
    for r in cell(&runs, Mode::Skill, 1.0) {
        assert!(r.success, "skill at 1 s, seed {}: {:?}", r.seed, r.failure);
        let t = r.completion_time_s.unwrap_or(f64::INFINITY);
        assert!(
            t <= 1.1 * (skill0 + 2.0),
            "skill at 1 s took {t:.2} s, zero-delay median {skill0:.2} s"
        );
    }
    // Teleoperation's time grows with delay (by more than the one extra round trip a skill pays).
    let tele0 = median_time(&cell(&runs, Mode::Teleop, 0.0));
    let tele1 = median_time(&cell(&runs, Mode::Teleop, 1.0));
    assert!(
        tele1 > tele0 + 2.0,
        "teleop {tele0:.2} s at 0 s, {tele1:.2} s at 1 s"
    );
    // With the predictive display every run at 1 s succeeds too, and its decisions on the ghost
    // are in the record (it makes aimed moves without waiting for the picture).
    for r in cell(&runs, Mode::TeleopPredictive, 1.0) {
        assert!(
            r.success,
            "teleop-predictive at 1 s, seed {}: {:?}",
            r.seed, r.failure
        );
        assert!(r.operator_moves > 0);
    }

    // summary.json: the contract's fields, one row per cell; a skill row also says when its
    // skill was uploaded.
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("summary parses");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 6);
    assert_eq!(summary.rows.len(), 6);
    for row in rows {
        let mut keys: Vec<&str> = row
            .as_object()
            .expect("row object")
            .keys()
            .map(String::as_str)
            .collect();
        keys.sort_unstable();
        let skill = row["mode"] != "teleop" && row["mode"] != "teleop-predictive";
        if skill {
            assert_eq!(row["upload"], "before task", "{row}");
            keys.retain(|k| *k != "upload");
        }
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
                "success_rate"
            ]
        );
        assert_eq!(row["runs"], 3);
    }
    for name in [
        "runs.csv",
        "time_vs_delay.svg",
        "success_vs_delay.svg",
        "run-teleop-1-0.mcap",
    ] {
        let bytes = std::fs::read(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(!bytes.is_empty(), "{name} is empty");
    }
    let svg = std::fs::read_to_string(out.join("time_vs_delay.svg")).expect("svg");
    assert!(
        svg.contains(">skill<")
            && svg.contains(">teleop<")
            && svg.contains(">teleop-predictive<")
            && svg.contains("one-way delay (s)")
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn one_seed_repeats_exactly() {
    let _beside = crate::common::beside();
    let fixture = fixture::build(&[Mode::Skill]).expect("fixture");
    for mode in [Mode::Skill, Mode::Teleop, Mode::TeleopPredictive] {
        let spec = RunSpec {
            condition: Condition {
                mode,
                delay_s: 0.3,
                bandwidth_bps: 1e6,
                loss: 0.02,
                current: "strong".into(),
                upload: (!mode.is_teleop()).then_some(Upload::BeforeTask),
            },
            seed: 5,
            record: false,
        };
        let (a, _) = harness::run(&fixture, &spec).expect("run");
        let (b, _) = harness::run(&fixture, &spec).expect("run");
        assert_eq!(a, b, "{}", mode.as_str());
    }
}

/// The README's rule where it is hardest: 3 s one way, a 10 kbit/s downlink, 2 % loss and the strong
/// current, for both learning methods. Every run succeeds, in at most 1.1 x (its method's zero-delay
/// median in the same link and current + one round trip).
#[test]
fn the_hardest_cell_of_the_readme_keeps_the_skill_rule_for_both_methods() {
    let _beside = crate::common::beside();
    const DELAY_S: f64 = 3.0;
    const SEEDS: [u64; 3] = [0, 1, 2];
    let fixture = fixture::build(&[Mode::Skill, Mode::SkillDmp]).expect("fixture");
    let run = |mode: Mode, delay_s: f64, seed: u64| {
        let spec = RunSpec {
            condition: Condition {
                mode,
                delay_s,
                bandwidth_bps: 1e4,
                loss: 0.02,
                current: "strong".into(),
                upload: Some(Upload::BeforeTask),
            },
            seed,
            record: false,
        };
        let (record, _) = harness::run(&fixture, &spec).expect("run");
        eprintln!(
            "{} d={delay_s} seed={seed} ok={} t={:?} err={:.2}mm motion end {:.2}mm fail={:?}",
            mode.as_str(),
            record.success,
            record.completion_time_s,
            record.final_position_error_m * 1e3,
            record.motion_end_position_error_m.unwrap_or(f64::NAN) * 1e3,
            record.failure
        );
        record
    };
    for mode in [Mode::Skill, Mode::SkillDmp] {
        let zero: Vec<RunRecord> = SEEDS.iter().map(|&s| run(mode, 0.0, s)).collect();
        let zero_median = median_time(&zero.iter().collect::<Vec<_>>());
        let limit = 1.1 * (zero_median + 2.0 * DELAY_S);
        for seed in SEEDS {
            let r = run(mode, DELAY_S, seed);
            assert!(
                r.success,
                "{} at 3 s, seed {seed}: {:?}",
                mode.as_str(),
                r.failure
            );
            let t = r.completion_time_s.unwrap_or(f64::INFINITY);
            assert!(
                t <= limit,
                "{} at 3 s, seed {seed}: {t:.2} s, over 1.1 x ({zero_median:.2} s + 6 s) = {limit:.2} s",
                mode.as_str()
            );
        }
    }
}

/// One loss-free UDMP run in the moderate current with the skill uploaded before the task, and the
/// same run as its first use (the upload in the task).
fn skill_on_board_and_first_use(
    fixture: &harness::Fixture,
    delay_s: f64,
    bandwidth_bps: f64,
    seed: u64,
) -> (RunRecord, RunRecord) {
    let run = |upload: Upload| {
        let spec = RunSpec {
            condition: Condition {
                mode: Mode::Skill,
                delay_s,
                bandwidth_bps,
                loss: 0.0,
                current: "moderate".into(),
                upload: Some(upload),
            },
            seed,
            record: false,
        };
        harness::run(fixture, &spec).expect("run").0
    };
    (run(Upload::BeforeTask), run(Upload::InTask))
}

/// A skill's first use pays its upload inside the task: the same run with the skill uploaded
/// before the task and with the upload in it, at 1 s one way. The first use sends the upload's
/// bytes more, and takes at most the upload's serialisation and 10 % longer: the execute goes
/// right behind the upload, so the first use costs no extra round trip.
#[test]
fn a_skills_first_use_pays_its_upload_and_no_extra_round_trip() {
    let _beside = crate::common::beside();
    let fixture = fixture::build(&[Mode::Skill]).expect("fixture");
    let upload_bytes = fixture.skills[&Mode::Skill].upload.skill.len() as u64;
    let (before, first) = skill_on_board_and_first_use(&fixture, 1.0, 1e6, 2);
    eprintln!(
        "before task: {:?} s, {} B up; in task: {:?} s, {} B up",
        before.completion_time_s, before.uplink_bytes, first.completion_time_s, first.uplink_bytes
    );
    assert!(before.success && first.success, "{before:?}\n{first:?}");
    assert!(
        first.uplink_bytes >= before.uplink_bytes + upload_bytes,
        "{} B vs {} B + the {upload_bytes} B upload",
        first.uplink_bytes,
        before.uplink_bytes
    );
    let (tb, tf) = (
        before.completion_time_s.unwrap_or(f64::NAN),
        first.completion_time_s.unwrap_or(f64::NAN),
    );
    let serialisation = upload_bytes as f64 * 8.0 / harness::UPLINK_BPS;
    // The task starts a few milliseconds later in the current's sway, which may move its end
    // by a tick or two either way.
    assert!(
        tf >= tb - 0.05 && tf <= 1.1 * (tb + serialisation),
        "first use {tf:.2} s, on board {tb:.2} s"
    );
}

/// Over the sweep's narrowest downlink (10 kbit/s, PNG frames of several kB on it) the upload's
/// result waits behind a frame on its way back; a ground that knows its link waits for it, so a
/// loss-free first use sends the upload once: its header and chunks, and at most 1.2 times the
/// compact skill's bytes more than the same run with the skill on board, at no delay and at 3 s
/// one way.
#[test]
fn a_skills_first_use_over_a_10_kbit_downlink_sends_its_upload_once() {
    let _beside = crate::common::beside();
    let fixture = fixture::build(&[Mode::Skill]).expect("fixture");
    let upload_bytes = fixture.skills[&Mode::Skill].upload.skill.len() as u64;
    let chunks = u64::from(shared::wire::protocol::chunk_count(upload_bytes as usize));
    for delay_s in [0.0, 3.0] {
        let (before, first) = skill_on_board_and_first_use(&fixture, delay_s, 1e4, 0);
        eprintln!(
            "{delay_s} s: before task {:?} s, {} B in {} messages up; in task {:?} s, {} B in {}",
            before.completion_time_s,
            before.uplink_bytes,
            before.uplink_messages,
            first.completion_time_s,
            first.uplink_bytes,
            first.uplink_messages
        );
        assert!(before.success && first.success, "{before:?}\n{first:?}");
        assert_eq!(
            first.uplink_messages,
            before.uplink_messages + 1 + chunks,
            "at {delay_s} s: the upload's header and {chunks} chunks once, nothing sent again"
        );
        assert!(
            (first.uplink_bytes as f64) < before.uplink_bytes as f64 + 1.2 * upload_bytes as f64,
            "at {delay_s} s: {} B vs {} B + the {upload_bytes} B upload",
            first.uplink_bytes,
            before.uplink_bytes
        );
    }
}
