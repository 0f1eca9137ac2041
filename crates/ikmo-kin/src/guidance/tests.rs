//! Gradient and descent checks of the whole guidance pipeline.

use super::forward::dot3;
use super::*;
use crate::align::align_offset;
use crate::recover::recover_joints;
use crate::skeleton::HUMANML3D;
use ndarray::{Array2, Array4};
use rand::{Rng, SeedableRng};

fn random(shape: (usize, usize, usize), seed: u64) -> Array3<f32> {
    let mut rng = rand_pcg::Pcg32::seed_from_u64(seed);
    Array3::from_shape_fn(shape, |_| rng.random_range(-0.5..0.5))
}

/// Normalised features of a batch and the arrays of its controls.
struct Inputs {
    z: Array3<f32>,
    traj: Array3<f32>,
    traj_mask: Array2<bool>,
    pose: Array4<f32>,
    pose_mask: Array2<bool>,
}

impl Inputs {
    /// Seeded features, trajectory and poses in `[-0.5, 0.5)` (seeds `seed`, `seed + 1`,
    /// `seed + 2`), a trajectory point every 4th frame and a keyframe where `keyframe(b, t)`.
    fn random(b: usize, t: usize, seed: u64, keyframe: fn((usize, usize)) -> bool) -> Self {
        Self {
            z: random((b, t, 263), seed),
            traj: random((b, t, 3), seed + 1),
            traj_mask: Array2::from_shape_fn((b, t), |(bi, ti)| (ti + bi) % 4 == 0),
            pose: random((b, t, 66), seed + 2)
                .into_shape_with_order((b, t, 22, 3))
                .unwrap(),
            pose_mask: Array2::from_shape_fn((b, t), keyframe),
        }
    }

    /// The controls on these arrays, counting the joints of `joint_mask` (`None`: all).
    fn controls<'a>(&'a self, joint_mask: Option<&'a Array3<bool>>) -> Controls<'a> {
        Controls {
            pose_joint_mask: joint_mask.map(|m| m.view()),
            ..Controls::new(
                self.traj.view(),
                self.traj_mask.view(),
                self.pose.view(),
                self.pose_mask.view(),
            )
        }
    }
}

/// `guidance_loss_grad` at unit statistics (mean 0, std 1: the features are `z`).
fn loss_grad_at_unit_stats(z: &Array3<f32>, c: &Controls) -> Result<GuidanceOutput> {
    guidance_loss_grad(
        z.view(),
        Array1::zeros(263).view(),
        Array1::ones(263).view(),
        c,
        &HUMANML3D,
    )
}

/// Loss by recovering joints with the forward kernel, for finite differences: the module
/// doc's formula term by term, the joint mask read element by element.
fn loss_of(z: &Array3<f32>, c: &Controls, alpha: &[f32]) -> Vec<f64> {
    terms_of(z, c)
        .iter()
        .zip(alpha)
        .map(|(&(lt, lp), &a)| f64::from(a) * lt + (1.0 - f64::from(a)) * lp)
        .collect()
}

