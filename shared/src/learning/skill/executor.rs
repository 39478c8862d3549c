//! The on-board executor ([`SkillExecutor`]): one fixed step per control tick towards a goal that may
//! change every tick, without allocating; and how a [`Skill`] starts one.

use super::{LearnError, Skill};
use crate::learning::dmp::{Coupling, Forcing, PositionDmp, PositionRun, Uncoupled};
use crate::learning::qdmp::{OrientationDmp, OrientationRun};
use crate::math::{norm3, qnormalize, rotation_error};
use crate::pose::Pose;
use serde::{Deserialize, Serialize};

/// When a motion counts as settled at its goal.
const SETTLE_POSITION_M: f64 = 1e-4;
const SETTLE_SPEED_M_S: f64 = 1e-3;
const SETTLE_ANGLE_RAD: f64 = 1e-3;
const SETTLE_RATE_RAD_S: f64 = 1e-2;

/// One tick of the executor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExecutorStep {
    /// Commanded end-effector pose in the manipulator base frame.
    pub pose: Pose,
    /// Linear m/s then angular rad/s, base frame.
    pub velocity: [f64; 6],
    /// Canonical phase s of the position DMP (1 at the start, -> 0).
    pub phase: f64,
    /// Past the nominal duration and settled at the current goal.
    pub done: bool,
}

/// The on-board, fixed-step executor of a skill: one [`SkillExecutor::step`] per control tick, with a
/// goal that may change every tick. Creating it allocates; stepping does not.
#[derive(Debug, Clone)]
pub struct SkillExecutor {
    pos: PositionRun,
    ori: OrientationRun,
    /// Whether both DMPs have the same basis functions and phase (the default UDMP skill): one
    /// evaluation of the activations then serves both forcing terms.
    shared_basis: bool,
    dt: f64,
    duration: f64,
    steps: u64,
    goal: Pose,
}

impl SkillExecutor {
    /// Advances one tick towards `goal` (base frame). An invalid goal (NaN, zero quaternion) is
    /// ignored and the previous goal kept, so one bad sample cannot derail the arm.
    pub fn step(&mut self, goal: &Pose) -> ExecutorStep {
        self.step_moving(goal, &[0.0; 3])
    }

    /// [`SkillExecutor::step`] towards a goal whose position moves at `goal_velocity` (m/s, base
    /// frame): a world target seen from a drifting base. The velocity is fed forward into the
    /// position DMP, which then follows a steadily moving goal without lag (plain
    /// [`SkillExecutor::step`] lags it by `(D / K) tau` times its speed: about 8 mm for a 10 s skill
    /// on a base drifting at 8 mm/s). "Done" then means settled relative to the moving goal. A
    /// non-finite velocity counts as zero.
    pub fn step_moving(&mut self, goal: &Pose, goal_velocity: &[f64; 3]) -> ExecutorStep {
        self.step_coupled(goal, goal_velocity, &Uncoupled)
    }

    /// [`SkillExecutor::step_moving`] with `coupling`'s acceleration on the position DMP (base
    /// frame): the obstacle avoidance of `crate::models::avoidance`. The orientation is not
    /// coupled.
    pub fn step_coupled(
        &mut self,
        goal: &Pose,
        goal_velocity: &[f64; 3],
        coupling: &(impl Coupling + ?Sized),
    ) -> ExecutorStep {
        if goal.is_valid() {
            self.goal = *goal;
        }
        let gv = if goal_velocity.iter().all(|v| v.is_finite()) {
            *goal_velocity
        } else {
            [0.0; 3]
        };
        let gq = qnormalize(&self.goal.orientation).unwrap_or([1.0, 0.0, 0.0, 0.0]);
        match (self.shared_basis, self.pos.forcing(), self.ori.forcing()) {
            (true, Forcing::Basis { basis, weights: wp }, Forcing::Basis { weights: wo, .. }) => {
                let ph = self.pos.phases(self.dt);
                let (fpm, fom) = basis.forcing_pair(ph.sm, wp, wo);
                let (fp1, fo1) = basis.forcing_pair(ph.s1, wp, wo);
                self.pos
                    .step_coupled(&self.goal.position, &gv, self.dt, &ph, fpm, fp1, coupling);
                self.ori.step_forced(&gq, self.dt, &ph, fom, fo1);
            }
            _ => {
                let ph = self.pos.phases(self.dt);
                let fm = self.pos.forcing().at(ph.sm);
                let f1 = self.pos.forcing().at(ph.s1);
                self.pos
                    .step_coupled(&self.goal.position, &gv, self.dt, &ph, fm, f1, coupling);
                self.ori.step(&gq, self.dt);
            }
        }
        self.steps += 1;
        let x = self.pos.position();
        let v = self.pos.velocity();
        let q = self.ori.orientation();
        let w = self.ori.angular_velocity();
        let t = self.steps as f64 * self.dt;
        let done = t >= self.duration - 0.5 * self.dt
            && norm3(&crate::math::sub3(&self.goal.position, &x)) < SETTLE_POSITION_M
            && norm3(&crate::math::sub3(&v, &gv)) < SETTLE_SPEED_M_S
            && norm3(&rotation_error(&gq, &q)) < SETTLE_ANGLE_RAD
            && norm3(&w) < SETTLE_RATE_RAD_S;
        ExecutorStep {
            pose: Pose {
                position: x,
                orientation: q,
            },
            velocity: [v[0], v[1], v[2], w[0], w[1], w[2]],
            phase: self.pos.phase(),
            done,
        }
    }

