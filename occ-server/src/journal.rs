//! The command journal, `DATA/commands.journal`: every command the OCC accepted and each change of
//! its state ([`CommandRecord`]), written durably before the request that caused it is answered
//! and before the command goes on the wire, and read back when the server starts, so that a
//! restarted OCC still knows every command it acknowledged (docs/protocol.md, "Faults").
//!
//! Format: JSON lines. The first line says when that run's ground time began,
//! `{"kind":"run","v":1,"epoch_unix_s":...}`; every later line is one command record,
//! `{"kind":"command","v":1,"command":{...},...}`. Appends are fsync'd once per core step.
//!
//! Opening reads every line. A last line cut short by a crash (no newline at its end, or not a
//! record) is dropped with a warning; a bad line with good lines after it is an error naming the
//! file and line, and the file is left untouched for the operator to look at. The file is then
//! compacted by an atomic rewrite: the latest state of each command, its times re-expressed in the
//! new run's ground time (seconds since this start: a command from before it has negative times),
//! the bodies of unfinished commands only, and at most [`KEEP_FINISHED`] finished commands, the
//! newest.

use crate::ground::CommandRecord;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Finished commands kept across a compaction (unfinished ones are always kept).
pub const KEEP_FINISHED: usize = 10_000;

/// The file name in the data folder.
pub const FILE_NAME: &str = "commands.journal";

/// Version of the `run` line.
const RUN_VERSION: u32 = 1;

#[derive(Debug, Error)]
pub enum JournalError {
    #[error("command journal {}: {source}", .path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "command journal {}, line {line}: {reason}; records follow it, so it is not a write \
         cut short by a crash. The file is left as it is: move it aside to start without the \
         commands it holds",
        .path.display()
    )]
    Corrupt {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    /// The compacted journal could not be written in place of the old one.
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    #[error("command journal {}: cannot encode a record: {reason}", .path.display())]
    Encode { path: PathBuf, reason: String },
}

/// One line: each kind carries its version `v`.
#[derive(Debug, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum Entry {
    /// The run that wrote the lines after it: its ground time 0 in Unix seconds.
    Run {
        v: u32,
        epoch_unix_s: f64,
    },
    Command(Box<CommandRecord>),
}

/// A command line as written: the record borrowed, not copied (an upload's body holds a skill).
#[derive(Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum CommandLine<'a> {
    Command(&'a CommandRecord),
}

/// What opening the journal found.
#[derive(Debug)]
pub struct Opened {
    pub journal: CommandJournal,
    /// The latest record of each command, oldest first, in the new run's ground time.
    pub recovered: Vec<CommandRecord>,
    /// What the operator should know (a torn last record dropped, finished commands let go).
    pub warnings: Vec<String>,
}

/// The journal, open for appending.
#[derive(Debug)]
pub struct CommandJournal {
    path: PathBuf,
    file: File,
}

