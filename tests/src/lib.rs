//! Helpers shared by the end-to-end tests: the workspace, its release binaries, free loopback ports,
//! child processes that are killed when dropped, and a minimal HTTP/1.1 client (one request per
//! connection, `Connection: close`).

pub mod pasted;

use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The checkout the test runs in: cargo sets CARGO_MANIFEST_DIR for the test process, which stays
/// right when a binary built from another clone of the same sources is reused (the compile-time
/// value then names that clone, whose untracked web-console/node_modules may be gone).
pub fn workspace_root() -> PathBuf {
    let manifest = std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
    manifest
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// target/<profile>/ of this build: the test binary is target/<profile>/deps/console-<hash>.
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<exe>")
        .to_path_buf()
}

/// Newest modification time of any file under `dir` (recursively).
pub fn newest_mtime(dir: &Path) -> Option<std::time::SystemTime> {
    let mut newest = None;
    for entry in std::fs::read_dir(dir).ok()?.flatten() {
        let path = entry.path();
        let t = if path.is_dir() {
            newest_mtime(&path)
        } else {
            entry.metadata().ok().and_then(|m| m.modified().ok())
        };
        newest = newest.max(t);
    }
    newest
}

/// The release binary `name` of this workspace (occ-server, rov-agent). `cargo test --workspace`
/// has built it already (occ-server has integration tests, so cargo builds its binary with the
/// workspace's features); it is built here only when it is missing or older than the sources it is
/// made of (e.g. when only one test was asked for), with the workspace's selection so that CI does
/// not build the server a second time with another feature set.
pub fn binary(name: &str) -> PathBuf {
    let bin = profile_dir().join(name);
    let root = workspace_root();
    let sources = [
        "occ-server/src",
        "rov-agent/src",
        "shared/src",
        "web-console/assets",
        "web-console/src",
    ]
    .iter()
    .filter_map(|d| newest_mtime(&root.join(d)))
    .max();
    let built = std::fs::metadata(&bin).and_then(|m| m.modified()).ok();
    let fresh = matches!((built, sources), (Some(b), Some(s)) if b >= s);
    if !fresh {
        eprintln!(
            "building {name} ({})",
            if built.is_some() {
                "older than its sources"
            } else {
                "missing"
            }
        );
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            // The workspace selection, as `cargo test --workspace` builds it: `-p occ-server` would
            // unify other features and rebuild zenoh (minutes).
            .args(["build", "--release", "--workspace", "--bins"])
            .current_dir(&root)
            .status()
            .expect("run cargo build");
        assert!(status.success(), "building {name} failed");
    }
    assert!(bin.exists(), "{name} binary not found at {}", bin.display());
    bin
}

pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .expect("bind a free port")
        .local_addr()
        .expect("addr")
        .port()
}

pub fn http_get_status(port: u16, path: &str) -> Option<u16> {
    let mut stream =
        TcpStream::connect_timeout(&([127, 0, 0, 1], port).into(), Duration::from_millis(500))
            .ok()?;
    stream.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
    write!(
        stream,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut head = [0u8; 64];
    let n = stream.read(&mut head).ok()?;
    let line = String::from_utf8_lossy(&head[..n]);
    line.split_whitespace().nth(1)?.parse().ok()
}

/// A child process killed and reaped when dropped (a failing test leaves nothing running).
pub struct Killed(pub Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `occ-server` with its bundled vehicle and every listener on loopback: HTTP on `http_port`, the
/// vehicle and ground zenoh networks on free ports; output piped for [`Started`]. Callers add the
/// rest (data folder, token, Foxglove).
pub fn occ_server(http_port: u16) -> Command {
    occ_server_on(http_port, free_port(), free_port())
}

/// The flags most tests start `occ-server` with: its data folder, the operator token, no telemetry
/// recording, and Foxglove live at `foxglove` (`off`, or an address).
pub fn test_flags<'c>(
    c: &'c mut Command,
    data: &Path,
    token: &str,
    foxglove: &str,
) -> &'c mut Command {
    c.arg("--data")
        .arg(data)
        .arg("--token")
        .arg(token)
        .arg("--no-record")
        .arg("--foxglove")
        .arg(foxglove)
}

/// [`occ_server`] with its vehicle and ground networks on the ports given.
pub fn occ_server_on(http_port: u16, vehicle_port: u16, ground_port: u16) -> Command {
    let mut c = Command::new(binary("occ-server"));
    c.arg("--http")
        .arg(format!("127.0.0.1:{http_port}"))
        .arg("--vehicle-listen")
        .arg(format!("tcp/127.0.0.1:{vehicle_port}"))
        .arg("--ground-listen")
        .arg(format!("tcp/127.0.0.1:{ground_port}"))
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    c
}

/// A process started with piped output: its lines forwarded to the test's output with a prefix
/// (stdout's also kept in `out`); killed and reaped when dropped.
pub struct Started {
    pub child: Killed,
    pub out: mpsc::Receiver<String>,
    _err: mpsc::Receiver<String>,
}

