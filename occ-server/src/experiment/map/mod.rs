//! `occ-server experiment map`: where the skill works. The skill runs in the fast
//! harness (`experiment::harness::run_in`, the latency experiment's code: the vehicle's
//! `Simulation` + `AgentCore`, `SimLink`, `GroundCore`) over a grid of valve poses across the panel
//! (`grid`), on a direct link without delay, in the seeded moderate current, for UDMP and the DMP
//! baseline. Every run records success (the physical grip held at the end), time and final grasp
//! error, the simulation's panel contacts, and its path's clearance from the panel
//! (`shared::models::clearance`, checked before any physics). `heatmap` draws the SVG.

pub mod grid;
pub mod heatmap;
pub mod summary;

use super::harness::{self, Fixture, RunSpec};
use super::report::{Condition, Mode, Upload};
use super::{fixture, progress};
use anyhow::{Context, Result};
use grid::{Cell, Grid};
use serde::{Deserialize, Serialize};
use shared::models::kinematics::ArmModel;
use std::path::{Path, PathBuf};
use summary::MapSummary;

/// Step of the rollout whose clearance is checked (s).
const PATH_DT_S: f64 = 0.02;

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct MapSweep {
    pub grid: Grid,
    pub methods: Vec<Mode>,
    pub seeds: u64,
    pub current: String,
}

impl MapSweep {
    /// The map: the full grid, both methods, 3 seeds per cell.
    pub fn full() -> Self {
        Self {
            grid: Grid::full(),
            methods: vec![Mode::Skill, Mode::SkillDmp],
            seeds: 3,
            current: "moderate".into(),
        }
    }

    /// The CLI's process test: two cells, UDMP, one seed.
    pub fn tiny() -> Self {
        Self {
            grid: Grid::tiny(),
            methods: vec![Mode::Skill],
            seeds: 1,
            current: "moderate".into(),
        }
    }

    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "full" => Ok(Self::full()),
            "tiny" => Ok(Self::tiny()),
            other => anyhow::bail!("unknown preset {other:?} (full, tiny)"),
        }
    }
}

/// Options of `occ-server experiment map`.
#[derive(Debug, Clone)]
pub struct MapOptions {
    pub sweep: MapSweep,
    pub out: PathBuf,
    pub threads: usize,
    pub progress: bool,
    /// Written under the figure: date, commit, machine.
    pub note: String,
}

/// One run of the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapRecord {
    #[serde(flatten)]
    pub cell: Cell,
    pub mode: Mode,
    pub seed: u64,
    /// The physical grip held at the end, the jaws within 1 cm and 3 deg when it took.
    pub success: bool,
    /// From the execute until the ground learned the task was done (s), successful runs.
    pub time_s: Option<f64>,
    pub final_position_error_m: f64,
    pub final_orientation_error_deg: f64,
    /// The skill's own error when its motion ended, before terminal servoing (m): this, not the
    /// final error, tells the methods apart.
    pub motion_end_error_m: Option<f64>,
    /// The vehicle flew to a standoff first (the planned station; the vehicle decides the same).
    pub repositions: bool,
    /// The planned path's least clearance from the panel (m); `None` when it conflicts.
    pub clearance_m: Option<f64>,
    /// The conflict, in words, when the path runs into the panel.
    pub conflict: Option<String>,
    /// Contact events between vehicle or arm and the panel in the simulation.
    pub panel_contacts: u32,
    pub failure: Option<String>,
    /// Wall time of the run (s).
    pub wall_s: f64,
}

/// What the pure check says of a cell before any physics: the station, and the path's clearance.
struct Prepared {
    repositions: bool,
    clearance: Result<f64, String>,
}

fn prepare(fixture: &Fixture, mode: Mode, cell: &Cell) -> Result<Prepared> {
    let skill = &fixture
        .skills
        .get(&mode)
        .with_context(|| format!("no {} skill in the fixture", mode.as_str()))?
        .skill;
    let scene = cell.scene(&fixture.demo_scene);
    let arm = ArmModel::work_class();
    let profile = &fixture.sim.profile;
    let plan = grid::plan(
        &scene.valve(),
        &scene.vehicle_start,
        &skill.goal(),
        profile.arm.mount_m,
        profile.size_m,
        &arm,
        &scene,
    );
    Ok(match plan {
        Ok(plan) => Prepared {
            repositions: plan.repositions,
            clearance: grid::clearance(skill, &plan, &arm, &scene, PATH_DT_S)
                .map(|c| c.min_m)
                .map_err(|e| e.to_string()),
        },
        Err(why) => Prepared {
            repositions: false,
            clearance: Err(format!("no station: {why}")),
        },
    })
}

