//! The fused Motion Optimization loss and its gradient with respect to the normalised features.
//!
//! For one sequence with features `x = z·std + mean` and joints `p = R(x)`:
//!
//! * `L_traj = Σ_t σ_traj(t) ‖p_t,root − c_traj(t)‖ / Σ_t σ_traj(t)`
//! * `L_pose = Σ_t σ_pose(t) (1/J) Σ_j ‖Align(p_t, c_pose(t), c_traj(t))_j − p_t,j‖ / Σ_t σ_pose(t)`
//! * `L = α L_traj + (1−α) L_pose` with `α = L_traj / (L_traj + L_pose)` held constant.
//!
//! Distances are in metres (KIT millimetres are divided by 1000). The per-frame pose term
//! is the mean joint distance, so both terms share a unit and the adaptive α compares like
//! with like. The gradient is exact (reverse mode written out by hand) and is non-zero
//! only in the dims that move joints: rotation velocity, root velocity, root height and
//! root-relative positions.

use ndarray::{
    Array1, Array3, ArrayView, ArrayView1, ArrayView2, ArrayView3, ArrayView4, ArrayViewMut3, Axis,
    CowArray, RemoveAxis,
};
use rayon::prelude::*;

use crate::align::align_offset;
use crate::error::{check_same, KinError, Result};
use crate::recover::{check_features, rotate_inverse_y};
use crate::skeleton::Skeleton;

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

