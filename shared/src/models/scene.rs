//! The work site: its panels and the valves mounted on them, where the vehicle starts, at what
//! depth, and the seabed. World frame is NED (x north, y east, z down, metres, origin at the sea
//! surface).
//!
//! The default site is the seed's valve-gripping task at 95 m, widened to a site: the vehicle holds
//! station facing north in front of a vertical subsea panel (`panel-1`); its first valve
//! (`valve-1`, the default valve of `GET /scene` and the one the bundled demonstrations grip) is a
//! vertical T-bar standing 0.1 m off the panel face, within reach of the 1.6 m arm (about 1.1 m in
//! front of the manipulator base). Two more valves sit on the same panel, one of them turned, and
//! a second panel stands west of the vehicle, facing east, with one valve: the ones out of the
//! arm's reach are where the vehicle repositions itself.
//!
//! A valve pose is the grasp pose: its x axis is the approach direction of the gripper (into the
//! panel) and the bar lies along its z axis, so the jaws (closing along tool y) close across it.
//! A panel's pose is its centre; its x axis is its thickness and points away from its face (the
//! face is its -x side), y its width, z its height.

use crate::pose::Pose;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// How far in front of a panel's face a valve's grasp pose may stand (m).
pub const MAX_OFF_FACE_M: f64 = 0.5;

/// One panel of the site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Panel {
    pub id: String,
    /// Centre of the panel (world frame).
    #[serde(flatten)]
    pub pose: Pose,
    /// Extent along the panel's own x (thickness), y (width) and z (height), metres.
    #[serde(default = "default_panel_size")]
    pub size_m: [f64; 3],
}

impl Panel {
    /// Whether `target` is a valve on this panel: on its face, within its extent, at most
    /// [`MAX_OFF_FACE_M`] in front of it, approached into it.
    pub fn holds(&self, target: &Pose) -> bool {
        let [thick, width, height] = self.size_m;
        let local = self.pose.to_isometry().inverse() * target.to_isometry();
        let p = local.translation.vector;
        let off_face = -0.5 * thick - p.x;
        let approach = local.rotation * Vector3::x();
        (0.0..=MAX_OFF_FACE_M).contains(&off_face)
            && p.y.abs() <= 0.5 * width
            && p.z.abs() <= 0.5 * height
            && approach.x > 0.5
    }

    /// Length of a valve's stem: from its bar's axis to this panel's face, along the face's
    /// normal (at least 2 cm, at most 1 m).
    pub fn stem_length(&self, valve: &Pose) -> f64 {
        let panel = self.pose.to_isometry();
        let face_point = panel * nalgebra::Point3::new(-0.5 * self.size_m[0], 0.0, 0.0);
        let normal = panel.rotation * Vector3::x();
        let d = (face_point.coords - valve.translation()).dot(&normal);
        d.clamp(0.02, 1.0)
    }
}

/// One valve: its grasp pose and the panel it is mounted on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Valve {
    pub id: String,
    /// The id of the panel it stands on.
    pub panel: String,
    /// The grasp pose (world frame).
    #[serde(flatten)]
    pub pose: Pose,
}

/// The work site. Always holds at least one panel and one valve; the first valve is the default
/// one (`valve` in `GET /scene`, and what [`Scene::valve`] and [`Scene::with_valve`] mean).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SceneFile", into = "SceneFile")]
pub struct Scene {
    pub panels: Vec<Panel>,
    pub valves: Vec<Valve>,
    /// Where the vehicle holds station at start (world frame, body frame x forward, z down).
    pub vehicle_start: Pose,
    /// Nominal working depth in metres (the seed's experiment: 95 m).
    pub depth_m: f64,
    /// Radius and length of every valve's handle bar (m).
    pub handle_radius_m: f64,
    pub handle_length_m: f64,
    /// Depth of the flat seabed (m).
    pub seabed_depth_m: f64,
}

