//! The offline commands: `learn`, `rollout` and `sample-demos`.
//!
//! Every command validates all of its input before it writes anything, and writes its files through a
//! temporary file in the same folder that is renamed into place, so a failed run leaves no output and
//! never a half-written file.

use anyhow::{bail, Context, Result};
use clap::Args;
use shared::learning::demo::{DemonstrationSet, Trajectory};
use shared::learning::sample::{valve_grip_demos, SampleSpec};
use shared::learning::skill::{learn_excluding, LearnParams, Method, RolloutSpec, Skill};
use shared::pose::Pose;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Which parameter set `learn` starts from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// What reproduces best (see docs/learning.md).
    Default,
    /// The paper's Table 2 (alpha, K and N as published; LWR weights).
    Table2,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    Udmp,
    Dmp,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::Udmp => Method::Udmp,
            MethodArg::Dmp => Method::Dmp,
        }
    }
}

#[derive(Debug, Args)]
pub struct LearnArgs {
    /// Demonstrations: a JSON file ({"demonstrations": [{"t", "position", "orientation"}, ...]}) or
    /// an MCAP file written by the system (a demonstration export or recording). Give several
    /// (`--demos a.mcap --demos b.mcap`, or `--demos a.mcap b.mcap`) to learn from all of them.
    #[arg(long, required = true, num_args = 1..)]
    pub demos: Vec<PathBuf>,
    #[arg(long, value_enum, default_value = "udmp")]
    pub method: MethodArg,
    /// Where the skill JSON goes.
    #[arg(long)]
    pub out: PathBuf,
    /// Where the learn report JSON goes.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Largest number of GMM components the BIC sweeps try (default 20).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=100))]
    pub kmax: Option<u16>,
    /// Basis functions per DMP (default 50).
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1000))]
    pub basis: Option<u16>,
    #[arg(long, value_enum, default_value = "default")]
    pub preset: Preset,
    /// Demonstrations to leave out, by 0-based index into the set as read (all files in order),
    /// e.g. the report's outliers: `--exclude 3` or `--exclude 3,5`.
    #[arg(long, value_delimiter = ',')]
    pub exclude: Vec<usize>,
}

#[derive(Debug, Args)]
pub struct RolloutArgs {
    /// Skill JSON written by `learn`.
    #[arg(long)]
    pub skill: PathBuf,
    /// Where the trajectory JSON goes.
    #[arg(long)]
    pub out: PathBuf,
    /// New goal position X,Y,Z (metres, manipulator base frame).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub goal: Option<[f64; 3]>,
    /// New goal orientation W,X,Y,Z (normalised).
    #[arg(long, value_parser = parse_quat, allow_hyphen_values = true)]
    pub goal_orientation: Option<[f64; 4]>,
    /// New start position X,Y,Z; the motion then starts at rest.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub start: Option<[f64; 3]>,
    /// Time step of the output, seconds (default 0.01).
    #[arg(long, value_parser = parse_dt, allow_hyphen_values = true)]
    pub dt: Option<f64>,
}

#[derive(Debug, Args)]
pub struct SampleArgs {
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where the demonstrations JSON goes.
    #[arg(long)]
    pub out: PathBuf,
    /// Sample rate, Hz.
    #[arg(long, default_value_t = 100.0, value_parser = parse_rate)]
    pub rate: f64,
    /// Number of demonstrations.
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u16).range(1..=100))]
    pub count: u16,
}

fn parse_floats<const N: usize>(s: &str, what: &str) -> Result<[f64; N]> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        anyhow::bail!("expected {what} as {N} comma-separated numbers, got {s:?}");
    }
    let mut out = [0.0; N];
    for (o, p) in out.iter_mut().zip(&parts) {
        let v: f64 = p
            .parse()
            .map_err(|_| anyhow::anyhow!("{p:?} is not a number"))?;
        anyhow::ensure!(v.is_finite(), "{p:?} is not a finite number");
        *o = v;
    }
    Ok(out)
}