/// `(L_traj, L_pose)` per sequence, recomputed from recovered joints.
fn terms_of(z: &Array3<f32>, c: &Controls) -> Vec<(f64, f64)> {
    let j = recover_joints(z.view(), &HUMANML3D).unwrap();
    let (b, t) = (z.shape()[0], z.shape()[1]);
    (0..b)
        .map(|bi| {
            let (mut lt, mut nt, mut lp, mut np) = (0.0, 0, 0.0, 0);
            for ti in 0..t {
                let p0 = [j[[bi, ti, 0, 0]], j[[bi, ti, 0, 1]], j[[bi, ti, 0, 2]]];
                let tp = c.traj_mask[[bi, ti]].then(|| {
                    [
                        c.traj[[bi, ti, 0]],
                        c.traj[[bi, ti, 1]],
                        c.traj[[bi, ti, 2]],
                    ]
                });
                if let Some(tp) = tp {
                    lt += f64::from(
                        dot3(
                            [p0[0] - tp[0], p0[1] - tp[1], p0[2] - tp[2]],
                            [p0[0] - tp[0], p0[1] - tp[1], p0[2] - tp[2]],
                        )
                        .sqrt(),
                    );
                    nt += 1;
                }
                let counts = |ji: usize| c.pose_joint_mask.is_none_or(|m| m[[bi, ti, ji]]);
                let n_used = (0..22).filter(|&ji| counts(ji)).count();
                if c.pose_mask[[bi, ti]] && n_used > 0 {
                    let pr = [
                        c.pose[[bi, ti, 0, 0]],
                        c.pose[[bi, ti, 0, 1]],
                        c.pose[[bi, ti, 0, 2]],
                    ];
                    let d = align_offset(p0, pr, tp);
                    let mut s = 0.0;
                    for ji in (0..22).filter(|&ji| counts(ji)) {
                        let e: Vec<f32> = (0..3)
                            .map(|k| c.pose[[bi, ti, ji, k]] + d[k] - j[[bi, ti, ji, k]])
                            .collect();
                        s += f64::from((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt());
                    }
                    lp += s / n_used as f64;
                    np += 1;
                }
            }
            let lt = if nt > 0 { lt / f64::from(nt) } else { 0.0 };
            let lp = if np > 0 { lp / f64::from(np) } else { 0.0 };
            (lt, lp)
        })
        .collect()
}

/// Checks `guidance_loss_grad`'s gradient against central differences of [`loss_of`] at a
/// spread of dims (rotation, root velocity, height, joint positions).
fn check_gradient(joint_mask: Option<&Array3<bool>>) {
    let (b, t) = (2, 12);
    let inputs = Inputs {
        z: random((b, t, 263), 1),
        traj: random((b, t, 3), 2) * 2.0,
        traj_mask: Array2::from_shape_fn((b, t), |(bi, ti)| (ti + bi) % 3 == 0),
        pose: Array4::from_shape_fn((b, t, 22, 3), |(bi, ti, ji, k)| {
            ((bi * 7 + ti * 3 + ji * 5 + k) % 11) as f32 * 0.1 - 0.5
        }),
        pose_mask: Array2::from_shape_fn((b, t), |(bi, ti)| (ti + 2 * bi) % 4 == 1),
    };
    let (z, pose_mask) = (&inputs.z, &inputs.pose_mask);
    let c = inputs.controls(joint_mask);
    let out = loss_grad_at_unit_stats(z, &c).unwrap();
    let alpha = out.alpha.to_vec();
    for (bi, (lt, lp)) in terms_of(z, &c).into_iter().enumerate() {
        assert!(
            (f64::from(out.l_traj[bi]) - lt).abs() < 1e-5 * (1.0 + lt),
            "l_traj {bi}"
        );
        assert!(
            (f64::from(out.l_pose[bi]) - lp).abs() < 1e-5 * (1.0 + lp),
            "l_pose {bi}"
        );
    }
    let eps = 1e-2f32;
    // A spread of dims, then every position dim of keyframes 5 and 9 of the first sequence
    // and 3 and 7 of the second (with `sparse_joint_mask`: frame 3 counts its pelvis only).
    let mut probes = vec![
        (0, 0, 0),
        (0, 3, 1),
        (1, 5, 2),
        (0, 7, 3),
        (1, 2, 10),
        (0, 9, 40),
        (1, 10, 66),
        (0, 1, 0),
    ];
    for (bi, ti) in [(0, 5), (0, 9), (1, 3), (1, 7)] {
        assert!(pose_mask[[bi, ti]]);
        probes.extend((0..67).map(|d| (bi, ti, d)));
    }
    for &(bi, ti, d) in &probes {
        let mut zp = z.clone();
        zp[[bi, ti, d]] += eps;
        let mut zm = z.clone();
        zm[[bi, ti, d]] -= eps;
        let fd =
            (loss_of(&zp, &c, &alpha)[bi] - loss_of(&zm, &c, &alpha)[bi]) / (2.0 * f64::from(eps));
        let an = f64::from(out.grad[[bi, ti, d]]);
        assert!(
            (fd - an).abs() < 2e-3 * (1.0 + fd.abs()),
            "dim ({bi},{ti},{d}): fd {fd} vs analytic {an}"
        );
    }
    assert!(out
        .grad
        .slice(ndarray::s![.., .., 67..])
        .iter()
        .all(|&v| v == 0.0));
}

#[test]
fn gradient_matches_finite_differences() {
    check_gradient(None);
}

/// A joint mask in the pattern the Python front sends: the pelvis and a few joints per
/// keyframe, a different few on each frame, one frame with the pelvis alone and one frame
/// with no joint at all (no keyframe, though `pose_mask` is set there).
fn sparse_joint_mask(b: usize, t: usize) -> Array3<bool> {
    Array3::from_shape_fn((b, t, 22), |(bi, ti, ji)| match (bi, ti) {
        (0, 1) => false,
        (1, 3) => ji == 0,
        _ => ji == 0 || (ji + 3 * ti + bi) % 4 == 0,
    })
}

#[test]
fn gradient_matches_finite_differences_with_a_joint_mask() {
    check_gradient(Some(&sparse_joint_mask(2, 12)));
}

/// The inputs of the joint-mask tests.
fn masked_inputs(b: usize, t: usize) -> Inputs {
    Inputs::random(b, t, 11, |(bi, ti)| (ti + 3 * bi) % 3 == 1)
}

fn run_both(c: &Controls, z: &Array3<f32>) -> (GuidanceOutput, Array3<f32>, Array1<f32>) {
    let mean = Array1::<f32>::from_elem(263, 0.05);
    let std = Array1::<f32>::from_elem(263, 0.7);
    let out = guidance_loss_grad(z.view(), mean.view(), std.view(), c, &HUMANML3D).unwrap();
    let step = Array1::from_elem(z.shape()[0], 0.2f32);
    let descent = Descent {
        step: step.view(),
        precondition: None,
        iters: 4,
        anneal: true,
        smooth_frames: 2.0,
    };
    let mut zd = z.clone();
    let (_, l_pose) = descend(
        zd.view_mut(),
        mean.view(),
        std.view(),
        &Objective::Ikmo(*c),
        &HUMANML3D,
        &descent,
    )
    .unwrap();
    (out, zd, l_pose)
}

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn assert_same_results(
    (a, za, la): &(GuidanceOutput, Array3<f32>, Array1<f32>),
    (b, zb, lb): &(GuidanceOutput, Array3<f32>, Array1<f32>),
    what: &str,
) {
    for (x, y, name) in [
        (&a.l_traj, &b.l_traj, "l_traj"),
        (&a.l_pose, &b.l_pose, "l_pose"),
        (&a.alpha, &b.alpha, "alpha"),
        (la, lb, "descend l_pose"),
    ] {
        assert!(
            same_bits(x.as_slice().unwrap(), y.as_slice().unwrap()),
            "{what}: {name} {x} vs {y}"
        );
    }
    assert!(
        same_bits(a.grad.as_slice().unwrap(), b.grad.as_slice().unwrap()),
        "{what}: grad"
    );
    assert!(
        same_bits(za.as_slice().unwrap(), zb.as_slice().unwrap()),
        "{what}: descended z"
    );
}

#[test]
fn an_all_true_joint_mask_is_no_mask_bit_for_bit() {
    let (b, t) = (3, 16);
    let inputs = masked_inputs(b, t);
    let all = Array3::from_elem((b, t, 22), true);
    let none = run_both(&inputs.controls(None), &inputs.z);
    let c = inputs.controls(Some(&all));
    assert_same_results(&none, &run_both(&c, &inputs.z), "all-true mask");
}

#[test]
fn masked_joints_targets_have_no_effect() {
    let (b, t) = (3, 16);
    let inputs = masked_inputs(b, t);
    let mask = sparse_joint_mask(b, t);
    let mut garbage = inputs.pose.clone();
    for ((bi, ti, ji, _), v) in garbage.indexed_iter_mut() {
        // The pelvis anchors Align on every keyframe, so it stays; everything else is
        // replaced, NaN included.
        let anchor = ji == 0 && mask.slice(ndarray::s![bi, ti, ..]).iter().any(|&m| m);
        if !mask[[bi, ti, ji]] && !anchor {
            *v = if (bi + ti + ji) % 2 == 0 {
                1e3
            } else {
                f32::NAN
            };
        }
    }
    let controls = |pose: &Array4<f32>| {
        let c = Controls {
            pose: pose.view(),
            ..inputs.controls(Some(&mask))
        };
        run_both(&c, &inputs.z)
    };
    let clean = controls(&inputs.pose);
    // The mask matters: without it the loss differs.
    let unmasked = inputs.controls(None);
    assert_ne!(run_both(&unmasked, &inputs.z).0.l_pose, clean.0.l_pose);
    assert_same_results(&clean, &controls(&garbage), "garbage in masked joints");
}

#[test]
fn a_keyframe_with_no_joint_set_is_no_keyframe() {
    let (b, t) = (2, 12);
    let inputs = masked_inputs(b, t);
    let mut mask = Array3::from_elem((b, t, 22), true);
    let mut fewer = inputs.pose_mask.clone();
    for (bi, ti) in [(0, 1), (1, 4)] {
        assert!(inputs.pose_mask[[bi, ti]]);
        mask.slice_mut(ndarray::s![bi, ti, ..]).fill(false);
        fewer[[bi, ti]] = false;
    }
    let with_mask = inputs.controls(Some(&mask));
    let without_frames = Controls {
        pose_mask: fewer.view(),
        pose_joint_mask: None,
        ..with_mask
    };
    assert_same_results(
        &run_both(&with_mask, &inputs.z),
        &run_both(&without_frames, &inputs.z),
        "empty frame",
    );
}

#[test]
fn a_joint_mask_of_the_wrong_shape_is_named() {
    let (b, t) = (2, 12);
    let inputs = masked_inputs(b, t);
    let mask = Array3::from_elem((b, t, 21), true);
    let c = inputs.controls(Some(&mask));
    let err = loss_grad_at_unit_stats(&inputs.z, &c).unwrap_err();
    assert!(
        matches!(
            err,
            KinError::Mismatch {
                arg: "pose_joint_mask",
                ..
            }
        ),
        "{err}"
    );
    // A NaN in a counted joint (or the pelvis of a keyframe) is still an error.
    let mut bad = inputs.pose.clone();
    bad[[1, 1, 0, 2]] = f32::NAN;
    let nothing = Array3::from_elem((b, t, 22), false);
    let mut without_the_pelvis = nothing;
    without_the_pelvis[[1, 1, 5]] = true;
    let c = Controls {
        pose: bad.view(),
        pose_joint_mask: Some(without_the_pelvis.view()),
        ..c
    };
    let err = loss_grad_at_unit_stats(&inputs.z, &c).unwrap_err();
    assert!(
        matches!(&err, KinError::NonFinite { arg: "pose", index, .. } if index == &[1, 1, 0, 2]),
        "{err}"
    );
}

#[test]
fn descend_takes_the_steps_of_a_gradient_loop() {
    let (b, t) = (2, 12);
    let inputs = Inputs::random(b, t, 4, |(bi, ti)| (ti + bi) % 5 == 2);
    let (z0, c) = (&inputs.z, inputs.controls(None));
    let mean = Array1::<f32>::from_elem(263, 0.1);
    let std = Array1::<f32>::from_elem(263, 0.5);
    let pre = random((b, t, 263), 7).mapv(|v| v + 1.0);
    let step = Array1::from(vec![0.3f32, 0.1]);
    let iters = 6;
    let mut looped = z0.clone();
    for i in 0..iters {
        let out =
            guidance_loss_grad(looped.view(), mean.view(), std.view(), &c, &HUMANML3D).unwrap();
        let factor = (1.0 - i as f64 / iters as f64) as f32;
        for ((bi, ti, d), v) in looped.indexed_iter_mut() {
            *v -= step[bi] * factor * (out.grad[[bi, ti, d]] * pre[[bi, ti, d]]);
        }
    }
    let mut fused = z0.clone();
    let descent = Descent {
        step: step.view(),
        precondition: Some(pre.view()),
        iters,
        anneal: true,
        smooth_frames: 0.0,
    };
    descend(
        fused.view_mut(),
        mean.view(),
        std.view(),
        &Objective::Ikmo(c),
        &HUMANML3D,
        &descent,
    )
    .unwrap();
    let worst = fused
        .iter()
        .zip(&looped)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-6, "fused and looped iterates differ by {worst}");
    assert!(
        fused.iter().zip(z0).any(|(a, b)| a != b),
        "the descent moved nothing"
    );
}