/// A scenario file and `GET /scene` as JSON. A site lists `panels` and `valves`; a file of a
/// single valve and panel (`valve`, `panel`, `panel_size_m`: the first scenario format) still
/// loads, as the site of that panel with that valve. Written out, the default valve and its panel
/// are repeated as `valve`, `panel` and `panel_size_m` for readers of that format.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct SceneFile {
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    panels: Vec<Panel>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    valves: Vec<Valve>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    valve: Option<Pose>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    panel: Option<Pose>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    panel_size_m: Option<[f64; 3]>,
    vehicle_start: Pose,
    depth_m: f64,
    #[serde(default = "default_handle")]
    handle_radius_m: f64,
    #[serde(default = "default_handle_length")]
    handle_length_m: f64,
    #[serde(default = "default_seabed")]
    seabed_depth_m: f64,
}

impl TryFrom<SceneFile> for Scene {
    type Error = SceneError;

    fn try_from(f: SceneFile) -> Result<Self, SceneError> {
        let (panels, valves) = match (f.panels.is_empty(), f.valve, f.panel) {
            (false, _, _) => (f.panels, f.valves),
            (true, Some(valve), Some(panel)) => (
                vec![Panel {
                    id: DEFAULT_PANEL.into(),
                    pose: panel,
                    size_m: f.panel_size_m.unwrap_or_else(default_panel_size),
                }],
                vec![Valve {
                    id: DEFAULT_VALVE.into(),
                    panel: DEFAULT_PANEL.into(),
                    pose: valve,
                }],
            ),
            _ => return Err(SceneError::NoSite),
        };
        let scene = Scene {
            panels,
            valves,
            vehicle_start: f.vehicle_start,
            depth_m: f.depth_m,
            handle_radius_m: f.handle_radius_m,
            handle_length_m: f.handle_length_m,
            seabed_depth_m: f.seabed_depth_m,
        };
        scene.validate()?;
        Ok(scene)
    }
}

impl From<Scene> for SceneFile {
    fn from(s: Scene) -> Self {
        let default_panel = s.panel().clone();
        SceneFile {
            valve: Some(s.valve()),
            panel: Some(default_panel.pose),
            panel_size_m: Some(default_panel.size_m),
            panels: s.panels,
            valves: s.valves,
            vehicle_start: s.vehicle_start,
            depth_m: s.depth_m,
            handle_radius_m: s.handle_radius_m,
            handle_length_m: s.handle_length_m,
            seabed_depth_m: s.seabed_depth_m,
        }
    }
}

fn default_panel_size() -> [f64; 3] {
    [0.1, 2.0, 1.6]
}
fn default_handle() -> f64 {
    0.025
}
fn default_handle_length() -> f64 {
    0.2
}
fn default_seabed() -> f64 {
    97.0
}

/// Ids of the default panel and valve (and of the one panel and valve of a first-format file).
pub const DEFAULT_PANEL: &str = "panel-1";
pub const DEFAULT_VALVE: &str = "valve-1";

#[derive(Debug, Error, PartialEq)]
pub enum SceneError {
    #[error("scene: {0} is not a valid pose (non-finite value or zero quaternion)")]
    InvalidPose(String),
    #[error("scene: {0} must be a positive finite number")]
    NotPositive(String),
    #[error("scene: the seabed ({seabed} m) must be deeper than the vehicle start ({start} m)")]
    SeabedAboveVehicle { seabed: f64, start: f64 },
    #[error(
        "scene: a site needs at least one panel and one valve (`panels` and `valves`, or `panel` \
         and `valve`)"
    )]
    NoSite,
    #[error("scene: the id {0:?} is used twice (panel and valve ids must be unique)")]
    DuplicateId(String),
    #[error("scene: an id must be 1-64 letters, digits, '-' or '_' (got {0:?})")]
    BadId(String),
    #[error("scene: valve {valve} names the panel {panel:?}, which the site does not have")]
    UnknownPanel { valve: String, panel: String },
    #[error(
        "scene: valve {valve} is not on the face of panel {panel}: a valve stands within the \
         panel's width and height, up to {MAX_OFF_FACE_M} m in front of its face, approached into it"
    )]
    OffPanel { valve: String, panel: String },
    #[error("scene: the site has no valve {0:?}")]
    UnknownValve(String),
    #[error(
        "scene: the pose is not on the face of any of the site's {panels} panels: a valve stands \
         within a panel's width and height, up to {MAX_OFF_FACE_M} m in front of its face, \
         approached into it"
    )]
    NotOnAnyPanel { panels: usize },
}