fn parse_vec3(s: &str) -> Result<[f64; 3]> {
    parse_floats::<3>(s, "X,Y,Z")
}

fn parse_quat(s: &str) -> Result<[f64; 4]> {
    let q = parse_floats::<4>(s, "W,X,Y,Z")?;
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    anyhow::ensure!(n >= 1e-6, "the goal orientation is a zero quaternion");
    Ok(q.map(|v| v / n))
}

fn parse_dt(s: &str) -> Result<f64> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| anyhow::anyhow!("{s:?} is not a number"))?;
    anyhow::ensure!(
        v.is_finite() && v > 0.0 && v <= 1.0,
        "dt must be in (0, 1] seconds, got {s}"
    );
    Ok(v)
}

fn parse_rate(s: &str) -> Result<f64> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| anyhow::anyhow!("{s:?} is not a number"))?;
    anyhow::ensure!(
        v.is_finite() && (1.0..=10_000.0).contains(&v),
        "rate must be in 1..=10000 Hz, got {s}"
    );
    Ok(v)
}

/// Reads and validates a demonstrations file: JSON as in the contracts, or MCAP as the server
/// writes it (`udmp.DemonstrationSample` channels, or else `foxglove.PoseInFrame` channels; one
/// demonstration per channel).
pub fn read_demonstrations(path: &Path) -> Result<DemonstrationSet> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read demonstrations {}", path.display()))?;
    if bytes.starts_with(b"\x89MCAP") {
        let read = crate::mcap_io::demonstrations_from_mcap(&bytes)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let set = DemonstrationSet {
            demonstrations: read.into_iter().map(|d| d.trajectory).collect(),
        };
        set.validate()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        return Ok(set);
    }
    let text = std::str::from_utf8(&bytes)
        .with_context(|| format!("{}: not UTF-8 text", path.display()))?;
    DemonstrationSet::from_json(text).map_err(|e| {
        let hint = if matches!(e, shared::learning::demo::DemoError::Json(_))
            && (text.contains("NaN") || text.contains("Infinity"))
        {
            " (NaN and Infinity are not finite numbers)"
        } else {
            ""
        };
        anyhow::anyhow!("{}: {e}{hint}", path.display())
    })
}

/// Reads every file and puts their demonstrations into one set, in the order given.
pub fn read_all_demonstrations(paths: &[PathBuf]) -> Result<DemonstrationSet> {
    let mut all = DemonstrationSet {
        demonstrations: Vec::new(),
    };
    for path in paths {
        all.demonstrations
            .extend(read_demonstrations(path)?.demonstrations);
    }
    Ok(all)
}

