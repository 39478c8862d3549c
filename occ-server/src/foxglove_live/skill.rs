//! The active skill's entities on `/scene`: its demonstrations, GMR band and generalised path, in
//! the world frame, from the execute handler's [`ActiveSkill`] (docs/ecosystem.md).

use super::{fx_pose, rgba, WORLD_FRAME};
use crate::active_skill::ActiveSkill;
use foxglove::messages::{
    Color, KeyValuePair, LinePrimitive, Point3, SceneEntity, SceneEntityDeletion, SpherePrimitive,
    Timestamp, Vector3,
};
use shared::pose::Pose;

/// The parts of a vehicle's active skill, each the entity `<vehicle>/skill/<part>`.
const SKILL_PARTS: [&str; 3] = ["demonstrations", "band", "path"];
/// Points per drawn line of a skill at most: a demonstration recorded at 50-100 Hz has thousands,
/// more than a 3D view can tell apart at arm's scale.
const SKILL_LINE_POINTS: usize = 300;
/// Ellipsoids along the band: enough to read its spread as a tube.
const BAND_ELLIPSOIDS: usize = 40;
/// The smallest drawn ellipsoid axis (m): the band's spread is nil where every demonstration
/// starts and ends, and a zero-size primitive does not draw.
const BAND_MIN_SIZE_M: f64 = 0.002;

/// The id of part `part` (one of [`SKILL_PARTS`]) of `vehicle`'s active skill.
fn skill_entity_id(vehicle: &str, part: &str) -> String {
    format!("{vehicle}/skill/{part}")
}

/// An execute's skill as scene entities in the world frame: its demonstrations (one thin line
/// each, in the order the `demonstrations` metadata names them), its GMR band (the mean line and
/// ellipsoids of ±2 sigma along the arm base's axes) and the generalised path. A part with nothing
/// to draw is left out.
pub(super) fn skill_entities(d: &ActiveSkill, now: Timestamp) -> Vec<SceneEntity> {
    let entity = |part: &str| SceneEntity {
        timestamp: Some(now),
        frame_id: WORLD_FRAME.into(),
        id: skill_entity_id(&d.vehicle, part),
        metadata: vec![
            key_value("skill", &d.skill_id),
            key_value("command", &d.command_id),
        ],
        ..Default::default()
    };
    let mut out = Vec::new();
    let demos: Vec<_> = d
        .demonstrations
        .iter()
        .filter(|demo| demo.position.len() >= 2)
        .collect();
    if !demos.is_empty() {
        let mut e = entity("demonstrations");
        let ids: Vec<&str> = demos.iter().map(|demo| demo.id.as_str()).collect();
        e.metadata.push(key_value("demonstrations", &ids.join(",")));
        e.lines = demos
            .iter()
            .map(|demo| line_strip(&demo.position, 0.004, rgba(0.65, 0.75, 0.9, 0.8)))
            .collect();
        out.push(e);
    }
    if let Some(band) = d.band.as_ref().filter(|b| b.mean.len() >= 2) {
        let mut e = entity("band");
        e.lines = vec![line_strip(&band.mean, 0.008, rgba(0.25, 0.5, 1.0, 1.0))];
        e.spheres = spread(band.mean.len().min(band.sigma.len()), BAND_ELLIPSOIDS)
            .into_iter()
            .map(|i| {
                let [sx, sy, sz] = band.sigma[i].map(|s| (4.0 * s).max(BAND_MIN_SIZE_M));
                SpherePrimitive {
                    pose: Some(fx_pose(&Pose::new(band.mean[i], band.axes))),
                    // Diameters: 2 sigma either side of the mean.
                    size: Some(Vector3 {
                        x: sx,
                        y: sy,
                        z: sz,
                    }),
                    color: Some(rgba(0.25, 0.5, 1.0, 0.15)),
                }
            })
            .collect();
        out.push(e);
    }
    if d.path.len() >= 2 {
        let mut e = entity("path");
        e.lines = vec![line_strip(&d.path, 0.012, rgba(1.0, 0.55, 0.1, 1.0))];
        out.push(e);
    }
    out
}

