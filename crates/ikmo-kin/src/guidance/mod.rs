//! The fused Motion Optimization loss and its gradient with respect to the normalised features.
//!
//! For one sequence with features `x = z·std + mean` and joints `p = R(x)`:
//!
//! * `L_traj = Σ_t σ_traj(t) ‖p_t,root − c_traj(t)‖ / Σ_t σ_traj(t)`
//! * `L_pose = Σ_t σ_pose(t) (1/|V_t|) Σ_{j∈V_t} ‖Align(p_t, c_pose(t), c_traj(t))_j − p_t,j‖ / Σ_t σ_pose(t)`
//! * `L = α L_traj + (1−α) L_pose` with `α = L_traj / (L_traj + L_pose)` held constant.
//!
//! `V_t` is the set of joints of keyframe `t` that count: all `J` of them, or those of
//! [`Controls::pose_joint_mask`] (a keyframe with no joint in `V_t` is no keyframe, so
//! `σ_pose(t) = 0`). Align places the pose by its pelvis whether or not the pelvis is in `V_t`.
//!
//! Joint paths extend `L_traj` beyond the pelvis: it is the mean distance over every path
//! target, the pelvis's trajectory points and each `(t, j)` of [`Controls::world_paths`]
//! (`‖p_tj − w_tj‖`) and [`Controls::body_paths`] (`‖b_tj − c_tj‖`, with `b_tj` joint `j` in
//! the body frame of frame `t`: relative to the pelvis, turned by the root's heading). The body
//! frame is that of the features (`b_tj` is the root-relative position `x_t[ric_j]` less the
//! pelvis height `x_t[3]`) and is held: a body-relative target moves its joint, not the body,
//! so its gradient reaches only `x_t[ric_j]`.
//!
//! Distances are in metres (KIT millimetres are divided by 1000). The per-frame pose term
//! is the mean joint distance, so both terms share a unit and the adaptive α compares like
//! with like. The gradient is exact (reverse mode written out by hand) and is non-zero
//! only in the dims that move joints: rotation velocity, root velocity, root height and
//! root-relative positions.
//!
//! The module is split by job: `forward` recovers joints, `backward` is its reverse
//! mode, `loss` holds the objectives, `batch` runs them over a batch, `descent` is the fused
//! inner loop and `smoothing` its temporal smoothing of the update.

mod backward;
mod batch;
mod descent;
mod forward;
mod loss;
mod smoothing;
#[cfg(test)]
mod tests;

use ndarray::{
    Array1, Array3, ArrayView, ArrayView1, ArrayView2, ArrayView3, ArrayView4, Axis, CowArray,
    RemoveAxis,
};
use rayon::prelude::*;

use crate::error::{check_same, KinError, Result};
use crate::recover::check_features;
use crate::skeleton::Skeleton;

use batch::batched;
use loss::{ikmo_loss, joints_loss};

pub use descent::{descend, Descent, Objective};
pub use loss::adaptive_alpha;
pub use smoothing::{TemporalSmoothing, ROOT_VELOCITY_DIMS};

/// Control signals of a batch: trajectory points and full poses with their frame masks.
#[derive(Debug, Clone, Copy)]
pub struct Controls<'a> {
    /// Pelvis targets `[B, T, 3]` (skeleton units).
    pub traj: ArrayView3<'a, f32>,
    /// Which frames have a trajectory target `[B, T]`.
    pub traj_mask: ArrayView2<'a, bool>,
    /// Keyframe poses `[B, T, J, 3]` (skeleton units; placed by Align).
    pub pose: ArrayView4<'a, f32>,
    /// Which frames have a keyframe pose `[B, T]`.
    pub pose_mask: ArrayView2<'a, bool>,
    /// Which joints of each keyframe pose count `[B, T, J]`; `None`: all of them. On a
    /// keyframe the pose term is the mean distance over these joints only and only they
    /// get gradient; a frame whose mask has no joint set is no keyframe. Align still places
    /// the pose by its pelvis (joint 0), which therefore must be finite on a keyframe and
    /// should be in the mask.
    pub pose_joint_mask: Option<ArrayView3<'a, bool>>,
    /// World-frame targets of any joints (a foot on a stepping stone); `None`: none.
    pub world_paths: Option<JointTargets<'a>>,
    /// Body-frame targets (relative to the pelvis and its heading; a wrist drawing a circle in
    /// front of the chest while walking); `None`: none. The pelvis (joint 0) cannot have one.
    pub body_paths: Option<JointTargets<'a>>,
}

/// Per-joint targets `[B, T, J, 3]` (skeleton units) where `mask` `[B, T, J]` is set.
#[derive(Debug, Clone, Copy)]
pub struct JointTargets<'a> {
    /// The targets; read only where `mask` is set.
    pub target: ArrayView4<'a, f32>,
    /// Which joint-frames have a target.
    pub mask: ArrayView3<'a, bool>,
}