/// The adaptive weight of the paper: `L_traj / (L_traj + L_pose)`, ½ when both are zero.
#[inline]
#[must_use]
pub fn adaptive_alpha(l_traj: f64, l_pose: f64) -> f64 {
    let total = l_traj + l_pose;
    if total > 0.0 {
        l_traj / total
    } else {
        0.5
    }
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
    // Checked per sequence in parallel: a serial pass here cost as much as the kernel.
    (0..batch).into_par_iter().try_for_each(|b| {
        let seq = SequenceControls::of(c, b);
        let (traj, traj_mask, pose, pose_mask) = seq.slices();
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
            if pose_mask[t] {
                let frame = &pose[t * width..(t + 1) * width];
                if let Some(i) = frame.iter().position(|v| !v.is_finite()) {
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
}

impl<'a> SequenceControls<'a> {
    fn of(c: &Controls<'a>, b: usize) -> Self {
        Self {
            traj: sequence_of(c.traj, b),
            traj_mask: sequence_of(c.traj_mask, b),
            pose: sequence_of(c.pose, b),
            pose_mask: sequence_of(c.pose_mask, b),
        }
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
}

/// Rotation `R_t` of frame t as (cos θ, sin θ) of the recovered heading θ = 2a, with
/// `R_t(v) = (cosθ vx − sinθ vz, vy, sinθ vx + cosθ vz)` (the inverse-quaternion rotation
/// of `recover_from_ric`).
#[inline]
fn transpose_apply(cos: f32, sin: f32, g: [f32; 3]) -> [f32; 3] {
    [cos * g[0] + sin * g[2], g[1], -sin * g[0] + cos * g[2]]
}

#[inline]
fn d_rotate_da(cos: f32, sin: f32, v: [f32; 3]) -> [f32; 3] {
    // d/da of R(2a) v.
    [
        -2.0 * sin * v[0] - 2.0 * cos * v[2],
        0.0,
        2.0 * cos * v[0] - 2.0 * sin * v[2],
    ]
}

#[inline]
fn dot3(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Joints of one de-normalised sequence and the per-frame heading rotations, kept for the
/// backward pass.
struct Forward {
    /// `(cos θ, sin θ)` of the recovered heading θ = 2a per frame.
    rot: Vec<(f32, f32)>,
    /// Joints `[T * J]`.
    joints: Vec<[f32; 3]>,
}

/// Working memory of one sequence's forward, loss and backward passes, allocated once per
/// rayon job (or per sequence of [`descend`]) and reused, so no pass allocates: Motion
/// Optimization runs thousands of passes per sample.
struct Workspace {
    /// De-normalised position dims `[T, used]`.
    x: Vec<f32>,
    /// `∂L/∂x` `[T, used]`.
    dx: Vec<f32>,
    fwd: Forward,
    /// `∂L/∂joints` `[T * J]`.
    g: Vec<[f32; 3]>,
    /// Per-frame scratch of the loss front-end `[T]`.
    frame: Vec<[f32; 3]>,
    /// `∂L/∂a_t` of the backward pass `[T]`.
    heading: Vec<f32>,
}

impl Workspace {
    fn new(frames: usize, used: usize, n_joints: usize) -> Self {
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

/// `recover_from_ric` of `x` (`[T, width]` row-major: the position dims of each frame) into
/// `fwd`, as in [`crate::recover_joints`].
fn forward(x: &[f32], width: usize, n_joints: usize, fwd: &mut Forward) {
    let row = |t: usize| &x[t * width..(t + 1) * width];
    let mut angle = 0.0f64;
    let (mut root_x, mut root_z) = (0.0f64, 0.0f64);
    for (t, (rot, joints)) in fwd
        .rot
        .iter_mut()
        .zip(fwd.joints.chunks_exact_mut(n_joints))
        .enumerate()
    {
        let (s, co) = (angle as f32).sin_cos();
        *rot = (1.0 - 2.0 * s * s, 2.0 * co * s);
        let r = row(t);
        if t > 0 {
            let prev = row(t - 1);
            let step = rotate_inverse_y(co, s, [prev[1], 0.0, prev[2]]);
            root_x += f64::from(step[0]);
            root_z += f64::from(step[2]);
        }
        let (rx, rz) = (root_x as f32, root_z as f32);
        joints[0] = [rx, r[3], rz];
        for (joint, local) in joints[1..].iter_mut().zip(r[4..].chunks_exact(3)) {
            let p = rotate_inverse_y(co, s, [local[0], local[1], local[2]]);
            *joint = [p[0] + rx, p[1], p[2] + rz];
        }
        angle += f64::from(r[0]);
    }
}

/// Back-propagates `g = ∂L/∂joints` (`[T * J]`) through `recover_from_ric`, adding `∂L/∂x`
/// into `dx` (`[T, width]`); `x` is `[T, width]` as in [`forward`]; `heading` (`[T]`) is
/// scratch.
fn backward(
    x: &[f32],
    width: usize,
    n_joints: usize,
    fwd: &Forward,
    g: &[[f32; 3]],
    heading: &mut [f32],
    dx: &mut [f32],
) {
    let frames = fwd.rot.len();
    let row = |t: usize| &x[t * width..(t + 1) * width];
    let mut suffix = [0.0f32; 2]; // Σ_{t' ≥ t} ∂L/∂root_xz(t')
    for t in (0..frames).rev() {
        let (cos, sin) = fwd.rot[t];
        let r = row(t);
        let gt = &g[t * n_joints..(t + 1) * n_joints];
        let dxt = &mut dx[t * width..(t + 1) * width];
        let mut da = 0.0f32;
        let (mut gx, mut gz) = (gt[0][0], gt[0][2]);
        dxt[3] += gt[0][1];
        for ((&gj, v), d) in gt[1..]
            .iter()
            .zip(r[4..].chunks_exact(3))
            .zip(dxt[4..].chunks_exact_mut(3))
        {
            gx += gj[0];
            gz += gj[2];
            let back = transpose_apply(cos, sin, gj);
            d[0] += back[0];
            d[1] += back[1];
            d[2] += back[2];
            da += dot3(gj, d_rotate_da(cos, sin, [v[0], v[1], v[2]]));
        }
        suffix[0] += gx;
        suffix[1] += gz;
        if t > 0 {
            let prev = row(t - 1);
            let u = [prev[1], 0.0, prev[2]];
            let h = [suffix[0], 0.0, suffix[1]];
            let back = transpose_apply(cos, sin, h);
            let dprev = &mut dx[(t - 1) * width..t * width];
            dprev[1] += back[0];
            dprev[2] += back[2];
            da += dot3(h, d_rotate_da(cos, sin, u));
        }
        heading[t] = da;
    }
    // a_t = Σ_{s<t} x_s[0]  ⇒  ∂L/∂x_s[0] = Σ_{t>s} ∂L/∂a_t.
    let mut acc = 0.0f32;
    for s in (0..frames).rev() {
        dx[s * width] += acc;
        acc += heading[s];
    }
}

/// IKMo's loss of one sequence; writes `∂L/∂joints` into `g` (zeroed by the caller) and
/// uses `traj_dirs` (`[T]`) as scratch; returns `(L_traj, L_pose, α)`.
fn ikmo_loss(
    b: usize,
    fwd: &Forward,
    skel: &Skeleton,
    c: &Controls,
    g: &mut [[f32; 3]],
    traj_dirs: &mut [[f32; 3]],
) -> (f32, f32, f32) {
    let n_joints = skel.n_joints();
    let unit = skel.units_per_metre;
    let frames = fwd.rot.len();
    let joints = &fwd.joints;
    let seq = SequenceControls::of(c, b);
    let (traj, traj_mask, pose, pose_mask) = seq.slices();
    let (mut traj_sum, mut traj_n) = (0.0f64, 0usize);
    let (mut pose_sum, mut pose_n) = (0.0f64, 0usize);
    // First pass: the distances and the unit error directions (the trajectory's in
    // `traj_dirs`, the pose's in `g`, scaled once α is known).
    for t in 0..frames {
        let root = joints[t * n_joints];
        let traj_point = traj_mask[t].then(|| [traj[3 * t], traj[3 * t + 1], traj[3 * t + 2]]);
        if let Some(target) = traj_point {
            let d = [
                (root[0] - target[0]) / unit,
                (root[1] - target[1]) / unit,
                (root[2] - target[2]) / unit,
            ];
            let n = dot3(d, d).sqrt();
            traj_sum += f64::from(n);
            traj_n += 1;
            traj_dirs[t] = if n > 0.0 {
                [d[0] / n, d[1] / n, d[2] / n]
            } else {
                [0.0; 3]
            };
        }
        if pose_mask[t] {
            let frame = &pose[t * 3 * n_joints..(t + 1) * 3 * n_joints];
            let delta = align_offset(root, [frame[0], frame[1], frame[2]], traj_point);
            let mut frame_sum = 0.0f64;
            let gt = &mut g[t * n_joints..(t + 1) * n_joints];
            for ((target, p), dir) in frame
                .chunks_exact(3)
                .zip(&joints[t * n_joints..(t + 1) * n_joints])
                .zip(gt)
            {
                let e = [
                    (target[0] + delta[0] - p[0]) / unit,
                    (target[1] + delta[1] - p[1]) / unit,
                    (target[2] + delta[2] - p[2]) / unit,
                ];
                let n = dot3(e, e).sqrt();
                frame_sum += f64::from(n);
                if n > 0.0 {
                    *dir = [e[0] / n, e[1] / n, e[2] / n];
                }
            }
            pose_sum += frame_sum / n_joints as f64;
            pose_n += 1;
        }
    }
    let l_traj = if traj_n > 0 {
        traj_sum / traj_n as f64
    } else {
        0.0
    };
    let l_pose = if pose_n > 0 {
        pose_sum / pose_n as f64
    } else {
        0.0
    };
    let alpha = adaptive_alpha(l_traj, l_pose);

    if pose_n > 0 {
        let w = ((1.0 - alpha) / (pose_n as f64 * n_joints as f64)) as f32 / unit;
        for t in (0..frames).filter(|&t| pose_mask[t]) {
            let (mut sx, mut sz) = (0.0f32, 0.0f32);
            let gt = &mut g[t * n_joints..(t + 1) * n_joints];
            for gj in gt.iter_mut() {
                let n = *gj;
                *gj = [-w * n[0], -w * n[1], -w * n[2]];
                sx += n[0];
                sz += n[2];
            }
            if !traj_mask[t] {
                // Align moved the pose with the generated root's x/z.
                gt[0][0] += w * sx;
                gt[0][2] += w * sz;
            }
        }
    }
    if traj_n > 0 {
        let w = (alpha / traj_n as f64) as f32 / unit;
        for t in (0..frames).filter(|&t| traj_mask[t]) {
            let (d, gt) = (traj_dirs[t], &mut g[t * n_joints]);
            for k in 0..3 {
                gt[k] += w * d[k];
            }
        }
    }
    (l_traj as f32, l_pose as f32, alpha as f32)
}

/// De-normalises the position dims (the first `mean.len()`) of sequence `b` of `z` into `x`
/// (`[T, used]` row-major), failing on NaN/inf. `mean` and `std` are cut to those dims.
fn denormalise_into(
    b: usize,
    zb: ArrayView2<f32>,
    mean: &[f32],
    std: &[f32],
    x: &mut [f32],
) -> Result<()> {
    // An all-ones exponent is NaN or ±inf. OR-ing the tests of a row (instead of `all`,
    // which stops early) lets the compiler test eight values at once.
    const EXPONENT: u32 = 0x7f80_0000;
    let (dim, used) = (zb.shape()[1], mean.len());
    let zb = zb.as_standard_layout();
    let z = zb.as_slice().expect("standard layout is contiguous");
    for (t, out) in x.chunks_exact_mut(used).enumerate() {
        let zt = &z[t * dim..t * dim + used];
        for (((o, &v), &m), &s) in out.iter_mut().zip(zt).zip(mean).zip(std) {
            *o = v * s + m;
        }
        let bad = zt
            .iter()
            .fold(false, |acc, v| acc | (v.to_bits() & EXPONENT == EXPONENT));
        if bad {
            let d = zt
                .iter()
                .position(|v| !v.is_finite())
                .expect("a non-finite value");
            return Err(KinError::NonFinite {
                arg: "z",
                index: vec![b, t, d],
                value: f64::from(zt[d]),
            });
        }
    }
    Ok(())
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

/// Per-sequence loss terms `(first, second, weight)` of a loss front-end.
type Terms = (f32, f32, f32);

/// A loss front-end: sequence `b`'s loss terms from its forward pass, writing `∂L/∂joints`
/// into the zeroed `[T * J]` buffer, with a `[T]` buffer as scratch.
trait LossFn: Fn(usize, &Forward, &mut [[f32; 3]], &mut [[f32; 3]]) -> Terms {}
impl<F: Fn(usize, &Forward, &mut [[f32; 3]], &mut [[f32; 3]]) -> Terms> LossFn for F {}

/// Loss terms of the de-normalised sequence in `ws.x` (`[T, used]`), with `∂L/∂x` left in
/// `ws.dx` (`[T, used]`; the other dims of the features get no gradient).
fn sequence_grad(
    b: usize,
    ws: &mut Workspace,
    used: usize,
    n_joints: usize,
    loss: &impl LossFn,
) -> Terms {
    forward(&ws.x, used, n_joints, &mut ws.fwd);
    ws.g.fill([0.0; 3]);
    let terms = loss(b, &ws.fwd, &mut ws.g, &mut ws.frame);
    ws.dx.fill(0.0);
    backward(
        &ws.x,
        used,
        n_joints,
        &ws.fwd,
        &ws.g,
        &mut ws.heading,
        &mut ws.dx,
    );
    terms
}

/// Runs `loss` on every sequence in parallel and back-propagates its joint gradient to `z`.
fn batched(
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
                denormalise_into(b, zb, &mean_used, &std_used, &mut ws.x)?;
                let terms = sequence_grad(b, ws, used, n_joints, &loss);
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
    let (results, grad) = batched(z, mean, std, skel, |b, fwd, g, scratch| {
        ikmo_loss(b, fwd, skel, controls, g, scratch)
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
    let (results, grad) = batched(z, mean, std, skel, |b, fwd, g, _| {
        joints_loss(b, fwd, skel, hint, mask, g)
    })?;
    Ok((
        Array1::from(results.iter().map(|r| r.0).collect::<Vec<_>>()),
        grad,
    ))
}

fn check_joint_targets(
    hint: ArrayView4<f32>,
    mask: ArrayView3<bool>,
    batch: usize,
    frames: usize,
    n_joints: usize,
) -> Result<()> {
    check_same(
        "hint",
        hint.shape(),
        "[B, T, J, 3] of z",
        &[batch, frames, n_joints, 3],
    )?;
    check_same(
        "mask",
        mask.shape(),
        "[B, T, J] of z",
        &[batch, frames, n_joints],
    )?;
    for ((b, t, j), &on) in mask.indexed_iter() {
        for k in 0..3 {
            let v = hint[[b, t, j, k]];
            if on && !v.is_finite() {
                return Err(KinError::NonFinite {
                    arg: "hint",
                    index: vec![b, t, j, k],
                    value: f64::from(v),
                });
            }
        }
    }
    Ok(())
}

/// OmniControl's loss of one sequence; writes `∂L/∂joints` into `g` (zeroed by the
/// caller); returns `(L, 0, 0)`.
fn joints_loss(
    b: usize,
    fwd: &Forward,
    skel: &Skeleton,
    hint: ArrayView4<f32>,
    mask: ArrayView3<bool>,
    g: &mut [[f32; 3]],
) -> Terms {
    const MSG: &str = "sequence_of gives row-major arrays";
    let unit = skel.units_per_metre;
    let (hint, mask) = (sequence_of(hint, b), sequence_of(mask, b));
    let (hint, mask) = (hint.as_slice().expect(MSG), mask.as_slice().expect(MSG));
    let mut total = 0.0f64;
    for (i, _) in mask.iter().enumerate().filter(|(_, &on)| on) {
        let (p, h) = (fwd.joints[i], &hint[3 * i..3 * i + 3]);
        let d = [
            (p[0] - h[0]) / unit,
            (p[1] - h[1]) / unit,
            (p[2] - h[2]) / unit,
        ];
        let n = dot3(d, d).sqrt();
        total += f64::from(n);
        if n > 0.0 {
            g[i] = [d[0] / n / unit, d[1] / n / unit, d[2] / n / unit];
        }
    }
    (total as f32, 0.0, 0.0)
}

/// What [`descend`] minimises.
#[derive(Debug, Clone, Copy)]
pub enum Objective<'a> {
    /// IKMo's `α L_traj + (1−α) L_pose` (see [`guidance_loss_grad`]).
    Ikmo(Controls<'a>),
    /// OmniControl's joint loss (see [`joint_loss_grad`]) toward `hint` `[B, T, J, 3]`
    /// where `mask` `[B, T, J]` is set.
    Joints {
        /// Global joint targets.
        hint: ArrayView4<'a, f32>,
        /// Which joint-frames are controlled.
        mask: ArrayView3<'a, bool>,
    },
}

impl Objective<'_> {
    /// Whether frame `t` of sequence `b` carries any control, and a whole-body one (a
    /// keyframe pose; for the joint objective, a target for any joint but the pelvis).
    fn frame_controls(&self, b: usize, t: usize) -> (bool, bool) {
        match self {
            Objective::Ikmo(c) => (
                c.traj_mask[[b, t]] || c.pose_mask[[b, t]],
                c.pose_mask[[b, t]],
            ),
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

/// Feature dims `0..3` of both layouts: the root's rotational and linear (x/z) velocity.
pub const ROOT_VELOCITY_DIMS: usize = 3;
/// Feature dim of the root height in both layouts; the joint positions follow it.
const ROOT_HEIGHT_DIM: usize = 3;

/// Temporal smoothing of a `[T, D]` update: a frame `t` whose controls move those dims
/// (`m(t)`: any control for the root height, a keyframe for the joint positions) keeps its
/// own update, and every other frame follows the nearest marked frame on each side within
/// 3σ, `a < t < b`: `u'(t) = w(t−a)·(b−t)/(b−a)·u(a) + w(b−t)·(t−a)/(b−a)·u(b)`, with
/// `w(d) = exp(−d²/2σ²)`; with one side only, `w(d)·u` of that side. A lone keyframe moves by
/// its full update and its neighbours follow with decaying weight, so the motion bends toward
/// the target instead of popping at that one frame. Between close controls the update is
/// interpolated linearly, so a frame next to a keyframe moves almost as that keyframe does;
/// a Gaussian average over every control in reach (the previous scheme) gave it the mean of
/// several keyframes' updates and left a kink at each keyframe. Controlled frames are never
/// averaged with each other: that low-passed dense controls. The root velocities are not
/// smoothed: their gradient already sums the errors of every later frame (a ramp, not a pop).
#[derive(Debug, Clone)]
pub struct TemporalSmoothing {
    /// Per frame, the root height's sources `[(frame, weight); 2]` (weight 0: none).
    height: Vec<[(usize, f32); 2]>,
    /// Per frame, the joint positions' sources.
    local: Vec<[(usize, f32); 2]>,
}

impl TemporalSmoothing {
    /// The smoothing for a sequence whose frames carry any control (`controlled`) and a
    /// keyframe pose (`keyframes`), one flag per frame each.
    #[must_use]
    pub fn new(sigma: f32, controlled: &[bool], keyframes: &[bool]) -> Self {
        let radius = (3.0 * sigma).ceil() as usize;
        let weight = |d: usize| (-(d as f32).powi(2) / (2.0 * sigma * sigma)).exp();
        let sources = |marked: &[bool]| -> Vec<[(usize, f32); 2]> {
            let frames = marked.len();
            (0..frames)
                .map(|t| {
                    if marked[t] {
                        return [(t, 1.0), (t, 0.0)];
                    }
                    let before = (t.saturating_sub(radius)..t).rev().find(|&s| marked[s]);
                    let after = (t + 1..=(t + radius).min(frames - 1)).find(|&s| marked[s]);
                    match (before, after) {
                        (Some(a), Some(b)) => {
                            let (da, db) = (t - a, b - t);
                            let span = (da + db) as f32;
                            [
                                (a, weight(da) * db as f32 / span),
                                (b, weight(db) * da as f32 / span),
                            ]
                        }
                        (Some(a), None) => [(a, weight(t - a)), (t, 0.0)],
                        (None, Some(b)) => [(b, weight(b - t)), (t, 0.0)],
                        (None, None) => [(t, 0.0), (t, 0.0)],
                    }
                })
                .collect()
        };
        Self {
            height: sources(controlled),
            local: sources(keyframes),
        }
    }

    /// Smooths `u` (`[T, width]` row-major) along time into `out`.
    pub fn apply(&self, u: &[f32], width: usize, out: &mut [f32]) {
        let row = |t: usize| &u[t * width..(t + 1) * width];
        for ((t, dst), (height, local)) in out
            .chunks_exact_mut(width)
            .enumerate()
            .zip(self.height.iter().zip(&self.local))
        {
            dst[..ROOT_VELOCITY_DIMS].copy_from_slice(&row(t)[..ROOT_VELOCITY_DIMS]);
            let [(a, wa), (b, wb)] = *height;
            dst[ROOT_HEIGHT_DIM] = wa * row(a)[ROOT_HEIGHT_DIM] + wb * row(b)[ROOT_HEIGHT_DIM];
            let [(a, wa), (b, wb)] = *local;
            let (ua, ub) = (
                &row(a)[ROOT_HEIGHT_DIM + 1..],
                &row(b)[ROOT_HEIGHT_DIM + 1..],
            );
            for ((o, &va), &vb) in dst[ROOT_HEIGHT_DIM + 1..].iter_mut().zip(ua).zip(ub) {
                *o = wa * va + wb * vb;
            }
        }
    }
}

/// Runs `iters` steps of (preconditioned) gradient descent on `z` in place:
/// `z ← z − k_i · P ⊙ ∂L/∂z` with `k_i = step_b · (1 − i/iters)` when annealing, else
/// `step_b`. The same iterates as calling [`guidance_loss_grad`] or [`joint_loss_grad`] in a
/// loop, but each sequence stays on one thread with its data in cache, nothing is allocated
/// per step and only the position dims (the only ones with gradient) are touched: Motion
/// Optimization runs thousands of steps per sample. Returns the per-sequence loss terms
/// `(first, second)` at the last iterate evaluated (before its update); for the joint
/// objective the second is zero.
///
/// # Errors
/// As [`guidance_loss_grad`]/[`joint_loss_grad`]; also for a `step` that is not `[B]` or a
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
    let loss =
        |b: usize, fwd: &Forward, g: &mut [[f32; 3]], scratch: &mut [[f32; 3]]| match objective {
            Objective::Ikmo(c) => ikmo_loss(b, fwd, skel, c, g, scratch),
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
            let smoothing = (descent.smooth_frames > 0.0).then(|| {
                let (controlled, keyframes): (Vec<bool>, Vec<bool>) =
                    (0..frames).map(|t| objective.frame_controls(b, t)).unzip();
                TemporalSmoothing::new(descent.smooth_frames, &controlled, &keyframes)
            });
            for i in 0..descent.iters {
                denormalise_into(b, zb.view(), &mean_used, &std_used, &mut ws.x)?;
                terms = sequence_grad(b, &mut ws, used, n_joints, &loss);
                // As numpy computes `step * (1 - i/iters)`: the factor in f64, rounded once.
                let factor = if descent.anneal {
                    (1.0 - i as f64 / descent.iters as f64) as f32
                } else {
                    1.0
                };
                let k = descent.step[b] * factor;
                let dx = &mut ws.dx;
                match precondition {
                    Some(p) => {
                        for (dxt, pt) in dx.chunks_exact_mut(used).zip(p.chunks_exact(dim)) {
                            for ((g, &s), &q) in dxt.iter_mut().zip(&std_used).zip(pt) {
                                *g = *g * s * q;
                            }
                        }
                    }
                    None => {
                        for dxt in dx.chunks_exact_mut(used) {
                            for (g, &s) in dxt.iter_mut().zip(&std_used) {
                                *g *= s;
                            }
                        }
                    }
                }
                let update = match &smoothing {
                    Some(sm) => {
                        sm.apply(dx, used, &mut smoothed);
                        &smoothed
                    }
                    None => &*dx,
                };
                for (mut row, ut) in zb.outer_iter_mut().zip(update.chunks_exact(used)) {
                    for (o, &u) in row.iter_mut().zip(ut) {
                        *o -= k * u;
                    }
                }
            }
            Ok(terms)
        })
        .collect::<Result<_>>()?;
    Ok((
        terms.iter().map(|t| t.0).collect(),
        terms.iter().map(|t| t.1).collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recover::recover_joints;
    use crate::skeleton::HUMANML3D;
    use ndarray::{Array2, Array4};
    use rand::{Rng, SeedableRng};

    fn random(shape: (usize, usize, usize), seed: u64) -> Array3<f32> {
        let mut rng = rand_pcg::Pcg32::seed_from_u64(seed);
        Array3::from_shape_fn(shape, |_| rng.random_range(-0.5..0.5))
    }

    #[test]
    fn smoothing_keeps_controlled_frames_own_update_and_spreads_it_to_the_rest() {
        let (frames, width) = (21, 6);
        let u: Vec<f32> = (0..frames * width)
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        // Every frame controlled: nothing is mixed, the update passes through.
        let all = vec![true; frames];
        let mut out = vec![0.0; frames * width];
        TemporalSmoothing::new(3.0, &all, &all).apply(&u, width, &mut out);
        assert_eq!(out, u);
        // One keyframe at frame 10 with an update there only: it keeps it, and the frames
        // around it follow with the Gaussian's weight.
        let mut lone = vec![0.0; frames * width];
        lone[10 * width..11 * width].copy_from_slice(&[0.1, 0.2, 0.3, 1.0, 2.0, -1.0]);
        let marked: Vec<bool> = (0..frames).map(|t| t == 10).collect();
        TemporalSmoothing::new(3.0, &marked, &marked).apply(&lone, width, &mut out);
        assert_eq!(&out[10 * width..11 * width], &lone[10 * width..11 * width]);
        let w = (-4.0f32 / 18.0).exp();
        for (k, &v) in out[12 * width + ROOT_HEIGHT_DIM..13 * width]
            .iter()
            .enumerate()
        {
            assert!((v - w * lone[10 * width + ROOT_HEIGHT_DIM + k]).abs() < 1e-6);
        }
        // The root velocities are never smoothed.
        assert!(out[12 * width..12 * width + ROOT_VELOCITY_DIMS]
            .iter()
            .all(|&v| v == 0.0));
        // Between two keyframes (10 and 14) a frame interpolates their updates linearly,
        // each side damped by its Gaussian weight; frames beyond reach of both stay still.
        let marked: Vec<bool> = (0..frames).map(|t| t == 10 || t == 14).collect();
        TemporalSmoothing::new(3.0, &marked, &marked).apply(&u, width, &mut out);
        let g = |d: f32| (-d * d / 18.0).exp();
        for k in ROOT_HEIGHT_DIM..width {
            let expected = g(1.0) * 0.75 * u[10 * width + k] + g(3.0) * 0.25 * u[14 * width + k];
            assert!((out[11 * width + k] - expected).abs() < 1e-6);
        }
        assert!(out[..width].iter().skip(ROOT_HEIGHT_DIM).all(|&v| v == 0.0));
    }

    /// Loss by recovering joints with the forward kernel, for finite differences.
    fn loss_of(z: &Array3<f32>, c: &Controls, alpha: &[f32]) -> Vec<f64> {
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
                    if c.pose_mask[[bi, ti]] {
                        let pr = [
                            c.pose[[bi, ti, 0, 0]],
                            c.pose[[bi, ti, 0, 1]],
                            c.pose[[bi, ti, 0, 2]],
                        ];
                        let d = align_offset(p0, pr, tp);
                        let mut s = 0.0;
                        for ji in 0..22 {
                            let e: Vec<f32> = (0..3)
                                .map(|k| c.pose[[bi, ti, ji, k]] + d[k] - j[[bi, ti, ji, k]])
                                .collect();
                            s += f64::from((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt());
                        }
                        lp += s / 22.0;
                        np += 1;
                    }
                }
                let lt = if nt > 0 { lt / f64::from(nt) } else { 0.0 };
                let lp = if np > 0 { lp / f64::from(np) } else { 0.0 };
                f64::from(alpha[bi]) * lt + (1.0 - f64::from(alpha[bi])) * lp
            })
            .collect()
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let (b, t) = (2, 12);
        let z = random((b, t, 263), 1);
        let traj = random((b, t, 3), 2) * 2.0;
        let pose = Array4::from_shape_fn((b, t, 22, 3), |(bi, ti, ji, k)| {
            ((bi * 7 + ti * 3 + ji * 5 + k) % 11) as f32 * 0.1 - 0.5
        });
        let traj_mask = Array2::from_shape_fn((b, t), |(bi, ti)| (ti + bi) % 3 == 0);
        let pose_mask = Array2::from_shape_fn((b, t), |(bi, ti)| (ti + 2 * bi) % 4 == 1);
        let c = Controls {
            traj: traj.view(),
            traj_mask: traj_mask.view(),
            pose: pose.view(),
            pose_mask: pose_mask.view(),
        };
        let mean = Array1::<f32>::zeros(263);
        let std = Array1::<f32>::ones(263);
        let out = guidance_loss_grad(z.view(), mean.view(), std.view(), &c, &HUMANML3D).unwrap();
        let alpha = out.alpha.to_vec();
        let eps = 1e-2f32;
        for &(bi, ti, d) in &[
            (0, 0, 0),
            (0, 3, 1),
            (1, 5, 2),
            (0, 7, 3),
            (1, 2, 10),
            (0, 9, 40),
            (1, 10, 66),
            (0, 1, 0),
        ] {
            let mut zp = z.clone();
            zp[[bi, ti, d]] += eps;
            let mut zm = z.clone();
            zm[[bi, ti, d]] -= eps;
            let fd = (loss_of(&zp, &c, &alpha)[bi] - loss_of(&zm, &c, &alpha)[bi])
                / (2.0 * f64::from(eps));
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
    fn descend_takes_the_steps_of_a_gradient_loop() {
        let (b, t) = (2, 12);
        let z0 = random((b, t, 263), 4);
        let traj = random((b, t, 3), 5);
        let pose = random((b, t, 66), 6)
            .into_shape_with_order((b, t, 22, 3))
            .unwrap();
        let traj_mask = Array2::from_shape_fn((b, t), |(bi, ti)| (ti + bi) % 4 == 0);
        let pose_mask = Array2::from_shape_fn((b, t), |(bi, ti)| (ti + bi) % 5 == 2);
        let c = Controls {
            traj: traj.view(),
            traj_mask: traj_mask.view(),
            pose: pose.view(),
            pose_mask: pose_mask.view(),
        };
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
            fused.iter().zip(&z0).any(|(a, b)| a != b),
            "the descent moved nothing"
        );
    }

    #[test]
    fn no_controls_give_zero_loss_and_gradient() {
        let z = random((1, 5, 263), 3);
        let traj = Array3::<f32>::zeros((1, 5, 3));
        let pose = Array4::<f32>::zeros((1, 5, 22, 3));
        let none = Array2::from_elem((1, 5), false);
        let c = Controls {
            traj: traj.view(),
            traj_mask: none.view(),
            pose: pose.view(),
            pose_mask: none.view(),
        };
        let out = guidance_loss_grad(
            z.view(),
            Array1::zeros(263).view(),
            Array1::ones(263).view(),
            &c,
            &HUMANML3D,
        )
        .unwrap();
        assert_eq!(out.l_traj[0], 0.0);
        assert_eq!(out.l_pose[0], 0.0);
        assert!(out.grad.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn alpha_is_the_share_of_the_trajectory_loss() {
        assert_eq!(adaptive_alpha(1.0, 3.0), 0.25);
        assert_eq!(adaptive_alpha(0.0, 0.0), 0.5);
        assert_eq!(adaptive_alpha(2.0, 0.0), 1.0);
    }
}