/// Deletions of the parts of `vehicle`'s skill that `entities` does not replace.
pub(super) fn skill_deletions(
    vehicle: &str,
    entities: &[SceneEntity],
    now: Timestamp,
) -> Vec<SceneEntityDeletion> {
    SKILL_PARTS
        .iter()
        .map(|part| skill_entity_id(vehicle, part))
        .filter(|id| !entities.iter().any(|e| &e.id == id))
        .map(|id| SceneEntityDeletion {
            timestamp: Some(now),
            // 0 = MATCHING_ID.
            r#type: 0,
            id,
        })
        .collect()
}

/// A line through `points` (world frame), at most [`SKILL_LINE_POINTS`] of them, first and last
/// kept.
fn line_strip(points: &[[f64; 3]], thickness: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        // 0 = LINE_STRIP.
        r#type: 0,
        pose: Some(fx_pose(&Pose::IDENTITY)),
        thickness,
        scale_invariant: false,
        points: spread(points.len(), SKILL_LINE_POINTS)
            .into_iter()
            .map(|i| {
                let [x, y, z] = points[i];
                Point3 { x, y, z }
            })
            .collect(),
        color: Some(color),
        ..Default::default()
    }
}

/// At most `max` indices into `n` items, evenly spread, the first and the last among them.
fn spread(n: usize, max: usize) -> Vec<usize> {
    let max = max.max(2);
    if n <= max {
        return (0..n).collect();
    }
    (0..max).map(|i| i * (n - 1) / (max - 1)).collect()
}

