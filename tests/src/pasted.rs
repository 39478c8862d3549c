//! The docs' shell examples, run as a reader pastes them: every ```sh block of a file, in order, in
//! one bash session (`set -euo pipefail`; `curl` fails on an HTTP error), from a folder of their
//! own. What the reader has and the test cannot have the same way is stood in for, and only that:
//!
//! - the fixed ports of the docs (8080, 7448, 7449, 8765, 9000) become free loopback ports, so that
//!   the test can run beside other tests and servers;
//! - `cargo run --release [-- ARGS]` runs the release `occ-server` that cargo would run, and
//!   `cargo build ...` runs nothing (the test's binaries are that build); `CARGO_TARGET_DIR` names
//!   the folder they are in, so `${CARGO_TARGET_DIR:-$PWD/target}/release` finds them;
//! - a command that runs until stopped (`cargo run --release`, `occ-server` with no subcommand or
//!   `serve`, `rov-agent` with no subcommand), which the reader starts in a terminal of its own,
//!   runs in the background, and so does `occ-server link` (the link emulator alone); the script
//!   goes on once it has printed its start-up line (`occ-server`: "OCC console:", `occ-server
//!   link`: "vehicle network: ", `rov-agent`: ": joined ") and, when its comment says
//!   `prints "TEXT"`, TEXT as well. At the end of its block it is stopped with Ctrl-C (SIGINT), as
//!   the reader stops it before going on, and must then exit, with status 0, within 30 s;
//! - the project files the docs read (`examples/`) are copied into the folder.
//!
//! A runnable block may run no other `cargo` command and name no folder of the host (`/var/`,
//! `/etc/`, ...: [`HOST_PATHS`]): the test refuses it before running anything of its file.
//!
//! A block that cannot run here says so in its info string: ```` ```sh not-run: REASON ````, e.g.
//! ```` ```sh not-run: needs ROS 2 ````. Any other word after `sh` fails the test (a misspelt
//! marker must not make a block silently runnable or silently skipped), and so does a shell
//! example fenced ```` ```bash ````, ```` ```shell ````, ```` ```console ```` or ```` ```zsh ````.
//! Blocks fenced with a bare ```` ``` ```` are output, synopses and diagrams, never run.

use crate::{binary, profile_dir, workspace_root};
use std::io::Read;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The info-string marker of a block that cannot run here; the reason follows it.
pub const NOT_RUN: &str = "not-run:";

/// The ports the docs name, each replaced by a free one.
pub const DOC_PORTS: [u16; 5] = [8080, 7448, 7449, 8765, 9000];

/// Folders of a real host that a runnable example must not write to (or read from): the test
/// refuses a runnable block that names one.
pub const HOST_PATHS: [&str; 7] = [
    "/var/", "/etc/", "/usr/", "/opt/", "/srv/", "/home/", "/root/",
];

/// The project files the docs' examples read, copied into the folder they run in.
pub const PROJECT_FILES: [&str; 1] = ["examples"];

/// One fenced ```sh block.
#[derive(Debug, Clone)]
pub struct Block {
    /// The file, relative to the workspace root.
    pub file: String,
    /// The line of the opening fence (1-based).
    pub line: usize,
    /// The info string after `sh` (empty, or `not-run: REASON`).
    pub info: String,
    pub text: String,
}

impl Block {
    /// Why the block is not run here, if it is marked so.
    pub fn not_run(&self) -> Option<&str> {
        self.info.strip_prefix(NOT_RUN).map(str::trim)
    }

    pub fn first_line(&self) -> &str {
        self.text.lines().next().unwrap_or_default()
    }

    pub fn place(&self) -> String {
        format!("{}:{}", self.file, self.line)
    }
}

/// README.md, then docs/*.md in name order.
pub fn doc_files() -> Vec<String> {
    let mut docs: Vec<String> = std::fs::read_dir(workspace_root().join("docs"))
        .expect("docs/")
        .flatten()
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|n| n.ends_with(".md"))
        .map(|n| format!("docs/{n}"))
        .collect();
    docs.sort();
    let mut files = vec!["README.md".to_string()];
    files.extend(docs);
    files
}

/// Every ```sh block of `file` (relative to the workspace root), in order. Panics on an info string
/// other than `sh` or `sh not-run: REASON`, and on an unclosed fence.
pub fn sh_blocks(file: &str) -> Vec<Block> {
    let text = std::fs::read_to_string(workspace_root().join(file))
        .unwrap_or_else(|e| panic!("read {file}: {e}"));
    parse_sh_blocks(file, &text)
}

