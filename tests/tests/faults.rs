//! Faults met by the processes of the split deployment (docs/deployment.md, started with the doc's
//! commands on free loopback ports, as tests/tests/deployment.rs does):
//! - the OCC killed with SIGKILL while its vehicle runs a skill, then started again on the same data
//!   folder: the restarted OCC still knows the command it had accepted (its journal), takes the
//!   command's final state from the vehicle, nothing runs twice, and the telemetry recording the kill
//!   cut short is completed at the restart;
//! - the link down for 10, 30 and 120 s in the middle of a skill, and a Gilbert-Elliott burst of
//!   20 % loss across an execution, set through the emulator's API (`PUT /api/v1/link`): the skill
//!   goes on, runs once, and its result reaches the ground when the link returns;
//! - the controlling console's connection dropped mid-teleop in the strong current: the vehicle
//!   holds station within the dead-man time, and the hold error is measured (goal: at most 0.1 m);
//! - the vehicle's process killed mid-skill and started again: it comes back holding station where
//!   it was, with the jaws as they were, and the ground shows the vehicle's report that the skill
//!   was interrupted.

use serde_json::{json as json_value, Value};
use std::path::PathBuf;
use std::process::{Child, Stdio};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};
use system_tests::{
    add_vehicle, command_state, execute_at_the_valve, forward, free_port, json,
    learn_and_execute_at_the_valve, learn_from_the_bundled_demonstrations, sh,
    split_deployment_commands, wait, with_ports, Killed, SplitSetup,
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

/// The split deployment running: the OCC and rov-1 started with the doc's commands.
struct Deployment {
    dir: PathBuf,
    path_env: String,
    http_port: u16,
    server_line: String,
    vehicle_line: String,
    server: Option<Killed>,
    vehicle: Option<Killed>,
    token: String,
}

impl Deployment {
    /// `vehicle_flags` are added to the vehicle's documented line (e.g. `--current strong`). The
    /// server also gets a free port for its ground-side network (`--ground-listen`), so that
    /// deployments can run side by side.
    fn start(name: &str, vehicle_flags: &str) -> Self {
        let SplitSetup {
            path_env,
            dir,
            http_port,
            vehicle_port,
            ..
        } = SplitSetup::new(name);
        let ports = |l: &str| with_ports(l, http_port, vehicle_port);
        let lines = split_deployment_commands();
        let vehicle_line = format!(
            "{} {vehicle_flags}",
            ports(&add_vehicle(&ports(&lines[0]), &dir, &path_env))
        );
        let server_line = format!(
            "{} --ground-listen tcp/127.0.0.1:{}",
            ports(&lines[1]),
            free_port()
        );
        let (server, token) = start_server(&server_line, &dir, &path_env);
        let mut d = Self {
            dir,
            path_env,
            http_port,
            server_line,
            vehicle_line,
            server: Some(server),
            vehicle: None,
            token,
        };
        d.start_vehicle();
        wait("rov-1 listed and verified", Duration::from_secs(60), || {
            d.rov1()
                .filter(|v| v["verified"] == true && v["status"].is_object())
        });
        d
    }

    /// rov-1, started with its line (again, after a kill).
    fn start_vehicle(&mut self) {
        let mut vehicle = sh(&self.vehicle_line, &self.dir, &self.path_env)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start rov-agent");
        forward(vehicle.stderr.take().expect("stderr"), "[rov-1]");
        self.vehicle = Some(Killed(vehicle));
    }

    /// rov-1 killed (SIGKILL: its computer stops at once; the vehicle is still in the water) and
    /// started again with its line; its first status from the new run (another `boot` than the
    /// status `previous`).
    fn restart_vehicle(&mut self, previous: &Value) -> Value {
        self.vehicle.take();
        self.start_vehicle();
        wait(
            "rov-1's status from its new run",
            Duration::from_secs(60),
            || {
                self.rov1()
                    .map(|v| v["status"].clone())
                    .filter(|s| s["boot"] != previous["boot"] && s["boot"].is_u64())
            },
        )
    }

    fn rov1(&self) -> Option<Value> {
        let (_, list) = json(self.http_port, "GET", "/api/v1/vehicles", &self.token, None);
        list.as_array()?
            .iter()
            .find(|v| v["id"] == "rov-1")
            .cloned()
    }

    /// The command gate's counters in rov-1's latest status.
    fn gate(&self) -> Value {
        wait("rov-1's status", Duration::from_secs(30), || {
            self.rov1()
                .map(|v| v["status"]["command_gate"].clone())
                .filter(Value::is_object)
        })
    }

    fn command(&self, id: &str) -> Value {
        command_state(self.http_port, &self.token, id)
    }

    /// The command once it is over (succeeded, failed or aborted).
    fn settled(&self, id: &str, limit: Duration) -> Value {
        wait("the command settles", limit, || {
            let c = self.command(id);
            matches!(
                c["state"].as_str(),
                Some("succeeded" | "failed" | "aborted")
            )
            .then_some(c)
        })
    }

    /// How many commands the OCC has sent to rov-1.
    fn commands_sent(&self) -> usize {
        let (_, list) = json(self.http_port, "GET", "/api/v1/commands", &self.token, None);
        list.as_array()
            .expect("commands")
            .iter()
            .filter(|c| c["vehicle"] == "rov-1")
            .count()
    }

    /// The emulator's counters (`GET /api/v1/link/stats`).
    fn link_stats(&self) -> Value {
        let (status, stats) = json(
            self.http_port,
            "GET",
            "/api/v1/link/stats",
            &self.token,
            None,
        );
        assert_eq!(status, 200, "{stats}");
        stats
    }

    /// Changes both directions of the emulated link with `edit`, through the API.
    fn edit_link(&self, edit: impl Fn(&mut Value)) {
        let (_, mut config) = json(self.http_port, "GET", "/api/v1/link", &self.token, None);
        for direction in ["uplink", "downlink"] {
            edit(&mut config[direction]);
        }
        let (status, answer) = json(
            self.http_port,
            "PUT",
            "/api/v1/link",
            &self.token,
            Some(&config.to_string()),
        );
        assert_eq!(status, 200, "PUT /api/v1/link {config}: {answer}");
    }
}

impl Drop for Deployment {
    fn drop(&mut self) {
        // The processes first, then their folder.
        self.vehicle.take();
        self.server.take();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[test]
fn an_occ_killed_mid_skill_comes_back_knowing_the_command_and_takes_its_result_from_the_vehicle() {
    let mut d = Deployment::start("occ-faults-kill", "");
    let started = Instant::now();
    // A skill from the bundled demonstrations, executed at the valve.
    let id = learn_and_execute_at_the_valve(d.http_port, &d.token);
    let running = wait("the skill runs", Duration::from_secs(60), || {
        let c = d.command(&id);
        (c["state"] == "running").then_some(c)
    });
    let gate_before = d.gate();
    eprintln!("before the kill: {running}\nvehicle gate: {gate_before}");

    // SIGKILL: nothing of the server gets to clean up.
    d.server.take();
    let journal = d.dir.join("occ-data/commands.journal");
    assert!(journal.exists(), "{} written", journal.display());
    let killed_at = Instant::now();
    let (server, token) = start_server(&d.server_line, &d.dir, &d.path_env);
    d.server = Some(server);
    d.token = token;
    let known = d.command(&id);
    assert_eq!(known["command_id"], id, "known after the restart: {known}");
    assert!(
        ["acknowledged", "running", "succeeded"].contains(&known["state"].as_str().unwrap_or("")),
        "{known}"
    );
    let done = d.settled(&id, Duration::from_secs(150));
    eprintln!("settled {:?} after the kill: {done}", killed_at.elapsed());
    assert_eq!(done["state"], "succeeded", "{done}");
    assert!(
        done["final_error"]["position_m"].as_f64().unwrap_or(1.0) < 0.01,
        "{done}"
    );
    // The vehicle's gate accepted nothing new: the restarted OCC ran nothing a second time.
    let gate_after = d.gate();
    assert_eq!(
        gate_after["accepted"], gate_before["accepted"],
        "before {gate_before}, after {gate_after}"
    );
    // The recording the kill cut short was completed at the restart, and reads to its end with
    // an independent MCAP reader (Python `mcap`, with its summary section).
    let recordings = d.dir.join("occ-data/recordings/rov-1");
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
}

/// What happens to the link while a skill runs.
#[derive(Clone, Copy)]
enum LinkFault {
    /// Both directions down for this long, from the moment the OCC reports the skill running.
    Outage(Duration),
    /// Gilbert-Elliott burst loss of 20 % on both directions, from before the execute (so the skill's
    /// upload and the execute may be lost and sent again too) to its result.
    Burst,
}

/// A skill executed at the valve through `fault`: it runs once, to its end, and the ground learns
/// its result after the fault.
fn a_skill_goes_on_through(name: &str, fault: LinkFault) {
    let d = Deployment::start(name, "");
    let started = Instant::now();
    let skill = learn_from_the_bundled_demonstrations(d.http_port, &d.token);
    let accepted_before = d.gate()["accepted"].as_u64().expect("accepted");
    let sent_before = d.commands_sent();
    let mut link_before = d.link_stats();
    let id = execute_at_the_valve(d.http_port, &d.token, &skill);
    let running = wait("the skill runs", Duration::from_secs(120), || {
        let c = d.command(&id);
        (c["state"] == "running").then_some(c)
    });
    if let LinkFault::Burst = fault {
        // Mid-skill, as the issue asks. Mean loss p/(p+r) = 0.05/0.25 = 20 %, bursts of 1/r = 5
        // messages on average. Not before the execute: the chain steps per message (netem's
        // gemodel), and the uplink carries little besides the command's own retransmissions, so
        // a burst met by the execute lasts 5 retransmissions on average, about a minute of backoff
        // (docs/protocol.md, fault table), which says nothing about the skill going on.
        link_before = d.link_stats();
        d.edit_link(|c| {
            c["gilbert_elliott"] = json_value!({"p_good_to_bad": 0.05, "p_bad_to_good": 0.2,
                "loss_good": 0.0, "loss_bad": 1.0});
        });
    }
    if let LinkFault::Outage(length) = fault {
        d.edit_link(|c| c["up"] = Value::Bool(false));
        let down_at = Instant::now();
        std::thread::sleep(length.saturating_sub(Duration::from_secs(1)));
        // Nothing crossed the link: the OCC knows no more than when it went down.
        let during = d.command(&id);
        assert_eq!(
            during["state"], "running",
            "while the link is down: {during}"
        );
        let heard = d.rov1().expect("rov-1")["status_received_s"].as_f64();
        eprintln!(
            "{:?} into the outage: {during}; last status at {heard:?} s ground time",
            down_at.elapsed()
        );
        std::thread::sleep(length.saturating_sub(down_at.elapsed()));
        d.edit_link(|c| c["up"] = Value::Bool(true));
        let up_at = Instant::now();
        let done = d.settled(&id, Duration::from_secs(90));
        eprintln!(
            "link down {length:?}: settled {:?} after the link returned: {done}",
            up_at.elapsed()
        );
    }
    let done = d.settled(&id, Duration::from_secs(120));
    eprintln!("running at {running}\nover: {done}");
    // The fault happened on the link, as counted by the emulator.
    let link = d.link_stats();
    let count = |direction: &str, field: &str| {
        link[direction][field].as_u64().unwrap_or(0)
            - link_before[direction][field].as_u64().unwrap_or(0)
    };
    let dropped = |direction: &str, cause: &str| {
        link[direction]["drops"][cause].as_u64().unwrap_or(0)
            - link_before[direction]["drops"][cause].as_u64().unwrap_or(0)
    };
    let offered = count("downlink", "offered_messages");
    match fault {
        LinkFault::Outage(_) => {
            let lost = dropped("downlink", "outage");
            eprintln!("{name}: {lost} of {offered} downlink messages lost to the outage");
            assert!(lost > 0, "no downlink message met the outage: {link}");
        }
        LinkFault::Burst => {
            let (down, up) = (dropped("downlink", "loss"), dropped("uplink", "loss"));
            let share = down as f64 / offered.max(1) as f64;
            eprintln!(
                "{name}: {down} of {offered} downlink messages lost ({:.1} %), {up} of {} uplink",
                share * 100.0,
                count("uplink", "offered_messages")
            );
            // 20 % on average, in bursts of 5: a few dozen bursts over the skill.
            assert!(
                (0.05..0.4).contains(&share),
                "downlink loss {share:.3} under a 20 % burst model: {link}"
            );
        }
    }
    assert_eq!(done["state"], "succeeded", "{done}");
    assert!(
        done["final_error"]["position_m"].as_f64().unwrap_or(1.0) < 0.01,
        "{done}"
    );
    // Exactly once: the vehicle's gate executed one command for each command the OCC sent (the
    // skill's upload and the execute); every retransmission was answered without running again.
    let gate = d.gate();
    let sent = d.commands_sent() - sent_before;
    assert_eq!(
        gate["accepted"].as_u64().expect("accepted") - accepted_before,
        sent as u64,
        "gate {gate} for {sent} commands sent"
    );
    let listed = d.rov1().expect("rov-1")["status"]["commands"].clone();
    let entries = listed.as_array().map_or(0, |l| {
        l.iter().filter(|c| c["command_id"] == id.as_str()).count()
    });
    assert_eq!(entries, 1, "the vehicle lists the command once: {listed}");
    eprintln!(
        "{name}: {} transmissions of the execute, gate {gate}, {:?} in all",
        done["attempts"],
        started.elapsed()
    );
    assert!(started.elapsed() < BUDGET, "took {:?}", started.elapsed());
}

#[test]
fn a_skill_goes_on_through_a_10_s_link_outage_and_its_result_arrives_after_it() {
    a_skill_goes_on_through(
        "occ-faults-down10",
        LinkFault::Outage(Duration::from_secs(10)),
    );
}

#[test]
fn a_skill_goes_on_through_a_30_s_link_outage_and_its_result_arrives_after_it() {
    a_skill_goes_on_through(
        "occ-faults-down30",
        LinkFault::Outage(Duration::from_secs(30)),
    );
}

#[test]
fn a_skill_goes_on_through_a_120_s_link_outage_and_its_result_arrives_after_it() {
    a_skill_goes_on_through(
        "occ-faults-down120",
        LinkFault::Outage(Duration::from_secs(120)),
    );
}

#[test]
fn a_skill_runs_once_through_a_gilbert_elliott_burst_of_20_percent_loss() {
    a_skill_goes_on_through("occ-faults-burst", LinkFault::Burst);
}

/// The console of docs: an independent WebSocket client (Python `websockets`) flies rov-1 back from
/// the panel (7.5 cm/s) with the dead-man held, then its connection drops without a close frame (the transport is
/// aborted, as when a laptop's network goes). Prints the Unix time of the drop.
const CONSOLE_THAT_DROPS: &str = r#"
import asyncio, json, sys, time
from websockets.asyncio.client import connect

async def main(port, token, lease):
    ws = await connect(f"ws://127.0.0.1:{port}/api/v1/ws?token={token}")
    for i in range(120):
        # The first sample sets the master's neutral point; then 2 cm back from it (0.5 cm of
        # dead band, 5 /s: 7.5 cm/s).
        master = [0.0, 0.0, 0.0] if i < 5 else [-0.02, 0.0, 0.0]
        await ws.send(json.dumps({"type": "teleop", "vehicle": "rov-1", "lease": lease,
                                  "target": "vehicle", "master": master, "deadman": True,
                                  "gripper": None}))
        await asyncio.sleep(0.05)
    ws.transport.abort()
    print(time.time(), flush=True)

asyncio.run(main(*sys.argv[1:]))
"#;

fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

fn distance(a: &Value, b: &Value) -> f64 {
    (0..3)
        .map(|i| (a[i].as_f64().unwrap_or(f64::NAN) - b[i].as_f64().unwrap_or(f64::NAN)).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn a_console_that_drops_mid_teleop_leaves_the_vehicle_holding_station_in_the_strong_current() {
    let d = Deployment::start("occ-faults-console", "--current strong");
    let started = Instant::now();
    let (status, lease) = json(
        d.http_port,
        "POST",
        "/api/v1/vehicles/rov-1/control",
        &d.token,
        Some(r#"{"operator": "pilot"}"#),
    );
    assert_eq!(status, 200, "{lease}");
    let lease = lease["lease"].as_str().expect("lease").to_string();
    let mode = json_value!({"mode": "teleoperation", "lease": lease}).to_string();
    let (status, answer) = json(
        d.http_port,
        "PUT",
        "/api/v1/vehicles/rov-1/mode",
        &d.token,
        Some(&mode),
    );
    assert_eq!(status, 202, "{answer}");
    wait("rov-1 in teleoperation", Duration::from_secs(30), || {
        d.rov1().filter(|v| v["status"]["mode"] == "teleoperation")
    });
    // The console flies for 6 s, then drops; its statuses are watched from here meanwhile.
    let python = std::env::var("UDMP_PYTHON").unwrap_or_else(|_| "python3".into());
    let console = std::process::Command::new(python)
        .args(["-c", CONSOLE_THAT_DROPS])
        .args([d.http_port.to_string(), d.token.clone(), lease])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python console");
    // It ends by itself after its 6 s of flying.
    let mut seen: Vec<(f64, Value)> = Vec::new();
    let mut last_t = f64::NAN;
    let poll_until = Instant::now() + Duration::from_secs(40);
    while Instant::now() < poll_until {
        if let Some(s) = d.rov1().map(|v| v["status"].clone()) {
            if s["t"].as_f64() != Some(last_t) {
                last_t = s["t"].as_f64().unwrap_or(f64::NAN);
                seen.push((unix_now(), s));
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let output = console.wait_with_output().expect("console output");
    assert!(output.status.success(), "{output:?}");
    let dropped_at: f64 = String::from_utf8_lossy(&output.stdout)
        .trim()
        .parse()
        .expect("the drop's time");
    // The vehicle flew: no hold point and moving, in the last status before the drop.
    let (_, flying) = seen
        .iter()
        .rev()
        .find(|(at, _)| *at < dropped_at)
        .expect("a status before the drop");
    let speed = distance(&flying["velocity"], &json_value!([0.0, 0.0, 0.0]));
    assert!(
        flying["hold_position"].is_null() && speed > 0.03,
        "rov-1 was not flying before the drop (speed {speed:.3} m/s): {flying}"
    );
    // Then it holds: the first status with a hold point after the drop.
    let held = seen
        .iter()
        .position(|(at, s)| *at > dropped_at && s["hold_position"].is_array())
        .expect("rov-1 never held station after the console dropped");
    let (held_at, first) = &seen[held];
    let hold_point = first["hold_position"].clone();
    let window: Vec<&Value> = seen[held..]
        .iter()
        .map(|(_, s)| s)
        .take_while(|s| s["t"].as_f64().unwrap_or(0.0) - first["t"].as_f64().unwrap_or(0.0) <= 20.0)
        .collect();
    let errors: Vec<f64> = window
        .iter()
        .map(|s| {
            assert_eq!(s["hold_position"], hold_point, "the hold point moved: {s}");
            distance(&s["pose"]["position"], &hold_point)
        })
        .collect();
    let max = errors.iter().copied().fold(0.0, f64::max);
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let span = window.last().map_or(0.0, |s| {
        s["t"].as_f64().unwrap_or(0.0) - first["t"].as_f64().unwrap_or(0.0)
    });
    let current = distance(&first["current"], &json_value!([0.0, 0.0, 0.0]));
    eprintln!(
        "console dropped at {speed:.3} m/s; hold seen at the OCC {:.2} s later; over {span:.1} s of \
         hold in a {current:.2} m/s current ({} statuses): max error {:.1} mm, rms {:.1} mm; mode \
         at the end {}",
        held_at - dropped_at,
        errors.len(),
        max * 1e3,
        rms * 1e3,
        window.last().map_or(Value::Null, |s| s["mode"].clone())
    );
    assert!(span >= 15.0, "only {span:.1} s of hold observed");
    // The OCC's dead-man (0.5 s) releases at once on the closed socket; the vehicle's own (3 s)
    // would hold it even if that release were lost. Plus the link's round trip.
    assert!(
        held_at - dropped_at < 3.0 + 2.0,
        "held {:.2} s after the drop",
        held_at - dropped_at
    );
    assert!(max <= 0.1, "hold error {max:.3} m in the strong current");
    assert!(started.elapsed() < BUDGET, "took {:?}", started.elapsed());
}

#[test]
fn a_vehicle_restarted_mid_skill_comes_back_holding_station_and_reports_the_skill_failed() {
    let mut d = Deployment::start("occ-faults-vehicle", "");
    let started = Instant::now();
    let id = learn_and_execute_at_the_valve(d.http_port, &d.token);
    wait("the skill runs", Duration::from_secs(60), || {
        let c = d.command(&id);
        (c["state"] == "running" && c["progress"].as_f64().unwrap_or(0.0) > 0.2).then_some(c)
    });
    let before = d.rov1().expect("rov-1")["status"].clone();
    let after = d.restart_vehicle(&before);
    // The vehicle says what happened to the skill, and the ground shows its words.
    let done = d.settled(&id, Duration::from_secs(30));
    eprintln!("before the restart: {before}\nafter: {after}\ncommand: {done}");
    assert_eq!(done["state"], "failed", "{done}");
    let reason = done["reason"].as_str().unwrap_or_default();
    assert!(
        reason.contains("the vehicle restarted while"),
        "the vehicle's reason: {done}"
    );
    // Holding station where it was (the state on disk is at most 0.5 s old), the jaws as they were.
    assert_eq!(after["mode"], "station_keeping", "{after}");
    let moved = distance(&after["pose"]["position"], &before["pose"]["position"]);
    let hold_off = distance(&after["hold_position"], &before["pose"]["position"]);
    let jaws = (after["gripper"]["opening"].as_f64().unwrap_or(f64::NAN)
        - before["gripper"]["opening"].as_f64().unwrap_or(f64::NAN))
    .abs();
    eprintln!(
        "the restarted vehicle is {:.1} mm from where it was, holds {:.1} mm from it, jaws {jaws:.3} apart",
        moved * 1e3,
        hold_off * 1e3
    );
    assert!(moved < 0.05 && hold_off < 0.05, "{before}\n{after}");
    assert!(jaws < 0.05, "{before}\n{after}");
    // It stays there.
    std::thread::sleep(Duration::from_secs(5));
    let later = d.rov1().expect("rov-1")["status"].clone();
    let drift = distance(&later["pose"]["position"], &after["hold_position"]);
    assert!(
        drift < 0.1,
        "drifted {drift:.3} m from its hold point: {later}"
    );
    // The arm as it was, too: the end effector where it was mid-skill.
    let ee_off = distance(&after["ee"]["position"], &before["ee"]["position"]);
    assert!(
        ee_off < 0.05,
        "the end effector moved {ee_off:.3} m: {before}\n{after}"
    );

    // `--fresh`, as docs/vehicle.md shows it: the start pose of the scene, the arm at home.
    d.vehicle_line.push_str(" --fresh");
    let fresh = d.restart_vehicle(&after);
    let ee_moved = distance(&fresh["ee"]["position"], &before["ee"]["position"]);
    eprintln!(
        "started fresh: the end effector {:.1} mm from where the skill had taken it",
        ee_moved * 1e3
    );
    assert!(
        ee_moved > 0.05,
        "--fresh kept the arm where it was: {fresh}"
    );
    assert!(started.elapsed() < BUDGET, "took {:?}", started.elapsed());
}
