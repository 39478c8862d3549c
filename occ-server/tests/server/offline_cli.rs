//! The offline commands through the real binary: the happy path end to end, and every bad-input case
//! of the contracts (one line naming the problem, non-zero exit, no output file).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_occ-server"))
}

/// A fresh scratch folder per test, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("occ-offline-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }
    fn path(&self, f: &str) -> PathBuf {
        self.0.join(f)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn run(cmd: &mut Command) -> Output {
    cmd.output().expect("binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn sample(dir: &Scratch) -> PathBuf {
    let demos = dir.path("demos.json");
    let o = run(bin()
        .args(["sample-demos", "--seed", "3", "--rate", "50", "--out"])
        .arg(&demos));
    assert!(o.status.success(), "{}", stderr(&o));
    demos
}

fn learn(demos: &Path, method: &str, out: &Path, report: Option<&Path>) -> Output {
    let mut c = bin();
    c.args(["learn", "--demos"])
        .arg(demos)
        .args(["--method", method, "--out"])
        .arg(out);
    if let Some(r) = report {
        c.arg("--report").arg(r);
    }
    run(&mut c)
}

#[test]
fn learn_then_rollout_to_a_new_goal() {
    let _beside = crate::common::beside();
    let dir = Scratch::new("happy");
    let demos = sample(&dir);
    for method in ["udmp", "dmp"] {
        let skill = dir.path(&format!("{method}.json"));
        let report = dir.path(&format!("{method}-report.json"));
        let o = learn(&demos, method, &skill, Some(&report));
        assert!(o.status.success(), "{}", stderr(&o));
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        assert_eq!(r["method"], method);
        assert!(r["k_position"].as_u64().unwrap() >= 1);
        assert_eq!(r["bic_position"].as_array().unwrap().len(), 20);
        assert!(r["timings_ms"]["total"].as_f64().unwrap() > 0.0);
        for key in ["x", "y", "z", "roll", "pitch", "yaw"] {
            assert!(r["reproduction_vs_typical"]["rmse"][key].is_f64());
            assert!(r["reproduction_vs_mean"]["max_error"][key].is_f64());
        }
        let traj = dir.path(&format!("{method}-traj.json"));
        let o = run(bin()
            .args(["rollout", "--skill"])
            .arg(&skill)
            .arg("--out")
            .arg(&traj)
            .args([
                "--goal",
                "1.15,-0.05,0.32",
                "--start",
                "0.5,0.02,0.45",
                "--dt",
                "0.02",
            ]));
        assert!(o.status.success(), "{}", stderr(&o));
        let t: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&traj).unwrap()).unwrap();
        let pos = t["position"].as_array().unwrap();
        let n = pos.len();
        assert_eq!(t["t"].as_array().unwrap().len(), n);
        assert_eq!(t["orientation"].as_array().unwrap().len(), n);
        let first: Vec<f64> = pos[0]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let last: Vec<f64> = pos[n - 1]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(first, vec![0.5, 0.02, 0.45]);
        for (a, b) in last.iter().zip([1.15, -0.05, 0.32]) {
            assert!((a - b).abs() < 1e-4, "{last:?}");
        }
        assert!((t["t"][1].as_f64().unwrap() - 0.02).abs() < 1e-12);
    }
}

/// Asserts a failed run: non-zero exit, exactly one line on stderr containing `needle`, no `out`.
fn assert_rejected(o: &Output, needle: &str, out: &Path) {
    let e = stderr(o);
    assert!(!o.status.success(), "expected failure for {needle}");
    assert_eq!(e.trim_end().lines().count(), 1, "one line: {e:?}");
    assert!(
        e.to_lowercase().contains(&needle.to_lowercase()),
        "{needle:?} not in {e:?}"
    );
    assert!(!out.exists(), "no output file may be written");
    let leftovers: Vec<_> = std::fs::read_dir(out.parent().unwrap())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left behind");
}

