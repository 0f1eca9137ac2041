//! Joint recovery of one de-normalised sequence (`recover_from_ric`), keeping what the
//! hand-written reverse mode of [`super::backward`] needs.

use ndarray::ArrayView2;

use crate::error::{KinError, Result};
use crate::recover::rotate_inverse_y;

/// The root's dims of a feature row: rotational and x/z velocity, height.
pub(super) const ROOT_DIMS: usize = super::smoothing::ROOT_HEIGHT_DIM + 1;

#[inline]
pub(super) fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Joints of one de-normalised sequence and the per-frame heading rotations, kept for the
/// backward pass.
pub(super) struct Forward {
    /// `(cos θ, sin θ)` of the recovered heading θ = 2a per frame.
    pub(super) rot: Vec<(f32, f32)>,
    /// Joints `[T * J]`.
    pub(super) joints: Vec<[f32; 3]>,
}

/// `recover_from_ric` of `x` (`[T, width]` row-major: the position dims of each frame) into
/// `fwd`, as in [`crate::recover_joints`]. With `rows`, only the frames it marks get their
/// joints past the pelvis (the others keep what they held): the loss reads no more, and
/// the pelvis path, which every frame moves, is always recovered whole.
pub(super) fn forward(
    x: &[f32],
    width: usize,
    n_joints: usize,
    fwd: &mut Forward,
    rows: Option<&[bool]>,
) {
    let row = |t: usize| &x[t * width..(t + 1) * width];
    let mut angle = 0.0f64;
    let (mut root_x, mut root_z) = (0.0f64, 0.0f64);
    for (t, (rot, joints)) in fwd
        .rot
        .iter_mut()
        .zip(fwd.joints.chunks_exact_mut(n_joints))
        .enumerate()
    {
        let (s, co) = (angle as f32).sin_cos();
        *rot = (1.0 - 2.0 * s * s, 2.0 * co * s);
        let r = row(t);
        if t > 0 {
            let prev = row(t - 1);
            let step = rotate_inverse_y(co, s, [prev[1], 0.0, prev[2]]);
            root_x += f64::from(step[0]);
            root_z += f64::from(step[2]);
        }
        let (rx, rz) = (root_x as f32, root_z as f32);
        joints[0] = [rx, r[3], rz];
        angle += f64::from(r[0]);
        if rows.is_some_and(|m| !m[t]) {
            continue;
        }
        for (joint, local) in joints[1..].iter_mut().zip(r[4..].chunks_exact(3)) {
            let p = rotate_inverse_y(co, s, [local[0], local[1], local[2]]);
            *joint = [p[0] + rx, p[1], p[2] + rz];
        }
    }
}

/// De-normalises the position dims (the first `mean.len()`) of sequence `b` of `z` into `x`
/// (`[T, used]` row-major), failing on NaN/inf. `mean` and `std` are cut to those dims.
/// With `rows`, the frames it does not mark get only their root dims (`0..4`), all that
/// [`forward`] reads of them then.
pub(super) fn denormalise_into(
    b: usize,
    zb: ArrayView2<f32>,
    mean: &[f32],
    std: &[f32],
    x: &mut [f32],
    rows: Option<&[bool]>,
) -> Result<()> {
    // An all-ones exponent is NaN or ±inf. OR-ing the tests of a row (instead of `all`,
    // which stops early) lets the compiler test eight values at once.
    const EXPONENT: u32 = 0x7f80_0000;
    let (dim, used) = (zb.shape()[1], mean.len());
    let zb = zb.as_standard_layout();
    let z = zb.as_slice().expect("standard layout is contiguous");
    for (t, out) in x.chunks_exact_mut(used).enumerate() {
        let width = if rows.is_some_and(|m| !m[t]) {
            ROOT_DIMS
        } else {
            used
        };
        let (zt, out) = (&z[t * dim..t * dim + width], &mut out[..width]);
        for (((o, &v), &m), &s) in out.iter_mut().zip(zt).zip(mean).zip(std) {
            *o = v * s + m;
        }
        let bad = zt
            .iter()
            .fold(false, |acc, v| acc | (v.to_bits() & EXPONENT == EXPONENT));
        if bad {
            let d = zt
                .iter()
                .position(|v| !v.is_finite())
                .expect("a non-finite value");
            return Err(KinError::NonFinite {
                arg: "z",
                index: vec![b, t, d],
                value: f64::from(zt[d]),
            });
        }
    }
    Ok(())
}
