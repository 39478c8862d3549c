//! Docs that work when pasted: every ```sh block of README.md and docs/*.md runs, in order per file,
//! in one bash session from a folder of the file's own, against real processes (how, and the only
//! things stood in for: `system_tests::pasted`). A file whose blocks start no server of their own
//! runs after `cargo run --release`, as the README says: the test starts that server first, in the
//! file's folder (data folder `./data`, its bundled vehicle rov-1 alive). A file that starts its
//! own (docs/deployment.md, docs/ecosystem.md) runs without one, as its reader has stopped it: they
//! hold the same ports.
//!
//! A block that cannot run here is marked in the doc, ```` ```sh not-run: REASON ```` (e.g.
//! ```` ```sh not-run: needs ROS 2 ````); the test lists each one with its reason in its output.
//! `curl` fails on an HTTP error, so a 415 or a 422 the reader would have seen fails the test, and
//! bash's trace names the command.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::pasted::{
    doc_files, occ_server_binary, run, script, sh_blocks, starts_its_own, Block, Folder, Ports,
};
use system_tests::{binary, wait_listed_alive, Started};

/// One file's examples (the latency experiment's quick preset, one seed, included).
const FILE_LIMIT: Duration = Duration::from_secs(240);
/// All of them: well under ten minutes on a shared 2-core machine.
const TOTAL_LIMIT: Duration = Duration::from_secs(480);

/// What `cargo run --release` starts, on the free ports, in `dir`.
fn the_running_server(ports: &Ports, dir: &std::path::Path) -> Started {
    let mut c = Command::new(occ_server_binary());
    for (flag, value) in ports.server_defaults() {
        c.arg(flag).arg(value);
    }
    c.current_dir(dir)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let server = Started::spawn(c, "[occ-server]");
    wait_listed_alive(ports.get(8080), "rov-1", Duration::from_secs(60));
    server
}

fn tail(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

#[test]
fn every_shell_example_of_the_docs_works_when_pasted() {
    // Built first (when stale), outside the time the examples take.
    let occ = occ_server_binary();
    let _ = binary("rov-agent");
    let started = Instant::now();
    let mut failures = Vec::new();
    let mut ran = Vec::new();
    for file in doc_files() {
        let blocks = sh_blocks(&file);
        for b in &blocks {
            if let Some(reason) = b.not_run() {
                eprintln!("not run here: {} `{}`: {reason}", b.place(), b.first_line());
            }
        }
        let runnable: Vec<Block> = blocks
            .into_iter()
            .filter(|b| b.not_run().is_none())
            .collect();
        if runnable.is_empty() {
            continue;
        }
        if started.elapsed() > TOTAL_LIMIT {
            failures.push(format!(
                "{file}: not run, the test's {TOTAL_LIMIT:?} are spent"
            ));
            continue;
        }
        let folder = Folder::new(&file);
        let ports = Ports::free();
        let _server =
            (!starts_its_own(&runnable)).then(|| the_running_server(&ports, &folder.work));
        let outcome = run(
            &script(&runnable, &ports, &occ, &folder.logs),
            &folder.work,
            FILE_LIMIT,
        );
        eprintln!(
            "{file}: {} blocks, {:.1} s, {}",
            runnable.len(),
            outcome.elapsed.as_secs_f64(),
            if outcome.success() { "ok" } else { "FAILED" }
        );
        ran.push((file.clone(), runnable.len()));
        if !outcome.success() {
            failures.push(format!(
                "{file}: {}; the trace names the command (its last lines):\n{}\n\
                 output (last lines):\n{}\nbackground commands:\n{}",
                outcome.status.map_or_else(
                    || format!("stopped after {FILE_LIMIT:?}"),
                    |s| s.to_string()
                ),
                tail(&outcome.stderr, 60),
                tail(&outcome.stdout, 30),
                tail(&folder.logs_text(), 60),
            ));
        }
    }
    eprintln!("all docs: {:.1} s", started.elapsed().as_secs_f64());
    // The examples the suite has always run are among them (a parser that found nothing would pass).
    for must in ["README.md", "docs/api.md", "docs/deployment.md"] {
        assert!(
            ran.iter().any(|(f, n)| f == must && *n > 0),
            "{must} has runnable ```sh blocks: {ran:?}"
        );
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// The README's API block is one of the blocks run, and runs against the server.
#[test]
fn the_readme_api_block_is_a_runnable_sh_block() {
    let readme = std::fs::read_to_string(system_tests::workspace_root().join("README.md"))
        .expect("README.md");
    let section = readme
        .split("\n## The API\n")
        .nth(1)
        .expect("a section \"## The API\"");
    let api = sh_blocks("README.md")
        .into_iter()
        .find(|b| section.contains(&b.text))
        .expect("a ```sh block in \"## The API\"");
    assert!(api.not_run().is_none(), "{}", api.place());
    assert!(api.text.contains("localhost:8080"), "{}", api.text);
}
