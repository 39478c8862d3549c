//! The README's API examples work when pasted: the block under "## The API" runs, exactly as
//! written, by bash against `occ-server` started the way `cargo run --release` starts it (from a
//! folder of its own, default data folder `./data`, its bundled vehicle). Only the port differs
//! (a free one for 8080). `curl` is made to fail on an HTTP error, so a 415 or a 422 that the
//! reader would have seen fails the test, naming the command.

use std::process::Command;
use std::time::Duration;
use system_tests::{free_port, http, occ_server, wait_listed_alive, workspace_root, Started};

/// The first ```sh block under `heading` in README.md.
fn readme_block(heading: &str) -> String {
    let readme = std::fs::read_to_string(workspace_root().join("README.md")).expect("README.md");
    let section = readme
        .split(heading)
        .nth(1)
        .unwrap_or_else(|| panic!("README.md has a section {heading:?}"));
    let block = section
        .split("```sh\n")
        .nth(1)
        .expect("a shell block in the section");
    block.split("```").next().unwrap_or_default().to_string()
}

#[test]
fn the_readme_api_examples_work_when_pasted() {
    let block = readme_block("\n## The API\n");
    assert!(block.contains("localhost:8080"), "{block}");
    let dir = std::env::temp_dir().join(format!("occ-readme-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let port = free_port();
    let mut server = occ_server(port);
    server.arg("--foxglove").arg("off").current_dir(&dir);
    let _server = Started::spawn(server, "[occ-server]");
    // What a reader does first: waits for the console URL and the vehicle.
    wait_listed_alive(port, "rov-1", Duration::from_secs(60));

    let script = format!(
        "set -euo pipefail\n\
         curl() {{ command curl --fail-with-body --max-time 60 \"$@\"; }}\n\
         {}",
        block.replace("localhost:8080", &format!("127.0.0.1:{port}"))
    );
    let run = Command::new("bash")
        .arg("-x")
        .arg("-c")
        .arg(&script)
        .current_dir(&dir)
        .output()
        .expect("run bash");
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        run.status.success(),
        "the README's API block failed ({}); the trace names the command:\n{stderr}\noutput:\n{stdout}",
        run.status
    );
    // Its last command set the link; the server holds it.
    let (_, link) = http(port, "GET", "/api/v1/link", None, None).expect("GET /link");
    assert!(link.contains("\"profile\":\"leo\""), "{link}");
    let _ = std::fs::remove_dir_all(&dir);
}
