//! What every run of an experiment shares: the scene of the demonstrations, the demonstrations, the
//! skills learned from them (UDMP and the DMP baseline), the simulation settings and the operator.

use super::harness::{Fixture, UploadableSkill};
use super::operator::OperatorParams;
use super::report::Mode;
use anyhow::{Context, Result};
use rov_agent::SimConfig;
use shared::learning::demo::DemonstrationSet;
use shared::learning::skill::{learn, LearnParams, Method};
use shared::models::scene::Scene;
use std::collections::HashMap;

/// The demonstrations the skills are learned from: six valve-grip demonstrations recorded in the
/// simulation (default scene, default current) by the scripted demonstrator flying the arm through
/// the teleoperation mapping, in the manipulator base frame, with the floating-base sway of the
/// paper's Figures 4-5.
pub fn demonstrations(sim: &SimConfig, scene: &Scene) -> Result<DemonstrationSet> {
    let (set, _) = rov_agent::demonstrator::record_set(
        sim,
        scene,
        6,
        21,
        &rov_agent::demonstrator::OperatorConfig::default(),
    )
    .context("recording the demonstrations")?;
    Ok(set)
}

/// Builds the fixture for the given modes (skills are learned only for the skill modes).
pub fn build(modes: &[Mode]) -> Result<Fixture> {
    let sim = SimConfig::default();
    let demo_scene = Scene::default();
    let needs_skill = modes.iter().any(|m| !m.is_teleop());
    let demos = if needs_skill {
        demonstrations(&sim, &demo_scene)?
    } else {
        DemonstrationSet {
            demonstrations: Vec::new(),
        }
    };
    let mut skills = HashMap::new();
    for &mode in modes {
        let method = match mode {
            Mode::Skill => Method::Udmp,
            Mode::SkillDmp => Method::Dmp,
            Mode::Teleop | Mode::TeleopPredictive => continue,
        };
        let params = LearnParams {
            method,
            ..LearnParams::default()
        };
        let (skill, _report) = learn(&demos, &params)
            .with_context(|| format!("learning the {} skill", method.as_str()))?;
        skills.insert(
            mode,
            UploadableSkill::new(&format!("valve-grip-{}", method.as_str()), &skill)?,
        );
    }
    Ok(Fixture {
        demo_scene,
        sim,
        skills,
        operator: OperatorParams::default(),
    })
}
