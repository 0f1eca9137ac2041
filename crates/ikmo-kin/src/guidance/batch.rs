//! One sequence's forward, loss and backward passes in reused memory, and the batched driver
//! that runs them over `[B, T, D]` in parallel.

use ndarray::{Array3, ArrayView1, ArrayView3, Axis};
use rayon::prelude::*;

use super::backward::backward;
use super::forward::{denormalise_into, forward, Forward, ROOT_DIMS};
use super::loss::{FeatureGrad, LossFn, Terms};
use crate::error::Result;
use crate::skeleton::Skeleton;

/// Working memory of one sequence's forward, loss and backward passes, allocated once per
/// rayon job (or per sequence of [`descend`]) and reused, so no pass allocates: Motion
/// Optimization runs thousands of passes per sample.
pub(super) struct Workspace {
    /// De-normalised position dims `[T, used]`.
    pub(super) x: Vec<f32>,
    /// `∂L/∂x` `[T, used]`.
    pub(super) dx: Vec<f32>,
    pub(super) fwd: Forward,
    /// `∂L/∂joints` `[T * J]`.
    pub(super) g: Vec<[f32; 3]>,
    /// Per-frame scratch of the loss front-end `[T]`.
    pub(super) frame: Vec<[f32; 3]>,
    /// `∂L/∂a_t` of the backward pass `[T]`.
    pub(super) heading: Vec<f32>,
}

impl Workspace {
    pub(super) fn new(frames: usize, used: usize, n_joints: usize) -> Self {
        Self {
            x: vec![0.0; frames * used],
            dx: vec![0.0; frames * used],
            fwd: Forward {
                rot: vec![(1.0, 0.0); frames],
                joints: vec![[0.0; 3]; frames * n_joints],
            },
            g: vec![[0.0; 3]; frames * n_joints],
            frame: vec![[0.0; 3]; frames],
            heading: vec![0.0; frames],
        }
    }
}

/// Loss terms of the de-normalised sequence in `ws.x` (`[T, used]`), with `∂L/∂x` left in
/// `ws.dx` (`[T, used]`; the other dims of the features get no gradient). With `rows` (the
/// frames whose joints past the pelvis the loss reads), only those frames' joints are
/// recovered and back-propagated, and elsewhere only the pelvis gradient and the root dims
/// are cleared: the rest stays zero from [`Workspace::new`], as the loss writes no more.
pub(super) fn sequence_grad(
    b: usize,
    ws: &mut Workspace,
    used: usize,
    n_joints: usize,
    loss: &impl LossFn,
    rows: Option<&[bool]>,
) -> Terms {
    forward(&ws.x, used, n_joints, &mut ws.fwd, rows);
    match rows {
        None => {
            ws.g.fill([0.0; 3]);
            ws.dx.fill(0.0);
        }
        Some(m) => {
            for ((&row, g), dx) in m
                .iter()
                .zip(ws.g.chunks_exact_mut(n_joints))
                .zip(ws.dx.chunks_exact_mut(used))
            {
                let (g, dx) = if row {
                    (g, dx)
                } else {
                    (&mut g[..1], &mut dx[..ROOT_DIMS])
                };
                g.fill([0.0; 3]);
                dx.fill(0.0);
            }
        }
    }
    let mut direct = FeatureGrad {
        x: &ws.x,
        dx: &mut ws.dx,
        width: used,
    };
    let terms = loss(b, &ws.fwd, &mut ws.g, &mut ws.frame, &mut direct);
    backward(
        &ws.x,
        used,
        n_joints,
        &ws.fwd,
        &ws.g,
        &mut ws.heading,
        &mut ws.dx,
        rows,
    );
    terms
}

/// Runs `loss` on every sequence in parallel and back-propagates its joint gradient to `z`.
pub(super) fn batched(
    z: ArrayView3<f32>,
    mean: ArrayView1<f32>,
    std: ArrayView1<f32>,
    skel: &Skeleton,
    loss: impl LossFn + Sync,
) -> Result<(Vec<Terms>, Array3<f32>)> {
    let (batch, frames, dim) = z.dim();
    let used = skel.layout().position_dims();
    let n_joints = skel.n_joints();
    let (mean_used, std_used) = (
        mean.slice(ndarray::s![..used]).to_vec(),
        std.slice(ndarray::s![..used]).to_vec(),
    );
    // Zeroed in parallel: a serial memset of the [B, T, D] output was a sixth of the kernel.
    let mut grad = Vec::with_capacity(batch * frames * dim);
    grad.par_extend(rayon::iter::repeat_n(0.0f32, batch * frames * dim));
    let results: Vec<Terms> = grad
        .par_chunks_mut(frames * dim)
        .zip(z.axis_iter(Axis(0)).into_par_iter())
        .enumerate()
        .map_init(
            || Workspace::new(frames, used, n_joints),
            |ws, (b, (gz, zb))| -> Result<Terms> {
                denormalise_into(b, zb, &mean_used, &std_used, &mut ws.x, None)?;
                let terms = sequence_grad(b, ws, used, n_joints, &loss, None);
                for (row, dxt) in gz.chunks_exact_mut(dim).zip(ws.dx.chunks_exact(used)) {
                    for ((o, &g), &s) in row.iter_mut().zip(dxt).zip(&std_used) {
                        *o = g * s;
                    }
                }
                Ok(terms)
            },
        )
        .collect::<Result<_>>()?;
    let grad = Array3::from_shape_vec((batch, frames, dim), grad).expect("B * T * D values");
    Ok((results, grad))
}
