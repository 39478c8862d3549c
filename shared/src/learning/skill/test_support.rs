//! Fixtures of the skill modules' unit tests: one demonstration set, learned once per method and
//! shared by every test.

use super::{learn, LearnParams, LearnReport, Method, Skill};
use crate::learning::demo::DemonstrationSet;
use crate::learning::sample::{valve_grip_demos, SampleSpec};
use crate::math::{norm3, Vec3};
use std::sync::OnceLock;

pub(super) fn demos() -> &'static DemonstrationSet {
    static SET: OnceLock<DemonstrationSet> = OnceLock::new();
    SET.get_or_init(|| {
        valve_grip_demos(&SampleSpec {
            rate_hz: 50.0,
            seed: 11,
            ..SampleSpec::default()
        })
    })
}

pub(super) fn learned(method: Method) -> &'static (Skill, LearnReport) {
    static UDMP: OnceLock<(Skill, LearnReport)> = OnceLock::new();
    static DMP: OnceLock<(Skill, LearnReport)> = OnceLock::new();
    let cell = if method == Method::Udmp { &UDMP } else { &DMP };
    cell.get_or_init(|| {
        learn(
            demos(),
            &LearnParams {
                method,
                ..LearnParams::default()
            },
        )
        .unwrap()
    })
}

pub(super) fn dist(a: &Vec3, b: &Vec3) -> f64 {
    norm3(&crate::math::sub3(a, b))
}