/// One run of one cell.
fn run_one(
    fixture: &Fixture,
    sweep: &MapSweep,
    mode: Mode,
    cell: &Cell,
    seed: u64,
) -> Result<MapRecord> {
    let prepared = prepare(fixture, mode, cell)?;
    let spec = RunSpec {
        condition: Condition {
            mode,
            delay_s: 0.0,
            bandwidth_bps: 1e6,
            loss: 0.0,
            current: sweep.current.clone(),
            upload: Some(Upload::BeforeTask),
        },
        seed,
        record: false,
    };
    let started = std::time::Instant::now();
    let (r, _) = harness::run_in(fixture, &spec, cell.scene(&fixture.demo_scene))?;
    Ok(MapRecord {
        cell: *cell,
        mode,
        seed,
        success: r.success,
        time_s: r.completion_time_s,
        final_position_error_m: r.final_position_error_m,
        final_orientation_error_deg: r.final_orientation_error_deg,
        motion_end_error_m: r.motion_end_position_error_m,
        repositions: prepared.repositions,
        clearance_m: prepared.clearance.as_ref().ok().copied(),
        conflict: prepared.clearance.err(),
        panel_contacts: r.panel_contacts,
        failure: r.failure,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// Every run of the sweep, in a fixed order (method, cell, seed).
pub fn runs_of(sweep: &MapSweep) -> Vec<(Mode, Cell, u64)> {
    let cells = sweep.grid.cells();
    let mut out = Vec::new();
    for &mode in &sweep.methods {
        for cell in &cells {
            for seed in 0..sweep.seeds {
                out.push((mode, *cell, seed));
            }
        }
    }
    out
}

/// Runs the sweep on `threads` workers; results in run order.
pub fn run_map(
    fixture: &Fixture,
    sweep: &MapSweep,
    threads: usize,
    show: bool,
) -> Result<Vec<MapRecord>> {
    progress::run_parallel(
        &runs_of(sweep),
        threads,
        show,
        |(mode, cell, seed)| {
            format!(
                "{} {} across {:+} up {:+} {:+} deg seed {seed}",
                mode.as_str(),
                cell.site.as_str(),
                cell.across_m,
                cell.up_m,
                cell.angle_deg
            )
        },
        |(mode, cell, seed)| format!("{} {cell:?} seed {seed}", mode.as_str()),
        |(mode, cell, seed)| run_one(fixture, sweep, *mode, cell, *seed),
    )
}

/// Writes summary.json, runs.csv, runs.json and map.svg into `out`.
pub fn write_outputs(
    out: &Path,
    sweep: &MapSweep,
    runs: &[MapRecord],
    note: &str,
) -> Result<MapSummary> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let summary = summary::summarise(sweep, runs);
    let w = |name: &str, bytes: &[u8]| -> Result<()> {
        let path = out.join(name);
        super::report::write_atomic(&path, bytes)
            .with_context(|| format!("writing {}", path.display()))
    };
    w("summary.json", &serde_json::to_vec_pretty(&summary)?)?;
    w("runs.json", &serde_json::to_vec_pretty(runs)?)?;
    w("runs.csv", summary::runs_csv(runs).as_bytes())?;
    w("map.svg", heatmap::map_svg(&summary, note).as_bytes())?;
    Ok(summary)
}

/// The whole command: the fixture (the latency experiment's demonstrations and skills), the runs,
/// the outputs.
pub fn map(opts: &MapOptions) -> Result<MapSummary> {
    let fixture = fixture::build(&opts.sweep.methods)
        .context("preparing the experiment (demonstrations and skills)")?;
    let runs = run_map(&fixture, &opts.sweep, opts.threads, opts.progress)?;
    write_outputs(&opts.out, &opts.sweep, &runs, &opts.note)
}
