//! Ocean current: a mean flow plus first-order Gauss-Markov variation of its speed and of its two
//! direction angles, as in UUV Simulator (Manhaes et al. 2016): `x' = -mu (x - mean) + sigma w`.
//! Each process is advanced with its exact discretisation, so the statistics do not depend on the
//! step size, and draws come from a seeded ChaCha8 stream: one seed, one current history.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurrentConfig {
    /// Mean speed (m/s).
    pub speed: f64,
    /// Direction the water flows towards, clockwise from north (rad).
    pub heading: f64,
    /// Angle of the flow above the horizontal (rad).
    pub elevation: f64,
    /// Stationary standard deviation of the speed (m/s).
    pub speed_std: f64,
    /// Stationary standard deviation of both angles (rad).
    pub angle_std: f64,
    /// Correlation time of the variations (s): 1/mu.
    pub correlation_time: f64,
}

impl Default for CurrentConfig {
    /// The default scenario: a 0.25 m/s (half a knot) tidal current from the south-west, varying by
    /// a few centimetres per second over about a minute.
    fn default() -> Self {
        Self {
            speed: 0.25,
            heading: 60f64.to_radians(),
            elevation: 0.0,
            speed_std: 0.04,
            angle_std: 0.1,
            correlation_time: 60.0,
        }
    }
}

/// A current profile name that [`CurrentConfig::named`] does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown current profile {0:?} (moderate, strong, still)")]
pub struct UnknownCurrentProfile(pub String);

impl CurrentConfig {
    /// A named current of the experiment and of `rov-agent --current`: "moderate" (the default scenario, 0.25 m/s with slow variation), "strong"
    /// (twice the speed and more variation: about a knot), "still".
    pub fn named(name: &str) -> Result<Self, UnknownCurrentProfile> {
        let base = Self::default();
        match name {
            "moderate" => Ok(base),
            "strong" => Ok(Self {
                speed: 0.5,
                speed_std: 0.08,
                angle_std: 0.15,
                ..base
            }),
            "still" => Ok(Self::still()),
            other => Err(UnknownCurrentProfile(other.to_string())),
        }
    }

    pub fn still() -> Self {
        Self {
            speed: 0.0,
            heading: 0.0,
            elevation: 0.0,
            speed_std: 0.0,
            angle_std: 0.0,
            correlation_time: 60.0,
        }
    }

    pub fn constant(speed: f64, heading: f64) -> Self {
        Self {
            speed,
            heading,
            elevation: 0.0,
            speed_std: 0.0,
            angle_std: 0.0,
            correlation_time: 60.0,
        }
    }

    pub fn is_valid(&self) -> bool {
        [
            self.speed,
            self.heading,
            self.elevation,
            self.speed_std,
            self.angle_std,
            self.correlation_time,
        ]
        .iter()
        .all(|v| v.is_finite())
            && self.speed >= 0.0
            && self.speed_std >= 0.0
            && self.angle_std >= 0.0
            && self.correlation_time > 0.0
    }
}

/// One first-order Gauss-Markov process.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaussMarkov {
    pub mean: f64,
    pub value: f64,
    /// Stationary standard deviation.
    pub std: f64,
    pub mu: f64,
}

impl GaussMarkov {
    /// Exact update over `dt`: decay towards the mean by exp(-mu dt) and add the variance the
    /// continuous process gains in that time.
    pub fn step(&mut self, dt: f64, normal: f64) {
        let decay = (-self.mu * dt).exp();
        let spread = self.std * (1.0 - decay * decay).max(0.0).sqrt();
        self.value = self.mean + (self.value - self.mean) * decay + spread * normal;
    }
}

/// The current at the vehicle (uniform in space).
#[derive(Debug, Clone)]
pub struct OceanCurrent {
    speed: GaussMarkov,
    heading: GaussMarkov,
    elevation: GaussMarkov,
    rng: ChaCha8Rng,
}

impl OceanCurrent {
    pub fn new(config: &CurrentConfig, seed: u64) -> Self {
        let mu = 1.0 / config.correlation_time;
        let gm = |mean: f64, std: f64| GaussMarkov {
            mean,
            value: mean,
            std,
            mu,
        };
        Self {
            speed: gm(config.speed, config.speed_std),
            heading: gm(config.heading, config.angle_std),
            elevation: gm(config.elevation, config.angle_std),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    pub fn step(&mut self, dt: f64) {
        for p in [&mut self.speed, &mut self.heading, &mut self.elevation] {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            p.step(dt, n);
        }
    }

    /// Current velocity in the world frame (NED, m/s). A negative speed sample is a flow reversal.
    pub fn velocity(&self) -> Vector3<f64> {
        let (s, h, e) = (self.speed.value, self.heading.value, self.elevation.value);
        Vector3::new(s * e.cos() * h.cos(), s * e.cos() * h.sin(), -s * e.sin())
    }

    pub fn speed(&self) -> f64 {
        self.speed.value
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_markov_has_the_configured_stationary_statistics() {
        let cfg = CurrentConfig {
            speed_std: 0.05,
            correlation_time: 2.0,
            ..CurrentConfig::default()
        };
        let mut c = OceanCurrent::new(&cfg, 7);
        let dt = 0.1;
        // Many correlation times: the sample mean and standard deviation approach the closed form.
        let n = 200_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            c.step(dt);
            let v = c.speed() - cfg.speed;
            s1 += v;
            s2 += v * v;
        }
        let mean = s1 / n as f64;
        let std = (s2 / n as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 0.005, "mean offset {mean}");
        assert!((std - 0.05).abs() < 0.004, "std {std}");
    }

    #[test]
    fn same_seed_same_current_and_direction_is_the_heading() {
        let cfg = CurrentConfig::default();
        let (mut a, mut b) = (OceanCurrent::new(&cfg, 1), OceanCurrent::new(&cfg, 1));
        for _ in 0..1000 {
            a.step(0.02);
            b.step(0.02);
        }
        assert_eq!(a.velocity(), b.velocity());
        let still = OceanCurrent::new(
            &CurrentConfig::constant(0.3, std::f64::consts::FRAC_PI_2),
            0,
        );
        let v = still.velocity();
        assert!(v.x.abs() < 1e-12 && (v.y - 0.3).abs() < 1e-12 && v.z.abs() < 1e-12);
    }
}