    /// Nominal duration of the motion (seconds).
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// Time since the start (ticks * dt).
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }
}

impl Skill {
    fn dmps(&self) -> (PositionDmp, OrientationDmp) {
        (
            PositionDmp {
                gains: self.position.gains,
                forcing: self.position.forcing(),
            },
            OrientationDmp {
                gains: self.orientation.gains,
                forcing: self.orientation.forcing(),
            },
        )
    }

    pub(super) fn start_executor(
        &self,
        start: Pose,
        velocity: [f64; 6],
        goal: Pose,
        dt: f64,
        duration: f64,
    ) -> SkillExecutor {
        let (p, o) = self.dmps();
        let q0 = qnormalize(&start.orientation).unwrap_or([1.0, 0.0, 0.0, 0.0]);
        let shared_basis = p.gains.alpha == o.gains.alpha
            && matches!((&p.forcing, &o.forcing), (Forcing::Basis { basis: a, .. }, Forcing::Basis { basis: b, .. }) if a == b);
        SkillExecutor {
            pos: p.start(
                start.position,
                [velocity[0], velocity[1], velocity[2]],
                duration,
            ),
            ori: o.start(q0, [velocity[3], velocity[4], velocity[5]], duration),
            shared_basis,
            dt,
            duration,
            steps: 0,
            goal,
        }
    }

