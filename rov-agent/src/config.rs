//! Simulation configuration: the vehicle profile (a data file, or one of the two built in), the
//! water, the rates and the solver settings. Parsed once and validated before anything runs.

use std::path::Path;

use serde::{Deserialize, Serialize};
use shared::models::kinematics::IkOptions;
use shared::models::vehicle::{CurrentConfig, VehicleProfile, SEAWATER_DENSITY};
use thiserror::Error;

/// The built-in profiles, compiled in so that the agent runs with nothing else installed.
pub const WORK_CLASS_TOML: &str = include_str!("../profiles/work-class.toml");
pub const BLUEROV2_HEAVY_TOML: &str = include_str!("../profiles/bluerov2-heavy.toml");

#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read vehicle profile {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("vehicle profile {origin} is not valid TOML for a profile: {message}")]
    Parse { origin: String, message: String },
    #[error(transparent)]
    Profile(#[from] shared::models::vehicle::ProfileError),
    #[error("simulation config: {0}")]
    Invalid(String),
}

/// Parses and validates a profile from TOML text; `origin` names it in errors.
pub fn parse_profile(text: &str, origin: &str) -> Result<VehicleProfile, ConfigError> {
    let p: VehicleProfile = toml::from_str(text).map_err(|e| ConfigError::Parse {
        origin: origin.to_string(),
        message: e.to_string(),
    })?;
    p.validate()?;
    Ok(p)
}

/// A profile by built-in name (`work-class`, `bluerov2-heavy`) or by path to a TOML file.
pub fn load_profile(name_or_path: &str) -> Result<VehicleProfile, ConfigError> {
    match name_or_path {
        "work-class" => parse_profile(WORK_CLASS_TOML, "work-class (built in)"),
        "bluerov2-heavy" => parse_profile(BLUEROV2_HEAVY_TOML, "bluerov2-heavy (built in)"),
        path => {
            let text =
                std::fs::read_to_string(Path::new(path)).map_err(|source| ConfigError::Read {
                    path: path.to_string(),
                    source,
                })?;
            parse_profile(&text, path)
        }
    }
}

/// The default vehicle: the seed's work-class ROV.
pub fn work_class() -> VehicleProfile {
    // The built-in text is covered by a test; failing here would be a build defect, not input.
    #[allow(clippy::expect_used)]
    parse_profile(WORK_CLASS_TOML, "work-class (built in)")
        .expect("built-in work-class profile is valid")
}

/// Settings of the rapier solver.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolverConfig {
    /// Outer solver iterations per physics step (rapier `num_solver_iterations`).
    pub iterations: usize,
    /// Inner PGS iterations (rapier `num_internal_pgs_iterations`).
    pub pgs_iterations: usize,
}

impl Default for SolverConfig {
    fn default() -> Self {
        // Chosen by the benchmark (docs/vehicle.md): the arm is a reduced-coordinate multibody whose
        // free motion is exact without iterations; iterations only resolve motors, limits and
        // contacts. One keeps joint tracking inside the IK tolerance (0.47 mm static, the same as
        // with 2 or 4) at about 1.6x the speed of two.
        Self {
            iterations: 1,
            pgs_iterations: 1,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    pub profile: VehicleProfile,
    /// Water density (kg/m^3): seawater of the seed's experiment by default.
    pub water_density: f64,
    /// Control rate (Hz): DP, IK, gripper, teleop mapping.
    pub control_hz: f64,
    /// Physics steps per control tick (joint servo and hydrodynamics run at this rate).
    pub substeps: u32,
    pub solver: SolverConfig,
    pub current: CurrentConfig,
    /// Build the manipulator (off only for tests of the bare vehicle).
    pub arm_enabled: bool,
    /// IK settings used at the control rate (warm-started from the previous solution).
    pub ik: IkOptions,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self::with_profile(work_class())
    }
}

impl SimConfig {
    pub fn with_profile(profile: VehicleProfile) -> Self {
        Self {
            profile,
            water_density: SEAWATER_DENSITY,
            control_hz: 50.0,
            substeps: 5,
            solver: SolverConfig::default(),
            current: CurrentConfig::default(),
            arm_enabled: true,
            ik: IkOptions {
                max_iterations: 40,
                restarts: false,
                ..IkOptions::default()
            },
        }
    }

    pub fn control_dt(&self) -> f64 {
        1.0 / self.control_hz
    }

    pub fn physics_dt(&self) -> f64 {
        self.control_dt() / f64::from(self.substeps)
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        self.profile.validate()?;
        let bad = |m: String| Err(ConfigError::Invalid(m));
        if !(self.water_density.is_finite() && self.water_density > 0.0) {
            return bad(format!(
                "water_density must be positive, got {}",
                self.water_density
            ));
        }
        if !(self.control_hz.is_finite() && self.control_hz >= 10.0 && self.control_hz <= 1000.0) {
            return bad(format!(
                "control_hz must be within 10..=1000, got {}",
                self.control_hz
            ));
        }
        if self.substeps == 0 || self.substeps > 100 {
            return bad(format!(
                "substeps must be within 1..=100, got {}",
                self.substeps
            ));
        }
        if self.solver.iterations == 0 || self.solver.pgs_iterations == 0 {
            return bad("solver iterations must be at least 1".into());
        }
        if !self.current.is_valid() {
            return bad(format!("current is not valid: {:?}", self.current));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_profiles_parse_and_validate() {
        let w = load_profile("work-class").unwrap();
        assert_eq!(w.thrusters.len(), 7);
        assert!(
            (w.total_mass_kg() - 1470.0).abs() < 1e-9,
            "Table 1: 1470 kg"
        );
        assert!(
            w.net_buoyancy_n(SEAWATER_DENSITY).abs() < 1.0,
            "neutral: {}",
            w.net_buoyancy_n(SEAWATER_DENSITY)
        );
        let b = load_profile("bluerov2-heavy").unwrap();
        assert_eq!(b.thrusters.len(), 8);
        assert_eq!(b.mass_kg, 13.5);
        SimConfig::default().validate().unwrap();
    }

    #[test]
    fn bad_profiles_are_named_errors() {
        let err = load_profile("/nonexistent/profile.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/profile.toml"), "{err}");
        let broken = WORK_CLASS_TOML.replace("mass_kg = 1370.0", "mass_kg = -3.0");
        let err = parse_profile(&broken, "x").unwrap_err().to_string();
        assert!(err.contains("mass_kg"), "{err}");
        let err = parse_profile("name = 3", "y").unwrap_err().to_string();
        assert!(err.contains("not valid TOML"), "{err}");
    }
}