fn key_value(key: &str, value: &str) -> KeyValuePair {
    KeyValuePair {
        key: key.into(),
        value: value.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::active_skill::{WorldBand, WorldDemo};
    use shared::learning::demo::Trajectory;
    use shared::learning::skill::GmrBand;

    const H: f64 = std::f64::consts::FRAC_1_SQRT_2;

    /// The arm base 10 m north at 90 m depth, turned a quarter turn about down: its x axis points
    /// east.
    fn base() -> Pose {
        Pose::new([10.0, 0.0, 90.0], [H, 0.0, 0.0, H])
    }

    fn demo(points: &[[f64; 3]]) -> Trajectory {
        Trajectory {
            t: (0..points.len()).map(|i| i as f64).collect(),
            position: points.to_vec(),
            orientation: vec![[1.0, 0.0, 0.0, 0.0]; points.len()],
        }
    }

    fn drawing(with_band: bool) -> ActiveSkill {
        let band = GmrBand {
            t: vec![0.0, 1.0],
            position_mean: vec![[0.0; 3], [1.0, 0.0, 0.0]],
            position_var: vec![[0.01, 0.0, 0.0], [0.0, 0.04, 0.0]],
            orientation_mean: vec![[1.0, 0.0, 0.0, 0.0]; 2],
            orientation_var: vec![[0.0; 3]; 2],
        };
        ActiveSkill {
            vehicle: "rov-1".into(),
            command_id: "cmd-7".into(),
            skill_id: "skill-3".into(),
            demonstrations: vec![
                WorldDemo::place(&base(), "demo-a", &demo(&[[0.0; 3], [1.0, 0.0, 0.0]])),
                // A single sample is no line: left out.
                WorldDemo::place(&base(), "demo-b", &demo(&[[0.0; 3]])),
                WorldDemo::place(
                    &base(),
                    "demo-c",
                    &demo(&[[0.0; 3], [0.0, 2.0, 0.0], [0.0, 2.0, 0.5]]),
                ),
            ],
            band: with_band.then(|| WorldBand::place(&base(), &band)),
            path: (0..500)
                .map(|i| [10.0 + i as f64 * 1e-3, 0.0, 90.0])
                .collect(),
        }
    }

    fn at(p: &Point3) -> [f64; 3] {
        [p.x, p.y, p.z]
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-9)
    }

    fn meta<'a>(e: &'a SceneEntity, key: &str) -> Option<&'a str> {
        e.metadata
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.as_str())
    }

    #[test]
    fn an_active_skill_draws_its_demonstrations_band_and_path_in_the_world_foxglove() {
        let entities = skill_entities(&drawing(true), Timestamp::now());
        let ids: Vec<&str> = entities.iter().map(|e| e.id.as_str()).collect();
        assert_eq!(
            ids,
            [
                "rov-1/skill/demonstrations",
                "rov-1/skill/band",
                "rov-1/skill/path"
            ]
        );
        for e in &entities {
            assert_eq!(e.frame_id, WORLD_FRAME);
            assert!(!e.frame_locked, "{}", e.id);
            assert_eq!(meta(e, "command"), Some("cmd-7"));
            assert_eq!(meta(e, "skill"), Some("skill-3"));
        }

        let demos = &entities[0];
        assert_eq!(meta(demos, "demonstrations"), Some("demo-a,demo-c"));
        assert_eq!(demos.lines.len(), 2);
        // Base x (1 m) is world east; base y (2 m) is world south; base z stays down.
        assert!(close(at(&demos.lines[0].points[1]), [10.0, 1.0, 90.0]));
        assert!(close(at(&demos.lines[1].points[2]), [8.0, 0.0, 90.5]));

        let band = &entities[1];
        assert_eq!(band.lines.len(), 1);
        assert!(close(at(&band.lines[0].points[1]), [10.0, 1.0, 90.0]));
        assert_eq!(band.spheres.len(), 2);
        let size = |s: &SpherePrimitive| {
            let v = s.size.expect("size");
            [v.x, v.y, v.z]
        };
        // ±2 sigma along the base's axes: sigma 0.1 m along x is 0.4 m across.
        assert!(close(
            size(&band.spheres[0]),
            [0.4, BAND_MIN_SIZE_M, BAND_MIN_SIZE_M]
        ));
        assert!(close(
            size(&band.spheres[1]),
            [BAND_MIN_SIZE_M, 0.8, BAND_MIN_SIZE_M]
        ));
        let pose = band.spheres[1].pose.expect("pose");
        let p = pose.position.expect("position");
        assert!(close([p.x, p.y, p.z], [10.0, 1.0, 90.0]));
        let q = pose.orientation.expect("orientation");
        assert!(close([q.x, q.y, q.z - H], [0.0; 3]) && (q.w - H).abs() < 1e-9);

        // The path, thinned to what a view can show, keeps its ends.
        let path = &entities[2].lines[0].points;
        assert_eq!(path.len(), SKILL_LINE_POINTS);
        assert!(close(at(&path[0]), [10.0, 0.0, 90.0]));
        assert!(close(at(&path[SKILL_LINE_POINTS - 1]), [10.499, 0.0, 90.0]));

        // Nothing of the previous skill stays when every part is replaced.
        assert!(skill_deletions("rov-1", &entities, Timestamp::now()).is_empty());
    }

    #[test]
    fn a_skill_without_a_band_deletes_the_previous_band_foxglove() {
        let entities = skill_entities(&drawing(false), Timestamp::now());
        assert_eq!(entities.len(), 2);
        let deletions = skill_deletions("rov-1", &entities, Timestamp::now());
        let deleted: Vec<(&str, i32)> = deletions
            .iter()
            .map(|d| (d.id.as_str(), d.r#type))
            .collect();
        assert_eq!(deleted, [("rov-1/skill/band", 0)]);
    }

    #[test]
    fn thinning_keeps_the_ends_and_spreads_the_rest_foxglove() {
        assert_eq!(spread(10, 4), [0, 3, 6, 9]);
        assert_eq!(spread(3, 300), [0, 1, 2]);
        assert_eq!(spread(5, 1), [0, 4]);
        assert!(spread(0, 300).is_empty());
    }
}
