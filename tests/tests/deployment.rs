//! The split deployment of docs/deployment.md, run as the processes a user starts: the commands of
//! its "Split deployment" block, read from the file, with `occ-server` and `rov-agent` on the PATH
//! as the doc says, in a temporary folder. Two things are changed, and only these: the fixed ports
//! 8080 and 7448 become free loopback ports (other tests may run beside this one), and the vehicle
//! is started with the line `occ-server vehicles add` printed last, exactly as printed (the doc's
//! third line is that line with the machine's paths in words).
//!
//! Then, through the real HTTP API: the vehicle is listed as verified and a skill learned from the
//! bundled demonstrations executes to `succeeded`; a second vehicle provisioned while the server
//! runs but started with another key gets a failed command naming the cause within two
//! retransmission timeouts; revoking it makes commands to it a 409.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::{
    binary, command_state, forward, json, learn_and_execute_at_the_valve, sh,
    split_deployment_commands, wait, with_ports, Killed, SplitSetup,
};

const BUDGET: Duration = Duration::from_secs(240);

#[test]
fn the_documented_split_deployment_executes_a_skill_and_refuses_a_stranger() {
    let SplitSetup {
        agent_bin,
        path_env,
        dir,
        http_port,
        vehicle_port,
        ..
    } = SplitSetup::new("occ-split");
    // The budget counts from here: building the binaries (when stale) is not the deployment's time.
    let started = Instant::now();
    let ports = |l: &str| with_ports(l, http_port, vehicle_port);
    let lines = split_deployment_commands();
    assert_eq!(lines.len(), 3, "add, server, vehicle: {lines:?}");
    assert!(
        lines[0].starts_with("occ-server vehicles add rov-1"),
        "{}",
        lines[0]
    );
    assert!(lines[2].starts_with("rov-agent --id rov-1"), "{}", lines[2]);

    // 1. Provision (before the server: the doc's order). Its last line is the vehicle's command.
    let add = sh(&ports(&lines[0]), &dir, &path_env)
        .output()
        .expect("vehicles add");
    let printed = String::from_utf8_lossy(&add.stdout).to_string();
    assert!(
        add.status.success(),
        "vehicles add failed: {printed} {:?}",
        add.stderr
    );
    let start_vehicle = printed.lines().last().expect("a last line").to_string();
    let key_file = dir.join("occ-data/vehicles/rov-1.key");
    let key_file = std::fs::canonicalize(&key_file).expect("key file written");
    // The printed line is the doc's third line with this machine's paths in place of the words.
    let expected = lines[2]
        .replacen("rov-agent", &agent_bin.display().to_string(), 1)
        .replace(
            "\"$PWD/occ-data/vehicles/rov-1.key\"",
            &key_file.display().to_string(),
        );
    assert_eq!(start_vehicle, expected, "printed: {printed}");

    // 2. The server, as documented.
    let mut server = sh(&ports(&lines[1]), &dir, &path_env)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start occ-server");
    let out = forward(server.stdout.take().expect("stdout"), "[occ-server]");
    let _err = forward(server.stderr.take().expect("stderr"), "[occ-server]");
    let _server = Killed(server);
    let token = wait(
        "the server prints its token",
        Duration::from_secs(90),
        || {
            out.try_iter()
                .find_map(|l| l.strip_prefix("operator token: ").map(str::to_string))
        },
    );

    // 3. The vehicle, with the printed line (and the free port).
    let start_vehicle = ports(&start_vehicle);
    let mut vehicle = sh(&start_vehicle, &dir, &path_env)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start rov-agent");
    let _verr = forward(vehicle.stderr.take().expect("stderr"), "[rov-1]");
    let _vehicle = Killed(vehicle);
    let listed = wait("rov-1 listed and verified", Duration::from_secs(60), || {
        let (_, v) = json(http_port, "GET", "/api/v1/vehicles", &token, None);
        v.as_array()?
            .iter()
            .find(|v| v["id"] == "rov-1" && v["verified"] == true && v["status"].is_object())
            .cloned()
    });
    assert!(
        listed["auth"]["accepted"].as_u64().unwrap_or(0) > 0,
        "{listed}"
    );

    // 4. Learn from the bundled demonstrations and execute at the valve.
    let id = learn_and_execute_at_the_valve(http_port, &token);
    let done = wait("the skill finishes", Duration::from_secs(150), || {
        let c = command_state(http_port, &token, &id);
        matches!(
            c["state"].as_str(),
            Some("succeeded" | "failed" | "aborted")
        )
        .then_some(c)
    });
    assert_eq!(done["state"], "succeeded", "{done}");
    assert!(
        done["final_error"]["position_m"].as_f64().unwrap_or(1.0) < 0.01,
        "{done}"
    );

    // 5. rov-2 provisioned while the server runs, but started with another key.
    let add = sh(
        "occ-server vehicles add rov-2 --data ./occ-data",
        &dir,
        &path_env,
    )
    .output()
    .expect("vehicles add rov-2");
    assert!(add.status.success());
    let printed = String::from_utf8_lossy(&add.stdout).to_string();
    let last = printed.lines().last().expect("line");
    assert!(
        last.contains(&format!("tcp/127.0.0.1:{vehicle_port}")),
        "the running server's endpoint: {last}"
    );
    let wrong_key = dir.join("wrong.key");
    std::fs::write(&wrong_key, format!("{}\n", "ab".repeat(32))).expect("key");
    let impostor_line = last.replace(
        &std::fs::canonicalize(dir.join("occ-data/vehicles/rov-2.key"))
            .expect("rov-2 key")
            .display()
            .to_string(),
        &wrong_key.display().to_string(),
    );
    let impostor = sh(&format!("{impostor_line} --no-video"), &dir, &path_env)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start rov-2");
    let _impostor = Killed(impostor);
    wait(
        "rov-2 is seen (its status dropped)",
        Duration::from_secs(60),
        || {
            let (_, list) = json(http_port, "GET", "/api/v1/vehicles", &token, None);
            list.as_array()?
                .iter()
                .find(|v| v["id"] == "rov-2" && v["auth"]["bad_tag"].as_u64().unwrap_or(0) > 5)
                .map(|_| ())
        },
    );
    let (status, lease) = json(
        http_port,
        "POST",
        "/api/v1/vehicles/rov-2/control",
        &token,
        Some(r#"{"operator":"deployment test"}"#),
    );
    assert_eq!(status, 200, "{lease}");
    let body = serde_json::json!({"mode": "hold", "lease": lease["lease"]}).to_string();
    let body = body.as_str();
    let (status, accepted) = json(
        http_port,
        "PUT",
        "/api/v1/vehicles/rov-2/mode",
        &token,
        Some(body),
    );
    assert_eq!(status, 202, "{accepted}");
    let id = accepted["command_id"].as_str().expect("id").to_string();
    let sent = Instant::now();
    let failed = wait(
        "the command to rov-2 fails",
        Duration::from_secs(30),
        || {
            let c = command_state(http_port, &token, &id);
            (c["state"] != "sent").then_some(c)
        },
    );
    let took = sent.elapsed();
    eprintln!("rov-2 (another key): the command failed after {took:?}");
    assert_eq!(failed["state"], "failed", "{failed}");
    let reason = failed["reason"].as_str().unwrap_or_default();
    assert!(reason.contains("other credentials"), "{reason}");
    // Two retransmission timeouts: the initial RTO is 2 s, or less once round trips are measured.
    assert!(took < Duration::from_secs(5), "failed after {took:?}");

    // 6. Revoked: a 409 naming the cause.
    let revoke = sh(
        "occ-server vehicles revoke rov-2 --data ./occ-data",
        &dir,
        &path_env,
    )
    .output()
    .expect("revoke");
    assert!(revoke.status.success());
    let (status, err) = wait(
        "the revocation is picked up",
        Duration::from_secs(10),
        || {
            let r = json(
                http_port,
                "PUT",
                "/api/v1/vehicles/rov-2/mode",
                &token,
                Some(body),
            );
            (r.0 == 409).then_some(r)
        },
    );
    assert_eq!(status, 409);
    assert!(err.to_string().contains("revoked"), "{err}");
    let list = sh(
        "occ-server vehicles list --data ./occ-data",
        &dir,
        &path_env,
    )
    .output()
    .expect("vehicles list");
    let listed = String::from_utf8_lossy(&list.stdout);
    assert!(
        listed
            .lines()
            .any(|l| l.starts_with("rov-1") && l.contains("provisioned"))
            && listed
                .lines()
                .any(|l| l.starts_with("rov-2") && l.contains("revoked")),
        "{listed}"
    );
    assert!(started.elapsed() < BUDGET, "took {:?}", started.elapsed());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_vehicle_without_credentials_refuses_to_start_and_says_how_to_get_them() {
    let agent = binary("rov-agent");
    let out = Command::new(&agent)
        .args(["--id", "rov-9", "--connect", "tcp/127.0.0.1:9"])
        .output()
        .expect("run rov-agent");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no credentials for vehicle rov-9")
            && err.contains("occ-server vehicles add rov-9"),
        "{err}"
    );
}
