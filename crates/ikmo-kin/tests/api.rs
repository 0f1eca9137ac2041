//! The public API of `ikmo-kin` from the outside: features ↔ joints, Align, the metrics on
//! constructed cases and the guidance gradient against finite differences.

mod common;

use common::random_batch;
use ikmo_kin::{
    align_offset, align_pose, control_errors, features_from_joints, guidance_loss_grad, pose_dist,
    recover_joints, skating_ratio, Controls, KinError, ProcessOptions, HUMANML3D, KIT,
};
use ndarray::{s, Array1, Array2, Array3, Array4, ArrayView4};
use rand::{Rng, SeedableRng};

/// `align_pose` of the keyframe poses of `c` onto its trajectory or `joints`' root.
fn align_controls(joints: ArrayView4<f32>, c: &Controls) -> Array4<f32> {
    align_pose(joints, c.pose, c.pose_mask, c.traj, c.traj_mask).unwrap()
}

fn distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
#[should_panic(expected = "|2 - 2.5| = 0.5 > 0.1 at index 1")]
fn assert_close_names_the_worst_entry() {
    assert_close!([1.0f32, 2.0, 3.0], vec![1.0f64, 2.5, 3.05], 0.1);
}

#[test]
fn features_recover_the_processed_joints() {
    let skel = &HUMANML3D;
    let joints = random_batch(skel, 3, 40, 7);
    let opts = ProcessOptions::for_skeleton(skel);
    let (features, positions) =
        ikmo_kin::process::features_and_positions(joints.view(), skel, &opts).unwrap();
    assert_eq!(features.dim(), (3, 39, skel.layout().dim));
    assert_eq!(
        features_from_joints(joints.view(), skel, &opts).unwrap(),
        features
    );
    let recovered = recover_joints(features.mapv(|v| v as f32).view(), skel).unwrap();
    let expected = positions.slice(s![.., ..39, .., ..]);
    assert_close!(recovered, expected, 2e-4, "recovered vs processed joints");
    // Processing puts the body on the target bones: every recovered bone has its length.
    let bones = skel.target_offsets.unwrap();
    for (j, parent) in skel.parents.iter().enumerate() {
        let Some(p) = parent else { continue };
        let len = distance(&bones[j], &[0.0; 3]);
        for ((b, t), _) in recovered.slice(s![.., .., 0, 0]).indexed_iter() {
            let a = recovered.slice(s![b, t, j, ..]).to_vec();
            let c = recovered.slice(s![b, t, *p, ..]).to_vec();
            assert_close!(distance(&a, &c), len, 1e-4, "bone {j} at [{b}, {t}]");
        }
    }
    // Frame 0: the root at the origin in x/z, facing +Z (hips along −X/+X).
    for b in 0..3 {
        assert_close!(recovered[[b, 0, 0, 0]], 0.0f32, 1e-5);
        assert_close!(recovered[[b, 0, 0, 2]], 0.0f32, 1e-5);
    }
}

#[test]
fn align_puts_the_pose_root_on_the_trajectory_or_under_the_body() {
    assert_close!(
        align_offset([1.0, 0.9, 2.0], [0.5, 1.0, -1.0], Some([3.0, 0.8, 4.0])),
        [2.5f32, -0.2, 5.0],
        1e-6
    );
    assert_eq!(
        align_offset([1.0, 0.9, 2.0], [0.5, 1.0, -1.0], None),
        [0.5, 0.0, 3.0]
    );
    let gen = random_batch(&HUMANML3D, 2, 6, 3);
    let pose = random_batch(&HUMANML3D, 2, 6, 30);
    let pose_mask = Array2::from_shape_fn((2, 6), |(b, t)| (b + t) % 2 == 0);
    let traj_mask = Array2::from_shape_fn((2, 6), |(_, t)| t < 3);
    let traj = Array3::from_shape_fn((2, 6, 3), |(b, t, k)| (b * 10 + t * 3 + k) as f32 * 0.1);
    let controls = Controls::new(traj.view(), traj_mask.view(), pose.view(), pose_mask.view());
    let placed = align_controls(gen.view(), &controls);
    for b in 0..2 {
        for t in 0..6 {
            let (p, q) = (placed.slice(s![b, t, .., ..]), pose.slice(s![b, t, .., ..]));
            if !pose_mask[[b, t]] {
                assert_eq!(p, q);
                continue;
            }
            // A translation only: the pose's shape is kept.
            let shift = &p.row(0) - &q.row(0);
            for j in 0..22 {
                assert_close!(&p.row(j) - &q.row(j), shift, 1e-5, "joint {j}");
            }
            if traj_mask[[b, t]] {
                assert_close!(p.row(0), traj.slice(s![b, t, ..]), 1e-6);
            } else {
                assert_close!(p[[0, 0]], gen[[b, t, 0, 0]], 1e-6);
                assert_close!(p[[0, 2]], gen[[b, t, 0, 2]], 1e-6);
                assert_eq!(p[[0, 1]], q[[0, 1]]);
            }
        }
    }
}