/// The ```sh blocks of `text`, the contents of `file` (see [`sh_blocks`]).
pub fn parse_sh_blocks(file: &str, text: &str) -> Vec<Block> {
    let mut blocks = Vec::new();
    let mut open: Option<(usize, Option<String>, String)> = None;
    for (i, line) in text.lines().enumerate() {
        let fence = line.trim_start().starts_with("```");
        match &mut open {
            None if fence => {
                let info = line.trim_start().trim_start_matches('`').trim();
                let (lang, rest) = info.split_once(' ').unwrap_or((info, ""));
                assert!(
                    !["bash", "shell", "console", "zsh"].contains(&lang),
                    "{file}:{}: shell examples are fenced ```sh (run by the docs test, or marked \
                     `sh {NOT_RUN} REASON`), not ```{lang}",
                    i + 1
                );
                let sh = (lang == "sh").then(|| rest.trim().to_string());
                if let Some(rest) = &sh {
                    let reason = rest.strip_prefix(NOT_RUN).map(str::trim);
                    assert!(
                        rest.is_empty() || reason.is_some_and(|r| !r.is_empty()),
                        "{file}:{}: a ```sh block's info string is `sh` or `sh {NOT_RUN} REASON`, \
                         not `{info}`",
                        i + 1
                    );
                }
                open = Some((i + 1, sh, String::new()));
            }
            Some((start, sh, body)) => {
                if fence {
                    if let Some(info) = sh.take() {
                        blocks.push(Block {
                            file: file.to_string(),
                            line: *start,
                            info,
                            text: std::mem::take(body),
                        });
                    }
                    open = None;
                } else {
                    body.push_str(line);
                    body.push('\n');
                }
            }
            None => {}
        }
    }
    assert!(open.is_none(), "{file}: a fence is not closed");
    blocks
}

/// The docs' ports and the free loopback ports that stand in for them.
#[derive(Debug, Clone)]
pub struct Ports(Vec<(u16, u16)>);

impl Ports {
    pub fn free() -> Self {
        Self(DOC_PORTS.iter().map(|&p| (p, crate::free_port())).collect())
    }

    /// The free port that stands in for the docs' `port`.
    pub fn get(&self, port: u16) -> u16 {
        self.0
            .iter()
            .find(|(doc, _)| *doc == port)
            .map(|(_, free)| *free)
            .unwrap_or_else(|| panic!("{port} is not one of the docs' ports"))
    }

    /// `text` with every `localhost:PORT` and `127.0.0.1:PORT` of the docs on its free port.
    pub fn apply(&self, text: &str) -> String {
        let mut text = text.to_string();
        for (doc, free) in &self.0 {
            for host in ["localhost", "127.0.0.1"] {
                text = text.replace(&format!("{host}:{doc}"), &format!("127.0.0.1:{free}"));
            }
        }
        text
    }

    /// The flags that put `occ-server`'s listeners where `cargo run --release` puts them, on the
    /// free ports.
    pub fn server_defaults(&self) -> Vec<(&'static str, String)> {
        vec![
            ("--http", format!("127.0.0.1:{}", self.get(8080))),
            (
                "--vehicle-listen",
                format!("tcp/127.0.0.1:{}", self.get(7448)),
            ),
            (
                "--ground-listen",
                format!("tcp/127.0.0.1:{}", self.get(7449)),
            ),
            ("--foxglove", format!("127.0.0.1:{}", self.get(8765))),
        ]
    }
}

/// `s` quoted for bash.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// `line` with a leading `cargo run --release [--]` made the `occ-server` it runs.
fn as_cargo_runs(line: &str, occ_server: &Path) -> String {
    let occ = occ_server.display().to_string();
    for run in ["cargo run --release -- ", "cargo run --release"] {
        if let Some(rest) = line.strip_prefix(run) {
            if rest.is_empty() || rest.starts_with([' ', '\t']) || run.ends_with(' ') {
                return format!("{occ} {}", rest.trim_start())
                    .trim_end()
                    .to_string();
            }
        }
    }
    line.to_string()
}

/// The program of a command that runs until stopped (`occ-server` serving, `rov-agent`).
fn long_running(line: &str) -> Option<&'static str> {
    let words: Vec<&str> = line
        .split_whitespace()
        .take_while(|w| !w.starts_with('#'))
        .collect();
    let (program, rest) = words.split_first()?;
    let next = rest.first();
    match Path::new(program).file_name()?.to_str()? {
        "occ-server" if next.is_none_or(|w| w.starts_with('-') || *w == "serve") => {
            Some("occ-server")
        }
        "occ-server" if next.is_some_and(|w| *w == "link") => Some("occ-server-link"),
        "rov-agent" if next.is_some_and(|w| w.starts_with('-')) => Some("rov-agent"),
        _ => None,
    }
}

