//! The descent of foot planting (`ikmo.diffusion.foot_plant`): hundreds of gradient steps on
//! the world positions of the leg joints, each sequence on its own thread. The torch loop
//! it replaces spent a tenth of a fast sampler call on the overhead of tiny tensor ops.
//!
//! Each step lowers `E = Σ m_t ‖Δ_xz p_foot(t)‖² + w Σ (‖p_child − p_parent‖ − ℓ)²` (the
//! velocity term on the last two joints of each leg over the planted transitions `m_t`, the
//! bone term on every bone of the chain) and moves only the joints below the hip on movable
//! frames. The terms are added in the order of the torch reference, so both give the same
//! numbers up to the rounding of the bone lengths.

use ndarray::{ArrayView2, ArrayView3, ArrayViewMut3, Axis, Dimension};
use rayon::prelude::*;

use crate::error::{check_same, KinError, Result};

/// Settings of [`plant_descend`].
#[derive(Debug, Clone, Copy)]
pub struct PlantDescent {
    /// Joints per leg chain, hip first, toe last (at least 3).
    pub joints_per_leg: usize,
    /// Gradient step.
    pub step: f32,
    /// Weight `w` of the bone term.
    pub bone_weight: f32,
    /// Gradient steps.
    pub iters: usize,
}