impl<'a> Controls<'a> {
    /// Controls on whole poses: every joint of a keyframe counts (`pose_joint_mask: None`;
    /// set that field with struct update syntax to count fewer).
    pub fn new(
        traj: ArrayView3<'a, f32>,
        traj_mask: ArrayView2<'a, bool>,
        pose: ArrayView4<'a, f32>,
        pose_mask: ArrayView2<'a, bool>,
    ) -> Self {
        Self {
            traj,
            traj_mask,
            pose,
            pose_mask,
            pose_joint_mask: None,
            world_paths: None,
            body_paths: None,
        }
    }

    /// Whether frame `t` of sequence `b` has a joint-path target (world or body frame).
    pub(crate) fn has_path_target(&self, b: usize, t: usize) -> bool {
        [self.world_paths, self.body_paths]
            .iter()
            .flatten()
            .any(|p| p.mask.slice(ndarray::s![b, t, ..]).iter().any(|&v| v))
    }

    /// Whether frame `t` of sequence `b` is a keyframe: its pose is set and (with a joint
    /// mask) at least one of its joints counts.
    pub(crate) fn is_keyframe(&self, b: usize, t: usize) -> bool {
        self.pose_mask[[b, t]]
            && self
                .pose_joint_mask
                .is_none_or(|m| m.slice(ndarray::s![b, t, ..]).iter().any(|&v| v))
    }
}

/// The joints of a sequence's keyframes that count: all, or those set in a `[T * J]` mask.
#[derive(Debug, Clone, Copy)]
struct KeyframeJoints<'s> {
    mask: Option<&'s [bool]>,
    n_joints: usize,
}

impl<'s> KeyframeJoints<'s> {
    /// Frame `t`'s mask `[J]`; `None` when every joint counts.
    #[inline]
    fn frame(&self, t: usize) -> Option<&'s [bool]> {
        self.mask
            .map(|m| &m[t * self.n_joints..(t + 1) * self.n_joints])
    }

    /// How many joints of frame `t` count (0: the frame is no keyframe).
    #[inline]
    fn count(&self, t: usize) -> usize {
        self.frame(t)
            .map_or(self.n_joints, |m| m.iter().filter(|&&v| v).count())
    }
}

/// What [`guidance_loss_grad`] returns.
#[derive(Debug, Clone)]
pub struct GuidanceOutput {
    /// `L_traj` per sequence (m); 0 where a sequence has no trajectory frame.
    pub l_traj: Array1<f32>,
    /// `L_pose` per sequence (m); 0 where a sequence has no pose frame.
    pub l_pose: Array1<f32>,
    /// The adaptive weight `α` per sequence.
    pub alpha: Array1<f32>,
    /// `∂L/∂z`, shaped like `z`.
    pub grad: Array3<f32>,
}

fn check_controls(c: &Controls, batch: usize, frames: usize, n_joints: usize) -> Result<()> {
    check_same(
        "traj",
        c.traj.shape(),
        "[B, T, 3] of z",
        &[batch, frames, 3],
    )?;
    check_same(
        "traj_mask",
        c.traj_mask.shape(),
        "[B, T] of z",
        &[batch, frames],
    )?;
    check_same(
        "pose",
        c.pose.shape(),
        "[B, T, J, 3] of z",
        &[batch, frames, n_joints, 3],
    )?;
    check_same(
        "pose_mask",
        c.pose_mask.shape(),
        "[B, T] of z",
        &[batch, frames],
    )?;
    if let Some(m) = c.pose_joint_mask {
        check_same(
            "pose_joint_mask",
            m.shape(),
            "[B, T, J] of z",
            &[batch, frames, n_joints],
        )?;
    }
    for (name, mask_name, paths) in [
        ("world_paths", "world_paths.mask", c.world_paths),
        ("body_paths", "body_paths.mask", c.body_paths),
    ] {
        if let Some(p) = paths {
            check_joint_targets_named(p.target, p.mask, batch, frames, n_joints, name, mask_name)?;
        }
    }
    if let Some(p) = c.body_paths {
        if let Some(b) =
            (0..batch).find(|&b| p.mask.slice(ndarray::s![b, .., 0]).iter().any(|&v| v))
        {
            return Err(KinError::Shape {
                arg: "body_paths.mask",
                expected: "no target for the pelvis (joint 0): the body frame is the pelvis's"
                    .into(),
                got: format!("a pelvis target in sequence {b}"),
            });
        }
    }
    // Checked per sequence in parallel: a serial pass here cost as much as the kernel.
    (0..batch).into_par_iter().try_for_each(|b| {
        let seq = SequenceControls::of(c, b);
        let (traj, traj_mask, pose, pose_mask) = seq.slices();
        let used = seq.keyframe_joints(n_joints);
        let width = 3 * n_joints;
        for t in 0..frames {
            if traj_mask[t] {
                if let Some(k) = traj[3 * t..3 * t + 3].iter().position(|v| !v.is_finite()) {
                    return Err(KinError::NonFinite {
                        arg: "traj",
                        index: vec![b, t, k],
                        value: f64::from(traj[3 * t + k]),
                    });
                }
            }
            if pose_mask[t] && used.count(t) > 0 {
                // Align reads the pelvis; the loss reads the joints that count.
                let frame = &pose[t * width..(t + 1) * width];
                let bad = match used.frame(t) {
                    None => frame.iter().position(|v| !v.is_finite()),
                    Some(m) => (0..width).find(|&i| (i < 3 || m[i / 3]) && !frame[i].is_finite()),
                };
                if let Some(i) = bad {
                    return Err(KinError::NonFinite {
                        arg: "pose",
                        index: vec![b, t, i / 3, i % 3],
                        value: f64::from(frame[i]),
                    });
                }
            }
        }
        Ok(())
    })
}

