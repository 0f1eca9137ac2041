//! The reverse mode of [`super::forward`]: `∂L/∂joints` back to `∂L/∂x`, written out by hand.

use super::forward::{dot3, Forward};

/// Rotation `R_t` of frame t as (cos θ, sin θ) of the recovered heading θ = 2a, with
/// `R_t(v) = (cosθ vx − sinθ vz, vy, sinθ vx + cosθ vz)` (the inverse-quaternion rotation
/// of `recover_from_ric`).
#[inline]
pub(super) fn transpose_apply(cos: f32, sin: f32, g: [f32; 3]) -> [f32; 3] {
    [cos * g[0] + sin * g[2], g[1], -sin * g[0] + cos * g[2]]
}

#[inline]
pub(super) fn d_rotate_da(cos: f32, sin: f32, v: [f32; 3]) -> [f32; 3] {
    // d/da of R(2a) v.
    [
        -2.0 * sin * v[0] - 2.0 * cos * v[2],
        0.0,
        2.0 * cos * v[0] - 2.0 * sin * v[2],
    ]
}

/// Back-propagates `g = ∂L/∂joints` (`[T * J]`) through `recover_from_ric`, adding `∂L/∂x`
/// into `dx` (`[T, width]`); `x` is `[T, width]` as in [`forward`]; `heading` (`[T]`) is
/// scratch. With `rows`, only the frames it marks may have a gradient on joints past the
/// pelvis (the others' are zero and skipped: adding them changes no bit).
// The reverse pass's inputs, outputs and scratch as plain slices, as the forward pass keeps them.
#[allow(clippy::too_many_arguments)]
pub(super) fn backward(
    x: &[f32],
    width: usize,
    n_joints: usize,
    fwd: &Forward,
    g: &[[f32; 3]],
    heading: &mut [f32],
    dx: &mut [f32],
    rows: Option<&[bool]>,
) {
    let frames = fwd.rot.len();
    let row = |t: usize| &x[t * width..(t + 1) * width];
    let mut suffix = [0.0f32; 2]; // Σ_{t' ≥ t} ∂L/∂root_xz(t')
    for t in (0..frames).rev() {
        let (cos, sin) = fwd.rot[t];
        let r = row(t);
        let gt = &g[t * n_joints..(t + 1) * n_joints];
        let dxt = &mut dx[t * width..(t + 1) * width];
        let mut da = 0.0f32;
        let (mut gx, mut gz) = (gt[0][0], gt[0][2]);
        dxt[3] += gt[0][1];
        let local = if rows.is_some_and(|m| !m[t]) {
            1
        } else {
            n_joints
        };
        for ((&gj, v), d) in gt[1..local]
            .iter()
            .zip(r[4..].chunks_exact(3))
            .zip(dxt[4..].chunks_exact_mut(3))
        {
            gx += gj[0];
            gz += gj[2];
            let back = transpose_apply(cos, sin, gj);
            d[0] += back[0];
            d[1] += back[1];
            d[2] += back[2];
            da += dot3(gj, d_rotate_da(cos, sin, [v[0], v[1], v[2]]));
        }
        suffix[0] += gx;
        suffix[1] += gz;
        if t > 0 {
            let prev = row(t - 1);
            let u = [prev[1], 0.0, prev[2]];
            let h = [suffix[0], 0.0, suffix[1]];
            let back = transpose_apply(cos, sin, h);
            let dprev = &mut dx[(t - 1) * width..t * width];
            dprev[1] += back[0];
            dprev[2] += back[2];
            da += dot3(h, d_rotate_da(cos, sin, u));
        }
        heading[t] = da;
    }
    // a_t = Σ_{s<t} x_s[0]  ⇒  ∂L/∂x_s[0] = Σ_{t>s} ∂L/∂a_t.
    let mut acc = 0.0f32;
    for s in (0..frames).rev() {
        dx[s * width] += acc;
        acc += heading[s];
    }
}
