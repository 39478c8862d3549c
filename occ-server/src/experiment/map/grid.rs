//! The grid of the map, and what the vehicle will do at each of its valves, without physics: the
//! site (the panel where it stands), the valve moved across the panel's face and turned about its
//! stem, the station the vehicle runs the skill from (where it is, or the standoff:
//! `shared::models::standoff`, decided as `rov_agent::core::skill::start_skill` decides it), and
//! the skill's generalised path to the valve from there with its clearance from the panel
//! (`shared::models::clearance`).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use shared::learning::demo::Trajectory;
use shared::learning::skill::{RolloutSpec, Skill};
use shared::models::clearance::{site_clearance, Clearance, Conflict};
use shared::models::kinematics::{is_reachable, ArmModel};
use shared::models::scene::Scene;
use shared::models::standoff::{approach, Approach, NoStandoff};
use shared::pose::Pose;

/// Where the panel stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Site {
    /// The default scene: the vertical panel ahead of the vehicle's start, facing it.
    Facing,
    /// The whole site turned 90 deg in yaw about the vehicle's start: the panel east of the
    /// vehicle, facing west. Every valve is out of reach from the start, so the vehicle turns 90
    /// deg and flies to a standoff before each grasp: the reposition path, turn included, which
    /// the latency experiment never takes.
    Turned,
}

impl Site {
    pub const ALL: [Site; 2] = [Site::Facing, Site::Turned];

    pub fn as_str(self) -> &'static str {
        match self {
            Site::Facing => "facing",
            Site::Turned => "turned",
        }
    }

    /// The demonstrations' panel and valve, alone (the other valves of the default site would
    /// stand in the grid), with the site placed.
    pub fn scene(self, demo: &Scene) -> Scene {
        match self {
            Site::Facing => Scene::single(demo.panel().clone(), demo.valve(), demo),
            Site::Turned => Scene::single(demo.panel().clone(), demo.valve(), demo)
                .turned(std::f64::consts::FRAC_PI_2),
        }
    }
}

/// One cell of the grid: the valve moved from the site's own valve along the panel's face
/// (`across_m` along its width, `up_m` upwards) and turned `angle_deg` about its stem (the panel
/// normal); it keeps its distance off the face.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub site: Site,
    pub across_m: f64,
    pub up_m: f64,
    pub angle_deg: f64,
}

impl Cell {
    /// The cell's scene: the site with the valve moved.
    pub fn scene(&self, demo: &Scene) -> Scene {
        let site = self.site.scene(demo);
        let panel = site.panel().pose.to_isometry();
        let valve = site.valve().to_isometry();
        // The panel's y is across its width, its z down (as the world's when it stands upright).
        let shift = panel.rotation * Vector3::new(0.0, self.across_m, -self.up_m);
        let turn = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.angle_deg.to_radians());
        let moved = Isometry3::from_parts(
            Translation3::from(valve.translation.vector + shift),
            valve.rotation * turn,
        );
        site.with_valve(Pose::from_isometry(&moved))
    }
}

/// The grid: every combination of the offsets, per site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    pub sites: Vec<Site>,
    pub across_m: Vec<f64>,
    pub up_m: Vec<f64>,
    pub angles_deg: Vec<f64>,
}

impl Grid {
    /// The grid: 5 across (+-0.6 m), 3 up and down (+-0.4 m), 3 angles (+-30 deg), both
    /// sites.
    pub fn full() -> Self {
        Self {
            sites: Site::ALL.to_vec(),
            across_m: vec![-0.6, -0.3, 0.0, 0.3, 0.6],
            up_m: vec![-0.4, 0.0, 0.4],
            angles_deg: vec![-30.0, 0.0, 30.0],
        }
    }

    /// For the CLI's process test: two cells of the facing site, the site's own valve (run from
    /// where the vehicle is) and 0.6 m across (beyond 0.5 m of the demonstrated goal: the vehicle
    /// repositions).
    pub fn tiny() -> Self {
        Self {
            sites: vec![Site::Facing],
            across_m: vec![0.0, 0.6],
            up_m: vec![0.0],
            angles_deg: vec![0.0],
        }
    }

    /// Every cell, site by site, then across, up, angle.
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for &site in &self.sites {
            for &across_m in &self.across_m {
                for &up_m in &self.up_m {
                    for &angle_deg in &self.angles_deg {
                        out.push(Cell {
                            site,
                            across_m,
                            up_m,
                            angle_deg,
                        });
                    }
                }
            }
        }
        out
    }
}

/// Where the skill runs from and to.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The arm base in the world when the motion starts.
    pub base: Pose,
    /// The valve in that base frame: the skill's goal.
    pub goal: Pose,
    /// Whether the vehicle flies to a standoff first.
    pub repositions: bool,
}

