//! A rigid pose as it crosses every outside interface: position in metres, unit quaternion scalar
//! first (`[w, x, y, z]`), exactly the JSON shape of the contracts.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: [f64; 3],
    /// Unit quaternion, scalar first: `[w, x, y, z]`.
    pub orientation: [f64; 4],
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        position: [0.0; 3],
        orientation: [1.0, 0.0, 0.0, 0.0],
    };

    pub fn new(position: [f64; 3], orientation: [f64; 4]) -> Self {
        Self {
            position,
            orientation,
        }
    }

    pub fn translation(&self) -> Vector3<f64> {
        Vector3::from(self.position)
    }

    /// The orientation as a unit quaternion (normalised, so a slightly off-unit input is accepted).
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        let [w, x, y, z] = self.orientation;
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z))
    }

    pub fn to_isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.translation()), self.rotation())
    }

    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion();
        Self {
            position: [t.x, t.y, t.z],
            orientation: [q.w, q.i, q.j, q.k],
        }
    }

    /// True when every component is finite and the quaternion is not (close to) zero.
    pub fn is_valid(&self) -> bool {
        let finite = self
            .position
            .iter()
            .chain(self.orientation.iter())
            .all(|v| v.is_finite());
        let norm2: f64 = self.orientation.iter().map(|v| v * v).sum();
        finite && norm2 > 1e-12
    }
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isometry_round_trip_keeps_the_pose() {
        let p = Pose::new([1.0, -2.0, 3.5], [0.5f64.sqrt(), 0.0, 0.5f64.sqrt(), 0.0]);
        let back = Pose::from_isometry(&p.to_isometry());
        for i in 0..3 {
            assert!((back.position[i] - p.position[i]).abs() < 1e-12);
        }
        for i in 0..4 {
            assert!((back.orientation[i] - p.orientation[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn zero_quaternion_and_nan_are_invalid() {
        assert!(!Pose::new([0.0; 3], [0.0; 4]).is_valid());
        assert!(!Pose::new([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]).is_valid());
        assert!(Pose::IDENTITY.is_valid());
    }
}