/// Depth of the seed's experiment (m).
pub const DEFAULT_DEPTH_M: f64 = 95.0;

fn yawed(deg: f64) -> [f64; 4] {
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians());
    [q.w, q.i, q.j, q.k]
}

/// A valve on the main panel's face turned `roll_deg` about its own axis (the stem).
fn rolled(deg: f64) -> [f64; 4] {
    let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), deg.to_radians());
    [q.w, q.i, q.j, q.k]
}

impl Scene {
    /// The default site at `depth` metres (the vehicle's start depth); everything else keeps its
    /// place relative to the vehicle.
    pub fn at_depth(depth: f64) -> Self {
        let d = depth - DEFAULT_DEPTH_M;
        let valve = |id: &str, panel: &str, position: [f64; 3], orientation: [f64; 4]| Valve {
            id: id.into(),
            panel: panel.into(),
            pose: Pose::new(position, orientation),
        };
        Self {
            panels: vec![
                Panel {
                    id: DEFAULT_PANEL.into(),
                    pose: Pose::new([2.45, 0.0, 95.6 + d], [1.0, 0.0, 0.0, 0.0]),
                    size_m: default_panel_size(),
                },
                // West of the vehicle's start, its face to the east: its x axis points west.
                Panel {
                    id: "panel-2".into(),
                    pose: Pose::new([1.0, -3.2, 95.6 + d], yawed(-90.0)),
                    size_m: [0.1, 1.6, 1.2],
                },
            ],
            valves: vec![
                valve(
                    DEFAULT_VALVE,
                    DEFAULT_PANEL,
                    [2.30, 0.0, 95.65 + d],
                    [1.0, 0.0, 0.0, 0.0],
                ),
                valve(
                    "valve-2",
                    DEFAULT_PANEL,
                    [2.30, 0.6, 95.35 + d],
                    rolled(30.0),
                ),
                valve(
                    "valve-3",
                    DEFAULT_PANEL,
                    [2.30, -0.6, 95.9 + d],
                    [1.0, 0.0, 0.0, 0.0],
                ),
                valve("valve-4", "panel-2", [1.0, -3.05, 95.6 + d], yawed(-90.0)),
            ],
            vehicle_start: Pose::new([0.0, 0.0, depth], [1.0, 0.0, 0.0, 0.0]),
            depth_m: depth,
            handle_radius_m: default_handle(),
            handle_length_m: default_handle_length(),
            seabed_depth_m: default_seabed() + d,
        }
    }

    /// The site of one panel and one valve (the first scenario format, and experiments that move
    /// a single valve over a panel).
    pub fn single(panel: Panel, valve: Pose, like: &Scene) -> Self {
        Self {
            valves: vec![Valve {
                id: DEFAULT_VALVE.into(),
                panel: panel.id.clone(),
                pose: valve,
            }],
            panels: vec![panel],
            ..like.clone()
        }
    }