/// What a line's comment says it prints: `# ... prints "TEXT"`.
fn says_it_prints(line: &str) -> Option<String> {
    let comment = line.split_once(" #")?.1;
    let text = comment.split_once("prints \"")?.1;
    Some(text.split_once('"')?.0.to_string())
}

/// The bash script that runs `blocks` (already freed of not-run ones) in order: the helpers, then
/// each block with its long-running commands started in the background and stopped at its end.
/// `logs` is where those commands' output goes.
pub fn script(blocks: &[Block], ports: &Ports, occ_server: &Path, logs: &Path) -> String {
    let mut s = String::from(PREAMBLE);
    let mut started = 0;
    for b in blocks {
        assert!(b.not_run().is_none(), "{}: not to be run", b.place());
        for host_path in HOST_PATHS {
            assert!(
                !b.text.contains(host_path),
                "{}: a runnable block names {host_path}..., outside the folder the test gives it; \
                 run it in a folder of its own, or mark it `sh {NOT_RUN} REASON`",
                b.place()
            );
        }
        s.push_str(&format!(": {}\n", quote(&format!("== {} ==", b.place()))));
        let text = ports.apply(&b.text);
        let mut lines = text.lines();
        while let Some(first) = lines.next() {
            // A logical line: continued by a trailing backslash.
            let mut line = first.to_string();
            while line.ends_with('\\') {
                let Some(next) = lines.next() else { break };
                line.push('\n');
                line.push_str(next);
            }
            // Lines within a quoted string keep their indentation; a command is read without it.
            let trimmed = as_cargo_runs(line.trim_start(), occ_server);
            if trimmed != line.trim_start() {
                line = trimmed.clone();
            }
            if let Some(program) = long_running(&trimmed) {
                let mut command = line.clone();
                if program == "occ-server" {
                    // The listeners cargo run --release opens by default, on the free ports.
                    let occ = command
                        .split_whitespace()
                        .next()
                        .expect("a program")
                        .to_string();
                    let given: Vec<String> =
                        command.split_whitespace().map(str::to_string).collect();
                    let defaults: String = ports
                        .server_defaults()
                        .into_iter()
                        .filter(|(flag, _)| !given.iter().any(|w| w == flag))
                        .map(|(flag, value)| format!(" {flag} {value}"))
                        .collect();
                    command = command.replacen(&occ, &format!("{occ}{defaults}"), 1);
                }
                let mut ready = vec![match program {
                    "occ-server" => "OCC console: ".to_string(),
                    "occ-server-link" => "vehicle network: ".to_string(),
                    _ => ": joined ".to_string(),
                }];
                ready.extend(says_it_prints(&line));
                started += 1;
                let log = logs.join(format!("{started}-{program}.log"));
                let ready: Vec<String> = ready.iter().map(|r| quote(r)).collect();
                s.push_str(&format!(
                    "__started {} {} -- {command}\n",
                    quote(&log.display().to_string()),
                    ready.join(" ")
                ));
            } else if trimmed.starts_with("cargo build") {
                s.push_str(&format!(": built by the test: {line}\n"));
            } else {
                assert!(
                    !trimmed.starts_with("cargo "),
                    "{}: the test runs no `{}`; mark the block `sh {NOT_RUN} REASON`",
                    b.place(),
                    trimmed.lines().next().unwrap_or_default()
                );
                s.push_str(&line);
                s.push('\n');
            }
        }
        s.push_str("__stop\n");
    }
    s
}