#[test]
fn no_controls_give_zero_loss_and_gradient() {
    let z = random((1, 5, 263), 3);
    let traj = Array3::<f32>::zeros((1, 5, 3));
    let pose = Array4::<f32>::zeros((1, 5, 22, 3));
    let none = Array2::from_elem((1, 5), false);
    let c = Controls::new(traj.view(), none.view(), pose.view(), none.view());
    let out = loss_grad_at_unit_stats(&z, &c).unwrap();
    assert_eq!(out.l_traj[0], 0.0);
    assert_eq!(out.l_pose[0], 0.0);
    assert!(out.grad.iter().all(|&v| v == 0.0));
}

/// World targets on a few joints every third frame and body targets on others every fourth,
/// for a batch of `b` sequences of `t` frames (skeleton units, the body ones near the chest).
fn path_targets(b: usize, t: usize) -> (JointOwned, JointOwned) {
    let world = JointOwned {
        target: Array4::from_shape_fn((b, t, 22, 3), |(bi, ti, ji, k)| {
            ((bi * 5 + ti * 7 + ji * 3 + k) % 13) as f32 * 0.1 - 0.6
        }),
        mask: Array3::from_shape_fn((b, t, 22), |(bi, ti, ji)| {
            ti % 3 == bi % 3 && [7, 10, 15, 21].contains(&ji)
        }),
    };
    let body = JointOwned {
        target: Array4::from_shape_fn((b, t, 22, 3), |(bi, ti, ji, k)| {
            ((bi * 3 + ti * 5 + ji + k * 7) % 9) as f32 * 0.1 - 0.4
        }),
        mask: Array3::from_shape_fn((b, t, 22), |(bi, ti, ji)| {
            (ti + bi) % 4 == 1 && [20, 21, 15].contains(&ji)
        }),
    };
    (world, body)
}

