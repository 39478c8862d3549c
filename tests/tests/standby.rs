//! A standby OCC pair as processes (docs/deployment.md, "A standby OCC"): the link emulator on its
//! own (`occ-server link`, whose ground side is the router both OCCs join), rov-1, the active OCC
//! `occ-a` and the standby `occ-b`, every listener on a free loopback port.
//! - the active OCC killed (SIGKILL) while rov-1 runs a skill: the standby takes over within the
//!   lease's takeover time, knows the command, settles it at the vehicle's final state, and the
//!   vehicle's gate accepted the execute once; the operator's control lease moved over; the
//!   standby's console (headless Chromium) shows it as the standby, then as active, and says the
//!   takeover; the takeover is timed over several kills (each OCC in turn), printed as a table;
//! - the active OCC frozen (SIGSTOP) until the standby took over, then resumed (SIGCONT): the
//!   vehicle obeys the new OCC and refuses the old one's commands, the old one steps down and says
//!   why; never two OCCs active at once after it;
//! - an OCC with another pair secret (a forged peer) claiming a higher fence makes nobody step
//!   down, and its messages are counted as refused.

use serde_json::Value;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};
use system_tests::{
    add_vehicle, execute_at_the_valve, fail_or_opt_out, forward, free_port, http, json,
    learn_from_the_bundled_demonstrations, missing_browser_tools, sh, wait, Killed, SplitSetup,
    Started,
};

const TOKEN: &str = "standby-test-token";

/// One OCC of the pair (a process, started again on the same data folder after a kill).
struct Occ {
    id: &'static str,
    data: PathBuf,
    http_port: u16,
    process: Option<Started>,
}

struct Pair {
    dir: PathBuf,
    path_env: String,
    ground: String,
    vehicle_port: u16,
    _link: Started,
    vehicle: Option<Killed>,
    occs: Vec<Occ>,
}

impl Occ {
    fn start(&mut self, pair_ground: &str, vehicle_port: u16, standby: bool) {
        let mut c = Command::new(system_tests::binary("occ-server"));
        c.arg("--http")
            .arg(format!("127.0.0.1:{}", self.http_port))
            .arg("--data")
            .arg(&self.data)
            .arg("--token")
            .arg(TOKEN)
            .args(["--no-record", "--foxglove", "off", "--no-agent"])
            .args(["--link-profile", "direct", "--ground-connect", pair_ground])
            .arg("--vehicle-listen")
            .arg(format!("tcp/127.0.0.1:{vehicle_port}"))
            .args(["--occ-id", self.id])
            .env("RUST_LOG", "warn")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped());
        if standby {
            c.arg("--standby");
        }
        let prefix: &'static str = if self.id == "occ-a" {
            "[occ-a]"
        } else if self.id == "occ-b" {
            "[occ-b]"
        } else {
            "[occ-z]"
        };
        let started = Started::spawn(c, prefix);
        wait(
            &format!("{} answers", self.id),
            Duration::from_secs(60),
            || http(self.http_port, "GET", "/api/v1/health", None, None),
        );
        self.process = Some(started);
    }

    fn pid(&self) -> u32 {
        self.process.as_ref().expect("running").child.0.id()
    }

    /// `GET /api/v1/occ`.
    fn occ(&self) -> Option<Value> {
        let (status, body) = http(self.http_port, "GET", "/api/v1/occ", None, None)?;
        (status == 200)
            .then(|| serde_json::from_str(&body).ok())
            .flatten()
    }

    fn role(&self) -> Option<String> {
        self.occ()
            .and_then(|o| o["role"].as_str().map(str::to_string))
    }

    fn json(&self, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
        json(self.http_port, method, path, TOKEN, body)
    }

    /// `POST /api/v1/vehicles/rov-1/control` for `operator`: the status and the answer.
    fn take_control(&self, operator: &str) -> (u16, Value) {
        let body = format!(r#"{{"operator": "{operator}"}}"#);
        self.json("POST", "/api/v1/vehicles/rov-1/control", Some(&body))
    }

    /// rov-1 as this OCC lists it.
    fn rov1(&self) -> Option<Value> {
        let (status, list) = self.json("GET", "/api/v1/vehicles", None);
        if status != 200 {
            return None;
        }
        list.as_array()?
            .iter()
            .find(|v| v["id"] == "rov-1")
            .cloned()
    }
}