/// The vehicle's decision at `target` from `body` (its pose, world): [`approach`], with the arm's
/// reach from here judged by [`is_reachable`] as the ground judges it.
pub fn plan(
    target: &Pose,
    body: &Pose,
    skill_goal: &Pose,
    mount: [f64; 3],
    hull: [f64; 3],
    arm: &ArmModel,
    scene: &Scene,
) -> Result<Plan, NoStandoff> {
    let base_of = |body: &Pose| body.to_isometry() * Translation3::from(Vector3::from(mount));
    let base_here = base_of(body);
    let here = Pose::from_isometry(&(base_here.inverse() * target.to_isometry()));
    let reachable = is_reachable(arm, &here);
    let decided = approach(
        target, &here, reachable, body, skill_goal, mount, hull, arm, scene,
    )?;
    Ok(match decided {
        Approach::FromHere => Plan {
            base: Pose::from_isometry(&base_here),
            goal: here,
            repositions: false,
        },
        Approach::FromStandoff(station) => {
            let base = base_of(&station);
            Plan {
                base: Pose::from_isometry(&base),
                goal: Pose::from_isometry(&(base.inverse() * target.to_isometry())),
                repositions: true,
            }
        }
    })
}

/// The skill's generalised path for `plan`: a rollout from the arm's ready pose (where it stands
/// when the motion starts) to the goal, at `dt`.
pub fn path(skill: &Skill, plan: &Plan, arm: &ArmModel, dt: f64) -> Trajectory {
    skill.rollout(&RolloutSpec {
        start: Some(Pose::from_isometry(&arm.forward(&arm.ready))),
        goal: Some(plan.goal),
        dt,
        ..RolloutSpec::default()
    })
}

/// The clearance of `plan`'s path from the site's panels.
pub fn clearance(
    skill: &Skill,
    plan: &Plan,
    arm: &ArmModel,
    scene: &Scene,
    dt: f64,
) -> Result<Clearance, Conflict> {
    site_clearance(
        &path(skill, plan, arm, dt),
        &plan.base,
        arm,
        &arm.ready,
        scene,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::learning::demo::DemonstrationSet;
    use shared::learning::skill::{learn, LearnParams, Method};

    #[test]
    fn cells_put_the_valve_on_the_panel_where_they_say() {
        let demo = Scene::default();
        for cell in Grid::full().cells() {
            let scene = cell.scene(&demo);
            assert!(scene.panel().holds(&scene.valve()), "{cell:?}");
            assert_eq!((scene.panels.len(), scene.valves.len()), (1, 1));
            // The valve keeps its distance off the face, and moved by the cell's offsets.
            let site = cell.site.scene(&demo);
            let panel = site.panel().pose.to_isometry().inverse();
            let before = panel * site.valve().to_isometry();
            let after = panel * scene.valve().to_isometry();
            let d = after.translation.vector - before.translation.vector;
            assert!((d - Vector3::new(0.0, cell.across_m, -cell.up_m)).norm() < 1e-12);
            let turned = before.rotation.angle_to(&after.rotation).to_degrees();
            assert!((turned - cell.angle_deg.abs()).abs() < 1e-9, "{turned}");
        }
        // The turned site: the panel east of the start, facing west (its x, into it, is +y).
        let turned = Site::Turned.scene(&demo);
        let into = turned.panel().pose.rotation() * Vector3::x();
        assert!((into - Vector3::y()).norm() < 1e-12);
        assert!((turned.panel().pose.position[1] - 2.45).abs() < 1e-12);
    }

    /// No generalised path over the grid runs into the panel. The bundled
    /// demonstrations' skill, both methods, every cell of the full grid: the vehicle's station
    /// decided as the vehicle decides it, the rollout from the ready pose, the arm following it.
    #[test]
    fn no_generalised_path_over_the_grid_intersects_the_panel() {
        let demos = DemonstrationSet::bundled().expect("bundled demonstrations");
        let demo = Scene::default();
        let profile = rov_agent::config::work_class();
        let arm = ArmModel::work_class();
        for method in [Method::Udmp, Method::Dmp] {
            let params = LearnParams {
                method,
                ..LearnParams::default()
            };
            let (skill, _) = learn(&demos, &params).expect("the bundled skill learns");
            let mut least: Option<(f64, Cell, usize, String)> = None;
            let mut repositioned = 0;
            for cell in Grid::full().cells() {
                let scene = cell.scene(&demo);
                let plan = plan(
                    &scene.valve(),
                    &scene.vehicle_start,
                    &skill.goal(),
                    profile.arm.mount_m,
                    profile.size_m,
                    &arm,
                    &scene,
                )
                .unwrap_or_else(|e| panic!("{cell:?}: no station: {e}"));
                repositioned += usize::from(plan.repositions);
                match clearance(&skill, &plan, &arm, &scene, 0.02) {
                    Ok(c) => {
                        if least.as_ref().is_none_or(|l| c.min_m < l.0) {
                            least = Some((c.min_m, cell, c.sample, c.part.to_string()));
                        }
                    }
                    Err(e) => panic!("{} {cell:?}: {e}", method.as_str()),
                }
            }
            let (least, at, sample, part) = least.expect("the grid has cells");
            eprintln!(
                "{}: least clearance over the grid {:.1} mm ({part}, sample {sample} of the \
                 path to {at:?}), {repositioned} of {} cells reposition",
                method.as_str(),
                1e3 * least,
                Grid::full().cells().len()
            );
            // Every turned-site cell repositions (its valves are out of reach from the start).
            assert!(repositioned >= Grid::full().cells().len() / 2);
            assert!(least >= 0.01);
        }
    }
}