struct JointOwned {
    target: Array4<f32>,
    mask: Array3<bool>,
}

impl JointOwned {
    fn view(&self) -> JointTargets<'_> {
        JointTargets {
            target: self.target.view(),
            mask: self.mask.view(),
        }
    }
}

/// `L_traj` over the pelvis points and both kinds of path, recomputed from recovered joints
/// (world) and from the features (body), the body frame's pelvis height read from `held`.
fn path_terms_of(
    z: &Array3<f32>,
    held: &Array3<f32>,
    c: &Controls,
    world: &JointOwned,
    body: &JointOwned,
) -> Vec<f64> {
    let j = recover_joints(z.view(), &HUMANML3D).unwrap();
    let (b, t) = (z.shape()[0], z.shape()[1]);
    let dist = |a: [f32; 3], b: [f32; 3]| {
        let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        f64::from(dot3(d, d).sqrt())
    };
    (0..b)
        .map(|bi| {
            let (mut sum, mut n) = (0.0, 0usize);
            for ti in 0..t {
                if c.traj_mask[[bi, ti]] {
                    let p = [j[[bi, ti, 0, 0]], j[[bi, ti, 0, 1]], j[[bi, ti, 0, 2]]];
                    let q = [
                        c.traj[[bi, ti, 0]],
                        c.traj[[bi, ti, 1]],
                        c.traj[[bi, ti, 2]],
                    ];
                    sum += dist(p, q);
                    n += 1;
                }
                for ji in 0..22 {
                    let target = |o: &JointOwned| [0, 1, 2].map(|k| o.target[[bi, ti, ji, k]]);
                    if world.mask[[bi, ti, ji]] {
                        let p = [0, 1, 2].map(|k| j[[bi, ti, ji, k]]);
                        sum += dist(p, target(world));
                        n += 1;
                    }
                    if body.mask[[bi, ti, ji]] {
                        let at = 4 + 3 * (ji - 1);
                        let p = [
                            z[[bi, ti, at]],
                            z[[bi, ti, at + 1]] - held[[bi, ti, 3]],
                            z[[bi, ti, at + 2]],
                        ];
                        sum += dist(p, target(body));
                        n += 1;
                    }
                }
            }
            if n > 0 {
                sum / n as f64
            } else {
                0.0
            }
        })
        .collect()
}