impl CommandJournal {
    /// Reads `path` (if it exists), compacts it and opens it for this run, whose ground time 0 is
    /// `epoch_unix_s`.
    pub fn open(path: &Path, epoch_unix_s: f64) -> Result<Opened, JournalError> {
        let io = |source| JournalError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut warnings = Vec::new();
        let bytes = match fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(io(e)),
        };
        let mut records = read(path, &bytes, epoch_unix_s, &mut warnings)?;
        let finished = records
            .iter()
            .filter(|r| r.command.state.is_terminal())
            .count();
        if finished > KEEP_FINISHED {
            let mut drop = finished - KEEP_FINISHED;
            records.retain(|r| {
                let let_go = drop > 0 && r.command.state.is_terminal();
                drop -= usize::from(let_go);
                !let_go
            });
            warnings.push(format!(
                "command journal: {} finished commands beyond the newest {KEEP_FINISHED} let go",
                finished - KEEP_FINISHED
            ));
        }
        for r in &mut records {
            if r.command.state.is_terminal() {
                r.body = None;
                r.upload = None;
            }
        }
        let mut text = line(
            path,
            &Entry::Run {
                v: RUN_VERSION,
                epoch_unix_s,
            },
        )?;
        for r in &records {
            text.push_str(&line(path, &CommandLine::Command(r))?);
        }
        crate::store::atomic_write(path, text.as_bytes())?;
        let file = OpenOptions::new().append(true).open(path).map_err(io)?;
        Ok(Opened {
            journal: CommandJournal {
                path: path.to_path_buf(),
                file,
            },
            recovered: records,
            warnings,
        })
    }

    /// Appends `records` and makes them durable (one write, one fsync).
    pub fn append(&mut self, records: &[CommandRecord]) -> Result<(), JournalError> {
        if records.is_empty() {
            return Ok(());
        }
        let mut text = String::new();
        for r in records {
            text.push_str(&line(&self.path, &CommandLine::Command(r))?);
        }
        let io = |source| JournalError::Io {
            path: self.path.clone(),
            source,
        };
        self.file.write_all(text.as_bytes()).map_err(io)?;
        self.file.sync_data().map_err(io)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

fn line(path: &Path, entry: &impl Serialize) -> Result<String, JournalError> {
    let mut s = serde_json::to_string(&entry).map_err(|e| JournalError::Encode {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    s.push('\n');
    Ok(s)
}

/// Reads the lines into the latest record per command, oldest first, times moved to the ground
/// time of the run starting at `epoch_unix_s`.
fn read(
    path: &Path,
    bytes: &[u8],
    epoch_unix_s: f64,
    warnings: &mut Vec<String>,
) -> Result<Vec<CommandRecord>, JournalError> {
    let mut records = Vec::new();
    // Ground time of the run that wrote the current lines, relative to the new run.
    let mut shift = 0.0;
    let lines: Vec<&[u8]> = bytes.split_inclusive(|b| *b == b'\n').collect();
    for (i, raw) in lines.iter().enumerate() {
        let last = i + 1 == lines.len();
        let complete = raw.ends_with(b"\n");
        let text = raw.strip_suffix(b"\n").unwrap_or(raw);
        if text.iter().all(u8::is_ascii_whitespace) && complete {
            continue;
        }
        let parsed = serde_json::from_slice::<Entry>(text)
            .map_err(|e| e.to_string())
            .and_then(|entry| {
                let (v, reads) = match &entry {
                    Entry::Run { v, .. } => (*v, RUN_VERSION),
                    Entry::Command(r) => (r.v, crate::ground::JOURNAL_VERSION),
                };
                if v == reads {
                    Ok(entry)
                } else {
                    Err(format!("version {v} (this OCC reads {reads})"))
                }
            });
        let line = match parsed {
            Ok(l) if complete => l,
            // A last line without its newline was cut short, even if it happens to parse.
            _ if last => {
                warnings.push(format!(
                    "command journal {}: the last record (line {}) was cut short by a crash and \
                     is dropped",
                    path.display(),
                    i + 1
                ));
                break;
            }
            Err(reason) => {
                return Err(JournalError::Corrupt {
                    path: path.to_path_buf(),
                    line: i + 1,
                    reason,
                })
            }
            Ok(l) => l,
        };
        match line {
            Entry::Run {
                epoch_unix_s: then, ..
            } => shift = then - epoch_unix_s,
            Entry::Command(r) => {
                let mut r = *r;
                let c = &mut r.command;
                c.sent_at_s += shift;
                c.updated_at_s += shift;
                c.acknowledged_at_s = c.acknowledged_at_s.map(|t| t + shift);
                records.push(r);
            }
        }
    }
    Ok(latest_per_command(records))
}

/// The latest record of each command, in the order the commands first appear: its newest state,
/// the body of its first record, the newest upload it waited for and vehicle run it went to.
pub fn latest_per_command(records: impl IntoIterator<Item = CommandRecord>) -> Vec<CommandRecord> {
    let mut order: Vec<String> = Vec::new();
    let mut latest: HashMap<String, CommandRecord> = HashMap::new();
    for r in records {
        let id = r.command.command_id.clone();
        match latest.get_mut(&id) {
            Some(known) => {
                known.command = r.command;
                known.after = r.after.or(known.after.take());
                known.boot = r.boot.or(known.boot);
                if known.body.is_none() {
                    known.body = r.body;
                }
                if known.upload.is_none() {
                    known.upload = r.upload;
                }
            }
            None => {
                order.push(id.clone());
                latest.insert(id, r);
            }
        }
    }
    order
        .into_iter()
        .filter_map(|id| latest.remove(&id))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::wire::protocol::{Command, CommandState, Mode, TrackedCommand};

    /// A fresh folder under the system's temporary folder, removed when dropped.
    struct Folder(PathBuf);

    impl Folder {
        fn new(name: &str) -> Self {
            let p = std::env::temp_dir().join(format!(
                "occ-journal-{name}-{}-{:x}",
                std::process::id(),
                rand::random::<u32>()
            ));
            fs::create_dir_all(&p).expect("temp folder");
            Folder(p)
        }
    }

    impl Drop for Folder {
        fn drop(&mut self) {
            let _ = fs::remove_dir_all(&self.0);
        }
    }

    fn record(id: &str, state: CommandState, at: f64, body: bool) -> CommandRecord {
        CommandRecord {
            v: crate::ground::JOURNAL_VERSION,
            command: TrackedCommand {
                command_id: id.into(),
                vehicle: "rov-1".into(),
                kind: "set_mode".into(),
                skill: None,
                state,
                progress: 0.0,
                final_error: None,
                reason: None,
                sent_at_s: at,
                updated_at_s: at,
                attempts: 1,
                acknowledged_at_s: None,
                paused: false,
                phase: None,
                upload: None,
            },
            body: body.then_some(Command::SetMode { mode: Mode::Hold }),
            upload: None,
            after: None,
            boot: Some(7),
        }
    }

    #[test]
    fn commands_come_back_in_the_new_runs_time_with_their_latest_state() {
        let dir = Folder::new("roundtrip");
        let path = dir.0.join(FILE_NAME);
        let mut first = CommandJournal::open(&path, 1_000.0).expect("open").journal;
        first
            .append(&[
                record("a", CommandState::Sent, 5.0, true),
                record("b", CommandState::Sent, 6.0, true),
            ])
            .expect("append");
        first
            .append(&[record("a", CommandState::Succeeded, 7.0, false)])
            .expect("append");
        drop(first);
        let opened = CommandJournal::open(&path, 1_100.0).expect("reopen");
        assert!(opened.warnings.is_empty(), "{:?}", opened.warnings);
        let got: Vec<_> = opened
            .recovered
            .iter()
            .map(|r| {
                (
                    r.command.command_id.as_str(),
                    r.command.state,
                    r.command.sent_at_s,
                    r.body.is_some(),
                )
            })
            .collect();
        // Ground time 7 s of a run that began 100 s before this one is -93 s now; a finished
        // command's body is let go, an unfinished one's kept.
        assert_eq!(
            got,
            [
                ("a", CommandState::Succeeded, 7.0 - 100.0, false),
                ("b", CommandState::Sent, 6.0 - 100.0, true)
            ]
        );
        // Compacted: one run line and one line per command.
        let text = fs::read_to_string(&path).expect("read");
        assert_eq!(text.lines().count(), 3, "{text}");
        // And again, from the compacted file, with no time lost.
        drop(opened);
        let again = CommandJournal::open(&path, 1_100.0).expect("reopen");
        assert_eq!(again.recovered[1].command.sent_at_s, -94.0);
    }

    #[test]
    fn a_last_record_cut_short_is_dropped_and_the_rest_kept() {
        let dir = Folder::new("torn");
        let path = dir.0.join(FILE_NAME);
        let mut j = CommandJournal::open(&path, 0.0).expect("open").journal;
        j.append(&[record("a", CommandState::Sent, 1.0, true)])
            .expect("append");
        drop(j);
        let whole = line(
            &path,
            &CommandLine::Command(&record("b", CommandState::Sent, 2.0, true)),
        )
        .expect("line");
        // A crash in the middle of the write: part of a record, no newline.
        let mut f = OpenOptions::new().append(true).open(&path).expect("open");
        f.write_all(&whole.as_bytes()[..whole.len() / 2])
            .expect("write");
        drop(f);
        let opened = CommandJournal::open(&path, 0.0).expect("a torn tail is not an error");
        assert_eq!(opened.recovered.len(), 1);
        assert_eq!(opened.recovered[0].command.command_id, "a");
        assert!(
            opened
                .warnings
                .iter()
                .any(|w| w.contains("line 3") && w.contains("cut short")),
            "{:?}",
            opened.warnings
        );
        // A whole record without its newline is cut short too (the newline is the commit).
        let mut f = OpenOptions::new().append(true).open(&path).expect("open");
        f.write_all(whole.trim_end().as_bytes()).expect("write");
        drop(f);
        let opened = CommandJournal::open(&path, 0.0).expect("open");
        assert_eq!(opened.recovered.len(), 1);
        // What is appended after a repaired tail reads back.
        let mut j = opened.journal;
        j.append(&[record("c", CommandState::Sent, 3.0, true)])
            .expect("append");
        drop(j);
        let ids: Vec<String> = CommandJournal::open(&path, 0.0)
            .expect("open")
            .recovered
            .into_iter()
            .map(|r| r.command.command_id)
            .collect();
        assert_eq!(ids, ["a", "c"]);
    }

    #[test]
    fn a_bad_record_before_good_ones_is_an_error_naming_the_line_and_the_file_is_kept() {
        let dir = Folder::new("corrupt");
        let path = dir.0.join(FILE_NAME);
        let mut j = CommandJournal::open(&path, 0.0).expect("open").journal;
        j.append(&[record("a", CommandState::Sent, 1.0, true)])
            .expect("append");
        drop(j);
        let mut f = OpenOptions::new().append(true).open(&path).expect("open");
        f.write_all(b"{\"v\":1,\"kind\":\"command\",\"comm\n")
            .expect("write");
        drop(f);
        let mut j = OpenOptions::new().append(true).open(&path).expect("open");
        j.write_all(
            line(
                &path,
                &CommandLine::Command(&record("b", CommandState::Sent, 2.0, true)),
            )
            .expect("line")
            .as_bytes(),
        )
        .expect("write");
        drop(j);
        let before = fs::read(&path).expect("read");
        let err = CommandJournal::open(&path, 0.0).expect_err("corrupt");
        let text = err.to_string();
        assert!(
            text.contains("line 3") && text.contains(&path.display().to_string()),
            "{text}"
        );
        assert_eq!(fs::read(&path).expect("read"), before, "left as it was");
        // A record of a version this OCC does not read is named as such.
        fs::write(
            &path,
            "{\"v\":2,\"kind\":\"run\",\"epoch_unix_s\":0}\n{\"v\":1,\"kind\":\"run\",\"epoch_unix_s\":0}\n",
        )
        .expect("write");
        let text = CommandJournal::open(&path, 0.0)
            .expect_err("version")
            .to_string();
        assert!(text.contains("line 1: version 2"), "{text}");
    }
}