/// Helpers every script starts with (`__started`, `__stop`), tracing on for the docs' commands.
const PREAMBLE: &str = r#"set -euo pipefail
# As the reader's curl, but an HTTP error fails the script, naming the command, and nothing hangs.
curl() { command curl --fail-with-body --max-time 60 --no-progress-meter "$@"; }
__pids=()
# __started LOG READY... -- COMMAND: COMMAND in the background, until it has printed every READY.
__started() {
  { set +x; } 2>/dev/null
  local log=$1 r t=0 pid
  shift
  local ready=()
  while [ "$1" != "--" ]; do ready+=("$1"); shift; done
  shift
  echo "+ $* (in the background, output in $log)" >&2
  : >"$log"
  "$@" >"$log" 2>&1 &
  pid=$!
  __pids+=("$pid")
  for r in "${ready[@]}"; do
    until grep -qF -- "$r" "$log"; do
      if ! kill -0 "$pid" 2>/dev/null; then
        echo "it ended before printing '$r':" >&2; cat "$log" >&2; return 1
      fi
      if [ "$t" -ge 900 ]; then
        echo "it did not print '$r' within 90 s:" >&2; cat "$log" >&2; return 1
      fi
      sleep 0.1; t=$((t + 1))
    done
  done
  set -x
}
# __stop: Ctrl-C for what the block started, last first; each must exit, with 0, within 30 s.
__stop() {
  { set +x; } 2>/dev/null
  local i pid t rc=0
  for ((i = ${#__pids[@]} - 1; i >= 0; i--)); do
    pid=${__pids[$i]}
    kill -INT "$pid" 2>/dev/null || true
    t=0
    while kill -0 "$pid" 2>/dev/null && [ "$t" -lt 300 ]; do sleep 0.1; t=$((t + 1)); done
    if kill -0 "$pid" 2>/dev/null; then
      echo "pid $pid did not stop within 30 s of Ctrl-C" >&2; kill -KILL "$pid"; rc=1
    fi
    wait "$pid" || { echo "pid $pid exited with status $? on Ctrl-C" >&2; rc=1; }
  done
  __pids=()
  set -x
  return "$rc"
}
trap '__stop >/dev/null 2>&1 || true' EXIT
set -x
"#;

/// What a script run gave.
#[derive(Debug)]
pub struct Outcome {
    /// `None` when it was stopped at its time limit.
    pub status: Option<std::process::ExitStatus>,
    pub stdout: String,
    pub stderr: String,
    pub elapsed: Duration,
}

impl Outcome {
    pub fn success(&self) -> bool {
        self.status.is_some_and(|s| s.success())
    }
}

/// Kills a process group when dropped: whatever a script left running goes with it.
struct Group(u32);

impl Drop for Group {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-KILL", "--", &format!("-{}", self.0)])
            .stderr(Stdio::null())
            .status();
    }
}

/// Runs `script` with bash in `dir`, in a process group of its own (killed, with everything it
/// started, when it ends or at `limit`). `PATH` is the test's without any folder holding an
/// `occ-server` (the docs must put it there), and `CARGO_TARGET_DIR` the folder of this build.
pub fn run(script: &str, dir: &Path, limit: Duration) -> Outcome {
    let path: Vec<PathBuf> = std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default())
        .filter(|p| !p.join("occ-server").exists())
        .collect();
    let target = profile_dir()
        .parent()
        .expect("target/<profile>")
        .to_path_buf();
    let start = Instant::now();
    let mut child = Command::new("bash")
        .arg("-c")
        .arg(script)
        .current_dir(dir)
        .env("PATH", std::env::join_paths(path).expect("PATH"))
        .env("CARGO_TARGET_DIR", target)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .expect("start bash");
    let _group = Group(child.id());
    let read = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            let _ = r.read_to_end(&mut bytes);
            String::from_utf8_lossy(&bytes).into_owned()
        })
    };
    let out = read(Box::new(child.stdout.take().expect("stdout")));
    let err = read(Box::new(child.stderr.take().expect("stderr")));
    let status = loop {
        if let Some(status) = child.try_wait().expect("wait for bash") {
            break Some(status);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let elapsed = start.elapsed();
    // Background commands hold the pipes open until the group is gone.
    drop(_group);
    Outcome {
        status,
        stdout: out.join().unwrap_or_default(),
        stderr: err.join().unwrap_or_default(),
        elapsed,
    }
}

/// A folder of its own for one file's examples, with the project files they read; removed when
/// dropped.
pub struct Folder {
    pub root: PathBuf,
    /// Where the examples run (the reader's project folder).
    pub work: PathBuf,
    /// Where the background commands' output goes (outside `work`: the examples do not see it).
    pub logs: PathBuf,
}

impl Folder {
    pub fn new(name: &str) -> Self {
        let root = std::env::temp_dir().join(format!(
            "occ-docs-{}-{}",
            std::process::id(),
            name.replace(['/', '.'], "-")
        ));
        let _ = std::fs::remove_dir_all(&root);
        let work = root.join("project");
        let logs = root.join("logs");
        std::fs::create_dir_all(&logs).expect("logs folder");
        std::fs::create_dir_all(&work).expect("work folder");
        for f in PROJECT_FILES {
            copy(&workspace_root().join(f), &work.join(f));
        }
        Self { root, work, logs }
    }

    /// Every log's text, each under its name.
    pub fn logs_text(&self) -> String {
        let mut names: Vec<PathBuf> = std::fs::read_dir(&self.logs)
            .map(|d| d.flatten().map(|e| e.path()).collect())
            .unwrap_or_default();
        names.sort();
        names
            .iter()
            .map(|p| {
                format!(
                    "--- {}\n{}",
                    p.display(),
                    std::fs::read_to_string(p).unwrap_or_default()
                )
            })
            .collect()
    }
}

impl Drop for Folder {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn copy(from: &Path, to: &Path) {
    if from.is_dir() {
        std::fs::create_dir_all(to).expect("folder");
        for e in std::fs::read_dir(from).expect("read folder").flatten() {
            copy(&e.path(), &to.join(e.file_name()));
        }
    } else {
        std::fs::copy(from, to).unwrap_or_else(|e| panic!("copy {}: {e}", from.display()));
    }
}

/// Whether any of `blocks` starts a server or vehicle of its own.
pub fn starts_its_own(blocks: &[Block]) -> bool {
    blocks.iter().any(|b| {
        b.text.lines().any(|l| {
            long_running(&as_cargo_runs(l.trim_start(), Path::new("occ-server"))).is_some()
        })
    })
}

/// The release `occ-server` the examples run for `cargo run --release`.
pub fn occ_server_binary() -> PathBuf {
    binary("occ-server")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_sh_fences_with_their_marker_and_other_fences_are_skipped() {
        let doc = "x\n```sh\na\nb\n```\n```\nnot sh\n```\n```sh not-run: needs ROS 2\nros2 topic list\n```\n";
        let blocks = parse_sh_blocks("d.md", doc);
        assert_eq!(blocks.len(), 2);
        assert_eq!((blocks[0].line, blocks[0].text.as_str()), (2, "a\nb\n"));
        assert_eq!(blocks[0].not_run(), None);
        assert_eq!(blocks[1].not_run(), Some("needs ROS 2"));
        assert_eq!(blocks[1].first_line(), "ros2 topic list");
    }

    #[test]
    #[should_panic(expected = "info string")]
    fn a_misspelt_marker_is_refused() {
        parse_sh_blocks("d.md", "```sh notrun: ROS\nx\n```\n");
    }

    #[test]
    #[should_panic(expected = "fenced ```sh")]
    fn a_shell_example_fenced_bash_is_refused() {
        parse_sh_blocks("d.md", "```bash\nx\n```\n");
    }

    #[test]
    #[should_panic(expected = "info string")]
    fn a_marker_without_a_reason_is_refused() {
        parse_sh_blocks("d.md", "```sh not-run:\nx\n```\n");
    }

    #[test]
    fn cargo_run_becomes_the_binary_and_servers_are_told_from_tools() {
        let occ = Path::new("/t/release/occ-server");
        assert_eq!(
            as_cargo_runs("cargo run --release", occ),
            "/t/release/occ-server"
        );
        assert_eq!(
            as_cargo_runs("cargo run --release -- --foxglove off  # none", occ),
            "/t/release/occ-server --foxglove off  # none"
        );
        assert_eq!(
            as_cargo_runs("cargo run --release -- experiment map", occ),
            "/t/release/occ-server experiment map"
        );
        assert_eq!(
            as_cargo_runs("cargo build --release", occ),
            "cargo build --release"
        );
        for serves in [
            "/t/release/occ-server",
            "/t/release/occ-server   # prints \"x\"",
            "occ-server --no-agent --data d",
            "occ-server serve --no-agent",
            "rov-agent --id rov-1",
        ] {
            assert!(long_running(serves).is_some(), "{serves}");
        }
        assert_eq!(
            long_running("occ-server link --ground-listen tcp/127.0.0.1:7449"),
            Some("occ-server-link")
        );
        for tool in [
            "occ-server vehicles add rov-1",
            "/t/release/occ-server experiment map",
            "rov-agent demonstrate --count 3",
            "occ-server pair key --data ./occ-a --to ./occ-b",
            "curl $B/health",
        ] {
            assert!(long_running(tool).is_none(), "{tool}");
        }
        assert_eq!(
            says_it_prints(r#"x --foxglove off   # prints "Foxglove live: off""#).as_deref(),
            Some("Foxglove live: off")
        );
    }

    #[test]
    fn the_docs_ports_move_to_free_ones_on_loopback() {
        let ports = Ports(vec![(8080, 1), (7448, 2)]);
        assert_eq!(
            ports.apply("localhost:8080/api 127.0.0.1:7448 10.0.0.2:8080"),
            "127.0.0.1:1/api 127.0.0.1:2 10.0.0.2:8080"
        );
    }
}