#[test]
fn joint_paths_gradient_matches_finite_differences_with_the_body_frame_held() {
    let (b, t) = (2, 12);
    let inputs = Inputs::random(b, t, 21, |(bi, ti)| ti == 4 + bi);
    let (mut world, mut body) = path_targets(b, t);
    for paths in [&mut world, &mut body] {
        paths.mask.slice_mut(ndarray::s![.., 6.., ..]).fill(false); // paths on the first frames only
    }
    let c = Controls {
        world_paths: Some(world.view()),
        body_paths: Some(body.view()),
        ..inputs.controls(None)
    };
    let z = &inputs.z;
    let out = loss_grad_at_unit_stats(z, &c).unwrap();
    let paths = path_terms_of(z, z, &c, &world, &body);
    let poses = terms_of(z, &c);
    for bi in 0..b {
        assert!(
            (f64::from(out.l_traj[bi]) - paths[bi]).abs() < 1e-5 * (1.0 + paths[bi]),
            "l_traj {bi}"
        );
        assert!(
            (f64::from(out.l_pose[bi]) - poses[bi].1).abs() < 1e-5,
            "l_pose {bi}"
        );
    }
    let alpha = out.alpha.to_vec();
    let total = |zz: &Array3<f32>| -> Vec<f64> {
        let lt = path_terms_of(zz, z, &c, &world, &body);
        terms_of(zz, &c)
            .iter()
            .zip(&lt)
            .zip(&alpha)
            .map(|((&(_, lp), &lt), &a)| f64::from(a) * lt + (1.0 - f64::from(a)) * lp)
            .collect()
    };
    let eps = 1e-2f32;
    for bi in 0..b {
        for ti in [0, 1, 4, 5, 9] {
            for d in 0..67 {
                let (mut zp, mut zm) = (z.clone(), z.clone());
                zp[[bi, ti, d]] += eps;
                zm[[bi, ti, d]] -= eps;
                let fd = (total(&zp)[bi] - total(&zm)[bi]) / (2.0 * f64::from(eps));
                let an = f64::from(out.grad[[bi, ti, d]]);
                assert!(
                    (fd - an).abs() < 2e-3 * (1.0 + fd.abs()),
                    "dim ({bi},{ti},{d}): fd {fd} vs analytic {an}"
                );
            }
        }
    }
}