impl Started {
    pub fn spawn(mut command: Command, prefix: &'static str) -> Self {
        let mut child = command
            .spawn()
            .unwrap_or_else(|e| panic!("start {prefix}: {e}"));
        let out = forward(child.stdout.take().expect("piped stdout"), prefix);
        let _err = forward(child.stderr.take().expect("piped stderr"), prefix);
        Self {
            child: Killed(child),
            out,
            _err,
        }
    }
}

/// Waits until `GET /api/v1/vehicles` lists `vehicle` alive.
pub fn wait_listed_alive(port: u16, vehicle: &str, limit: Duration) {
    wait(&format!("{vehicle} listed alive"), limit, || {
        let (status, body) = http(port, "GET", "/api/v1/vehicles", None, None)?;
        let vehicles: Value = serde_json::from_str(&body).ok()?;
        let alive = vehicles
            .as_array()?
            .iter()
            .any(|v| v["id"] == vehicle && v["alive"] == true);
        (status == 200 && alive).then_some(())
    });
}

/// Forwards a child's output to this test's output with a prefix, and keeps the last lines.
pub fn forward(reader: impl Read + Send + 'static, prefix: &'static str) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(reader).lines().map_while(Result::ok) {
            eprintln!("{prefix} {line}");
            let _ = tx.send(line);
        }
    });
    rx
}

/// One HTTP request to 127.0.0.1:`port`: (status, body). `None` when the server cannot be reached.
pub fn http(
    port: u16,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> Option<(u16, String)> {
    let mut stream =
        TcpStream::connect_timeout(&([127, 0, 0, 1], port).into(), Duration::from_secs(2)).ok()?;
    stream
        .set_read_timeout(Some(Duration::from_secs(60)))
        .ok()?;
    let auth = token.map_or_else(String::new, |t| format!("Authorization: Bearer {t}\r\n"));
    let body = body.unwrap_or("");
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n{auth}\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .ok()?;
    let mut raw = Vec::new();
    stream.read_to_end(&mut raw).ok()?;
    let text = String::from_utf8_lossy(&raw);
    let (head, rest) = text.split_once("\r\n\r\n")?;
    let status = head.split_whitespace().nth(1)?.parse().ok()?;
    let chunked = head.lines().any(|l| {
        l.to_ascii_lowercase()
            .starts_with("transfer-encoding: chunked")
    });
    Some((
        status,
        if chunked {
            dechunk(rest)
        } else {
            rest.to_string()
        },
    ))
}

fn dechunk(mut rest: &str) -> String {
    let mut out = String::new();
    while let Some((size, tail)) = rest.split_once("\r\n") {
        let Ok(n) = usize::from_str_radix(size.trim(), 16) else {
            break;
        };
        if n == 0 || tail.len() < n {
            break;
        }
        out.push_str(&tail[..n]);
        rest = tail[n..].trim_start_matches("\r\n");
    }
    out
}

/// The commands of docs/deployment.md's split-deployment block, one per line.
pub fn split_deployment_commands() -> Vec<String> {
    let doc = std::fs::read_to_string(workspace_root().join("docs/deployment.md")).expect("doc");
    let section = doc
        .split("## Split deployment")
        .nth(1)
        .expect("a split deployment section");
    let blocks: Vec<&str> = section.split("```sh\n").skip(1).collect();
    // The first block builds and sets PATH; the second runs the deployment.
    let block = blocks.get(1).expect("the deployment block");
    let block = block.split("```").next().unwrap_or_default();
    block
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(str::to_string)
        .collect()
}

/// `line` run by `sh -c` in `dir` with `PATH` set to `path_env` (a command exactly as a user types it).
pub fn sh(line: &str, dir: &Path, path_env: &str) -> Command {
    let mut c = Command::new("sh");
    c.arg("-c")
        .arg(format!("exec {line}"))
        .current_dir(dir)
        .env("PATH", path_env)
        .env("RUST_LOG", "warn");
    c
}

/// Runs an `occ-server vehicles add ...` line as typed and returns the vehicle's command line it
/// prints last (the one the operator copies to the vehicle).
pub fn add_vehicle(line: &str, dir: &Path, path_env: &str) -> String {
    let add = sh(line, dir, path_env).output().expect("vehicles add");
    assert!(add.status.success(), "{add:?}");
    String::from_utf8_lossy(&add.stdout)
        .lines()
        .last()
        .expect("the vehicle's line")
        .to_string()
}

/// One API request with the operator token: (status, JSON body or the text as a JSON string).
pub fn json(port: u16, method: &str, path: &str, token: &str, body: Option<&str>) -> (u16, Value) {
    let (status, text) = http(port, method, path, Some(token), body)
        .unwrap_or_else(|| panic!("{method} {path}: no answer"));
    (
        status,
        serde_json::from_str(&text).unwrap_or(Value::String(text)),
    )
}

/// Polls `f` every 250 ms until it returns something; fails the test after `limit`.
pub fn wait<T>(what: &str, limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < limit, "timed out after {limit:?}: {what}");
        std::thread::sleep(Duration::from_millis(250));
    }
}

/// `GET /api/v1/commands/{id}`.
pub fn command_state(port: u16, token: &str, id: &str) -> Value {
    json(port, "GET", &format!("/api/v1/commands/{id}"), token, None).1
}