#[test]
fn control_errors_of_known_distances() {
    // Joints at rest; targets 5 cm, 30 cm and 60 cm away on three controlled entries of the
    // first sequence (KIT, in millimetres); the second sequence is controlled nowhere.
    let joints = Array4::<f32>::zeros((2, 5, 21, 3));
    let mut hint = Array4::<f32>::zeros((2, 5, 21, 3));
    let mut mask = Array3::from_elem((2, 5, 21), false);
    for (t, j, d) in [(0, 0, 50.0f32), (2, 4, 300.0), (4, 20, 600.0)] {
        hint[[0, t, j, 1]] = d;
        mask[[0, t, j]] = true;
    }
    let rows = control_errors(joints.view(), hint.view(), mask.view(), &KIT).unwrap();
    assert_close!(
        rows.row(0),
        [1.0, 1.0, 2.0 / 3.0, 1.0 / 3.0, 0.95 / 3.0],
        1e-7
    );
    assert!(rows.row(1).iter().all(|v| v.is_nan()));
}

#[test]
fn pose_dist_is_the_mean_joint_distance_after_removing_the_pelvis() {
    let joints = random_batch(&HUMANML3D, 1, 4, 8);
    let mut poses = joints.clone();
    // Move the whole body on frame 1 (no distance) and one joint by 22 cm on frame 3:
    // that frame's mean over 22 joints is 1 cm.
    poses.slice_mut(s![0, 1, .., ..]).mapv_inplace(|v| v + 3.0);
    poses[[0, 3, 7, 2]] += 0.22;
    let mask = Array2::from_shape_vec((1, 4), vec![false, true, false, true]).unwrap();
    let d = pose_dist(joints.view(), poses.view(), mask.view(), &HUMANML3D).unwrap();
    assert_close!(d[0], 0.005, 1e-6);
    let none = Array2::from_elem((1, 4), false);
    let d = pose_dist(joints.view(), poses.view(), none.view(), &HUMANML3D).unwrap();
    assert!(d[0].is_nan());
}

#[test]
fn skating_counts_grounded_feet_that_slide() {
    // 30 frames at 20 fps; the skating feet (HumanML3D toes 10, 11). Sequence 0: both feet
    // lifted except the left, which slides at 1 m/s from frame 10 on. Sequence 1: a foot
    // on the ground that never moves.
    let mut j = Array4::<f32>::zeros((2, 30, 22, 3));
    let feet = HUMANML3D.skating_feet;
    j.slice_mut(s![.., .., feet[1], 1]).fill(0.3);
    j.slice_mut(s![0, .., feet[0], 1]).fill(0.3);
    for t in 10..30 {
        j[[0, t, feet[0], 1]] = 0.0;
        j[[0, t, feet[0], 0]] = (t - 10) as f32 * 0.05;
    }
    let r = skating_ratio(j.view(), &HUMANML3D, None).unwrap();
    assert!(r[0] > 0.4 && r[0] < 0.75, "{}", r[0]);
    assert_eq!(r[1], 0.0);
    // Only the first 10 frames counted: the foot is still in the air there.
    let r = skating_ratio(j.view(), &HUMANML3D, Some(&[10, 30])).unwrap();
    assert_eq!(r[0], 0.0);
}

/// `α L_traj + (1−α) L_pose` from the public forward kernels, in f64, with a joint mask.
fn reference_loss(
    z: &Array3<f32>,
    mean: &Array1<f32>,
    std: &Array1<f32>,
    c: &Controls,
    alpha: &[f32],
) -> Vec<f64> {
    let skel = &KIT;
    let x = z * std + mean;
    let joints = recover_joints(x.view(), skel).unwrap();
    let placed = align_controls(joints.view(), c);
    let unit = f64::from(skel.units_per_metre);
    (0..z.shape()[0])
        .map(|b| {
            let (mut lt, mut nt, mut lp, mut np) = (0.0, 0.0, 0.0, 0.0);
            for t in 0..z.shape()[1] {
                let root = joints.slice(s![b, t, 0, ..]).to_vec();
                if c.traj_mask[[b, t]] {
                    lt += distance(&root, &c.traj.slice(s![b, t, ..]).to_vec()) / unit;
                    nt += 1.0;
                }
                let counted: Vec<usize> = (0..21)
                    .filter(|&j| c.pose_joint_mask.is_none_or(|m| m[[b, t, j]]))
                    .collect();
                if c.pose_mask[[b, t]] && !counted.is_empty() {
                    let sum: f64 = counted
                        .iter()
                        .map(|&j| {
                            distance(
                                &placed.slice(s![b, t, j, ..]).to_vec(),
                                &joints.slice(s![b, t, j, ..]).to_vec(),
                            )
                        })
                        .sum();
                    lp += sum / unit / counted.len() as f64;
                    np += 1.0;
                }
            }
            let a = f64::from(alpha[b]);
            let (lt, lp) = (
                if nt > 0.0 { lt / nt } else { 0.0 },
                if np > 0.0 { lp / np } else { 0.0 },
            );
            a * lt + (1.0 - a) * lp
        })
        .collect()
}

