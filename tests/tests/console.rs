//! End-to-end test of the web console: the real all-in-one `occ-server` (HTTP on a free loopback
//! port, a temporary data folder, a known token, its own bundled simulated ROV) driven by headless
//! Chromium through `web-console/e2e/console.e2e.mjs` (playwright-core with Debian's chromium).
//!
//! The script checks: the page loads without console errors; live status updates appear; recording a
//! demonstration through the page works; replaying the vehicle's telemetry recording of that flying
//! from the Replay tab moves the 3D view's vehicle and the slider, seeking changes the status shown,
//! and back to live ends it; learning shows the plots and the error table; executing at the clicked
//! valve ends with "succeeded" on screen; an API error is shown in words; a ROS 2
//! vehicle publishing its pose on the vehicle network is drawn where it says and listed watch only. Screenshots of
//! the main views go to `<target>/console-screenshots/`.
//!
//! Needs `node`, `/usr/bin/chromium` and `npm ci` in `web-console/`, all installed by `./test.sh` (the
//! README's test command, which CI runs). When one is missing the tests fail and name that command.
//! `OCC_SKIP_CONSOLE_E2E=1` is a developer's opt-out on a machine without them, which CI never sets
//! (it is ignored under `CI=true`): the tests then skip with a SKIPPED line in the run's output.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::{
    binary, fail_or_opt_out, forward, free_port, http_get_status, missing_browser_tools,
    profile_dir, workspace_root, Killed,
};

const TOKEN: &str = "console-e2e-token";
/// The ROS 2 vehicle the script expects to see drawn.
const ROS2_VEHICLE: &str = "auv_3";
/// Whole-run budget for the browser script (it has its own, slightly shorter, watchdog).
const SCRIPT_BUDGET: Duration = Duration::from_secs(300);
const SERVER_START_BUDGET: Duration = Duration::from_secs(90);

#[test]
fn console_end_to_end_in_headless_chromium() {
    let root = workspace_root();
    let console_dir = root.join("web-console");
    let missing = missing_browser_tools(&console_dir);
    if !missing.is_empty() {
        // A skip that reports "ok" hid a real failure once (the tools were looked up under another
        // clone's path): missing tools fail the test unless the skip is asked for by name.
        fail_or_opt_out(&format!(
            "console end-to-end test cannot run: missing {}",
            missing.join(", ")
        ));
        return;
    }

    let bin = binary("occ-server");
    let data = std::env::temp_dir().join(format!("occ-console-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&data);
    std::fs::create_dir_all(&data).expect("create data dir");
    let http_port = free_port();
    let vehicle_port = free_port();
    let ground_port = free_port();
    let mut server = Command::new(&bin)
        .arg("--http")
        .arg(format!("127.0.0.1:{http_port}"))
        .arg("--data")
        .arg(&data)
        .arg("--token")
        .arg(TOKEN)
        .arg("--vehicle-listen")
        .arg(format!("tcp/127.0.0.1:{vehicle_port}"))
        .arg("--ground-listen")
        .arg(format!("tcp/127.0.0.1:{ground_port}"))
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start occ-server");
    let _server_out = forward(server.stdout.take().expect("stdout"), "[occ-server]");
    let _server_err = forward(server.stderr.take().expect("stderr"), "[occ-server]");
    let mut server = Killed(server);

    let start = Instant::now();
    loop {
        if http_get_status(http_port, "/api/v1/health") == Some(200) {
            break;
        }
        if let Ok(Some(status)) = server.0.try_wait() {
            panic!("occ-server exited before it served /api/v1/health: {status}");
        }
        assert!(
            start.elapsed() < SERVER_START_BUDGET,
            "occ-server did not answer /api/v1/health within {SERVER_START_BUDGET:?}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    eprintln!(
        "occ-server up on 127.0.0.1:{http_port} after {:.1} s",
        start.elapsed().as_secs_f64()
    );

    let shots = profile_dir()
        .parent()
        .unwrap_or(&root)
        .join("console-screenshots");
    let demo_file = root.join("examples/valve-grip-demos.json");
    // A ROS 2 vehicle on the vehicle network (tests/ros2_client.py: eclipse-zenoh and rosbags),
    // which the script finds drawn and listed watch only.
    let python = std::env::var("UDMP_PYTHON").unwrap_or_else(|_| "python3".into());
    let _ros2_vehicle = Killed(
        Command::new(&python)
            .arg(root.join("tests/ros2_client.py"))
            .arg("publish")
            .arg(format!("tcp/127.0.0.1:{vehicle_port}"))
            .args([ROS2_VEHICLE, "6", "-3", "92"])
            .args(["--seconds", &SCRIPT_BUDGET.as_secs().to_string()])
            .spawn()
            .expect("start tests/ros2_client.py"),
    );
    let mut node = Command::new("node");
    node.arg("e2e/console.e2e.mjs")
        .current_dir(&console_dir)
        .env("OCC_URL", format!("http://127.0.0.1:{http_port}"))
        .env("OCC_TOKEN", TOKEN)
        .env("OCC_ROS2_VEHICLE", ROS2_VEHICLE)
        .env("OCC_ROS2_POSITION", "[6, -3, 92]")
        .env("SCREENSHOT_DIR", &shots)
        .env(
            "OCC_E2E_TIMEOUT_S",
            (SCRIPT_BUDGET.as_secs() - 10).to_string(),
        )
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if demo_file.exists() {
        node.env("OCC_DEMO_FILE", &demo_file);
    }
    let mut node = Killed(node.spawn().expect("start node"));
    let out = forward(node.0.stdout.take().expect("stdout"), "[console-e2e]");
    let _err = forward(
        node.0.stderr.take().expect("stderr"),
        "[console-e2e stderr]",
    );

    let start = Instant::now();
    let status = loop {
        if let Some(status) = node.0.try_wait().expect("wait for node") {
            break status;
        }
        assert!(
            start.elapsed() < SCRIPT_BUDGET,
            "the browser script did not finish within {SCRIPT_BUDGET:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    // Give the output threads a moment to drain the pipes.
    std::thread::sleep(Duration::from_millis(200));
    let lines: Vec<String> = out.try_iter().collect();
    let verdict = lines
        .iter()
        .rev()
        .find(|l| l.starts_with("PASS") || l.starts_with("FAIL"))
        .cloned();
    drop(server);
    let _ = std::fs::remove_dir_all(&data);
    assert!(
        status.success(),
        "console end-to-end failed: {}",
        verdict.unwrap_or_else(|| format!("node exited {status}"))
    );
    assert_eq!(verdict.as_deref(), Some("PASS: console end-to-end"));
    eprintln!("screenshots in {}", shots.display());
}

/// The page's own frame maths (world target -> arm-base goal, base frame from a status, roll/pitch/yaw)
/// against closed forms, and the vendored three.js against web-console/package.json, with node's
/// test runner on web-console/test/.
#[test]
fn console_frame_maths_match_closed_forms() {
    let console_dir = workspace_root().join("web-console");
    if Command::new("node")
        .arg("--version")
        .output()
        .map(|o| !o.status.success())
        .unwrap_or(true)
    {
        fail_or_opt_out("console frame maths test cannot run: missing node");
        return;
    }
    let out = Command::new("node")
        .args(["--test", "test/"])
        .current_dir(&console_dir)
        .output()
        .expect("run node --test");
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{text}");
    assert!(
        out.status.success(),
        "node --test failed:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("# fail 0"), "{text}");
}
