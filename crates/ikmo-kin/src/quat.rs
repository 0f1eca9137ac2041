//! Quaternion helpers written exactly as HumanML3D's `common/quaternion.py` computes them
//! (`w, x, y, z` order), so results match the reference to the last few ulps.

/// A quaternion `[w, x, y, z]`.
pub type Quat = [f64; 4];
/// A 3-vector.
pub type Vec3 = [f64; 3];

/// Identity rotation.
pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

#[inline]
#[must_use]
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
#[must_use]
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
#[must_use]
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
#[must_use]
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
#[must_use]
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline]
#[must_use]
pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}

/// `a / |a|`; a zero vector stays zero.
#[inline]
#[must_use]
pub fn normalize(a: Vec3) -> Vec3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}

/// Conjugate (the inverse of a unit quaternion).
#[inline]
#[must_use]
pub fn qinv(q: Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// Hamilton product `q * r`.
#[inline]
#[must_use]
pub fn qmul(q: Quat, r: Quat) -> Quat {
    [
        r[0] * q[0] - r[1] * q[1] - r[2] * q[2] - r[3] * q[3],
        r[0] * q[1] + r[1] * q[0] - r[2] * q[3] + r[3] * q[2],
        r[0] * q[2] + r[1] * q[3] + r[2] * q[0] - r[3] * q[1],
        r[0] * q[3] - r[1] * q[2] + r[2] * q[1] + r[3] * q[0],
    ]
}

/// Rotates `v` by `q`: `v + 2 (w (q×v) + q×(q×v))`.
#[inline]
#[must_use]
pub fn qrot(q: Quat, v: Vec3) -> Vec3 {
    let qv = [q[1], q[2], q[3]];
    let uv = cross(qv, v);
    let uuv = cross(qv, uv);
    [
        v[0] + 2.0 * (q[0] * uv[0] + uuv[0]),
        v[1] + 2.0 * (q[0] * uv[1] + uuv[1]),
        v[2] + 2.0 * (q[0] * uv[2] + uuv[2]),
    ]
}

/// The shortest-arc rotation taking direction `v0` to `v1`.
///
/// For opposite directions (where HumanML3D's formula divides zero by zero) this returns a
/// half turn about an axis perpendicular to `v0`, the limit of the formula's solutions.
#[must_use]
pub fn qbetween(v0: Vec3, v1: Vec3) -> Quat {
    let v = cross(v0, v1);
    let w = (dot(v0, v0) * dot(v1, v1)).sqrt() + dot(v0, v1);
    let q = [w, v[0], v[1], v[2]];
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n > 1e-12 * (dot(v0, v0) * dot(v1, v1)).sqrt().max(1e-300) {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        let axis = if v0[0].abs() < 0.9 {
            cross(v0, [1.0, 0.0, 0.0])
        } else {
            cross(v0, [0.0, 1.0, 0.0])
        };
        let a = normalize(axis);
        [0.0, a[0], a[1], a[2]]
    }
}

/// First two columns of the rotation matrix of `q` (HumanML3D's `quaternion_to_cont6d`).
#[must_use]
pub fn to_cont6d(q: Quat) -> [f64; 6] {
    let [r, i, j, k] = q;
    let two_s = 2.0 / (r * r + i * i + j * j + k * k);
    [
        1.0 - two_s * (j * j + k * k),
        two_s * (i * j + k * r),
        two_s * (i * k - j * r),
        two_s * (i * j - k * r),
        1.0 - two_s * (i * i + k * k),
        two_s * (j * k + i * r),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn qbetween_rotates_v0_onto_v1() {
        let v0 = [0.3, -0.2, 0.9];
        let v1 = [-0.5, 0.7, 0.1];
        let q = qbetween(v0, v1);
        let r = qrot(q, normalize(v0));
        assert!(close(&r, &normalize(v1)), "{r:?}");
    }

    #[test]
    fn qbetween_of_opposite_directions_is_a_half_turn() {
        let q = qbetween([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]);
        let r = qrot(q, [0.0, 0.0, 1.0]);
        assert!(close(&r, &[0.0, 0.0, -1.0]), "{r:?}");
    }

    #[test]
    fn qmul_composes_rotations() {
        let a = qbetween([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        let b = qbetween([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let v = [1.0, 0.0, 0.0];
        assert!(close(&qrot(qmul(b, a), v), &qrot(b, qrot(a, v))));
        assert!(close(&qrot(qinv(a), qrot(a, v)), &v));
    }

    #[test]
    fn cont6d_of_identity() {
        assert!(close(&to_cont6d(IDENTITY), &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]));
    }
}