/// Runs the descent on `legs` `[B, T, S·L·3]` (per frame, `S` leg chains of
/// `L = joints_per_leg` joints, metres) in place. `planted` `[B, T−1, S]` marks the
/// transitions `t → t+1` whose foot is held, `rest` `[B, S·(L−1)]` is each bone's length and
/// `movable` `[B, T]` the frames that may move (the hips never do).
///
/// # Errors
/// Shapes that disagree, fewer than 3 joints per leg, a non-finite position, length, step
/// or weight.
pub fn plant_descend(
    mut legs: ArrayViewMut3<f32>,
    planted: ArrayView3<bool>,
    rest: ArrayView2<f32>,
    movable: ArrayView2<bool>,
    descent: &PlantDescent,
) -> Result<()> {
    let (batch, frames, width) = legs.dim();
    let chain = descent.joints_per_leg;
    if chain < 3 || width % (3 * chain) != 0 {
        return Err(KinError::Shape {
            arg: "legs",
            expected: format!("[B, T, S*{chain}*3] with at least 3 joints per leg"),
            got: format!("{:?}", legs.shape()),
        });
    }
    let sides = width / (3 * chain);
    check_same(
        "planted",
        planted.shape(),
        "[B, T-1, S] of legs",
        &[batch, frames.saturating_sub(1), sides],
    )?;
    check_same(
        "rest",
        rest.shape(),
        "[B, S*(L-1)] of legs",
        &[batch, sides * (chain - 1)],
    )?;
    check_same(
        "movable",
        movable.shape(),
        "[B, T] of legs",
        &[batch, frames],
    )?;
    for (name, values) in [("legs", legs.view().into_dyn()), ("rest", rest.into_dyn())] {
        if let Some((index, &v)) = values.indexed_iter().find(|(_, v)| !v.is_finite()) {
            return Err(KinError::NonFinite {
                arg: name,
                index: index.slice().to_vec(),
                value: f64::from(v),
            });
        }
    }
    for (name, v) in [("step", descent.step), ("bone_weight", descent.bone_weight)] {
        if !v.is_finite() {
            return Err(KinError::NonFinite {
                arg: name,
                index: vec![],
                value: f64::from(v),
            });
        }
    }
    // As the torch reference computes `2 * bone_weight` in Python (f64), then in f32.
    let pull_factor = (2.0 * f64::from(descent.bone_weight)) as f32;
    legs.axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .for_each(|(b, mut seq)| {
            let x = seq.as_slice_mut().expect("legs is row-major");
            let mut grad = vec![0.0f32; frames * width];
            let at = |t: usize, s: usize, j: usize| t * width + (s * chain + j) * 3;
            for _ in 0..descent.iters {
                grad.fill(0.0);
                // Velocity: the ankle and the toe still over planted transitions (horizontally).
                for t in 0..frames.saturating_sub(1) {
                    for s in 0..sides {
                        if !planted[[b, t, s]] {
                            continue;
                        }
                        for j in chain - 2..chain {
                            let (p, q) = (at(t, s, j), at(t + 1, s, j));
                            for c in [0, 2] {
                                let d = 2.0 * (x[q + c] - x[p + c]);
                                grad[q + c] += d;
                                grad[p + c] -= d;
                            }
                        }
                    }
                }
                // Bones: each pulled toward its rest length.
                for t in 0..frames {
                    for s in 0..sides {
                        for i in 0..chain - 1 {
                            let (p, q) = (at(t, s, i), at(t, s, i + 1));
                            let bone = [x[q] - x[p], x[q + 1] - x[p + 1], x[q + 2] - x[p + 2]];
                            let length =
                                (bone[0] * bone[0] + bone[1] * bone[1] + bone[2] * bone[2])
                                    .sqrt()
                                    .max(1e-6);
                            let stretch = pull_factor * (length - rest[[b, s * (chain - 1) + i]]);
                            for c in 0..3 {
                                let pull = stretch * bone[c] / length;
                                grad[q + c] += pull;
                                grad[p + c] -= pull;
                            }
                        }
                    }
                }
                for t in (0..frames).filter(|&t| movable[[b, t]]) {
                    for s in 0..sides {
                        for j in 1..chain {
                            let p = at(t, s, j);
                            for c in 0..3 {
                                x[p + c] -= descent.step * grad[p + c];
                            }
                        }
                    }
                }
            }
        });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array2, Array3};

    /// A straight vertical leg of 3 joints (hip, knee, foot: 0.5 m bones) per frame, its foot
    /// sliding 1 cm a frame along x.
    fn sliding_leg(frames: usize) -> Array3<f32> {
        Array3::from_shape_fn((1, frames, 9), |(_, t, k)| {
            let (j, c) = (k / 3, k % 3);
            match c {
                0 => 0.01 * t as f32 * (j as f32 / 2.0),
                1 => 1.0 - 0.5 * j as f32,
                _ => 0.0,
            }
        })
    }

    #[test]
    fn a_planted_foot_stops_sliding_and_the_hips_stay() {
        let frames = 6;
        let mut legs = sliding_leg(frames);
        let before = legs.clone();
        let planted = Array3::from_elem((1, frames - 1, 1), true);
        let rest = Array2::from_elem((1, 2), 0.5f32);
        let movable = Array2::from_elem((1, frames), true);
        let descent = PlantDescent {
            joints_per_leg: 3,
            step: 0.04,
            bone_weight: 4.0,
            iters: 300,
        };
        plant_descend(
            legs.view_mut(),
            planted.view(),
            rest.view(),
            movable.view(),
            &descent,
        )
        .unwrap();
        let slide = |l: &Array3<f32>| (l[[0, frames - 1, 6]] - l[[0, 0, 6]]).abs();
        assert!(
            slide(&legs) < 0.2 * slide(&before),
            "foot still slides {} m",
            slide(&legs)
        );
        for t in 0..frames {
            for c in 0..3 {
                assert_eq!(legs[[0, t, c]], before[[0, t, c]], "the hip moved");
            }
        }
    }

    #[test]
    fn fixed_frames_stay_and_bad_shapes_are_named() {
        let frames = 4;
        let mut legs = sliding_leg(frames);
        let before = legs.clone();
        let planted = Array3::from_elem((1, frames - 1, 1), true);
        let rest = Array2::from_elem((1, 2), 0.5f32);
        let mut movable = Array2::from_elem((1, frames), true);
        movable[[0, 2]] = false;
        let descent = PlantDescent {
            joints_per_leg: 3,
            step: 0.04,
            bone_weight: 4.0,
            iters: 50,
        };
        plant_descend(
            legs.view_mut(),
            planted.view(),
            rest.view(),
            movable.view(),
            &descent,
        )
        .unwrap();
        assert_eq!(legs.index_axis(Axis(1), 2), before.index_axis(Axis(1), 2));
        let short = Array2::from_elem((1, 3), 0.5f32);
        let err = plant_descend(
            legs.view_mut(),
            planted.view(),
            short.view(),
            movable.view(),
            &descent,
        )
        .unwrap_err();
        assert!(err.to_string().contains("rest"), "{err}");
    }
}