/// Writes `contents` to `path` through a temporary file in the same folder and a rename.
fn write_atomic(path: &Path, contents: &str) -> Result<()> {
    let tmp = temp_path(path);
    std::fs::write(&tmp, contents).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        anyhow::anyhow!("cannot write {}: {e}", path.display())
    })
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Several files that appear together or not at all: all are written to temporary files first.
fn write_all_atomic(files: &[(&Path, String)]) -> Result<()> {
    let mut staged = Vec::new();
    for (path, contents) in files {
        let tmp = temp_path(path);
        if let Err(e) = std::fs::write(&tmp, contents) {
            for t in &staged {
                let _ = std::fs::remove_file(t);
            }
            let _ = std::fs::remove_file(&tmp);
            bail!("cannot write {}: {e}", path.display());
        }
        staged.push(tmp);
    }
    for ((path, _), tmp) in files.iter().zip(&staged) {
        std::fs::rename(tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

pub fn learn_command(args: &LearnArgs) -> Result<()> {
    let demos = read_all_demonstrations(&args.demos)?;
    let method: Method = args.method.into();
    let mut params = match args.preset {
        Preset::Default => LearnParams {
            method,
            ..LearnParams::default()
        },
        Preset::Table2 => LearnParams::table2(method),
    };
    if let Some(k) = args.kmax {
        params.kmax = k as usize;
    }
    if let Some(n) = args.basis {
        params.basis = n as usize;
    }
    let started = Instant::now();
    let (skill, mut report) =
        learn_excluding(&demos, &args.exclude, &params).with_context(|| {
            let files: Vec<String> = args.demos.iter().map(|p| p.display().to_string()).collect();
            format!("cannot learn from {}", files.join(", "))
        })?;
    report.timings_ms.total = started.elapsed().as_secs_f64() * 1e3;
    let skill_json = skill.to_json();
    let mut files = vec![(args.out.as_path(), skill_json)];
    if let Some(r) = &args.report {
        files.push((
            r.as_path(),
            serde_json::to_string_pretty(&report).context("cannot encode the report")?,
        ));
    }
    write_all_atomic(&files)?;
    let e = &report.reproduction_vs_typical.rmse;
    println!(
        "learned {} skill from {} demonstrations in {:.1} ms: K position {}, orientation {}; reproduction RMSE vs typical x {:.3} y {:.3} z {:.3} mm, roll {:.2} pitch {:.2} yaw {:.2} mrad; {} ({} bytes)",
        method,
        report.demonstrations,
        report.timings_ms.total,
        report.k_position,
        report.k_orientation,
        e.x * 1e3,
        e.y * 1e3,
        e.z * 1e3,
        e.roll * 1e3,
        e.pitch * 1e3,
        e.yaw * 1e3,
        args.out.display(),
        report.skill_bytes
    );
    // What the operator must read before using the skill: on stderr, so stdout stays one line.
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    for o in &report.outliers {
        let left_out = if report.excluded.contains(&o.index) {
            " (left out)"
        } else {
            " (learned from: leave it out with --exclude)"
        };
        eprintln!("outlier: demonstration {} {}{left_out}", o.index, o.reason);
    }
    Ok(())
}

/// Reads and validates a skill file.
pub fn read_skill(path: &Path) -> Result<Skill> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read skill {}", path.display()))?;
    Skill::from_json(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// The rollout the command line asks for.
pub fn rollout_spec(skill: &Skill, args: &RolloutArgs) -> RolloutSpec {
    let goal = match (args.goal, args.goal_orientation) {
        (None, None) => None,
        (p, q) => Some(Pose::new(
            p.unwrap_or(skill.goal().position),
            q.unwrap_or(skill.goal().orientation),
        )),
    };
    let start = args.start.map(|p| Pose::new(p, skill.start().orientation));
    RolloutSpec {
        start,
        goal,
        dt: args.dt.unwrap_or(0.01),
        ..RolloutSpec::default()
    }
}

pub fn rollout_command(args: &RolloutArgs) -> Result<()> {
    let skill = read_skill(&args.skill)?;
    let traj: Trajectory = skill.rollout(&rollout_spec(&skill, args));
    let json = serde_json::to_string(&traj).context("cannot encode the trajectory")?;
    write_atomic(&args.out, &json)?;
    let last = traj.position.last().copied().unwrap_or_default();
    println!(
        "rolled out {} samples over {:.2} s, ending at [{:.4}, {:.4}, {:.4}] -> {}",
        traj.len(),
        traj.duration(),
        last[0],
        last[1],
        last[2],
        args.out.display()
    );
    Ok(())
}

pub fn sample_command(args: &SampleArgs) -> Result<()> {
    let spec = SampleSpec {
        demonstrations: args.count as usize,
        rate_hz: args.rate,
        seed: args.seed,
        ..SampleSpec::default()
    };
    let set = valve_grip_demos(&spec);
    let json = serde_json::to_string(&set).context("cannot encode the demonstrations")?;
    write_atomic(&args.out, &json)?;
    println!(
        "wrote {} valve-grip demonstrations (seed {}, {} Hz, {} bytes) -> {}",
        set.demonstrations.len(),
        args.seed,
        args.rate,
        json.len(),
        args.out.display()
    );
    Ok(())
}