    /// The on-board executor: starts at rest at `start`, heads for `goal` (which each
    /// [`SkillExecutor::step`] may replace), over the skill's duration, one step every `dt` seconds.
    /// A non-positive or non-finite `dt` is replaced by 0.02 s (50 Hz); an invalid start or goal by
    /// the skill's own (use [`Skill::try_executor`] to get an error instead).
    pub fn executor(&self, start: Pose, goal: Pose, dt: f64) -> SkillExecutor {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.02 };
        let start = if start.is_valid() { start } else { self.start };
        let goal = if goal.is_valid() { goal } else { self.goal };
        self.start_executor(start, [0.0; 6], goal, dt, self.duration)
    }

    /// [`Skill::executor`] that rejects bad arguments.
    pub fn try_executor(
        &self,
        start: Pose,
        goal: Pose,
        dt: f64,
    ) -> Result<SkillExecutor, LearnError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(LearnError::Params(format!("dt must be positive, got {dt}")));
        }
        if !start.is_valid() || !goal.is_valid() {
            return Err(LearnError::Params(
                "start and goal must be finite poses with non-zero quaternions".into(),
            ));
        }
        Ok(self.start_executor(start, [0.0; 6], goal, dt, self.duration))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::skill::test_support::{dist, learned};
    use crate::learning::skill::Method;
    use crate::math::{from_rpy, qmul};

    #[test]
    fn the_executor_shares_the_basis_and_still_steps_exactly_as_the_two_dmps_alone() {
        // A UDMP skill's position and orientation DMPs have the same basis and phase, so the
        // executor evaluates the activations once for both; the result must be bit for bit what
        // the two DMPs give when each is stepped on its own.
        let (skill, _) = learned(Method::Udmp);
        let (start, goal, dt) = (skill.start(), skill.goal(), 0.02);
        let mut ex = skill.executor(start, goal, dt);
        assert!(ex.shared_basis);
        let (p, o) = skill.dmps();
        let mut pos = p.start(start.position, [0.0; 3], skill.duration());
        let mut ori = o.start(start.orientation, [0.0; 3], skill.duration());
        // The executor steps towards the normalised goal quaternion.
        let gq = qnormalize(&goal.orientation).unwrap();
        for _ in 0..(skill.duration() / dt) as usize + 50 {
            let st = ex.step(&goal);
            pos.step(&goal.position, dt);
            ori.step(&gq, dt);
            assert_eq!(st.pose.position, pos.position());
            assert_eq!(st.pose.orientation, ori.orientation());
            assert_eq!(st.phase, pos.phase());
        }
        // The baseline's GMR forcing terms take the separate path.
        assert!(
            !learned(Method::Dmp)
                .0
                .executor(start, goal, dt)
                .shared_basis
        );
    }

    #[test]
    fn executor_tracks_a_goal_that_moves_every_tick() {
        let (skill, _) = learned(Method::Udmp);
        let dt = 0.02;
        let g0 = skill.goal();
        let mut ex = skill.executor(skill.start(), g0, dt);
        assert_eq!(ex.duration(), skill.duration());
        // The base drifts: the goal, re-expressed in the base frame, slides 5 cm and sways 1 cm.
        let goal_at = |t: f64| {
            let drift = (t / 8.0).min(1.0) * 0.05;
            let sway = 0.01 * (t * 1.3).sin() * (-(t / 5.0)).exp();
            let q = qmul(
                &from_rpy(0.0, 0.0, 0.03 * (t / 8.0).min(1.0)),
                &g0.orientation,
            );
            Pose::new(
                [
                    g0.position[0] + drift,
                    g0.position[1] - drift / 2.0 + sway,
                    g0.position[2],
                ],
                q,
            )
        };
        let mut last = None;
        for i in 1..=((4.0 * skill.duration()) / dt) as usize {
            let g = goal_at(i as f64 * dt);
            let st = ex.step(&g);
            assert!(st.pose.position.iter().all(|v| v.is_finite()));
            assert!(st.phase > 0.0 && st.phase <= 1.0);
            last = Some((st, g));
        }
        let (st, g) = last.unwrap();
        assert!(
            dist(&st.pose.position, &g.position) < 1e-4,
            "{:?} vs {:?}",
            st.pose.position,
            g.position
        );
        assert!(norm3(&rotation_error(&g.orientation, &st.pose.orientation)) < 2e-3);
        // And a goal that jumps once, then holds: done, at the goal.
        let mut ex = skill.executor(skill.start(), g0, dt);
        let g2 = Pose::new(
            [
                g0.position[0] - 0.1,
                g0.position[1] + 0.05,
                g0.position[2] + 0.03,
            ],
            g0.orientation,
        );
        let mut done_at = None;
        for i in 1..=((4.0 * skill.duration()) / dt) as usize {
            let g = if (i as f64) * dt < 0.3 * skill.duration() {
                g0
            } else {
                g2
            };
            let st = ex.step(&g);
            if st.done && done_at.is_none() {
                done_at = Some(st);
            }
        }
        let st = done_at.expect("settles");
        assert!(dist(&st.pose.position, &g2.position) < 1e-4);
        assert!(ex.time() >= skill.duration());
    }

    #[test]
    fn a_goal_ramp_is_lagged_by_d_over_k_tau_its_speed_unless_its_velocity_is_fed_forward() {
        // A world target seen from a base drifting at a steady 8 mm/s: the goal slides along a ramp.
        // Long after the forcing term has died out, a critically damped spring-damper following a
        // ramp trails it by (D / K) tau |g'| (the steady state of tau v' = K (g - x) - D v with
        // x' = g'); the velocity fed forward removes that lag.
        let (skill, _) = learned(Method::Udmp);
        let dt = 0.02;
        let g0 = skill.goal();
        let rate = [0.008 * 0.6, -0.008 * 0.8, 0.0];
        let goal_at = |t: f64| {
            Pose::new(
                [
                    g0.position[0] + rate[0] * t,
                    g0.position[1] + rate[1] * t,
                    g0.position[2],
                ],
                g0.orientation,
            )
        };
        let (mut plain, mut fed) = (
            skill.executor(skill.start(), g0, dt),
            skill.executor(skill.start(), g0, dt),
        );
        let steps = ((4.0 * skill.duration()) / dt) as usize;
        let (mut lag_plain, mut lag_fed, mut fed_done) = (0.0, 0.0, false);
        for i in 1..=steps {
            let g = goal_at(i as f64 * dt);
            let a = plain.step(&g);
            let b = fed.step_moving(&g, &rate);
            lag_plain = dist(&a.pose.position, &g.position);
            lag_fed = dist(&b.pose.position, &g.position);
            fed_done = b.done;
        }
        let gains = skill.position.gains;
        let expected = gains.d / gains.k * skill.duration() * norm3(&rate);
        assert!(
            (lag_plain - expected).abs() < 0.02 * expected,
            "plain lag {lag_plain} vs closed form {expected}"
        );
        assert!(lag_fed < 1e-4, "fed-forward lag {lag_fed}");
        assert!(fed_done, "settled relative to the moving goal");
        // A goal at rest: the same as plain stepping, bit for bit.
        let (mut a, mut b) = (
            skill.executor(skill.start(), g0, dt),
            skill.executor(skill.start(), g0, dt),
        );
        for _ in 0..100 {
            assert_eq!(a.step(&g0), b.step_moving(&g0, &[0.0; 3]));
        }
    }

    #[test]
    fn executor_ignores_a_bad_goal_sample() {
        let (skill, _) = learned(Method::Udmp);
        let mut ex = skill.executor(skill.start(), skill.goal(), 0.02);
        let bad = Pose::new([f64::NAN, 0.0, 0.0], [0.0; 4]);
        for _ in 0..10 {
            let st = ex.step(&bad);
            assert!(st.pose.position.iter().all(|v| v.is_finite()));
        }
        assert!(skill.try_executor(skill.start(), bad, 0.02).is_err());
        assert!(skill
            .try_executor(skill.start(), skill.goal(), 0.0)
            .is_err());
    }
}