impl Pair {
    fn start(name: &str) -> Self {
        let setup = SplitSetup::new(name);
        let (dir, path_env, vehicle_port) = (setup.dir, setup.path_env, setup.vehicle_port);
        let ground = format!("tcp/127.0.0.1:{}", free_port());
        let (data_a, data_b) = (dir.join("occ-a"), dir.join("occ-b"));
        let vehicle_line = add_vehicle(
            &format!(
                "occ-server vehicles add rov-1 --data {} --connect tcp/127.0.0.1:{vehicle_port}",
                data_a.display()
            ),
            &dir,
            &path_env,
        );
        let key = sh(
            &format!(
                "occ-server pair key --data {} --to {}",
                data_a.display(),
                data_b.display()
            ),
            &dir,
            &path_env,
        )
        .output()
        .expect("pair key");
        assert!(key.status.success(), "{key:?}");
        assert!(data_b.join("vehicles/rov-1.key").exists());
        let mut link = Command::new(system_tests::binary("occ-server"));
        link.args([
            "link",
            "--link-profile",
            "direct",
            "--ground-listen",
            &ground,
        ])
        .arg("--vehicle-listen")
        .arg(format!("tcp/127.0.0.1:{vehicle_port}"))
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
        let link = Started::spawn(link, "[link]");
        wait("the link listens", Duration::from_secs(30), || {
            link.out
                .try_iter()
                .find(|l| l.starts_with("vehicle network:"))
        });
        let mut vehicle = sh(&vehicle_line, &dir, &path_env)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("start rov-agent");
        let _ = vehicle.stdin.take();
        let occ = |id, data| Occ {
            id,
            data,
            http_port: free_port(),
            process: None,
        };
        let mut pair = Self {
            dir,
            path_env,
            ground,
            vehicle_port,
            _link: link,
            vehicle: Some(Killed(vehicle)),
            occs: vec![occ("occ-a", data_a), occ("occ-b", data_b)],
        };
        let (g, v) = (pair.ground.clone(), pair.vehicle_port);
        pair.occs[0].start(&g, v, false);
        pair.occs[1].start(&g, v, true);
        wait(
            "occ-a active, occ-b its standby",
            Duration::from_secs(30),
            || {
                let b = pair.occs[1].occ()?;
                (pair.occs[0].role()? == "active"
                    && b["role"] == "standby"
                    && b["active"] == "occ-a")
                    .then_some(())
            },
        );
        wait("rov-1 verified at both", Duration::from_secs(60), || {
            pair.occs
                .iter()
                .all(|o| {
                    o.rov1()
                        .is_some_and(|v| v["verified"] == true && v["status"].is_object())
                })
                .then_some(())
        });
        pair
    }

