//! Control and foot-skating metrics of the GMD/OmniControl protocol, and the paper's Pose Dist.
//!
//! Distances are in metres whatever the skeleton's units (KIT millimetres are divided by 1000).

use ndarray::{Array1, Array2, ArrayView2, ArrayView3, ArrayView4, Axis};
use rayon::prelude::*;

use crate::error::{check_same, KinError, Result};
use crate::skeleton::Skeleton;

/// Foot height (m) under which a foot may skate.
pub const SKATE_HEIGHT: f64 = 0.05;
/// Horizontal foot speed (m/s) above which a grounded foot skates.
pub const SKATE_SPEED: f64 = 0.5;
/// Frames of the moving average of the foot speed.
pub const SKATE_WINDOW: usize = 5;
/// Frame rate the skating protocol assumes (OmniControl hard-codes 20).
pub const SKATE_FPS: f64 = 20.0;

/// Share of frame transitions in which a foot skates (GMD/OmniControl `calculate_skating_ratio`).
///
/// A transition `t → t+1` skates when a watched foot is below 5 cm in both frames and its
/// horizontal speed is above 0.5 m/s both on that transition and in a centred 5-frame mean
/// (zero-padded, as `scipy.ndimage.uniform_filter1d(mode="constant")`).
/// `lengths` limits each sequence to its first `lengths[b]` frames.
///
/// # Errors
/// [`KinError::Shape`] for a joint count that is not the skeleton's or a length outside `2..=T`.
pub fn skating_ratio(
    joints: ArrayView4<f32>,
    skel: &Skeleton,
    lengths: Option<&[usize]>,
) -> Result<Array1<f64>> {
    let (batch, frames, n_joints, _) = joints.dim();
    if n_joints != skel.n_joints() {
        return Err(KinError::Shape {
            arg: "joints",
            expected: format!("{} joints", skel.n_joints()),
            got: format!("{n_joints}"),
        });
    }
    if let Some(l) = lengths {
        if l.len() != batch {
            return Err(KinError::Shape {
                arg: "lengths",
                expected: format!("{batch} lengths"),
                got: format!("{}", l.len()),
            });
        }
        if let Some(bad) = l.iter().find(|&&n| n < 2 || n > frames) {
            return Err(KinError::Shape {
                arg: "lengths",
                expected: format!("lengths in 2..={frames}"),
                got: format!("{bad}"),
            });
        }
    } else if frames < 2 {
        return Err(KinError::TooShort {
            arg: "joints",
            min: 2,
            got: frames,
        });
    }
    let inv_unit = 1.0 / f64::from(skel.units_per_metre);
    let ratios: Vec<f64> = joints
        .axis_iter(Axis(0))
        .into_par_iter()
        .enumerate()
        .map(|(b, seq)| {
            let len = lengths.map_or(frames, |l| l[b]);
            let steps = len - 1;
            let seq = seq.as_standard_layout();
            let data = seq.as_slice().expect("standard layout is contiguous");
            // Per foot: grounded flags per frame and horizontal speed per transition, the
            // speeds zero-padded by half a window on both sides so every window sums a fixed
            // five terms (adding the zeros first leaves each sum bit-identical to the clipped
            // one). The counting is branch-free: random contacts defeat branch prediction.
            let half = SKATE_WINDOW / 2;
            let mut low = [vec![false; len], vec![false; len]];
            let mut speed = [
                vec![0.0f64; steps + 2 * half],
                vec![0.0f64; steps + 2 * half],
            ];
            for k in 0..2 {
                let col = 3 * skel.skating_feet[k];
                let at = |t: usize| &data[t * 3 * n_joints + col..t * 3 * n_joints + col + 3];
                let mut prev = at(0);
                low[k][0] = f64::from(prev[1]) * inv_unit < SKATE_HEIGHT;
                for t in 0..steps {
                    let next = at(t + 1);
                    let dx = (f64::from(next[0]) - f64::from(prev[0])) * inv_unit;
                    let dz = (f64::from(next[2]) - f64::from(prev[2])) * inv_unit;
                    speed[k][t + half] = (dx * dx + dz * dz).sqrt() * SKATE_FPS;
                    low[k][t + 1] = f64::from(next[1]) * inv_unit < SKATE_HEIGHT;
                    prev = next;
                }
            }
            let mut count = 0usize;
            for t in 0..steps {
                let mut skates = false;
                for k in 0..2 {
                    let w: &[f64; SKATE_WINDOW] = speed[k][t..t + SKATE_WINDOW]
                        .try_into()
                        .expect("the padding holds a whole window");
                    let mean = w.iter().sum::<f64>() / SKATE_WINDOW as f64;
                    skates |=
                        low[k][t] & low[k][t + 1] & (w[half] > SKATE_SPEED) & (mean > SKATE_SPEED);
                }
                count += usize::from(skates);
            }
            count as f64 / steps as f64
        })
        .collect();
    Ok(Array1::from(ratios))
}