#[test]
fn every_bad_demonstration_file_is_rejected() {
    let _beside = crate::common::beside();
    let dir = Scratch::new("bad");
    let good_q = "[1,0,0,0]";
    let demo = |t: &str, p: &str, q: &str| {
        format!(r#"{{"demonstrations": [{{"t": {t}, "position": {p}, "orientation": {q}}}]}}"#)
    };
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "malformed",
            "{\"demonstrations\": [".to_string(),
            "malformed JSON",
        ),
        (
            "nan",
            demo(
                "[0, 0.1]",
                "[[0,0,0],[NaN,0,0]]",
                &format!("[{good_q},{good_q}]"),
            ),
            "not finite",
        ),
        (
            "huge",
            demo(
                "[0, 0.1]",
                "[[0,0,0],[1e999,0,0]]",
                &format!("[{good_q},{good_q}]"),
            ),
            "malformed JSON",
        ),
        (
            "short",
            demo("[0]", "[[0,0,0]]", &format!("[{good_q}]")),
            "fewer than two samples",
        ),
        (
            "lengths",
            demo(
                "[0, 0.1, 0.2]",
                "[[0,0,0],[1,0,0]]",
                &format!("[{good_q},{good_q},{good_q}]"),
            ),
            "lengths disagree",
        ),
        (
            "zeroq",
            demo(
                "[0, 0.1]",
                "[[0,0,0],[1,0,0]]",
                &format!("[{good_q},[0,0,0,0]]"),
            ),
            "zero quaternion",
        ),
        (
            "time",
            demo(
                "[0, 0.1, 0.1]",
                "[[0,0,0],[1,0,0],[2,0,0]]",
                &format!("[{good_q},{good_q},{good_q}]"),
            ),
            "not strictly increasing",
        ),
        (
            "empty",
            r#"{"demonstrations": []}"#.to_string(),
            "no demonstrations",
        ),
    ];
    for (name, text, needle) in cases {
        let input = dir.path(&format!("{name}.json"));
        std::fs::write(&input, text).unwrap();
        let out = dir.path(&format!("{name}-skill.json"));
        let report = dir.path(&format!("{name}-report.json"));
        let o = learn(&input, "udmp", &out, Some(&report));
        assert_rejected(&o, needle, &out);
        assert!(!report.exists());
    }
    let out = dir.path("missing-skill.json");
    let o = learn(&dir.path("does-not-exist.json"), "udmp", &out, None);
    assert_rejected(&o, "cannot read demonstrations", &out);
}

#[test]
fn bad_rollout_arguments_are_rejected() {
    let _beside = crate::common::beside();
    let dir = Scratch::new("rollout");
    let demos = sample(&dir);
    let skill = dir.path("skill.json");
    assert!(learn(&demos, "udmp", &skill, None).status.success());
    let out = dir.path("traj.json");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--goal", "1,2"], "3 comma-separated"),
        (vec!["--goal", "1,x,2"], "not a number"),
        (vec!["--goal-orientation", "0,0,0,0"], "zero quaternion"),
        (vec!["--dt", "-1"], "dt must be"),
        (vec!["--start", "nan,0,0"], "not a finite number"),
    ];
    for (args, needle) in cases {
        let o = run(bin()
            .args(["rollout", "--skill"])
            .arg(&skill)
            .arg("--out")
            .arg(&out)
            .args(&args));
        assert!(
            !o.status.success() && stderr(&o).contains(needle),
            "{args:?}: {}",
            stderr(&o)
        );
        assert!(!out.exists());
    }
    // A skill file that is not one.
    let not_skill = dir.path("not-skill.json");
    std::fs::write(&not_skill, r#"{"format": "something", "version": 1}"#).unwrap();
    let o = run(bin()
        .args(["rollout", "--skill"])
        .arg(&not_skill)
        .arg("--out")
        .arg(&out));
    assert_rejected(&o, "not a skill file", &out);
    let o = run(bin()
        .args(["rollout", "--skill"])
        .arg(dir.path("nope.json"))
        .arg("--out")
        .arg(&out));
    assert_rejected(&o, "cannot read skill", &out);
}