    /// The same site with every panel and valve turned by `yaw_rad` about the vertical through the
    /// vehicle's start (which stays as it is).
    pub fn turned(mut self, yaw_rad: f64) -> Self {
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
        let about = self.vehicle_start.translation();
        let turn = |p: &mut Pose| {
            let iso = p.to_isometry();
            *p = Pose::from_isometry(&nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::from(about + yaw * (iso.translation.vector - about)),
                yaw * iso.rotation,
            ));
        };
        self.panels.iter_mut().for_each(|p| turn(&mut p.pose));
        self.valves.iter_mut().for_each(|v| turn(&mut v.pose));
        self
    }

    /// The default valve's grasp pose.
    pub fn valve(&self) -> Pose {
        self.valves.first().map_or(Pose::IDENTITY, |v| v.pose)
    }

    /// The panel the default valve stands on.
    pub fn panel(&self) -> &Panel {
        let id = self.valves.first().map(|v| v.panel.as_str());
        self.panels
            .iter()
            .find(|p| Some(p.id.as_str()) == id)
            .unwrap_or(&self.panels[0])
    }

    /// The panel a valve stands on.
    pub fn panel_of(&self, valve: &Valve) -> Option<&Panel> {
        self.panels.iter().find(|p| p.id == valve.panel)
    }

    /// The panel `target` is a valve on, if any (the first, should panels touch).
    pub fn panel_holding(&self, target: &Pose) -> Option<&Panel> {
        self.panels.iter().find(|p| p.holds(target))
    }

    pub fn valve_index(&self, id: &str) -> Option<usize> {
        self.valves.iter().position(|v| v.id == id)
    }

    /// The same site with the default valve moved (a new target for a skill), on its panel.
    pub fn with_valve(mut self, valve: Pose) -> Self {
        if let Some(v) = self.valves.first_mut() {
            v.pose = valve;
        }
        self
    }

    /// Moves the valve `id` to `pose`, onto whichever panel's face holds it.
    pub fn move_valve(&mut self, id: &str, pose: Pose) -> Result<(), SceneError> {
        let i = self
            .valve_index(id)
            .ok_or_else(|| SceneError::UnknownValve(id.to_string()))?;
        if !pose.is_valid() {
            return Err(SceneError::InvalidPose(format!("valve {id}")));
        }
        let panel = self
            .panel_holding(&pose)
            .ok_or(SceneError::NotOnAnyPanel {
                panels: self.panels.len(),
            })?
            .id
            .clone();
        let v = &mut self.valves[i];
        v.pose = pose;
        v.panel = panel;
        Ok(())
    }

    pub fn validate(&self) -> Result<(), SceneError> {
        if self.panels.is_empty() || self.valves.is_empty() {
            return Err(SceneError::NoSite);
        }
        let mut ids = std::collections::HashSet::new();
        let ids_ok = |id: &str| {
            !id.is_empty()
                && id.len() <= 64
                && id
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        };
        for p in &self.panels {
            if !ids_ok(&p.id) {
                return Err(SceneError::BadId(p.id.clone()));
            }
            if !ids.insert(p.id.as_str()) {
                return Err(SceneError::DuplicateId(p.id.clone()));
            }
            if !p.pose.is_valid() {
                return Err(SceneError::InvalidPose(format!("panel {}", p.id)));
            }
            for (k, v) in p.size_m.iter().enumerate() {
                if !(v.is_finite() && *v > 0.0) {
                    return Err(SceneError::NotPositive(format!(
                        "panel {} size_m[{k}]",
                        p.id
                    )));
                }
            }
        }
        for v in &self.valves {
            if !ids_ok(&v.id) {
                return Err(SceneError::BadId(v.id.clone()));
            }
            if !ids.insert(v.id.as_str()) {
                return Err(SceneError::DuplicateId(v.id.clone()));
            }
            if !v.pose.is_valid() {
                return Err(SceneError::InvalidPose(format!("valve {}", v.id)));
            }
            let panel = self.panel_of(v).ok_or_else(|| SceneError::UnknownPanel {
                valve: v.id.clone(),
                panel: v.panel.clone(),
            })?;
            if !panel.holds(&v.pose) {
                return Err(SceneError::OffPanel {
                    valve: v.id.clone(),
                    panel: panel.id.clone(),
                });
            }
        }
        if !self.vehicle_start.is_valid() {
            return Err(SceneError::InvalidPose("vehicle_start".into()));
        }
        for (name, v) in [
            ("depth_m", self.depth_m),
            ("handle_radius_m", self.handle_radius_m),
            ("handle_length_m", self.handle_length_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(SceneError::NotPositive(name.into()));
            }
        }
        if !(self.seabed_depth_m.is_finite()
            && self.seabed_depth_m > self.vehicle_start.position[2])
        {
            return Err(SceneError::SeabedAboveVehicle {
                seabed: self.seabed_depth_m,
                start: self.vehicle_start.position[2],
            });
        }
        Ok(())
    }
}