/// Per-sequence control rows `(traj_fail_20cm, traj_fail_50cm, kps_fail_20cm, kps_fail_50cm,
/// mean_err)` of OmniControl's `calculate_trajectory_error` (strict mode).
///
/// `mask[b, t, j]` selects the controlled joint-frames. A sequence fails a threshold when
/// any controlled entry is farther than it; the `kps` columns are the failing share of
/// entries; `mean_err` is the mean distance (m). A sequence without any controlled entry
/// gets NaN in every column (the metric is undefined there).
///
/// # Errors
/// [`KinError::Mismatch`] when shapes disagree.
pub fn control_errors(
    joints: ArrayView4<f32>,
    hint: ArrayView4<f32>,
    mask: ArrayView3<bool>,
    skel: &Skeleton,
) -> Result<Array2<f64>> {
    check_same("hint", hint.shape(), "joints", joints.shape())?;
    check_same(
        "mask",
        mask.shape(),
        "joints[..., :3]",
        &joints.shape()[..3],
    )?;
    // Distances in f32, as the protocol's numpy loops compute them on float32 joints (the
    // thresholds then compare exactly as there); the mean is summed in f64.
    let inv_unit = 1.0 / skel.units_per_metre;
    let (frames, n_joints) = (joints.shape()[1], joints.shape()[2]);
    let rows: Vec<[f64; 5]> = (0..joints.shape()[0])
        .into_par_iter()
        .map(|b| {
            let seq = joints.index_axis(Axis(0), b);
            let target = hint.index_axis(Axis(0), b);
            let on = mask.index_axis(Axis(0), b);
            let (seq, target) = (seq.as_standard_layout(), target.as_standard_layout());
            let (seq, target) = (
                seq.as_slice().expect("contiguous"),
                target.as_slice().expect("contiguous"),
            );
            let (mut count, mut over02, mut over05, mut sum) = (0usize, 0usize, 0usize, 0.0f64);
            // `entry` is the flat index `t * J + j` of a controlled joint-frame.
            let mut visit = |entry: usize| {
                let mut d2 = 0.0f32;
                let e = 3 * entry;
                for k in 0..3 {
                    let d = (seq[e + k] - target[e + k]) * inv_unit;
                    d2 += d * d;
                }
                let d = d2.sqrt();
                count += 1;
                sum += f64::from(d);
                over02 += usize::from(d > 0.2);
                over05 += usize::from(d > 0.5);
            };
            if let Some(flat) = on.as_slice() {
                // Eight mask bytes per word: most words of a sparse mask are skipped at once,
                // and set entries are found by bit tricks instead of a mispredicted branch each.
                let mut chunks = flat.chunks_exact(8);
                for (w, chunk) in chunks.by_ref().enumerate() {
                    let mut word = u64::from_le_bytes(std::array::from_fn(|i| u8::from(chunk[i])));
                    while word != 0 {
                        visit(8 * w + (word.trailing_zeros() / 8) as usize);
                        word &= word - 1;
                    }
                }
                let base = flat.len() - chunks.remainder().len();
                for (i, _) in chunks.remainder().iter().enumerate().filter(|(_, &m)| m) {
                    visit(base + i);
                }
            } else {
                for t in 0..frames {
                    for j in 0..n_joints {
                        if on[[t, j]] {
                            visit(t * n_joints + j);
                        }
                    }
                }
            }
            if count == 0 {
                return [f64::NAN; 5];
            }
            let n = count as f64;
            [
                f64::from(u8::from(over02 > 0)),
                f64::from(u8::from(over05 > 0)),
                over02 as f64 / n,
                over05 as f64 / n,
                sum / n,
            ]
        })
        .collect();
    let flat: Vec<f64> = rows.into_iter().flatten().collect();
    Ok(Array2::from_shape_vec((joints.shape()[0], 5), flat).expect("five columns per sequence"))
}

