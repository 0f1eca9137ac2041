//! Global joints → features (HumanML3D's `process_file`), in double precision.
//!
//! The steps, in the reference's order: retarget to the target skeleton by inverse then
//! forward kinematics, put the lowest joint on the floor, move the first root to the xz
//! origin, turn the first frame to face +Z, detect foot contacts, solve inverse kinematics
//! with a smoothed facing direction for the 6D rotations, and assemble root velocities,
//! root-relative positions, rotations, local velocities and contacts.
//!
//! Three quirks of the reference are kept on purpose, since every published model was
//! trained on them: the inverse kinematics reads the hip indices in swapped order (the
//! shoulders, being wider, still set the facing); it sets the first frame's root rotation
//! to the identity (so frame 0's root-relative features are not turned to face +Z); and
//! joints that start a side chain (the collars) store rotations relative to the root, not
//! to their parent.
//!
//! One reference bug is fixed: the root rotation velocity is taken from the shortest-arc
//! representative of the frame-to-frame rotation, so a heading that crosses ±180° no longer
//! stores a wrong-way step (the reference's features then fail to recover the motion).
//! Wherever the reference is right, the two agree.

use ndarray::{Array2, Array3, ArrayView3, Axis};
use rayon::prelude::*;

use crate::error::{KinError, Result};
use crate::quat::{self, Quat, Vec3};
use crate::skeleton::Skeleton;

/// Options of [`features_from_joints`].
#[derive(Debug, Clone)]
pub struct ProcessOptions {
    /// Bone offsets of the target skeleton `[J][3]`; `None` uses the skeleton's shipped one.
    pub target_offsets: Option<Vec<[f64; 3]>>,
    /// Squared per-frame displacement under which a foot is in contact (HumanML3D: 0.002).
    pub contact_threshold: f64,
}

impl ProcessOptions {
    /// The reference settings of a skeleton.
    #[must_use]
    pub fn for_skeleton(skel: &Skeleton) -> Self {
        Self {
            target_offsets: skel.target_offsets.map(|t| {
                t.iter()
                    .map(|o| [f64::from(o[0]), f64::from(o[1]), f64::from(o[2])])
                    .collect()
            }),
            contact_threshold: f64::from(skel.contact_threshold),
        }
    }
}

/// Frame-major joints of one sequence, `pos[t][j]`.
type Frames = Vec<Vec<Vec3>>;

fn raw_offset(skel: &Skeleton, j: usize) -> Vec3 {
    let o = skel.raw_offsets[j];
    [f64::from(o[0]), f64::from(o[1]), f64::from(o[2])]
}

/// Bone offsets of one pose: raw direction times bone length (`get_offsets_joints`).
fn offsets_of_pose(skel: &Skeleton, pose: &[Vec3]) -> Vec<Vec3> {
    (0..skel.n_joints())
        .map(|j| match skel.parents[j] {
            None => raw_offset(skel, j),
            Some(p) => quat::scale(raw_offset(skel, j), quat::norm(quat::sub(pose[j], pose[p]))),
        })
        .collect()
}

/// scipy's `gaussian_filter1d(x, sigma, mode="nearest")` (truncate 4) along frames.
fn gaussian_smooth(values: &[Vec3], sigma: f64) -> Vec<Vec3> {
    let radius = (4.0 * sigma + 0.5) as i64;
    let mut weights: Vec<f64> = (-radius..=radius)
        .map(|x| (-0.5 * (x as f64 / sigma).powi(2)).exp())
        .collect();
    let total: f64 = weights.iter().sum();
    weights.iter_mut().for_each(|w| *w /= total);
    let last = values.len() as i64 - 1;
    (0..values.len() as i64)
        .map(|i| {
            let mut acc = [0.0; 3];
            for (k, w) in weights.iter().enumerate() {
                let src = (i + k as i64 - radius).clamp(0, last) as usize;
                for (a, v) in acc.iter_mut().zip(values[src]) {
                    *a += w * v;
                }
            }
            acc
        })
        .collect()
}

/// The rotation that turns the body's facing direction (from hips and shoulders) onto +Z.
fn facing_rotation(across: Vec3) -> Quat {
    let forward = quat::normalize(quat::cross([0.0, 1.0, 0.0], quat::normalize(across)));
    quat::qbetween(forward, [0.0, 0.0, 1.0])
}