impl Default for Scene {
    fn default() -> Self {
        Self::at_depth(DEFAULT_DEPTH_M)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_site_is_valid_and_moves_with_depth() {
        let s = Scene::default();
        s.validate().unwrap();
        assert_eq!(s.valves.len(), 4);
        assert_eq!(s.panels.len(), 2);
        let deep = Scene::at_depth(300.0);
        deep.validate().unwrap();
        assert!((deep.valve().position[2] - s.valve().position[2] - 205.0).abs() < 1e-9);
        let moved = s
            .clone()
            .with_valve(Pose::new([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]));
        assert_eq!(
            moved.validate(),
            Err(SceneError::InvalidPose("valve valve-1".into()))
        );
    }

    #[test]
    fn a_first_format_scenario_loads_as_a_site_of_one_panel_and_round_trips() {
        let text = r#"{"valve": {"position": [1.9, 0, 95], "orientation": [1, 0, 0, 0]},
            "panel": {"position": [2, 0, 95], "orientation": [1, 0, 0, 0]},
            "vehicle_start": {"position": [0, 0, 95], "orientation": [1, 0, 0, 0]}, "depth_m": 95}"#;
        let old: Scene = serde_json::from_str(text).unwrap();
        assert_eq!(old.panel().size_m, [0.1, 2.0, 1.6]);
        assert_eq!(old.valves[0].id, DEFAULT_VALVE);
        assert_eq!(old.valve().position, [1.9, 0.0, 95.0]);
        // Written out, it keeps the first format's fields beside the site's.
        let json = serde_json::to_value(Scene::default()).unwrap();
        assert_eq!(json["valve"]["position"][0], 2.30);
        assert_eq!(json["valves"][3]["id"], "valve-4");
        assert_eq!(json["valves"][3]["panel"], "panel-2");
        assert!(json["valves"][3]["orientation"].is_array());
        let back: Scene = serde_json::from_value(json).unwrap();
        assert_eq!(back, Scene::default());
    }

    #[test]
    fn bad_sites_are_refused_naming_the_problem() {
        let parse = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v = serde_json::to_value(Scene::default()).unwrap();
            f(&mut v);
            serde_json::from_value::<Scene>(v).unwrap_err().to_string()
        };
        let e = parse(&|v| v["valves"][1]["id"] = "panel-1".into());
        assert!(e.contains("\"panel-1\" is used twice"), "{e}");
        let e = parse(&|v| v["valves"][1]["panel"] = "panel-9".into());
        assert!(e.contains("names the panel \"panel-9\""), "{e}");
        // 1.5 m in front of the panel's face: not on it.
        let e = parse(&|v| v["valves"][2]["position"][0] = 0.8.into());
        assert!(
            e.contains("valve-3 is not on the face of panel panel-1"),
            "{e}"
        );
        let e = parse(&|v| {
            v["panels"] = serde_json::json!([]);
            v.as_object_mut().unwrap().remove("valve");
        });
        assert!(e.contains("at least one panel and one valve"), "{e}");
    }

    #[test]
    fn a_valve_moves_onto_whichever_panel_holds_it_and_not_into_open_water() {
        let mut s = Scene::default();
        // valve-1 onto panel-2's face, 0.15 m in front of it.
        let onto = Pose::new([1.3, -3.0, 95.5], yawed(-90.0));
        s.move_valve(DEFAULT_VALVE, onto).unwrap();
        assert_eq!(s.valves[0].panel, "panel-2");
        s.validate().unwrap();
        let open_water = Pose::new([10.0, 0.0, 95.0], [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(
            s.move_valve("valve-2", open_water),
            Err(SceneError::NotOnAnyPanel { panels: 2 })
        );
        assert_eq!(
            s.move_valve("valve-9", onto),
            Err(SceneError::UnknownValve("valve-9".into()))
        );
        // Facing away from the panel (approach out of it): not a valve on it.
        let backwards = Pose::new([2.30, 0.0, 95.65], yawed(180.0));
        assert!(s.move_valve("valve-3", backwards).is_err());
        // The stem of the default valve: 0.1 m from the bar to the face.
        let site = Scene::default();
        assert!((site.panel().stem_length(&site.valve()) - 0.1).abs() < 1e-9);
    }
}
