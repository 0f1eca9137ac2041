//! Golden outputs of the guidance kernels on fixed seeded inputs, recorded before the
//! per-joint keyframe mask and the split of `guidance` into modules: refactors must keep
//! every bit. The values are FNV-1a hashes of the f32 bit patterns (plus a few plain
//! values, to make a failure readable). They hold for IEEE f32 with the platform's libm
//! `sinf`/`cosf` (recorded on x86_64 Linux); a platform whose libm rounds differently fails
//! here without a bug, and should re-record them from the pre-change code.

mod common;

use common::GuidanceInputs;
use ikmo_kin::{descend, guidance_loss_grad, joint_loss_grad, Descent, Objective, HUMANML3D};
use ndarray::{Array1, Array2, Array3, Array4};
use rand::{Rng, SeedableRng};

fn fnv(values: impl IntoIterator<Item = f32>) -> u64 {
    values.into_iter().fold(0xcbf2_9ce4_8422_2325u64, |h, v| {
        v.to_bits().to_le_bytes().iter().fold(h, |h, &b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        })
    })
}

/// The recorded inputs, with the descent's `step [B]` and `precondition [B, T, D]`.
fn inputs() -> (GuidanceInputs, Array1<f32>, Array3<f32>) {
    let (b, t, d, j) = (3, 24, 263, 22);
    let mut rng = rand_pcg::Pcg64::seed_from_u64(20_240_917);
    let mut u = |lo: f32, hi: f32| rng.random_range(lo..hi);
    let z = Array3::from_shape_fn((b, t, d), |_| u(-1.0, 1.0));
    let mean = Array1::from_shape_fn(d, |_| u(-0.05, 0.05));
    let std = Array1::from_shape_fn(d, |_| u(0.05, 0.3));
    let traj = Array3::from_shape_fn((b, t, 3), |_| u(-1.5, 1.5));
    let pose = Array4::from_shape_fn((b, t, j, 3), |_| u(-1.0, 1.0));
    let traj_mask = Array2::from_shape_fn((b, t), |_| u(0.0, 1.0) < 0.3);
    let pose_mask = Array2::from_shape_fn((b, t), |_| u(0.0, 1.0) < 0.2);
    let joint_mask = Array3::from_shape_fn((b, t, j), |_| u(0.0, 1.0) < 0.15);
    let step = Array1::from_shape_fn(b, |_| u(0.05, 0.5));
    let precondition = Array3::from_shape_fn((b, t, d), |_| u(0.5, 1.5));
    let inputs = GuidanceInputs {
        z,
        mean,
        std,
        traj,
        traj_mask,
        pose,
        pose_mask,
        joint_mask,
    };
    (inputs, step, precondition)
}

#[test]
fn guidance_loss_grad_is_unchanged() {
    let (i, _, _) = inputs();
    let out = guidance_loss_grad(
        i.z.view(),
        i.mean.view(),
        i.std.view(),
        &i.controls(false),
        &HUMANML3D,
    )
    .unwrap();
    assert_eq!(out.l_traj.to_vec(), [1.499_357_8, 1.539_205_7, 1.521_941_5]);
    assert_eq!(out.l_pose.to_vec(), [1.491_415_1, 1.291_677_1, 1.286_296_6]);
    assert_eq!(out.alpha.to_vec(), [0.501_327_9, 0.543_719_35, 0.541_956]);
    assert_eq!(fnv(out.grad.iter().copied()), 0x11d3_3062_6fc9_a915);
}

#[test]
fn descend_is_unchanged() {
    let (i, step, precondition) = inputs();
    // ((smooth_frames, anneal, precondition), l_traj, l_pose, hash of z after the descent)
    type Case = ((f32, bool, bool), [f32; 3], [f32; 3], u64);
    let cases: [Case; 2] = [
        (
            (0.0, false, false),
            [1.490_790_6, 1.493_008_9, 1.476_023_8],
            [1.486_345_3, 1.273_975_5, 1.243_282_8],
            0x003b_9354_719e_7e34,
        ),
        (
            (2.5, true, true),
            [1.493_65, 1.509_309_6, 1.490_783_1],
            [1.488_011_5, 1.279_112_3, 1.257_320_6],
            0xc1c0_74a8_9997_36f5,
        ),
    ];
    for ((smooth_frames, anneal, pre), l_traj, l_pose, z_hash) in cases {
        let mut z = i.z.clone();
        let descent = Descent {
            step: step.view(),
            precondition: pre.then(|| precondition.view()),
            iters: 7,
            anneal,
            smooth_frames,
        };
        let (a, b) = descend(
            z.view_mut(),
            i.mean.view(),
            i.std.view(),
            &Objective::Ikmo(i.controls(false)),
            &HUMANML3D,
            &descent,
        )
        .unwrap();
        assert_eq!(a.to_vec(), l_traj, "smooth_frames {smooth_frames}");
        assert_eq!(b.to_vec(), l_pose, "smooth_frames {smooth_frames}");
        assert_eq!(
            fnv(z.iter().copied()),
            z_hash,
            "smooth_frames {smooth_frames}"
        );
    }
}

#[test]
fn joint_objective_is_unchanged() {
    let (i, step, _) = inputs();
    let hint = i.pose.clone();
    let (loss, grad) = joint_loss_grad(
        i.z.view(),
        i.mean.view(),
        i.std.view(),
        hint.view(),
        i.joint_mask.view(),
        &HUMANML3D,
    )
    .unwrap();
    assert_eq!(loss.to_vec(), [73.1715, 94.096_59, 89.272_43]);
    assert_eq!(fnv(grad.iter().copied()), 0x9ccf_5903_e66d_dd1d);
    let mut z = i.z.clone();
    let descent = Descent {
        step: step.view(),
        precondition: None,
        iters: 5,
        anneal: true,
        smooth_frames: 1.5,
    };
    let (a, _) = descend(
        z.view_mut(),
        i.mean.view(),
        i.std.view(),
        &Objective::Joints {
            hint: hint.view(),
            mask: i.joint_mask.view(),
        },
        &HUMANML3D,
        &descent,
    )
    .unwrap();
    assert_eq!(a.to_vec(), [58.6399, 81.659_92, 68.112_39]);
    assert_eq!(fnv(z.iter().copied()), 0x8b68_7f38_c1cf_9edc);
}