#[test]
fn a_world_path_on_the_pelvis_is_a_trajectory_point() {
    let (b, t) = (2, 10);
    let inputs = Inputs::random(b, t, 5, |_| false);
    let mut world = JointOwned {
        target: Array4::zeros((b, t, 22, 3)),
        mask: Array3::from_elem((b, t, 22), false),
    };
    for ((bi, ti), &on) in inputs.traj_mask.indexed_iter() {
        if on {
            world.mask[[bi, ti, 0]] = true;
            for k in 0..3 {
                world.target[[bi, ti, 0, k]] = inputs.traj[[bi, ti, k]];
            }
        }
    }
    let no_traj = Array2::from_elem((b, t), false);
    let as_traj = loss_grad_at_unit_stats(&inputs.z, &inputs.controls(None)).unwrap();
    let as_path = Controls {
        traj_mask: no_traj.view(),
        world_paths: Some(world.view()),
        ..inputs.controls(None)
    };
    let as_path = loss_grad_at_unit_stats(&inputs.z, &as_path).unwrap();
    for (a, p) in as_traj.l_traj.iter().zip(&as_path.l_traj) {
        assert!((a - p).abs() < 1e-6);
    }
    for (a, p) in as_traj.grad.iter().zip(&as_path.grad) {
        assert!((a - p).abs() < 1e-6);
    }
}

#[test]
fn a_body_path_on_the_pelvis_is_refused_and_a_nan_target_is_named() {
    let (b, t) = (1, 6);
    let inputs = Inputs::random(b, t, 9, |_| false);
    let mut body = JointOwned {
        target: Array4::zeros((b, t, 22, 3)),
        mask: Array3::from_elem((b, t, 22), false),
    };
    body.mask[[0, 2, 0]] = true;
    let c = Controls {
        body_paths: Some(body.view()),
        ..inputs.controls(None)
    };
    let err = loss_grad_at_unit_stats(&inputs.z, &c)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("body_paths.mask") && err.contains("pelvis"),
        "{err}"
    );
    body.mask[[0, 2, 0]] = false;
    body.mask[[0, 3, 20]] = true;
    body.target[[0, 3, 20, 1]] = f32::NAN;
    let c = Controls {
        body_paths: Some(body.view()),
        ..inputs.controls(None)
    };
    let err = loss_grad_at_unit_stats(&inputs.z, &c)
        .unwrap_err()
        .to_string();
    assert!(err.contains("body_paths"), "{err}");
}