    fn restart(&mut self, i: usize, standby: bool) {
        let (g, v) = (self.ground.clone(), self.vehicle_port);
        self.occs[i].start(&g, v, standby);
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        for o in &mut self.occs {
            if let Some(p) = &o.process {
                // A frozen process is killed too, but resumed first so nothing is left stopped.
                signal("CONT", p.child.0.id());
            }
            o.process.take();
        }
        self.vehicle.take();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn signal(name: &str, pid: u32) {
    let _ = Command::new("kill")
        .arg(format!("-{name}"))
        .arg(pid.to_string())
        .status();
}

/// Polls `f` every 20 ms (finer than `wait`: it times the takeover) until it returns something.
fn until<T>(what: &str, limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < limit, "timed out after {limit:?}: {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The vehicle's status as `occ` shows it: its gate counters and the fence it obeys.
fn obeys(occ: &Occ) -> Option<(Value, Value)> {
    let v = occ.rov1()?;
    Some((
        v["status"]["obeys"].clone(),
        v["status"]["command_gate"].clone(),
    ))
}

/// An OCC's console in headless Chromium (`web-console/e2e/occ-role.e2e.mjs`) waiting for its OCC
/// pill to show each of a list of texts in turn.
struct ConsoleWatch {
    node: Killed,
    lines: Receiver<String>,
    log: Vec<String>,
}

impl ConsoleWatch {
    const BUDGET: Duration = Duration::from_secs(60);

    fn open(http_port: u16, expect: &[&str]) -> Self {
        let console_dir = system_tests::workspace_root().join("web-console");
        let missing = missing_browser_tools(&console_dir);
        if !missing.is_empty() {
            fail_or_opt_out(&format!(
                "the standby's console check cannot run: missing {}",
                missing.join(", ")
            ));
        }
        let mut node = Command::new("node");
        node.arg("e2e/occ-role.e2e.mjs")
            .current_dir(&console_dir)
            .env("OCC_URL", format!("http://127.0.0.1:{http_port}"))
            .env("OCC_EXPECT", serde_json::to_string(expect).expect("json"))
            .env("OCC_E2E_TIMEOUT_S", Self::BUDGET.as_secs().to_string())
            .stdout(Stdio::piped());
        let mut node = Killed(node.spawn().expect("start node"));
        let lines = forward(node.0.stdout.take().expect("stdout"), "[occ-role-e2e]");
        Self {
            node,
            lines,
            log: Vec::new(),
        }
    }

    /// Waits until the script printed `prefix` (or failed).
    fn line(&mut self, prefix: &str) {
        let deadline = Instant::now() + Self::BUDGET;
        while Instant::now() < deadline {
            if let Ok(l) = self.lines.recv_timeout(Duration::from_millis(200)) {
                let done = l.starts_with(prefix);
                assert!(
                    !l.starts_with("FAIL"),
                    "the console: {l} (after {:?})",
                    self.log
                );
                self.log.push(l);
                if done {
                    return;
                }
            }
        }
        panic!(
            "the console did not print `{prefix}` in {:?}: {:?}",
            Self::BUDGET,
            self.log
        );
    }

    fn seen(&mut self, n: usize) {
        self.line(&format!("seen {n}:"));
    }

    fn finished(&mut self) {
        self.line("OK");
        let status = self.node.0.wait().expect("node");
        assert!(status.success(), "{:?}", self.log);
        let said = self
            .log
            .iter()
            .find(|l| l.starts_with("messages:"))
            .cloned()
            .unwrap_or_default();
        assert!(
            said.contains("this OCC is active at occ-b term 2"),
            "the takeover is said in the console's messages: {said}"
        );
        // A joined OCC has no link emulator: its Link panel says so, not an error message.
        assert!(!said.contains("failed"), "{said}");
    }
}

/// Kills the active OCC `from` and times the standby `to` taking over: (to active, the vehicle
/// obeying it: its first accepted command).
fn kill_and_time(pair: &mut Pair, from: usize, to: usize) -> (Duration, Duration) {
    let killed = Instant::now();
    pair.occs[from].process.take();
    until("the standby takes over", Duration::from_secs(20), || {
        (pair.occs[to].role()? == "active").then_some(())
    });
    let active = killed.elapsed();
    let id = pair.occs[to].id;
    until("rov-1 obeys the new OCC", Duration::from_secs(20), || {
        obeys(&pair.occs[to]).filter(|(o, _)| o["occ"] == id)
    });
    (active, killed.elapsed())
}

#[test]
fn the_standby_takes_over_a_killed_active_and_settles_its_command_from_the_vehicle() {
    let mut pair = Pair::start("occ-standby-kill");
    let (a, b) = (&pair.occs[0], &pair.occs[1]);
    // The operator's control lease, at the active OCC.
    let (status, lease) = a.take_control("alice");
    assert_eq!(status, 200, "{lease}");
    // The standby commands nothing and says who does.
    let (status, refused) = b.take_control("bob");
    assert_eq!(status, 409, "{refused}");
    assert!(
        refused["error"].as_str().unwrap_or("").contains("occ-a"),
        "{refused}"
    );
    let skill = learn_from_the_bundled_demonstrations(a.http_port, TOKEN);
    let id = execute_at_the_valve(a.http_port, TOKEN, &skill);
    wait("the skill runs", Duration::from_secs(60), || {
        (a.json("GET", &format!("/api/v1/commands/{id}"), None).1["state"] == "running")
            .then_some(())
    });
    // The standby's command view has it already (the records replicated).
    let seen = wait(
        "the standby knows the command",
        Duration::from_secs(10),
        || {
            let (s, c) = b.json("GET", &format!("/api/v1/commands/{id}"), None);
            (s == 200).then_some(c)
        },
    );
    eprintln!("at the standby before the kill: {seen}");
    let (_, gate_before) = obeys(a).expect("rov-1's status");
    let takeover_s = b.occ().expect("occ")["takeover_after_s"]
        .as_f64()
        .expect("takeover time");

    // The standby's console, in Chromium, says it is the standby and who commands.
    let mut console = ConsoleWatch::open(
        b.http_port,
        &[
            "occ-b · STANDBY · commands go through occ-a",
            "occ-b · active · term 2",
        ],
    );
    console.seen(1);

    let mut runs = Vec::new();
    runs.push(kill_and_time(&mut pair, 0, 1));
    // ... and that it took over, in the pill and the messages.
    console.finished();
    let b = &pair.occs[1];
    let view = b.occ().expect("occ");
    eprintln!("occ-b after the takeover: {view}");
    assert_eq!(view["fence"]["occ"], "occ-b");
    assert_eq!(view["fence"]["term"], 2, "{view}");
    // Known at the new active OCC and settled at the vehicle's final state.
    let done = wait("the command settles", Duration::from_secs(150), || {
        let c = b.json("GET", &format!("/api/v1/commands/{id}"), None).1;
        ["succeeded", "failed", "aborted"]
            .contains(&c["state"].as_str().unwrap_or(""))
            .then_some(c)
    });
    let vehicle = b.rov1().expect("rov-1");
    let reported = vehicle["status"]["commands"]
        .as_array()
        .and_then(|l| l.iter().find(|c| c["command_id"] == id.as_str()).cloned())
        .expect("rov-1 reports the command");
    eprintln!("settled at occ-b: {done}\nthe vehicle's report: {reported}");
    assert_eq!(done["state"], reported["state"]);
    assert_eq!(done["state"], "succeeded", "{done}");
    // The gate accepted one command since (the new OCC's fence), never the execute again.
    let gate_after = &vehicle["status"]["command_gate"];
    assert_eq!(
        gate_after["accepted"].as_u64().unwrap_or(0),
        gate_before["accepted"].as_u64().unwrap_or(0) + 1,
        "before {gate_before}, after {gate_after}"
    );
    // The console's lease moved over: it sets the mode at the new OCC with the same lease.
    let body = format!(
        r#"{{"mode": "hold", "lease": "{}"}}"#,
        lease["lease"].as_str().unwrap()
    );
    let (status, answer) = b.json("PUT", "/api/v1/vehicles/rov-1/mode", Some(&body));
    assert_eq!(status, 202, "{answer}");

    // Two more takeovers, each OCC in turn, for the figures.
    pair.restart(0, true);
    wait("occ-a back as the standby", Duration::from_secs(30), || {
        (pair.occs[0].occ()?["active"] == "occ-b").then_some(())
    });
    runs.push(kill_and_time(&mut pair, 1, 0));
    pair.restart(1, true);
    wait("occ-b back as the standby", Duration::from_secs(30), || {
        (pair.occs[1].occ()?["active"] == "occ-a").then_some(())
    });
    runs.push(kill_and_time(&mut pair, 0, 1));
    eprintln!(
        "\ntakeover after SIGKILL of the active OCC (lease: {takeover_s} s without a heartbeat)"
    );
    eprintln!("| run | kill -> standby active (s) | kill -> first command accepted by rov-1 (s) |");
    eprintln!("|---|---|---|");
    for (i, (active, obeyed)) in runs.iter().enumerate() {
        eprintln!(
            "| {} | {:.2} | {:.2} |",
            i + 1,
            active.as_secs_f64(),
            obeyed.as_secs_f64()
        );
    }
    for (active, _) in &runs {
        // The lease's time and one heartbeat period, plus the test's polling and HTTP.
        assert!(
            active.as_secs_f64() < takeover_s + 1.0,
            "took over after {active:?} (lease {takeover_s} s)"
        );
        assert!(active.as_secs_f64() >= takeover_s * 0.7, "{active:?}");
    }
    let last = pair.occs[1].occ().expect("occ");
    assert_eq!(last["fence"]["term"], 4, "{last}");
}

#[test]
fn a_frozen_active_is_shut_out_by_the_vehicle_and_steps_down_when_resumed() {
    let pair = Pair::start("occ-standby-freeze");
    let (a, b) = (&pair.occs[0], &pair.occs[1]);
    let (status, lease) = a.take_control("alice");
    assert_eq!(status, 200, "{lease}");
    let mode = format!(
        r#"{{"mode": "hold", "lease": "{}"}}"#,
        lease["lease"].as_str().unwrap()
    );
    assert_eq!(
        a.json("PUT", "/api/v1/vehicles/rov-1/mode", Some(&mode)).0,
        202
    );
    let (_, gate_before) = obeys(a).expect("status");
    signal("STOP", a.pid());
    until("occ-b takes over", Duration::from_secs(20), || {
        (b.role()? == "active").then_some(())
    });
    until("rov-1 obeys occ-b", Duration::from_secs(20), || {
        obeys(b).filter(|(o, _)| o["occ"] == "occ-b")
    });
    // A request sent to the frozen OCC waits in its socket and is served when it resumes: it
    // commands as occ-a term 1 if occ-a has not yet learnt that it was replaced.
    let port = a.http_port;
    let request = std::thread::spawn({
        let mode = mode.clone();
        move || {
            json(
                port,
                "PUT",
                "/api/v1/vehicles/rov-1/mode",
                TOKEN,
                Some(&mode),
            )
        }
    });
    std::thread::sleep(Duration::from_millis(300));
    signal("CONT", a.pid());
    let (status, answer) = request.join().expect("request");
    eprintln!("the resumed OCC answered {status}: {answer}");
    let stepped = until("occ-a steps down", Duration::from_secs(10), || {
        a.occ().filter(|o| o["role"] == "standby")
    });
    eprintln!("occ-a: {stepped}");
    let why = stepped["last_change"][1].as_str().unwrap_or("").to_string();
    assert!(
        why.contains("stepped down") && why.contains("occ-b"),
        "{why}"
    );
    // Whatever occ-a sent after it resumed, the vehicle executed none of it: either the vehicle
    // refused it (counted, worded in the gate's counters) or occ-a had stepped down and refused
    // the request itself, naming the active OCC.
    let (obeyed, gate) = until("rov-1's gate", Duration::from_secs(10), || {
        obeys(b).filter(|(o, _)| o["occ"] == "occ-b")
    });
    eprintln!("rov-1 obeys {obeyed}; gate before {gate_before}, after {gate}");
    let fenced = gate["rejected_fenced"].as_u64().unwrap_or(0);
    if status == 202 {
        let id = answer["command_id"].as_str().expect("id").to_string();
        wait(
            "the vehicle refused occ-a's command",
            Duration::from_secs(10),
            || obeys(b).filter(|(_, g)| g["rejected_fenced"].as_u64().unwrap_or(0) >= 1),
        );
        eprintln!("occ-a's command {id} refused by rov-1 (rejected_fenced)");
    } else {
        assert_eq!(status, 409, "{answer}");
        assert!(
            answer["error"].as_str().unwrap_or("").contains("occ-b"),
            "{answer}"
        );
        eprintln!("occ-a refused the request itself; rov-1 refused {fenced} fenced commands");
    }
    // One active OCC, and it stays so.
    for _ in 0..10 {
        let roles = (a.role(), b.role());
        assert_eq!(roles, (Some("standby".into()), Some("active".into())));
        std::thread::sleep(Duration::from_millis(200));
    }
    // The new active OCC commands rov-1 (the lease moved over with the takeover).
    let (status, answer) = b.json("PUT", "/api/v1/vehicles/rov-1/mode", Some(&mode));
    assert_eq!(status, 202, "{answer}");
}

#[test]
fn a_peer_with_another_secret_makes_nobody_step_down() {
    let pair = Pair::start("occ-standby-forged");
    // occ-z: an OCC with its own secret, active at term 1, whose fence (occ-z term 1) is above
    // occ-a's (occ-a term 1): believed, its heartbeats would make occ-a step down.
    let forged_data = pair.dir.join("occ-z");
    let made = sh(
        &format!("occ-server pair key --data {}", forged_data.display()),
        &pair.dir,
        &pair.path_env,
    )
    .output()
    .expect("pair key");
    assert!(made.status.success());
    let mut forger = Occ {
        id: "occ-z",
        data: forged_data,
        http_port: free_port(),
        process: None,
    };
    forger.start(&pair.ground.clone(), pair.vehicle_port, false);
    assert_eq!(forger.role().as_deref(), Some("active"));
    let refused = |o: &Occ| {
        o.occ().map_or(0, |v| {
            v["peer_messages"]["rejected_auth"].as_u64().unwrap_or(0)
        })
    };
    wait(
        "both refuse occ-z's messages",
        Duration::from_secs(10),
        || (refused(&pair.occs[0]) >= 5 && refused(&pair.occs[1]) >= 5).then_some(()),
    );
    std::thread::sleep(Duration::from_secs(2));
    let (a, b) = (
        pair.occs[0].occ().expect("a"),
        pair.occs[1].occ().expect("b"),
    );
    eprintln!("occ-a: {a}\nocc-b: {b}");
    assert_eq!(a["role"], "active");
    assert_eq!(b["role"], "standby");
    assert_eq!(b["active"], "occ-a");
    // Its only change of role is the claim it made at start.
    assert!(
        a["last_change"][1]
            .as_str()
            .is_some_and(|w| w.contains("started as the active OCC")),
        "{a}"
    );
    assert!(b["last_change"].is_null(), "{b}");
    // The standby keeps hearing the real active OCC.
    assert!(
        b["peer_last_heard_ago_s"].as_f64().unwrap_or(9.0) < 1.0,
        "{b}"
    );
    forger.process.take();
}