/// The paper's Pose Dist per sequence: at each pose-controlled frame, subtract the pelvis
/// from both the generated and the reference pose and average the joint distances (all `J`
/// joints, metres); then average over the sequence's controlled frames. NaN for a sequence
/// without pose-controlled frames.
///
/// # Errors
/// [`KinError::Mismatch`] when shapes disagree.
pub fn pose_dist(
    joints: ArrayView4<f32>,
    poses: ArrayView4<f32>,
    pose_mask: ArrayView2<bool>,
    skel: &Skeleton,
) -> Result<Array1<f64>> {
    check_same("poses", poses.shape(), "joints", joints.shape())?;
    check_same(
        "pose_mask",
        pose_mask.shape(),
        "joints[..., :2]",
        &joints.shape()[..2],
    )?;
    let unit = f64::from(skel.units_per_metre);
    let n_joints = joints.shape()[2];
    let out: Vec<f64> = joints
        .axis_iter(Axis(0))
        .into_par_iter()
        .enumerate()
        .map(|(b, seq)| {
            let (mut frames, mut total) = (0usize, 0.0f64);
            for t in 0..seq.shape()[0] {
                if !pose_mask[[b, t]] {
                    continue;
                }
                let mut frame_sum = 0.0;
                for j in 0..n_joints {
                    let mut d2 = 0.0;
                    for k in 0..3 {
                        let g = f64::from(seq[[t, j, k]] - seq[[t, 0, k]]);
                        let p = f64::from(poses[[b, t, j, k]] - poses[[b, t, 0, k]]);
                        d2 += ((g - p) / unit).powi(2);
                    }
                    frame_sum += d2.sqrt();
                }
                total += frame_sum / n_joints as f64;
                frames += 1;
            }
            if frames == 0 {
                f64::NAN
            } else {
                total / frames as f64
            }
        })
        .collect();
    Ok(Array1::from(out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::HUMANML3D;
    use ndarray::{Array3, Array4};

    #[test]
    fn a_sliding_grounded_foot_skates_and_a_lifted_one_does_not() {
        let mut j = Array4::<f32>::zeros((2, 20, 22, 3));
        for t in 0..20 {
            j[[0, t, 10, 0]] = t as f32 * 0.05; // 1 m/s at 20 fps, on the ground
            j[[1, t, 10, 0]] = t as f32 * 0.05;
            j[[1, t, 10, 1]] = 0.2; // in the air
            j[[0, t, 11, 1]] = 0.2;
            j[[1, t, 11, 1]] = 0.2;
        }
        let r = skating_ratio(j.view(), &HUMANML3D, None).unwrap();
        assert_eq!(r[0], 1.0);
        assert_eq!(r[1], 0.0);
    }

    #[test]
    fn control_rows_count_failures() {
        let joints = Array4::<f32>::zeros((1, 4, 22, 3));
        let mut hint = Array4::<f32>::zeros((1, 4, 22, 3));
        let mut mask = Array3::from_elem((1, 4, 22), false);
        hint[[0, 0, 0, 0]] = 0.1;
        hint[[0, 1, 0, 0]] = 0.3;
        hint[[0, 2, 0, 0]] = 0.6;
        hint[[0, 3, 0, 0]] = 0.0;
        for t in 0..4 {
            mask[[0, t, 0]] = true;
        }
        let r = control_errors(joints.view(), hint.view(), mask.view(), &HUMANML3D).unwrap();
        let row = r.row(0).to_vec();
        assert_eq!(row[..4], [1.0, 1.0, 0.5, 0.25]);
        assert!((row[4] - 0.25).abs() < 1e-7);
    }

    #[test]
    fn pose_dist_ignores_translation() {
        let joints = Array4::from_shape_fn((1, 3, 22, 3), |(_, t, j, k)| {
            (j * 3 + k) as f32 * 0.01 + t as f32
        });
        let poses = Array4::from_shape_fn((1, 3, 22, 3), |(_, _, j, k)| {
            (j * 3 + k) as f32 * 0.01 - 4.0
        });
        let mask = ndarray::Array2::from_elem((1, 3), true);
        let d = pose_dist(joints.view(), poses.view(), mask.view(), &HUMANML3D).unwrap();
        assert!(d[0] < 1e-6);
    }
}