/// HumanML3D's `inverse_kinematics_np`: per-joint quaternions `[T][J]`.
fn inverse_kinematics(skel: &Skeleton, pos: &Frames, smooth_forward: bool) -> Vec<Vec<Quat>> {
    // Reference quirk: the IK unpacks face_joint_idx as (l_hip, r_hip, sdr_r, sdr_l).
    let [l_hip, r_hip, sdr_r, sdr_l] = skel.face_joints;
    let across: Vec<Vec3> = pos
        .iter()
        .map(|p| {
            quat::normalize(quat::add(
                quat::sub(p[r_hip], p[l_hip]),
                quat::sub(p[sdr_r], p[sdr_l]),
            ))
        })
        .collect();
    let mut forward: Vec<Vec3> = across
        .iter()
        .map(|&a| quat::cross([0.0, 1.0, 0.0], a))
        .collect();
    if smooth_forward {
        forward = gaussian_smooth(&forward, 20.0);
    }
    let n_joints = skel.n_joints();
    pos.iter()
        .zip(forward)
        .enumerate()
        .map(|(t, (p, fwd))| {
            // Reference quirk: the first frame's root rotation is the identity.
            let root = if t == 0 {
                quat::IDENTITY
            } else {
                quat::qbetween(quat::normalize(fwd), [0.0, 0.0, 1.0])
            };
            let mut q = vec![quat::IDENTITY; n_joints];
            q[0] = root;
            for chain in skel.chains {
                let mut r = root;
                for w in chain.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    let dir = quat::normalize(quat::sub(p[b], p[a]));
                    let rot = quat::qbetween(raw_offset(skel, b), dir);
                    let local = quat::qmul(quat::qinv(r), rot);
                    q[b] = local;
                    r = quat::qmul(r, local);
                }
            }
            q
        })
        .collect()
}

/// HumanML3D's `forward_kinematics_np` with fixed offsets.
fn forward_kinematics(
    skel: &Skeleton,
    quats: &[Vec<Quat>],
    roots: &[Vec3],
    offsets: &[Vec3],
) -> Frames {
    quats
        .iter()
        .zip(roots)
        .map(|(q, &root)| {
            let mut p = vec![[0.0; 3]; skel.n_joints()];
            p[0] = root;
            for chain in skel.chains {
                let mut r = q[0];
                for w in chain.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    r = quat::qmul(r, q[b]);
                    p[b] = quat::add(quat::qrot(r, offsets[b]), p[a]);
                }
            }
            p
        })
        .collect()
}

/// Retargets to the target bone lengths, scaling the root path by the leg-length ratio.
fn uniform_skeleton(skel: &Skeleton, pos: &Frames, target: &[Vec3]) -> Frames {
    let src = offsets_of_pose(skel, &pos[0]);
    let leg = |o: &[Vec3]| -> f64 {
        skel.lower_legs
            .iter()
            .map(|&j| o[j].iter().fold(0.0f64, |m, v| m.max(v.abs())))
            .sum()
    };
    let ratio = leg(target) / leg(&src);
    let roots: Vec<Vec3> = pos.iter().map(|p| quat::scale(p[0], ratio)).collect();
    let quats = inverse_kinematics(skel, pos, false);
    forward_kinematics(skel, &quats, &roots, target)
}

fn validate_sequence(arg: &'static str, joints: &ArrayView3<f32>, b: usize) -> Result<()> {
    for ((t, j, k), &v) in joints.indexed_iter() {
        if !v.is_finite() {
            return Err(KinError::NonFinite {
                arg,
                index: vec![b, t, j, k],
                value: f64::from(v),
            });
        }
    }
    Ok(())
}

/// Features `[T-1, D]` of one joint sequence `[T, J, 3]`.
///
/// # Errors
/// [`KinError::TooShort`] for fewer than 2 frames; [`KinError::Degenerate`] if the target
/// skeleton has zero leg length or the first pose has coincident leg joints.
pub fn process_sequence(
    joints: ArrayView3<f32>,
    skel: &Skeleton,
    opts: &ProcessOptions,
) -> Result<Array2<f64>> {
    process_sequence_with_positions(joints, skel, opts).map(|(f, _)| f)
}