/// Sequence `b` of `a` in row-major order: borrowed when the caller's array already is, so
/// the kernels can read plain slices.
fn sequence_of<'a, A: Clone, D: RemoveAxis>(
    a: ArrayView<'a, A, D>,
    b: usize,
) -> CowArray<'a, A, D::Smaller> {
    let seq = a.index_axis_move(Axis(0), b);
    if seq.is_standard_layout() {
        CowArray::from(seq)
    } else {
        CowArray::from(seq.to_owned())
    }
}

/// The controls of one sequence, each readable as a row-major slice.
struct SequenceControls<'a> {
    traj: CowArray<'a, f32, ndarray::Ix2>,
    traj_mask: CowArray<'a, bool, ndarray::Ix1>,
    pose: CowArray<'a, f32, ndarray::Ix3>,
    pose_mask: CowArray<'a, bool, ndarray::Ix1>,
    pose_joint_mask: Option<CowArray<'a, bool, ndarray::Ix2>>,
    world_paths: Option<SequenceTargets<'a>>,
    body_paths: Option<SequenceTargets<'a>>,
}

/// One sequence's joint targets, row-major: `target [T, J, 3]`, `mask [T, J]`.
pub(super) struct SequenceTargets<'a> {
    target: CowArray<'a, f32, ndarray::Ix3>,
    mask: CowArray<'a, bool, ndarray::Ix2>,
}

impl<'a> SequenceTargets<'a> {
    fn of(p: &JointTargets<'a>, b: usize) -> Self {
        Self {
            target: sequence_of(p.target, b),
            mask: sequence_of(p.mask, b),
        }
    }

    /// `(target [T*J*3], mask [T*J])`.
    pub(super) fn slices(&self) -> (&[f32], &[bool]) {
        const MSG: &str = "sequence_of gives row-major arrays";
        (
            self.target.as_slice().expect(MSG),
            self.mask.as_slice().expect(MSG),
        )
    }
}

impl<'a> SequenceControls<'a> {
    fn of(c: &Controls<'a>, b: usize) -> Self {
        Self {
            traj: sequence_of(c.traj, b),
            traj_mask: sequence_of(c.traj_mask, b),
            pose: sequence_of(c.pose, b),
            pose_mask: sequence_of(c.pose_mask, b),
            pose_joint_mask: c.pose_joint_mask.map(|m| sequence_of(m, b)),
            world_paths: c.world_paths.map(|p| SequenceTargets::of(&p, b)),
            body_paths: c.body_paths.map(|p| SequenceTargets::of(&p, b)),
        }
    }

    /// The world-frame and body-frame joint targets, where given.
    pub(super) fn paths(&self) -> (Option<&SequenceTargets<'a>>, Option<&SequenceTargets<'a>>) {
        (self.world_paths.as_ref(), self.body_paths.as_ref())
    }

    /// `(traj [T*3], traj_mask [T], pose [T*J*3], pose_mask [T])`.
    fn slices(&self) -> (&[f32], &[bool], &[f32], &[bool]) {
        const MSG: &str = "sequence_of gives row-major arrays";
        (
            self.traj.as_slice().expect(MSG),
            self.traj_mask.as_slice().expect(MSG),
            self.pose.as_slice().expect(MSG),
            self.pose_mask.as_slice().expect(MSG),
        )
    }

