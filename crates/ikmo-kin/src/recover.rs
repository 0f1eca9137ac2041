//! Features → global joint positions (HumanML3D's `recover_from_ric`).
//!
//! The root heading is the running sum of the rotation velocity, shifted one frame; the root
//! xz position is the running sum of the root-frame velocities turned into the world frame;
//! every other joint is its root-relative position turned the same way plus the root xz.
//! Only the first `3J + 1` feature dims are read.

use ndarray::{Array4, ArrayView3, Axis};
use rayon::prelude::*;

use crate::error::{KinError, Result};
use crate::skeleton::Skeleton;

/// Rotates `v` by the inverse of the y-rotation quaternion `(c, 0, s, 0)`, with exactly the
/// operations of HumanML3D's `qrot(qinv(q), v)` so results agree to the last ulp or two.
#[inline]
#[must_use]
pub fn rotate_inverse_y(c: f32, s: f32, v: [f32; 3]) -> [f32; 3] {
    // qv = (0, -s, 0); uv = qv × v; uuv = qv × uv.
    let uv_x = -(s * v[2]);
    let uv_z = s * v[0];
    let uuv_x = -(s * uv_z);
    let uuv_z = s * uv_x;
    [
        v[0] + 2.0 * (c * uv_x + uuv_x),
        v[1],
        v[2] + 2.0 * (c * uv_z + uuv_z),
    ]
}

/// Checks that `features` is `[B, T, D]` with `D` the skeleton's feature width.
pub(crate) fn check_features(
    arg: &'static str,
    features: &ArrayView3<f32>,
    skel: &Skeleton,
) -> Result<()> {
    let dim = skel.layout().dim;
    if features.shape()[2] != dim {
        return Err(KinError::Shape {
            arg,
            expected: format!(
                "last dimension {dim} ({} features of {} joints)",
                skel.name,
                skel.n_joints()
            ),
            got: format!("{}", features.shape()[2]),
        });
    }
    if features.shape()[1] == 0 {
        return Err(KinError::TooShort {
            arg,
            min: 1,
            got: 0,
        });
    }
    Ok(())
}

/// Recovers one sequence: `feats` is `[T, dim]` row-major, `out` is `[T, J, 3]` row-major.
/// Returns the `[frame, dim]` of the first non-finite value that moves a joint, if any.
fn recover_into(
    feats: &[f32],
    dim: usize,
    skel: &Skeleton,
    out: &mut [f32],
) -> std::result::Result<(), (usize, usize, f32)> {
    let n_joints = skel.n_joints();
    let used = skel.layout().position_dims();
    let mut angle = 0.0f64; // running sums in double, as torch.cumsum accumulates
    let (mut root_x, mut root_z) = (0.0f64, 0.0f64);
    for (t, (row, dst)) in feats
        .chunks_exact(dim)
        .zip(out.chunks_exact_mut(3 * n_joints))
        .enumerate()
    {
        if let Some(d) = row[..used].iter().position(|v| !v.is_finite()) {
            return Err((t, d, row[d]));
        }
        let (s, c) = (angle as f32).sin_cos();
        if t > 0 {
            let last = &feats[(t - 1) * dim..];
            let step = rotate_inverse_y(c, s, [last[1], 0.0, last[2]]);
            root_x += f64::from(step[0]);
            root_z += f64::from(step[2]);
        }
        let (rx, rz) = (root_x as f32, root_z as f32);
        dst[0] = rx;
        dst[1] = row[3];
        dst[2] = rz;
        for (local, joint) in row[4..used]
            .chunks_exact(3)
            .zip(dst[3..].chunks_exact_mut(3))
        {
            let p = rotate_inverse_y(c, s, [local[0], local[1], local[2]]);
            joint[0] = p[0] + rx;
            joint[1] = p[1];
            joint[2] = p[2] + rz;
        }
        angle += f64::from(row[0]);
    }
    Ok(())
}

/// Recovers global joints `[B, T, J, 3]` from features `[B, T, D]`, one sequence per task.
///
/// # Errors
/// [`KinError::Shape`] if `D` is not the skeleton's feature width or `T == 0`;
/// [`KinError::NonFinite`] if a value that moves a joint is NaN/inf (index `[b, t, d]`).
pub fn recover_joints(features: ArrayView3<f32>, skel: &Skeleton) -> Result<Array4<f32>> {
    check_features("features", &features, skel)?;
    let (batch, frames, dim) = features.dim();
    let per_seq = frames * skel.n_joints() * 3;
    let mut out = vec![0.0f32; batch * per_seq];
    out.par_chunks_mut(per_seq)
        .enumerate()
        .try_for_each(|(b, dst)| {
            let seq = features.index_axis(Axis(0), b);
            let seq = seq.as_standard_layout();
            let src = seq.as_slice().expect("standard layout is contiguous");
            recover_into(src, dim, skel, dst).map_err(|(t, d, v)| KinError::NonFinite {
                arg: "features",
                index: vec![b, t, d],
                value: f64::from(v),
            })
        })?;
    Ok(
        Array4::from_shape_vec((batch, frames, skel.n_joints(), 3), out)
            .expect("length matches the shape"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::HUMANML3D;
    use ndarray::Array3;

    #[test]
    fn standing_still_keeps_the_root_at_the_origin() {
        let mut f = Array3::<f32>::zeros((1, 5, 263));
        f.slice_mut(ndarray::s![.., .., 3]).fill(0.9);
        let j = recover_joints(f.view(), &HUMANML3D).unwrap();
        for t in 0..5 {
            assert_eq!(j[[0, t, 0, 0]], 0.0);
            assert_eq!(j[[0, t, 0, 1]], 0.9);
        }
    }

    #[test]
    fn walking_forward_while_turned_moves_sideways() {
        // A heading of pi/4 in features is a quarter turn (the feature stores half the
        // angle), which sends the root frame's +Z to world -X.
        let mut f = Array3::<f32>::zeros((1, 3, 263));
        f[[0, 0, 0]] = std::f32::consts::FRAC_PI_4;
        f[[0, 1, 2]] = 1.0; // one metre forward (+z in the root frame) between frames 1 and 2
        let j = recover_joints(f.view(), &HUMANML3D).unwrap();
        assert!((j[[0, 2, 0, 0]] + 1.0).abs() < 1e-6, "{}", j[[0, 2, 0, 0]]);
        assert!(j[[0, 2, 0, 2]].abs() < 1e-6);
    }

    #[test]
    fn nan_in_a_used_dim_is_reported_with_its_index() {
        let mut f = Array3::<f32>::zeros((2, 4, 263));
        f[[1, 2, 10]] = f32::NAN;
        f[[0, 1, 200]] = f32::NAN; // a rotation dim, which joints do not use: ignored
        match recover_joints(f.view(), &HUMANML3D) {
            Err(KinError::NonFinite { arg, index, .. }) => {
                assert_eq!(arg, "features");
                assert_eq!(index, vec![1, 2, 10]);
            }
            other => panic!("expected NonFinite, got {other:?}"),
        }
    }

    #[test]
    fn wrong_width_is_rejected() {
        let f = Array3::<f32>::zeros((1, 4, 251));
        assert!(matches!(
            recover_joints(f.view(), &HUMANML3D),
            Err(KinError::Shape { .. })
        ));
    }
}