/// Like [`process_sequence`], also returning the retargeted, floored, origin-centred and
/// +Z-facing joints `[T, J, 3]` that the features encode (what `recover_joints` gives back).
///
/// # Errors
/// As [`process_sequence`].
pub fn process_sequence_with_positions(
    joints: ArrayView3<f32>,
    skel: &Skeleton,
    opts: &ProcessOptions,
) -> Result<(Array2<f64>, Array3<f64>)> {
    let (frames, n_joints, _) = joints.dim();
    if frames < 2 {
        return Err(KinError::TooShort {
            arg: "joints",
            min: 2,
            got: frames,
        });
    }
    let target = opts
        .target_offsets
        .as_ref()
        .ok_or_else(|| KinError::Degenerate {
            arg: "target_offsets",
            reason: format!(
                "the {} skeleton ships no target skeleton; pass target_offsets",
                skel.name
            ),
        })?;
    if target.len() != n_joints {
        return Err(KinError::Shape {
            arg: "target_offsets",
            expected: format!("{n_joints} offsets"),
            got: format!("{}", target.len()),
        });
    }
    let raw: Frames = joints
        .outer_iter()
        .map(|f| {
            f.outer_iter()
                .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])])
                .collect()
        })
        .collect();
    let src_leg: f64 = offsets_of_pose(skel, &raw[0])
        .iter()
        .enumerate()
        .filter(|(j, _)| skel.lower_legs.contains(j))
        .map(|(_, o)| quat::norm(*o))
        .sum();
    if src_leg <= 0.0 {
        return Err(KinError::Degenerate {
            arg: "joints",
            reason: "the first pose has zero lower-leg length".into(),
        });
    }

    let mut pos = uniform_skeleton(skel, &raw, target);

    // Put on the floor.
    let floor = pos
        .iter()
        .flatten()
        .map(|p| p[1])
        .fold(f64::INFINITY, f64::min);
    pos.iter_mut().flatten().for_each(|p| p[1] -= floor);

    // First root at the xz origin.
    let origin = [pos[0][0][0], 0.0, pos[0][0][2]];
    pos.iter_mut()
        .flatten()
        .for_each(|p| *p = quat::sub(*p, origin));

    // First frame faces +Z.
    let [r_hip, l_hip, sdr_r, sdr_l] = skel.face_joints;
    let first = &pos[0];
    let across = quat::add(
        quat::sub(first[r_hip], first[l_hip]),
        quat::sub(first[sdr_r], first[sdr_l]),
    );
    let turn = facing_rotation(across);
    pos.iter_mut()
        .flatten()
        .for_each(|p| *p = quat::qrot(turn, *p));
    let global = pos.clone();

    // Foot contacts.
    let contact = |feet: [usize; 2]| -> Vec<[f64; 2]> {
        (0..frames - 1)
            .map(|t| {
                feet.map(|j| {
                    let d = quat::sub(global[t + 1][j], global[t][j]);
                    if quat::dot(d, d) < opts.contact_threshold {
                        1.0
                    } else {
                        0.0
                    }
                })
            })
            .collect()
    };
    let feet_l = contact(skel.feet_left);
    let feet_r = contact(skel.feet_right);

    // Rotations with a smoothed facing direction.
    let quats = inverse_kinematics(skel, &pos, true);
    let r_rot: Vec<Quat> = quats.iter().map(|q| q[0]).collect();

    // Root-relative, root-facing positions (`get_rifke`).
    let ric: Frames = pos
        .iter()
        .zip(&r_rot)
        .map(|(p, &r)| {
            let root = p[0];
            p.iter()
                .map(|&x| quat::qrot(r, [x[0] - root[0], x[1], x[2] - root[2]]))
                .collect()
        })
        .collect();

    let layout = skel.layout();
    let mut data = Array2::<f64>::zeros((frames - 1, layout.dim));
    for t in 0..frames - 1 {
        let mut row = data.row_mut(t);
        let r_vel = quat::qmul(r_rot[t + 1], quat::qinv(r_rot[t]));
        let vel = quat::qrot(r_rot[t + 1], quat::sub(global[t + 1][0], global[t][0]));
        // The reference takes asin(y) whatever the sign of w, which turns a heading that
        // crosses ±180° into a wrong-way step that recovery never undoes; taking the
        // w ≥ 0 representative is the same wherever the reference is right.
        let half_sin = if r_vel[0] < 0.0 { -r_vel[2] } else { r_vel[2] };
        row[layout.root_rot_vel] = half_sin.clamp(-1.0, 1.0).asin();
        row[layout.root_lin_vel] = vel[0];
        row[layout.root_lin_vel + 1] = vel[2];
        row[layout.root_height] = ric[t][0][1];
        for j in 1..n_joints {
            for k in 0..3 {
                row[layout.ric + 3 * (j - 1) + k] = ric[t][j][k];
            }
            let c6 = quat::to_cont6d(quats[t][j]);
            for k in 0..6 {
                row[layout.rot + 6 * (j - 1) + k] = c6[k];
            }
        }
        for j in 0..n_joints {
            let v = quat::qrot(r_rot[t], quat::sub(global[t + 1][j], global[t][j]));
            for k in 0..3 {
                row[layout.local_vel + 3 * j + k] = v[k];
            }
        }
        row[layout.contacts] = feet_l[t][0];
        row[layout.contacts + 1] = feet_l[t][1];
        row[layout.contacts + 2] = feet_r[t][0];
        row[layout.contacts + 3] = feet_r[t][1];
    }
    let positions = Array3::from_shape_fn((frames, n_joints, 3), |(t, j, k)| global[t][j][k]);
    Ok((data, positions))
}

