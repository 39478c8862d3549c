//! The one place where our f64 nalgebra math meets rapier's f32 glam types.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::math::{Pose as RPose, Rotation, Vector};

pub fn scalar_na(x: f32) -> f64 {
    f64::from(x)
}

#[allow(clippy::cast_possible_truncation)] // rapier runs in f32 by design
pub fn scalar_r(x: f64) -> f32 {
    x as f32
}

pub fn vec_na(v: Vector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

#[allow(clippy::cast_possible_truncation)] // rapier runs in f32 by design
pub fn vec_r(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

pub fn rot_na(q: Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(
        f64::from(q.w),
        f64::from(q.x),
        f64::from(q.y),
        f64::from(q.z),
    ))
}

#[allow(clippy::cast_possible_truncation)]
pub fn rot_r(q: &UnitQuaternion<f64>) -> Rotation {
    Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize()
}

pub fn iso_na(p: &RPose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(vec_na(p.translation)),
        rot_na(p.rotation),
    )
}

pub fn iso_r(p: &Isometry3<f64>) -> RPose {
    RPose::from_parts(vec_r(&p.translation.vector), rot_r(&p.rotation))
}
