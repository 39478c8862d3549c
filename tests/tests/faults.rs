//! Faults met by the processes of the split deployment (docs/deployment.md, started with the doc's
//! commands on free loopback ports, as tests/tests/deployment.rs does): the OCC killed with SIGKILL
//! while its vehicle runs a skill, then started again on the same data folder. The vehicle goes on
//! on its own; the restarted OCC still knows the command it had accepted (its journal), takes the
//! command's final state from the vehicle, and nothing runs twice; the telemetry recording the
//! kill cut short is completed at the restart.

use serde_json::Value;
use std::process::{Child, Stdio};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};
use system_tests::{
    command_state, forward, json, learn_and_execute_at_the_valve, sh, split_deployment_commands,
    wait, with_ports, Killed, SplitSetup,
};

const BUDGET: Duration = Duration::from_secs(300);

/// The documented server line, started; returns the process and the token it printed.
fn start_server(line: &str, dir: &std::path::Path, path_env: &str) -> (Killed, String) {
    let mut server: Child = sh(line, dir, path_env)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start occ-server");
    let out: Receiver<String> = forward(server.stdout.take().expect("stdout"), "[occ-server]");
    // The reader threads end with the process.
    forward(server.stderr.take().expect("stderr"), "[occ-server]");
    let server = Killed(server);
    let token = wait(
        "the server prints its token",
        Duration::from_secs(90),
        || {
            out.try_iter()
                .find_map(|l| l.strip_prefix("operator token: ").map(str::to_string))
        },
    );
    (server, token)
}

fn rov1(port: u16, token: &str) -> Option<Value> {
    let (_, list) = json(port, "GET", "/api/v1/vehicles", token, None);
    list.as_array()?
        .iter()
        .find(|v| v["id"] == "rov-1")
        .cloned()
}

#[test]
fn an_occ_killed_mid_skill_comes_back_knowing_the_command_and_takes_its_result_from_the_vehicle() {
    let SplitSetup {
        path_env,
        dir,
        http_port,
        vehicle_port,
        ..
    } = SplitSetup::new("occ-faults");
    let started = Instant::now();
    let ports = |l: &str| with_ports(l, http_port, vehicle_port);
    let lines = split_deployment_commands();
    let add = sh(&ports(&lines[0]), &dir, &path_env)
        .output()
        .expect("vehicles add");
    assert!(add.status.success(), "{add:?}");
    let start_vehicle = String::from_utf8_lossy(&add.stdout)
        .lines()
        .last()
        .expect("the vehicle's line")
        .to_string();
    let server_line = ports(&lines[1]);
    let (server, token) = start_server(&server_line, &dir, &path_env);
    let mut vehicle = sh(&ports(&start_vehicle), &dir, &path_env)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start rov-agent");
    forward(vehicle.stderr.take().expect("stderr"), "[rov-1]");
    let _vehicle = Killed(vehicle);
    wait("rov-1 listed and verified", Duration::from_secs(60), || {
        rov1(http_port, &token).filter(|v| v["verified"] == true && v["status"].is_object())
    });

    // A skill from the bundled demonstrations, executed at the valve.
    let id = learn_and_execute_at_the_valve(http_port, &token);
    let running = wait("the skill runs", Duration::from_secs(60), || {
        let c = command_state(http_port, &token, &id);
        (c["state"] == "running").then_some(c)
    });
    let gate_before = rov1(http_port, &token).expect("rov-1")["status"]["command_gate"].clone();
    eprintln!("before the kill: {running}\nvehicle gate: {gate_before}");

    // SIGKILL: nothing of the server gets to clean up.
    drop(server);
    let journal = dir.join("occ-data/commands.journal");
    assert!(journal.exists(), "{} written", journal.display());
    let killed_at = Instant::now();
    let (_server, token) = start_server(&server_line, &dir, &path_env);
    let known = command_state(http_port, &token, &id);
    assert_eq!(known["command_id"], id, "known after the restart: {known}");
    assert!(
        ["acknowledged", "running", "succeeded"].contains(&known["state"].as_str().unwrap_or("")),
        "{known}"
    );
    let done = wait(
        "the command settles from the vehicle",
        Duration::from_secs(150),
        || {
            let c = command_state(http_port, &token, &id);
            matches!(
                c["state"].as_str(),
                Some("succeeded" | "failed" | "aborted")
            )
            .then_some(c)
        },
    );
    eprintln!("settled {:?} after the kill: {done}", killed_at.elapsed());
    assert_eq!(done["state"], "succeeded", "{done}");
    assert!(
        done["final_error"]["position_m"].as_f64().unwrap_or(1.0) < 0.01,
        "{done}"
    );
    // The vehicle's gate accepted nothing new: the restarted OCC ran nothing a second time.
    let gate_after = wait("rov-1's status again", Duration::from_secs(30), || {
        rov1(http_port, &token)
            .map(|v| v["status"]["command_gate"].clone())
            .filter(Value::is_object)
    });
    assert_eq!(
        gate_after["accepted"], gate_before["accepted"],
        "before {gate_before}, after {gate_after}"
    );
    // The recording the kill cut short was completed at the restart, and reads to its end with
    // an independent MCAP reader (Python `mcap`, with its summary section).
    let recordings = dir.join("occ-data/recordings/rov-1");
    let completed: Vec<String> = std::fs::read_dir(&recordings)
        .expect("recordings")
        .flatten()
        .map(|e| e.path().display().to_string())
        .filter(|p| p.ends_with(".mcap"))
        .collect();
    assert!(
        !completed.is_empty(),
        "no completed recording in {}",
        recordings.display()
    );
    let python = std::env::var("UDMP_PYTHON").unwrap_or_else(|_| "python3".into());
    let check = std::process::Command::new(python)
        .arg("-c")
        .arg(
            "import sys\nfrom mcap.reader import make_reader\nfor p in sys.argv[1:]:\n    \
             r = make_reader(open(p, 'rb'))\n    assert r.get_summary() is not None, p\n    \
             print(p, sum(1 for _ in r.iter_messages()), 'messages')",
        )
        .args(&completed)
        .output()
        .expect("python");
    assert!(check.status.success(), "{check:?}");
    let read = String::from_utf8_lossy(&check.stdout).to_string();
    eprintln!("{read}");
    // A chunk is cut every second: the seconds before the kill are in it.
    assert!(
        read.lines().any(|l| !l.ends_with(" 0 messages")),
        "nothing of the killed run's telemetry kept: {read}"
    );
    assert!(started.elapsed() < BUDGET, "took {:?}", started.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}
