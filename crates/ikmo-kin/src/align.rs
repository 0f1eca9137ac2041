//! The paper's `Align(x, c_pose, c_traj)`: place a keyframe pose where the body is.
//!
//! On a frame with a trajectory point the pose root goes onto that point; otherwise the
//! pose root's x and z go onto the generated root's x and z and its height is kept. Either
//! way only a translation is applied, so the pose's own shape is untouched.

use ndarray::{Array4, ArrayView2, ArrayView3, ArrayView4, Axis};
use rayon::prelude::*;

use crate::error::{check_same, Result};

/// The translation `Δ_align` that Align adds to every joint of `pose` at one frame.
#[inline]
#[must_use]
pub fn align_offset(
    gen_root: [f32; 3],
    pose_root: [f32; 3],
    traj_point: Option<[f32; 3]>,
) -> [f32; 3] {
    match traj_point {
        Some(c) => [
            c[0] - pose_root[0],
            c[1] - pose_root[1],
            c[2] - pose_root[2],
        ],
        None => [gen_root[0] - pose_root[0], 0.0, gen_root[2] - pose_root[2]],
    }
}

/// Aligned poses `[B, T, J, 3]`: `pose + Δ_align` on frames where `pose_mask` is set, the
/// pose unchanged elsewhere.
///
/// # Errors
/// [`crate::KinError::Mismatch`] when the shapes disagree.
pub fn align_pose(
    gen: ArrayView4<f32>,
    pose: ArrayView4<f32>,
    pose_mask: ArrayView2<bool>,
    traj: ArrayView3<f32>,
    traj_mask: ArrayView2<bool>,
) -> Result<Array4<f32>> {
    check_same("pose", pose.shape(), "gen_joints", gen.shape())?;
    let bt = &gen.shape()[..2];
    check_same("pose_mask", pose_mask.shape(), "gen_joints[..., :2]", bt)?;
    check_same("traj_mask", traj_mask.shape(), "gen_joints[..., :2]", bt)?;
    check_same("traj", traj.shape(), "[B, T, 3]", &[bt[0], bt[1], 3])?;
    let mut out = pose.to_owned();
    out.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(b, mut seq)| {
            for t in 0..seq.shape()[0] {
                if !pose_mask[[b, t]] {
                    continue;
                }
                let root =
                    |a: &ArrayView4<f32>| [a[[b, t, 0, 0]], a[[b, t, 0, 1]], a[[b, t, 0, 2]]];
                let point =
                    traj_mask[[b, t]].then(|| [traj[[b, t, 0]], traj[[b, t, 1]], traj[[b, t, 2]]]);
                let delta = align_offset(root(&gen), root(&pose), point);
                for mut joint in seq.index_axis_mut(Axis(0), t).outer_iter_mut() {
                    for k in 0..3 {
                        joint[k] += delta[k];
                    }
                }
            }
        });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array2, Array3};

    #[test]
    fn both_cases_of_align() {
        let gen = Array4::from_shape_fn((1, 2, 2, 3), |(_, t, j, k)| {
            (t * 10 + j) as f32 + k as f32 * 0.1
        });
        let pose = Array4::from_shape_fn((1, 2, 2, 3), |(_, _, j, k)| j as f32 + k as f32);
        let pose_mask = Array2::from_elem((1, 2), true);
        let mut traj = Array3::zeros((1, 2, 3));
        traj[[0, 0, 0]] = 5.0;
        traj[[0, 0, 1]] = 0.9;
        traj[[0, 0, 2]] = -2.0;
        let traj_mask = Array2::from_shape_vec((1, 2), vec![true, false]).unwrap();
        let out = align_pose(
            gen.view(),
            pose.view(),
            pose_mask.view(),
            traj.view(),
            traj_mask.view(),
        )
        .unwrap();
        // Frame 0 has a trajectory point: the root lands on it.
        assert_eq!(
            [out[[0, 0, 0, 0]], out[[0, 0, 0, 1]], out[[0, 0, 0, 2]]],
            [5.0, 0.9, -2.0]
        );
        // Frame 1 has none: the root takes the generated root's x/z, keeps its own height.
        assert_eq!(
            [out[[0, 1, 0, 0]], out[[0, 1, 0, 1]], out[[0, 1, 0, 2]]],
            [10.0, 1.0, 10.2]
        );
        // The pose's shape is kept.
        for t in 0..2 {
            for k in 0..3 {
                let d = out[[0, t, 1, k]] - out[[0, t, 0, k]];
                assert!((d - 1.0).abs() < 1e-6);
            }
        }
    }
}
