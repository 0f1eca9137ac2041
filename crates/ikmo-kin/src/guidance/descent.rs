//! The fused inner loop of Motion Optimization: gradient descent on `z` in place.

use ndarray::{Array1, ArrayView1, ArrayView3, ArrayView4, ArrayViewMut3, Axis};
use rayon::prelude::*;

use super::batch::{sequence_grad, Workspace};
use super::forward::{denormalise_into, Forward, ROOT_DIMS};
use super::loss::{ikmo_loss, joints_loss, FeatureGrad, Terms};
use super::smoothing::TemporalSmoothing;
use super::{check_controls, check_joint_targets, check_stats, sequence_of, Controls};
use crate::error::{check_same, KinError, Result};
use crate::skeleton::Skeleton;

/// What [`descend`] minimises.
#[derive(Debug, Clone, Copy)]
// One objective is built per kernel call and passed by reference: its size does not matter.
#[allow(clippy::large_enum_variant)]
pub enum Objective<'a> {
    /// IKMo's `α L_traj + (1−α) L_pose` (see [`guidance_loss_grad`](super::guidance_loss_grad)).
    Ikmo(Controls<'a>),
    /// OmniControl's joint loss (see [`joint_loss_grad`](super::joint_loss_grad)) toward `hint` `[B, T, J, 3]`
    /// where `mask` `[B, T, J]` is set.
    Joints {
        /// Global joint targets.
        hint: ArrayView4<'a, f32>,
        /// Which joint-frames are controlled.
        mask: ArrayView3<'a, bool>,
    },
}

impl Objective<'_> {
    /// Whether frame `t` of sequence `b` carries any control, and one on the joints' positions
    /// (a keyframe pose or a joint-path target; for the joint objective, a target for any
    /// joint but the pelvis).
    pub(super) fn frame_controls(&self, b: usize, t: usize) -> (bool, bool) {
        match self {
            Objective::Ikmo(c) => {
                // A joint-path target moves its joint's position dims as a keyframe does.
                let local = c.is_keyframe(b, t) || c.has_path_target(b, t);
                (c.traj_mask[[b, t]] || local, local)
            }
            Objective::Joints { mask, .. } => {
                let m = mask.slice(ndarray::s![b, t, ..]);
                (m.iter().any(|&v| v), m.iter().skip(1).any(|&v| v))
            }
        }
    }
}

/// Step sizes and schedule of [`descend`].
#[derive(Debug, Clone, Copy)]
pub struct Descent<'a> {
    /// Step size per sequence `[B]`.
    pub step: ArrayView1<'a, f32>,
    /// Optional diagonal preconditioner `[B, T, D]` multiplying the gradient.
    pub precondition: Option<ArrayView3<'a, f32>>,
    /// Gradient steps.
    pub iters: usize,
    /// Shrink the step linearly from `step` toward zero over the iterations.
    pub anneal: bool,
    /// Spread each frame's update over its neighbours with a Gaussian of this width in
    /// frames (0: off); see [`TemporalSmoothing`].
    pub smooth_frames: f32,
}