/// The dense reference of one smoothed descent: the gradient of every frame from
/// [`guidance_loss_grad`], preconditioned, smoothed over all frames and applied to all dims.
fn dense_smoothed_loop(
    z0: &Array3<f32>,
    c: &Controls,
    pre: &Array3<f32>,
    step: f32,
    iters: usize,
    sigma: f32,
) -> Array3<f32> {
    let (b, t, d) = z0.dim();
    let (mean, std) = (
        Array1::<f32>::from_elem(263, 0.1),
        Array1::<f32>::from_elem(263, 0.5),
    );
    let objective = Objective::Ikmo(*c);
    let mut z = z0.clone();
    for _ in 0..iters {
        let out = guidance_loss_grad(z.view(), mean.view(), std.view(), c, &HUMANML3D).unwrap();
        for bi in 0..b {
            let (controlled, keyframes): (Vec<bool>, Vec<bool>) =
                (0..t).map(|ti| objective.frame_controls(bi, ti)).unzip();
            let used = HUMANML3D.layout().position_dims();
            let mut u = vec![0.0f32; t * used];
            for ti in 0..t {
                for k in 0..used {
                    u[ti * used + k] = out.grad[[bi, ti, k]] * pre[[bi, ti, k]];
                }
            }
            let mut smoothed = vec![0.0f32; t * used];
            TemporalSmoothing::new(sigma, &controlled, &keyframes).apply(
                &u,
                used,
                &mut smoothed,
                None,
            );
            for ti in 0..t {
                for k in 0..used.min(d) {
                    z[[bi, ti, k]] -= step * smoothed[ti * used + k];
                }
            }
        }
    }
    z
}

#[test]
fn the_sparse_smoothed_descent_takes_the_dense_steps_bit_for_bit() {
    // Sparse keyframes (most frames carry only a trajectory point or nothing), a joint mask
    // and joint paths: every pass the fused descent skips must have been a zero.
    let (b, t) = (2, 40);
    let inputs = Inputs::random(b, t, 11, |(bi, ti)| ti == 9 + bi || ti == 27);
    let joint_mask = sparse_joint_mask(b, t);
    let (mut world, mut body) = path_targets(b, t);
    for paths in [&mut world, &mut body] {
        paths.mask.slice_mut(ndarray::s![.., 6.., ..]).fill(false); // paths on the first frames only
    }
    let c = Controls {
        world_paths: Some(world.view()),
        body_paths: Some(body.view()),
        ..inputs.controls(Some(&joint_mask))
    };
    let pre = random((b, t, 263), 12).mapv(|v| v + 1.0);
    let (step, iters, sigma) = (0.05f32, 5, 3.0f32);
    let dense = dense_smoothed_loop(&inputs.z, &c, &pre, step, iters, sigma);
    let mut fused = inputs.z.clone();
    let steps = Array1::from_elem(b, step);
    let descent = Descent {
        step: steps.view(),
        precondition: Some(pre.view()),
        iters,
        anneal: false,
        smooth_frames: sigma,
    };
    let (mean, std) = (
        Array1::<f32>::from_elem(263, 0.1),
        Array1::<f32>::from_elem(263, 0.5),
    );
    descend(
        fused.view_mut(),
        mean.view(),
        std.view(),
        &Objective::Ikmo(c),
        &HUMANML3D,
        &descent,
    )
    .unwrap();
    let differ = fused
        .iter()
        .zip(&dense)
        .filter(|(a, d)| a.to_bits() != d.to_bits() && a != d)
        .count();
    assert_eq!(differ, 0, "{differ} values differ from the dense loop");
    let moved_far = (0..t)
        .filter(|&ti| fused[[0, ti, 40]] != inputs.z[[0, ti, 40]])
        .count();
    assert!(
        moved_far > 2 && moved_far < t,
        "joint dims moved on {moved_far} of {t} frames: expected the keyframes' reach only"
    );
}