/// Learns a UDMP skill from the bundled demonstrations through the API; returns its id.
pub fn learn_from_the_bundled_demonstrations(port: u16, token: &str) -> String {
    let (_, demos) = json(port, "GET", "/api/v1/demonstrations", token, None);
    let ids: Vec<Value> = demos
        .as_array()
        .expect("demonstrations")
        .iter()
        .filter(|d| d["source"] == "bundled")
        .map(|d| d["id"].clone())
        .collect();
    assert!(ids.len() >= 3, "{demos}");
    let learn = serde_json::json!({"name": "grip", "demonstrations": ids, "method": "udmp"});
    let (status, skill) = json(
        port,
        "POST",
        "/api/v1/skills",
        token,
        Some(&learn.to_string()),
    );
    assert_eq!(status, 201, "{skill}");
    skill["id"].as_str().expect("skill id").to_string()
}

/// Executes `skill` at the scene's valve on rov-1; returns the accepted command's id.
pub fn execute_at_the_valve(port: u16, token: &str, skill: &str) -> String {
    let (_, scene) = json(port, "GET", "/api/v1/scene", token, None);
    let execute = serde_json::json!({"skill": skill, "target": scene["valve"]});
    let (status, accepted) = json(
        port,
        "POST",
        "/api/v1/vehicles/rov-1/execute",
        token,
        Some(&execute.to_string()),
    );
    assert_eq!(status, 202, "{accepted}");
    accepted["command_id"]
        .as_str()
        .expect("command id")
        .to_string()
}

/// Learns a UDMP skill from the bundled demonstrations through the API and executes it at the
/// scene's valve on rov-1; returns the accepted command's id.
pub fn learn_and_execute_at_the_valve(port: u16, token: &str) -> String {
    let skill = learn_from_the_bundled_demonstrations(port, token);
    execute_at_the_valve(port, token, &skill)
}

/// What a split-deployment test starts from: both release binaries (on `path_env`'s PATH), a fresh
/// folder, and two free loopback ports standing in for the doc's 8080 (HTTP) and 7448 (vehicles).
pub struct SplitSetup {
    pub server_bin: PathBuf,
    pub agent_bin: PathBuf,
    pub path_env: String,
    pub dir: PathBuf,
    pub http_port: u16,
    pub vehicle_port: u16,
}

impl SplitSetup {
    /// `name` names the folder under the system's temporary folder (with this process's id).
    pub fn new(name: &str) -> Self {
        let server_bin = binary("occ-server");
        let agent_bin = binary("rov-agent");
        assert_eq!(server_bin.parent(), agent_bin.parent());
        let bin_dir = server_bin.parent().expect("bin dir").display().to_string();
        let path_env = format!("{bin_dir}:{}", std::env::var("PATH").unwrap_or_default());
        let dir = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Self {
            server_bin,
            agent_bin,
            path_env,
            dir,
            http_port: free_port(),
            vehicle_port: free_port(),
        }
    }
}

/// A documented command line with the free ports in place of 8080 and 7448.
pub fn with_ports(line: &str, http_port: u16, vehicle_port: u16) -> String {
    line.replace("127.0.0.1:8080", &format!("127.0.0.1:{http_port}"))
        .replace("127.0.0.1:7448", &format!("127.0.0.1:{vehicle_port}"))
}

/// A missing tool of the console's browser tests: fails with the one command that installs
/// everything, unless the developer's opt-out `OCC_SKIP_CONSOLE_E2E=1` is set outside CI; then the
/// SKIPPED line is written past the test harness's capture, so that it shows in the run's output
/// even though the test reports "ok".
pub fn fail_or_opt_out(msg: &str) {
    let opt_out = std::env::var("OCC_SKIP_CONSOLE_E2E").is_ok_and(|v| v == "1");
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    if opt_out && !ci {
        let _ = writeln!(
            std::io::stderr(),
            "\n!!!!!!!! SKIPPED (developer opt-out OCC_SKIP_CONSOLE_E2E=1): {msg} !!!!!!!!\n"
        );
        return;
    }
    panic!(
        "{msg}. Run ./test.sh (the README's test command): it installs them, then runs the tests"
    );
}

/// What the console's browser tests need and this machine lacks: node, Debian's chromium, and
/// playwright-core in `console_dir` (web-console/).
pub fn missing_browser_tools(console_dir: &Path) -> Vec<String> {
    let mut missing = Vec::new();
    if Command::new("node")
        .arg("--version")
        .output()
        .map(|o| !o.status.success())
        .unwrap_or(true)
    {
        missing.push("node".to_string());
    }
    let chromium = std::env::var("CHROMIUM").unwrap_or_else(|_| "/usr/bin/chromium".into());
    if !Path::new(&chromium).exists() {
        missing.push(format!("{chromium} (apt-get install -y chromium)"));
    }
    if !console_dir.join("node_modules/playwright-core").exists() {
        missing
            .push("web-console/node_modules/playwright-core (npm ci in web-console/)".to_string());
    }
    missing
}