/// Features `[B, T-1, D]` of joint sequences `[B, T, J, 3]` (in the skeleton's units).
///
/// # Errors
/// As [`process_sequence`], plus [`KinError::Shape`] for a joint count that is not the
/// skeleton's and [`KinError::NonFinite`] for NaN/inf input.
pub fn features_from_joints(
    joints: ndarray::ArrayView4<f32>,
    skel: &Skeleton,
    opts: &ProcessOptions,
) -> Result<Array3<f64>> {
    features_and_positions(joints, skel, opts).map(|(f, _)| f)
}

/// Features `[B, T-1, D]` and the normalised joints `[B, T, J, 3]` they encode.
///
/// # Errors
/// As [`features_from_joints`].
pub fn features_and_positions(
    joints: ndarray::ArrayView4<f32>,
    skel: &Skeleton,
    opts: &ProcessOptions,
) -> Result<(Array3<f64>, ndarray::Array4<f64>)> {
    let (batch, frames, n_joints, three) = joints.dim();
    if n_joints != skel.n_joints() || three != 3 {
        return Err(KinError::Shape {
            arg: "joints",
            expected: format!("[..., T, {}, 3] ({} joints)", skel.n_joints(), skel.name),
            got: format!("[..., {frames}, {n_joints}, {three}]"),
        });
    }
    if frames < 2 {
        return Err(KinError::TooShort {
            arg: "joints",
            min: 2,
            got: frames,
        });
    }
    let rows: Vec<(Array2<f64>, Array3<f64>)> = joints
        .axis_iter(Axis(0))
        .into_par_iter()
        .enumerate()
        .map(|(b, seq)| {
            validate_sequence("joints", &seq, b)?;
            process_sequence_with_positions(seq, skel, opts)
        })
        .collect::<Result<_>>()?;
    let mut out = Array3::<f64>::zeros((batch, frames - 1, skel.layout().dim));
    let mut pos = ndarray::Array4::<f64>::zeros((batch, frames, n_joints, 3));
    for ((mut dst, mut dpos), (f, p)) in out.outer_iter_mut().zip(pos.outer_iter_mut()).zip(rows) {
        dst.assign(&f);
        dpos.assign(&p);
    }
    Ok((out, pos))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaussian_smoothing_keeps_constants_and_matches_scipy_weights() {
        let v = vec![[1.0, 2.0, 3.0]; 7];
        for s in gaussian_smooth(&v, 20.0) {
            assert!((s[0] - 1.0).abs() < 1e-12 && (s[2] - 3.0).abs() < 1e-12);
        }
        // A step: scipy.ndimage.gaussian_filter1d([0]*5+[1]*5, 1.0, mode="nearest")[4] = 0.30052827
        let step: Vec<Vec3> = (0..10)
            .map(|i| [if i < 5 { 0.0 } else { 1.0 }, 0.0, 0.0])
            .collect();
        let s = gaussian_smooth(&step, 1.0);
        assert!((s[4][0] - 0.300_528_27).abs() < 1e-6, "{}", s[4][0]);
    }
}