#[test]
fn kit_guidance_gradient_matches_finite_differences() {
    // KIT: millimetres, 21 joints, 251 features; mean/std as a dataset's would be; a joint
    // mask on the keyframes.
    let skel = &KIT;
    let (b, t, d) = (2, 10, skel.layout().dim);
    let mut rng = rand_pcg::Pcg64::seed_from_u64(99);
    let z = Array3::from_shape_fn((b, t, d), |_| rng.random_range(-0.5f32..0.5));
    let mean = Array1::from_shape_fn(d, |i| if i == 3 { 950.0 } else { 0.0 });
    let std = Array1::from_shape_fn(d, |i| match i {
        0 => 0.05,
        1 | 2 => 10.0,
        _ => 100.0,
    });
    let traj = Array3::from_shape_fn((b, t, 3), |_| rng.random_range(-500.0f32..500.0));
    let pose = Array4::from_shape_fn((b, t, 21, 3), |_| rng.random_range(-800.0f32..800.0));
    let traj_mask = Array2::from_shape_fn((b, t), |(bi, ti)| (ti + bi) % 3 == 0);
    let pose_mask = Array2::from_shape_fn((b, t), |(bi, ti)| (ti + bi) % 4 == 1);
    let joint_mask =
        Array3::from_shape_fn((b, t, 21), |(bi, ti, j)| j == 0 || (j + ti + bi) % 3 == 0);
    let c = Controls {
        pose_joint_mask: Some(joint_mask.view()),
        ..Controls::new(traj.view(), traj_mask.view(), pose.view(), pose_mask.view())
    };
    let out = guidance_loss_grad(z.view(), mean.view(), std.view(), &c, skel).unwrap();
    let alpha = out.alpha.to_vec();
    let combined: Vec<f64> = (0..b)
        .map(|i| {
            f64::from(alpha[i]) * f64::from(out.l_traj[i])
                + (1.0 - f64::from(alpha[i])) * f64::from(out.l_pose[i])
        })
        .collect();
    assert_close!(
        combined,
        reference_loss(&z, &mean, &std, &c, &alpha),
        1e-5,
        "loss"
    );
    let eps = 1e-3f32;
    let used = skel.layout().position_dims();
    for bi in 0..b {
        for ti in [0, 1, 5, 8] {
            for di in (0..used).step_by(4).chain([1, 2, 3]) {
                let mut zp = z.clone();
                zp[[bi, ti, di]] += eps;
                let mut zm = z.clone();
                zm[[bi, ti, di]] -= eps;
                let fd = (reference_loss(&zp, &mean, &std, &c, &alpha)[bi]
                    - reference_loss(&zm, &mean, &std, &c, &alpha)[bi])
                    / (2.0 * f64::from(eps));
                let an = f64::from(out.grad[[bi, ti, di]]);
                assert_close!(an, fd, 3e-3 * (1.0 + fd.abs()), "∂L/∂z[{bi}, {ti}, {di}]");
            }
        }
    }
    assert!(out.grad.slice(s![.., .., used..]).iter().all(|&v| v == 0.0));
}

#[test]
fn bad_input_is_named() {
    let z = Array3::<f32>::zeros((1, 4, 263));
    let (traj, tm) = (Array3::zeros((1, 4, 3)), Array2::from_elem((1, 4), true));
    let pose = Array4::zeros((1, 4, 22, 3));
    let wrong = Array3::from_elem((1, 5, 22), true);
    let c = Controls {
        pose_joint_mask: Some(wrong.view()),
        ..Controls::new(traj.view(), tm.view(), pose.view(), tm.view())
    };
    let err = guidance_loss_grad(
        z.view(),
        Array1::zeros(263).view(),
        Array1::ones(263).view(),
        &c,
        &HUMANML3D,
    )
    .unwrap_err();
    assert!(err.to_string().contains("pose_joint_mask"), "{err}");
    let err = features_from_joints(
        Array4::zeros((1, 1, 22, 3)).view(),
        &HUMANML3D,
        &ProcessOptions::for_skeleton(&HUMANML3D),
    )
    .unwrap_err();
    assert!(
        matches!(err, KinError::TooShort { min: 2, got: 1, .. }),
        "{err}"
    );
}