/// Runs `iters` steps of (preconditioned) gradient descent on `z` in place:
/// `z ← z − k_i · P ⊙ ∂L/∂z` with `k_i = step_b · (1 − i/iters)` when annealing, else
/// `step_b`. The same iterates as calling [`guidance_loss_grad`](super::guidance_loss_grad) or [`joint_loss_grad`](super::joint_loss_grad) in a
/// loop, but each sequence stays on one thread with its data in cache, nothing is allocated
/// per step and only the position dims (the only ones with gradient) are touched: Motion
/// Optimization runs thousands of steps per sample. Returns the per-sequence loss terms
/// `(first, second)` at the last iterate evaluated (before its update); for the joint
/// objective the second is zero.
///
/// # Errors
/// As [`guidance_loss_grad`](super::guidance_loss_grad)/[`joint_loss_grad`](super::joint_loss_grad); also for a `step` that is not `[B]` or a
/// preconditioner that is not shaped like `z`, and for NaN/inf in either.
pub fn descend(
    mut z: ArrayViewMut3<f32>,
    mean: ArrayView1<f32>,
    std: ArrayView1<f32>,
    objective: &Objective,
    skel: &Skeleton,
    descent: &Descent,
) -> Result<(Array1<f32>, Array1<f32>)> {
    check_stats(&z.view(), &mean, &std, skel)?;
    let (batch, frames, dim) = z.dim();
    let n_joints = skel.n_joints();
    match objective {
        Objective::Ikmo(c) => check_controls(c, batch, frames, n_joints)?,
        Objective::Joints { hint, mask } => {
            check_joint_targets(*hint, *mask, batch, frames, n_joints)?
        }
    }
    check_same("step", descent.step.shape(), "[B] of z", &[batch])?;
    if let Some((b, &v)) = descent.step.indexed_iter().find(|(_, v)| !v.is_finite()) {
        return Err(KinError::NonFinite {
            arg: "step",
            index: vec![b],
            value: f64::from(v),
        });
    }
    if let Some(p) = descent.precondition {
        check_same("precondition", p.shape(), "z", z.shape())?;
        if let Some(((b, t, d), &v)) = p.indexed_iter().find(|(_, v)| !v.is_finite()) {
            return Err(KinError::NonFinite {
                arg: "precondition",
                index: vec![b, t, d],
                value: f64::from(v),
            });
        }
    }
    if !(descent.smooth_frames.is_finite() && descent.smooth_frames >= 0.0) {
        return Err(KinError::Shape {
            arg: "smooth_frames",
            expected: "a finite width >= 0 (frames)".into(),
            got: format!("{}", descent.smooth_frames),
        });
    }
    let used = skel.layout().position_dims();
    let (mean_used, std_used) = (
        mean.slice(ndarray::s![..used]).to_vec(),
        std.slice(ndarray::s![..used]).to_vec(),
    );
    let loss = |b: usize,
                fwd: &Forward,
                g: &mut [[f32; 3]],
                scratch: &mut [[f32; 3]],
                direct: &mut FeatureGrad| match objective {
        Objective::Ikmo(c) => ikmo_loss(b, fwd, skel, c, g, scratch, direct),
        Objective::Joints { hint, mask } => joints_loss(b, fwd, skel, *hint, *mask, g),
    };
    let terms: Vec<Terms> = z
        .axis_iter_mut(Axis(0))
        .into_par_iter()
        .enumerate()
        .map(|(b, mut zb)| -> Result<Terms> {
            let mut ws = Workspace::new(frames, used, n_joints);
            let mut smoothed = vec![0.0f32; frames * used];
            let mut terms = (0.0, 0.0, 0.0);
            let precondition = descent.precondition.map(|p| sequence_of(p, b));
            let precondition = precondition
                .as_ref()
                .map(|p| p.as_slice().expect("sequence_of gives row-major arrays"));
            let (controlled, keyframes): (Vec<bool>, Vec<bool>) =
                (0..frames).map(|t| objective.frame_controls(b, t)).unzip();
            let smoothing = (descent.smooth_frames > 0.0)
                .then(|| TemporalSmoothing::new(descent.smooth_frames, &controlled, &keyframes));
            // Sparse passes: only the keyframes' joints feed the loss past the pelvis, and only
            // the frames in the smoothing's reach of one get a joint-position update. Every
            // skipped term is zero, so the iterates are those of the dense passes.
            let reached = smoothing
                .as_ref()
                .map_or_else(|| keyframes.clone(), TemporalSmoothing::local_support);
            for i in 0..descent.iters {
                // The first pass reads (and checks) every position dim; later ones what changed.
                let rows = (i > 0).then_some(keyframes.as_slice());
                denormalise_into(b, zb.view(), &mean_used, &std_used, &mut ws.x, rows)?;
                terms = sequence_grad(b, &mut ws, used, n_joints, &loss, Some(&keyframes));
                // As numpy computes `step * (1 - i/iters)`: the factor in f64, rounded once.
                let factor = if descent.anneal {
                    (1.0 - i as f64 / descent.iters as f64) as f32
                } else {
                    1.0
                };
                let k = descent.step[b] * factor;
                let dx = &mut ws.dx;
                for (t, dxt) in dx.chunks_exact_mut(used).enumerate() {
                    let width = if keyframes[t] { used } else { ROOT_DIMS };
                    let dxt = &mut dxt[..width];
                    match precondition {
                        Some(p) => {
                            let pt = &p[t * dim..t * dim + width];
                            for ((g, &s), &q) in dxt.iter_mut().zip(&std_used).zip(pt) {
                                *g = *g * s * q;
                            }
                        }
                        None => {
                            for (g, &s) in dxt.iter_mut().zip(&std_used) {
                                *g *= s;
                            }
                        }
                    }
                }
                let update = match &smoothing {
                    Some(sm) => {
                        sm.apply(dx, used, &mut smoothed, Some(&reached));
                        &smoothed
                    }
                    None => &*dx,
                };
                let step_row = |row: &mut [f32], u: &[f32]| {
                    for (o, &u) in row.iter_mut().zip(u) {
                        *o -= k * u;
                    }
                };
                let rows = update.chunks_exact(used).zip(&reached);
                match zb.as_slice_mut() {
                    // Row-major (what the bindings pass): plain slices, no view per row.
                    Some(zs) => {
                        for (row, (ut, &moved)) in zs.chunks_exact_mut(dim).zip(rows) {
                            let width = if moved { used } else { ROOT_DIMS };
                            step_row(&mut row[..width], &ut[..width]);
                        }
                    }
                    None => {
                        for (mut row, (ut, &moved)) in zb.outer_iter_mut().zip(rows) {
                            let width = if moved { used } else { ROOT_DIMS };
                            row.iter_mut()
                                .zip(&ut[..width])
                                .for_each(|(o, &u)| *o -= k * u);
                        }
                    }
                }
            }
            if descent.iters > 0 {
                // The skipped dims moved too: a step that overflowed them is caught here.
                denormalise_into(b, zb.view(), &mean_used, &std_used, &mut ws.x, None)?;
            }
            Ok(terms)
        })
        .collect::<Result<_>>()?;
    Ok((
        terms.iter().map(|t| t.0).collect(),
        terms.iter().map(|t| t.1).collect(),
    ))
}
