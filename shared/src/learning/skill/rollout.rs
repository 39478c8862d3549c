//! Offline rollouts of a skill ([`Skill::rollout`]): the executor run at a fixed step until settled.

use super::Skill;
use crate::learning::demo::Trajectory;
use crate::learning::dmp::{Coupling, Uncoupled};
use crate::math::qnormalize;
use crate::pose::Pose;
use serde::{Deserialize, Serialize};

/// What a rollout should do. `Default`: the skill's own start (with its start velocity) and goal, its
/// own duration, 100 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RolloutSpec {
    /// Start pose; when given, the motion starts at rest unless `start_velocity` says otherwise.
    pub start: Option<Pose>,
    pub goal: Option<Pose>,
    /// Initial velocity, linear m/s then angular rad/s.
    pub start_velocity: Option<[f64; 6]>,
    /// Duration (temporal scaling: tau); the skill's own when `None`.
    pub duration: Option<f64>,
    pub dt: f64,
}

impl Default for RolloutSpec {
    fn default() -> Self {
        Self {
            start: None,
            goal: None,
            start_velocity: None,
            duration: None,
            dt: 0.01,
        }
    }
}

/// A rollout that has not settled after this many durations stops anyway (for slow gain presets).
const MAX_DURATIONS: f64 = 20.0;

impl Skill {
    /// An offline rollout: runs the duration, then on until settled at the goal (position within
    /// 0.1 mm, speed under 1 mm/s, orientation within 1 mrad), at most 20 durations.
    pub fn rollout(&self, spec: &RolloutSpec) -> Trajectory {
        self.rollout_coupled(spec, &Uncoupled)
    }

    /// [`Skill::rollout`] with `coupling` on the position DMP at every step, exactly as the
    /// vehicle's executor applies it ([`super::SkillExecutor::step_coupled`]).
    pub fn rollout_coupled(
        &self,
        spec: &RolloutSpec,
        coupling: &(impl Coupling + ?Sized),
    ) -> Trajectory {
        let dt = if spec.dt.is_finite() && spec.dt > 0.0 {
            spec.dt
        } else {
            0.01
        };
        let duration = spec
            .duration
            .filter(|d| d.is_finite() && *d > 0.0)
            .unwrap_or(self.duration);
        let (start, default_velocity) = match spec.start.filter(Pose::is_valid) {
            Some(s) => (s, [0.0; 6]),
            None => {
                // Temporal scaling slows the start velocity with the rest of the motion.
                let k = self.duration / duration;
                (self.start, self.start_velocity.map(|v| v * k))
            }
        };
        let velocity = spec
            .start_velocity
            .filter(|v| v.iter().all(|x| x.is_finite()))
            .unwrap_or(default_velocity);
        let goal = spec.goal.filter(Pose::is_valid).unwrap_or(self.goal);
        let mut ex = self.start_executor(start, velocity, goal, dt, duration);
        let max_steps = ((MAX_DURATIONS * duration) / dt).ceil() as usize;
        let mut t = vec![0.0];
        let mut position = vec![start.position];
        let mut orientation = vec![qnormalize(&start.orientation).unwrap_or([1.0, 0.0, 0.0, 0.0])];
        for i in 1..=max_steps {
            let st = ex.step_coupled(&goal, &[0.0; 3], coupling);
            t.push(i as f64 * dt);
            position.push(st.pose.position);
            orientation.push(st.pose.orientation);
            if st.done {
                break;
            }
        }
        Trajectory {
            t,
            position,
            orientation,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::skill::test_support::{dist, learned};
    use crate::learning::skill::Method;
    use crate::math::{from_rpy, norm3, qmul, rotation_error};

    #[test]
    fn rollouts_end_settled_at_new_goals_from_new_starts() {
        let (skill, _) = learned(Method::Udmp);
        let goal = Pose::new(
            [1.25, -0.08, 0.38],
            qmul(&from_rpy(0.05, -0.1, 0.2), &skill.goal().orientation),
        );
        let start = Pose::new([0.55, 0.05, 0.5], from_rpy(0.1, 0.3, -0.1));
        let tr = skill.rollout(&RolloutSpec {
            start: Some(start),
            goal: Some(goal),
            ..RolloutSpec::default()
        });
        assert_eq!(tr.position[0], start.position);
        let n = tr.len();
        assert!(tr.duration() >= skill.duration() - 0.011);
        assert!(dist(&tr.position[n - 1], &goal.position) < 1e-4);
        assert!(norm3(&rotation_error(&goal.orientation, &tr.orientation[n - 1])) < 1e-3);
        // The path stays in a sane region around start and goal (no blow-up, no mirroring).
        assert!(tr.position.iter().all(|p| p[0] > 0.2 && p[0] < 1.6));
    }

    #[test]
    fn temporal_scaling_keeps_the_reproduction_error_bounded() {
        let (skill, _) = learned(Method::Udmp);
        let base = skill.rollout(&RolloutSpec::default());
        let slow = skill.rollout(&RolloutSpec {
            duration: Some(2.0 * skill.duration()),
            ..RolloutSpec::default()
        });
        let n = (skill.duration() / 0.01).round() as usize;
        let mut worst_p: f64 = 0.0;
        let mut worst_q: f64 = 0.0;
        for i in 0..n {
            worst_p = worst_p.max(dist(&base.position[i], &slow.position[2 * i]));
            worst_q = worst_q.max(norm3(&rotation_error(
                &base.orientation[i],
                &slow.orientation[2 * i],
            )));
        }
        assert!(worst_p < 1e-3, "position {worst_p}");
        assert!(worst_q < 2e-3, "orientation {worst_q}");
    }
}