    /// The joints of this sequence's keyframes that count.
    fn keyframe_joints(&self, n_joints: usize) -> KeyframeJoints<'_> {
        KeyframeJoints {
            mask: self
                .pose_joint_mask
                .as_ref()
                .map(|m| m.as_slice().expect("sequence_of gives row-major arrays")),
            n_joints,
        }
    }
}

fn check_stats(
    z: &ArrayView3<f32>,
    mean: &ArrayView1<f32>,
    std: &ArrayView1<f32>,
    skel: &Skeleton,
) -> Result<()> {
    check_features("z", z, skel)?;
    let dim = z.shape()[2];
    check_same("mean", mean.shape(), "[D] of z", &[dim])?;
    check_same("std", std.shape(), "[D] of z", &[dim])?;
    let used = skel.layout().position_dims();
    for (arg, v) in [("mean", mean), ("std", std)] {
        if let Some(d) = (0..used).find(|&d| !v[d].is_finite()) {
            return Err(KinError::NonFinite {
                arg,
                index: vec![d],
                value: f64::from(v[d]),
            });
        }
    }
    Ok(())
}

fn check_joint_targets(
    hint: ArrayView4<f32>,
    mask: ArrayView3<bool>,
    batch: usize,
    frames: usize,
    n_joints: usize,
) -> Result<()> {
    check_joint_targets_named(hint, mask, batch, frames, n_joints, "hint", "mask")
}

fn check_joint_targets_named(
    hint: ArrayView4<f32>,
    mask: ArrayView3<bool>,
    batch: usize,
    frames: usize,
    n_joints: usize,
    hint_name: &'static str,
    mask_name: &'static str,
) -> Result<()> {
    check_same(
        hint_name,
        hint.shape(),
        "[B, T, J, 3] of z",
        &[batch, frames, n_joints, 3],
    )?;
    check_same(
        mask_name,
        mask.shape(),
        "[B, T, J] of z",
        &[batch, frames, n_joints],
    )?;
    for ((b, t, j), &on) in mask.indexed_iter() {
        for k in 0..3 {
            let v = hint[[b, t, j, k]];
            if on && !v.is_finite() {
                return Err(KinError::NonFinite {
                    arg: hint_name,
                    index: vec![b, t, j, k],
                    value: f64::from(v),
                });
            }
        }
    }
    Ok(())
}

/// `L_traj`, `L_pose`, `α` and `∂L/∂z` for a batch of normalised features `z` `[B, T, D]`.
///
/// # Errors
/// [`KinError::Shape`]/[`KinError::Mismatch`] for inconsistent shapes, [`KinError::NonFinite`]
/// for NaN/inf in `z`, `mean`, `std` or in a controlled entry of the controls.
pub fn guidance_loss_grad(
    z: ArrayView3<f32>,
    mean: ArrayView1<f32>,
    std: ArrayView1<f32>,
    controls: &Controls,
    skel: &Skeleton,
) -> Result<GuidanceOutput> {
    check_stats(&z, &mean, &std, skel)?;
    let (batch, frames, _) = z.dim();
    check_controls(controls, batch, frames, skel.n_joints())?;
    let (results, grad) = batched(z, mean, std, skel, |b, fwd, g, scratch, direct| {
        ikmo_loss(b, fwd, skel, controls, g, scratch, direct)
    })?;
    let pick =
        |f: fn(&(f32, f32, f32)) -> f32| Array1::from(results.iter().map(f).collect::<Vec<_>>());
    Ok(GuidanceOutput {
        l_traj: pick(|r| r.0),
        l_pose: pick(|r| r.1),
        alpha: pick(|r| r.2),
        grad,
    })
}

/// OmniControl's guidance loss for the single-mechanism baseline: the sum over controlled
/// joint-frames of the distance (m) between the recovered joint and its global target,
/// `Σ_{t,j} m_tj ‖p_tj − h_tj‖`, with its gradient with respect to `z`.
///
/// # Errors
/// As [`guidance_loss_grad`]; `hint` is `[B, T, J, 3]`, `mask` `[B, T, J]`.
pub fn joint_loss_grad(
    z: ArrayView3<f32>,
    mean: ArrayView1<f32>,
    std: ArrayView1<f32>,
    hint: ArrayView4<f32>,
    mask: ArrayView3<bool>,
    skel: &Skeleton,
) -> Result<(Array1<f32>, Array3<f32>)> {
    check_stats(&z, &mean, &std, skel)?;
    let (batch, frames, _) = z.dim();
    check_joint_targets(hint, mask, batch, frames, skel.n_joints())?;
    let (results, grad) = batched(z, mean, std, skel, |b, fwd, g, _, _| {
        joints_loss(b, fwd, skel, hint, mask, g)
    })?;
    Ok((
        Array1::from(results.iter().map(|r| r.0).collect::<Vec<_>>()),
        grad,
    ))
}
