//! Small numeric helpers shared by the learning modules: unit quaternions as `[w, x, y, z]` arrays
//! (the shape of [`crate::pose::Pose`]), their log and exp maps, sign consistency, roll-pitch-yaw,
//! and a local polynomial smoother/differentiator for sampled signals.
//!
//! Conventions. `log` is the paper's eq. 17 (half the rotation vector: `log(q) = theta/2 * axis`),
//! `exp` is eq. 20, so `exp(log(q)) == q`. A rotation of `q1` relative to `q2` is measured as
//! `2 log(q1 * conj(q2))` taken the short way round ([`rotation_error`]): `q` and `-q` are the same
//! rotation, and without the flip the error near 180 degrees would point the long way.

pub type Quat = [f64; 4];
pub type Vec3 = [f64; 3];

pub const QUAT_IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

/// Hamilton product `a * b`.
#[inline]
pub fn qmul(a: &Quat, b: &Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

#[inline]
pub fn qconj(q: &Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

#[inline]
pub fn qdot(a: &Quat, b: &Quat) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

#[inline]
pub fn qneg(q: &Quat) -> Quat {
    [-q[0], -q[1], -q[2], -q[3]]
}

/// The unit quaternion in the direction of `q`, or `None` for a (near) zero or non-finite input.
pub fn qnormalize(q: &Quat) -> Option<Quat> {
    let n = qdot(q, q).sqrt();
    if !n.is_finite() || n < 1e-9 {
        return None;
    }
    Some([q[0] / n, q[1] / n, q[2] / n, q[3] / n])
}

/// Quaternion logarithm, eq. 17: `atan2(|u|, w) * u / |u|` (equal to `arccos(w) u/|u|` for a unit
/// quaternion, but well conditioned near `w = +-1`). Near the identity the ratio tends to `1/w`.
#[inline]
pub fn qlog(q: &Quat) -> Vec3 {
    let un = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let w = q[0].clamp(-1.0, 1.0);
    let scale = if un < 1e-12 {
        // atan2(un, w) / un -> 1 / w for w > 0; for w = -1 the rotation is the identity too.
        if w > 0.0 {
            1.0 / w
        } else {
            0.0
        }
    } else {
        un.atan2(w) / un
    };
    [q[1] * scale, q[2] * scale, q[3] * scale]
}

/// `log` of `q` or `-q`, whichever has the non-negative scalar part: the shortest rotation.
#[inline]
pub fn qlog_shortest(q: &Quat) -> Vec3 {
    if q[0] < 0.0 {
        qlog(&qneg(q))
    } else {
        qlog(q)
    }
}

/// Quaternion exponential, eq. 20: `exp(r) = cos|r| + sin|r| r/|r|`.
#[inline]
pub fn qexp(r: &Vec3) -> Quat {
    let n = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if n < 1e-12 {
        // Second-order accurate and exactly unit after normalisation.
        let q = [1.0, r[0], r[1], r[2]];
        let m = qdot(&q, &q).sqrt();
        return [q[0] / m, q[1] / m, q[2] / m, q[3] / m];
    }
    let s = n.sin() / n;
    [n.cos(), r[0] * s, r[1] * s, r[2] * s]
}

/// Rotation vector (axis * angle, radians) that takes `q` to `g`, the short way: `2 log(g * conj(q))`.
/// This is the orientation error of the quaternion DMP (eq. 18); it is zero at the goal.
#[inline]
pub fn rotation_error(g: &Quat, q: &Quat) -> Vec3 {
    let l = qlog_shortest(&qmul(g, &qconj(q)));
    [2.0 * l[0], 2.0 * l[1], 2.0 * l[2]]
}

/// The rotation by the rotation vector `r` (axis * angle) applied on the left of `q`: `exp(r/2) * q`.
#[inline]
pub fn rotate_by(r: &Vec3, q: &Quat) -> Quat {
    qmul(&qexp(&[0.5 * r[0], 0.5 * r[1], 0.5 * r[2]]), q)
}

/// Flips quaternions so that neighbours lie in the same hemisphere (`dot(q_i, q_{i-1}) >= 0`): the
/// same rotations, but a sequence that is continuous in R^4, which interpolation and averaging need.
pub fn make_sign_consistent(qs: &mut [Quat]) {
    for i in 1..qs.len() {
        if qdot(&qs[i], &qs[i - 1]) < 0.0 {
            qs[i] = qneg(&qs[i]);
        }
    }
}

/// Spherical linear interpolation between two unit quaternions on the short arc.
pub fn slerp(a: &Quat, b: &Quat, u: f64) -> Quat {
    let mut b = *b;
    let mut d = qdot(a, &b);
    if d < 0.0 {
        b = qneg(&b);
        d = -d;
    }
    if d > 0.9995 {
        let q = [
            a[0] + u * (b[0] - a[0]),
            a[1] + u * (b[1] - a[1]),
            a[2] + u * (b[2] - a[2]),
            a[3] + u * (b[3] - a[3]),
        ];
        return qnormalize(&q).unwrap_or(*a);
    }
    let theta = d.clamp(-1.0, 1.0).acos();
    let s = theta.sin();
    let ka = ((1.0 - u) * theta).sin() / s;
    let kb = (u * theta).sin() / s;
    [
        ka * a[0] + kb * b[0],
        ka * a[1] + kb * b[1],
        ka * a[2] + kb * b[2],
        ka * a[3] + kb * b[3],
    ]
}

/// Roll, pitch, yaw (radians) of a unit quaternion, Z-Y-X (yaw about z, then pitch about y, then roll
/// about x), the convention of the paper's Figure 11.
pub fn rpy(q: &Quat) -> Vec3 {
    let [w, x, y, z] = *q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let sp = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0);
    let pitch = sp.asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

/// The unit quaternion of roll, pitch, yaw (Z-Y-X), inverse of [`rpy`].
pub fn from_rpy(roll: f64, pitch: f64, yaw: f64) -> Quat {
    let (sr, cr) = (0.5 * roll).sin_cos();
    let (sp, cp) = (0.5 * pitch).sin_cos();
    let (sy, cy) = (0.5 * yaw).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Angle wrapped to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a % two_pi;
    if r > std::f64::consts::PI {
        r -= two_pi;
    } else if r <= -std::f64::consts::PI {
        r += two_pi;
    }
    r
}

#[inline]
pub fn add3(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
pub fn sub3(a: &Vec3, b: &Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub fn scale3(a: &Vec3, k: f64) -> Vec3 {
    [a[0] * k, a[1] * k, a[2] * k]
}

#[inline]
/// The median of `v` (sorted in place; the mean of the middle two for an even count). `v` must
/// not be empty.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let h = v.len() / 2;
    if v.len() % 2 == 1 {
        v[h]
    } else {
        0.5 * (v[h - 1] + v[h])
    }
}

pub fn norm3(a: &Vec3) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Value, first and second derivative of a uniformly sampled signal (step `dt`) at every sample, from
/// a least-squares quadratic through the `2 * half + 1` samples around it (a Savitzky-Golay filter;
/// at the ends the window is shifted inwards so it stays inside the data). `half = 1` is the plain
/// central difference; a wider window smooths sensor noise before differentiating. Needs at least
/// three samples.
pub fn local_quadratic(values: &[Vec3], dt: f64, half: usize) -> (Vec<Vec3>, Vec<Vec3>, Vec<Vec3>) {
    let n = values.len();
    let half = half.max(1).min((n.saturating_sub(1)) / 2).max(1);
    let mut val = vec![[0.0; 3]; n];
    let mut d1 = vec![[0.0; 3]; n];
    let mut d2 = vec![[0.0; 3]; n];
    if n < 3 {
        // Two samples: constant velocity, no acceleration.
        if n == 2 {
            let v = scale3(&sub3(&values[1], &values[0]), 1.0 / dt);
            val.copy_from_slice(values);
            d1 = vec![v; 2];
        } else if n == 1 {
            val[0] = values[0];
        }
        return (val, d1, d2);
    }
    let w = 2 * half + 1;
    let w = w.min(n);
    for i in 0..n {
        let lo = i.saturating_sub(half).min(n - w);
        // Fit a + b u + c u^2 with u = (j - i) dt over j in lo..lo+w.
        let (mut s0, mut s1, mut s2, mut s3, mut s4) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let mut r0 = [0.0; 3];
        let mut r1 = [0.0; 3];
        let mut r2 = [0.0; 3];
        for (j, v) in values.iter().enumerate().skip(lo).take(w) {
            let u = (j as f64 - i as f64) * dt;
            let u2 = u * u;
            s0 += 1.0;
            s1 += u;
            s2 += u2;
            s3 += u2 * u;
            s4 += u2 * u2;
            for a in 0..3 {
                r0[a] += v[a];
                r1[a] += v[a] * u;
                r2[a] += v[a] * u2;
            }
        }
        let m = nalgebra::Matrix3::new(s0, s1, s2, s1, s2, s3, s2, s3, s4);
        let Some(inv) = m.try_inverse() else { continue };
        for a in 0..3 {
            let c = inv * nalgebra::Vector3::new(r0[a], r1[a], r2[a]);
            val[i][a] = c[0];
            d1[i][a] = c[1];
            d2[i][a] = 2.0 * c[2];
        }
    }
    (val, d1, d2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn exp_inverts_log_and_log_matches_closed_form() {
        let axis = [0.0, 0.6, 0.8];
        for &angle in &[1e-9, 0.1, 1.0, 3.0] {
            let (s, c) = (angle / 2.0f64).sin_cos();
            let q = [c, 0.0, 0.6 * s, 0.8 * s];
            let l = qlog(&q);
            // log(q) = angle/2 * axis
            for i in 0..3 {
                assert!(close(l[i], angle / 2.0 * axis[i], 1e-12), "{angle}: {l:?}");
            }
            let back = qexp(&l);
            for i in 0..4 {
                assert!(close(back[i], q[i], 1e-12));
            }
        }
    }

    #[test]
    fn rotation_error_is_short_way_for_antipodal_quaternions() {
        let g = from_rpy(0.0, 0.0, 0.3);
        let q = from_rpy(0.0, 0.0, 0.1);
        let e1 = rotation_error(&g, &q);
        let e2 = rotation_error(&g, &qneg(&q));
        let e3 = rotation_error(&qneg(&g), &q);
        for i in 0..3 {
            assert!(close(e1[i], e2[i], 1e-12) && close(e1[i], e3[i], 1e-12));
        }
        assert!(close(e1[2], 0.2, 1e-12));
        // Applying the error rotates q onto g.
        let r = rotate_by(&e1, &q);
        assert!(qdot(&r, &g).abs() > 1.0 - 1e-12);
    }

    #[test]
    fn rpy_round_trip() {
        let q = from_rpy(0.2, -0.4, 2.5);
        let r = rpy(&q);
        assert!(close(r[0], 0.2, 1e-12) && close(r[1], -0.4, 1e-12) && close(r[2], 2.5, 1e-12));
    }

    #[test]
    fn sign_consistency_removes_flips() {
        let a = from_rpy(0.0, 0.1, 0.0);
        let mut qs = vec![a, qneg(&a), a, qneg(&a)];
        make_sign_consistent(&mut qs);
        assert!(qs.iter().all(|q| qdot(q, &a) > 0.0));
    }

    #[test]
    fn local_quadratic_differentiates_a_parabola_exactly() {
        let dt = 0.01;
        let xs: Vec<Vec3> = (0..50)
            .map(|i| {
                let t = i as f64 * dt;
                [1.0 + 2.0 * t + 3.0 * t * t, -t * t, 0.5]
            })
            .collect();
        let (v, d1, d2) = local_quadratic(&xs, dt, 5);
        for i in 0..50 {
            let t = i as f64 * dt;
            assert!(close(v[i][0], 1.0 + 2.0 * t + 3.0 * t * t, 1e-9));
            assert!(close(d1[i][0], 2.0 + 6.0 * t, 1e-7));
            assert!(close(d2[i][0], 6.0, 1e-5));
            assert!(close(d2[i][1], -2.0, 1e-5));
        }
    }
}