/// MCAP demonstrations (as the server exports them, one file per demonstration) learn into the same
/// skill as the JSON they came from; a file that is not a demonstration MCAP is refused by name.
#[test]
fn learn_reads_mcap_demonstrations() {
    let _beside = crate::common::beside();
    use occ_server::mcap_io::{demonstration_to_mcap, DemoMeta};
    let dir = Scratch::new("mcap");
    let demos = sample(&dir);
    let set = shared::learning::demo::DemonstrationSet::from_json(
        &std::fs::read_to_string(&demos).unwrap(),
    )
    .unwrap();
    let mut files = Vec::new();
    for (i, d) in set.demonstrations.iter().enumerate() {
        let meta = DemoMeta {
            id: format!("d{i}"),
            name: "valve grip".into(),
            source: "upload".into(),
            created: "2026-12-12T00:00:00Z".into(),
            created_unix_ns: 1_796_000_000_000_000_000,
        };
        let f = dir.path(&format!("d{i}.mcap"));
        std::fs::write(&f, demonstration_to_mcap(&meta, d).unwrap()).unwrap();
        files.push(f);
    }
    let (json_skill, json_report) = (dir.path("json-skill.json"), dir.path("json-report.json"));
    let o = learn(&demos, "udmp", &json_skill, Some(&json_report));
    assert!(o.status.success(), "{}", stderr(&o));
    let (mcap_skill, mcap_report) = (dir.path("mcap-skill.json"), dir.path("mcap-report.json"));
    let o = run(bin()
        .arg("learn")
        .arg("--demos")
        .args(&files)
        .args(["--method", "udmp", "--out"])
        .arg(&mcap_skill)
        .arg("--report")
        .arg(&mcap_report));
    assert!(o.status.success(), "{}", stderr(&o));
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let (a, b) = (read(&json_report), read(&mcap_report));
    assert_eq!(b["demonstrations"], a["demonstrations"]);
    assert_eq!(b["k_position"], a["k_position"]);
    assert_eq!(b["k_orientation"], a["k_orientation"]);
    for axis in ["x", "y", "z", "roll", "pitch", "yaw"] {
        let (x, y) = (
            a["reproduction_vs_mean"]["rmse"][axis].as_f64().unwrap(),
            b["reproduction_vs_mean"]["rmse"][axis].as_f64().unwrap(),
        );
        assert!(
            (x - y).abs() <= 1e-9 + 1e-6 * x.abs(),
            "{axis}: json {x}, mcap {y}"
        );
    }

    // A truncated MCAP and an MCAP without demonstration channels are refused, naming the file.
    let bytes = std::fs::read(&files[0]).unwrap();
    let truncated = dir.path("truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).unwrap();
    let out = dir.path("truncated-skill.json");
    assert_rejected(
        &learn(&truncated, "udmp", &out, None),
        "truncated.mcap",
        &out,
    );
    let telemetry = dir.path("telemetry.mcap");
    let w = occ_server::mcap_io::TelemetryWriter::new(std::io::Cursor::new(Vec::new()), "rov-1")
        .unwrap();
    std::fs::write(&telemetry, w.finish().unwrap().into_inner()).unwrap();
    let out = dir.path("telemetry-skill.json");
    assert_rejected(
        &learn(&telemetry, "udmp", &out, None),
        "telemetry.mcap",
        &out,
    );
}

/// A demonstration detoured 15 cm across its path among six: `learn` names it on stderr as an
/// outlier (and in the report), `--exclude 3` leaves it out, and leaving out one that is not there
/// is one line naming the problem, with no file written.
#[test]
fn learn_flags_an_outlier_and_leaves_it_out_with_exclude() {
    let _beside = crate::common::beside();
    let dir = Scratch::new("outlier");
    let demos = sample(&dir);
    let mut set: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&demos).unwrap()).unwrap();
    let p = set["demonstrations"][3]["position"].as_array_mut().unwrap();
    let n = p.len();
    for (k, s) in p.iter_mut().enumerate() {
        let u = k as f64 / (n - 1) as f64;
        if u > 0.3 && u < 0.6 {
            let bump = (std::f64::consts::PI * (u - 0.3) / 0.3).sin().powi(2);
            s[1] = serde_json::json!(s[1].as_f64().unwrap() + 0.15 * bump);
        }
    }
    std::fs::write(&demos, set.to_string()).unwrap();
    let (skill, report) = (dir.path("skill.json"), dir.path("report.json"));
    let o = learn(&demos, "udmp", &skill, Some(&report));
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("outlier: demonstration 3 bends "), "{e}");
    assert!(
        e.contains("(learned from: leave it out with --exclude)"),
        "{e}"
    );
    assert_eq!(
        e.lines().filter(|l| l.starts_with("outlier:")).count(),
        1,
        "{e}"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["outliers"][0]["index"], 3);
    assert_eq!(r["excluded"], serde_json::json!([]));

    let o = run(bin()
        .args(["learn", "--demos"])
        .arg(&demos)
        .arg("--out")
        .arg(&skill)
        .arg("--report")
        .arg(&report)
        .args(["--exclude", "3"]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout_of(&o).contains("from 5 demonstrations"),
        "{}",
        stdout_of(&o)
    );
    assert!(stderr(&o).contains("outlier: demonstration 3 bends "));
    assert!(stderr(&o).contains("(left out)"), "{}", stderr(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["excluded"], serde_json::json!([3]));
    assert_eq!(r["demonstrations"], 5);

    let fresh = dir.path("never.json");
    let o = run(bin()
        .args(["learn", "--demos"])
        .arg(&demos)
        .arg("--out")
        .arg(&fresh)
        .args(["--exclude", "2,9"]));
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains(
            "cannot leave out demonstrations: demonstration 9 does not exist (the set has 6"
        ),
        "{e}"
    );
    assert!(!fresh.exists());
}

fn stdout_of(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn a_site_file_that_does_not_hold_together_stops_the_server_naming_the_problem() {
    let dir = Scratch::new("site");
    let site = dir.path("site.json");
    // The default site with valve-3 moved 1.5 m off its panel's face.
    let mut v = serde_json::to_value(shared::models::scene::Scene::default()).unwrap();
    v["valves"][2]["position"][0] = 0.8.into();
    std::fs::write(&site, v.to_string()).unwrap();
    let o = run(bin()
        .args([
            "--http",
            "127.0.0.1:0",
            "--no-agent",
            "--foxglove",
            "off",
            "--data",
        ])
        .arg(dir.path("data"))
        .arg("--scene")
        .arg(&site));
    assert!(!o.status.success());
    let said = stderr(&o);
    assert!(
        said.contains("--scene") && said.contains("valve-3 is not on the face of panel panel-1"),
        "{said}"
    );
    // Nothing was kept: the data folder holds no site.
    assert!(!dir.path("data").join("scene.json").exists());
}
