//! What a running execute draws: the skill's demonstrations and GMR band (learned in the
//! manipulator base frame) placed where the execute's plan puts the arm base, and the generalised
//! path the vehicle is asked to fly, all in the world frame (NED, metres).
//!
//! The execute handler makes one [`ActiveSkill`] per accepted execute and hands it to
//! [`ActiveSkills`]; a viewer (Foxglove's live connection) subscribes. The value knows neither
//! HTTP nor any viewer's types, and is built only when a viewer listens.

use shared::learning::demo::Trajectory;
use shared::learning::skill::GmrBand;
use shared::pose::Pose;
use std::sync::Arc;
use tokio::sync::broadcast;

/// Executes kept for a viewer that has not read them yet: one per execute, and only the newest
/// per vehicle matters, so a viewer that falls behind loses nothing it still needs.
const CAPACITY: usize = 16;

/// One execute's drawing, in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ActiveSkill {
    pub vehicle: String,
    pub command_id: String,
    pub skill_id: String,
    /// The demonstrations the skill was learned from (those it left out are not drawn).
    pub demonstrations: Vec<WorldDemo>,
    /// The GMR typical trajectory and its spread; `None` for a skill stored without one.
    pub band: Option<WorldBand>,
    /// The generalised path the vehicle is asked to fly: the plan's `path_world`.
    pub path: Vec<[f64; 3]>,
}

/// A demonstration's positions, world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldDemo {
    pub id: String,
    pub position: Vec<[f64; 3]>,
}

/// The GMR band in the world: the mean, and the standard deviation along each axis of the arm
/// base, which is how GMR gives it (a per-axis variance in the base frame); `axes` is the arm
/// base's orientation in the world, so a viewer can draw the spread as ellipsoids turned with it.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldBand {
    pub mean: Vec<[f64; 3]>,
    pub sigma: Vec<[f64; 3]>,
    /// Unit quaternion `[w, x, y, z]`: the base frame's axes in the world.
    pub axes: [f64; 4],
}

/// `positions` (manipulator base frame) seen in the world from the arm base pose `base`.
pub fn to_world(base: &Pose, positions: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let iso = base.to_isometry();
    positions
        .iter()
        .map(|p| {
            let w = iso * nalgebra::Point3::from(*p);
            [w.x, w.y, w.z]
        })
        .collect()
}

impl WorldDemo {
    /// Demonstration `id`, recorded in the base frame, placed at the arm base `base`.
    pub fn place(base: &Pose, id: &str, demo: &Trajectory) -> Self {
        Self {
            id: id.to_string(),
            position: to_world(base, &demo.position),
        }
    }
}

impl WorldBand {
    /// The band (base frame) placed at the arm base `base`. A negative variance (rounding in GMR)
    /// counts as none.
    pub fn place(base: &Pose, band: &GmrBand) -> Self {
        Self {
            mean: to_world(base, &band.position_mean),
            sigma: band
                .position_var
                .iter()
                .map(|v| v.map(|a| a.max(0.0).sqrt()))
                .collect(),
            axes: {
                // Normalised: the plan's pose may be slightly off unit.
                let q = base.rotation();
                [q.w, q.i, q.j, q.k]
            },
        }
    }
}

/// Where execute handlers publish what they draw and viewers subscribe.
#[derive(Clone)]
pub struct ActiveSkills(broadcast::Sender<Arc<ActiveSkill>>);

impl Default for ActiveSkills {
    fn default() -> Self {
        Self(broadcast::channel(CAPACITY).0)
    }
}

impl ActiveSkills {
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<ActiveSkill>> {
        self.0.subscribe()
    }

    /// Whether any viewer listens: the drawing is built (demonstrations read from the store) only
    /// then.
    pub fn watched(&self) -> bool {
        self.0.receiver_count() > 0
    }

    pub fn publish(&self, drawing: ActiveSkill) {
        // Sending fails only when nobody listens, which is no error for the execute.
        let _ = self.0.send(Arc::new(drawing));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Base 10 m north, 90 m down, turned a quarter turn about z (down): the base's x axis points
    /// east in the world.
    fn base() -> Pose {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        Pose::new([10.0, 0.0, 90.0], [h, 0.0, 0.0, h])
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < 1e-9)
    }

    #[test]
    fn base_frame_positions_land_where_the_arm_base_puts_them() {
        let w = to_world(&base(), &[[1.0, 0.0, 0.0], [0.0, 2.0, 0.5]]);
        assert!(close(w[0], [10.0, 1.0, 90.0]), "{w:?}");
        assert!(close(w[1], [8.0, 0.0, 90.5]), "{w:?}");
    }

    #[test]
    fn a_band_keeps_its_spread_along_the_base_axes_and_says_how_they_turn() {
        let band = GmrBand {
            t: vec![0.0, 1.0],
            position_mean: vec![[0.0; 3], [1.0, 0.0, 0.0]],
            position_var: vec![[0.04, 0.01, 0.0], [-1e-12, 0.0, 0.09]],
            orientation_mean: vec![[1.0, 0.0, 0.0, 0.0]; 2],
            orientation_var: vec![[0.0; 3]; 2],
        };
        let w = WorldBand::place(&base(), &band);
        assert!(close(w.mean[1], [10.0, 1.0, 90.0]), "{:?}", w.mean);
        assert!(close(w.sigma[0], [0.2, 0.1, 0.0]), "{:?}", w.sigma);
        assert!(close(w.sigma[1], [0.0, 0.0, 0.3]), "{:?}", w.sigma);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let [qw, qx, qy, qz] = w.axes;
        assert!(
            close([qw, qx, qy], [h, 0.0, 0.0]) && (qz - h).abs() < 1e-9,
            "{:?}",
            w.axes
        );
    }
}
