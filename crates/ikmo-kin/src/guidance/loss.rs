//! The per-sequence objectives on recovered joints: IKMo's trajectory + keyframe loss with
//! its adaptive α, and OmniControl's joint loss. Each writes `∂L/∂joints`.

use super::forward::{dot3, Forward};
use super::{sequence_of, Controls, SequenceControls};
use crate::align::align_offset;
use crate::skeleton::Skeleton;
use ndarray::{ArrayView3, ArrayView4};

/// `(a − b) / unit`, in metres, and its length.
#[inline]
fn metres_between(a: [f32; 3], b: &[f32], unit: f32) -> ([f32; 3], f32) {
    let d = [
        (a[0] - b[0]) / unit,
        (a[1] - b[1]) / unit,
        (a[2] - b[2]) / unit,
    ];
    (d, dot3(d, d).sqrt())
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

/// Per-sequence loss terms `(first, second, weight)` of a loss front-end.
pub(super) type Terms = (f32, f32, f32);

/// The de-normalised position dims of a sequence (`x`, `[T, width]`) and the zeroed `∂L/∂x`
/// (`dx`) a loss term that reads the features directly (the held body frame of body paths)
/// writes into; the joints' gradient is added to `dx` after it, by the backward pass.
pub(super) struct FeatureGrad<'w> {
    pub(super) x: &'w [f32],
    pub(super) dx: &'w mut [f32],
    pub(super) width: usize,
}

/// A loss front-end: sequence `b`'s loss terms from its forward pass, writing `∂L/∂joints`
/// into the zeroed `[T * J]` buffer (and any direct `∂L/∂x`), with a `[T]` buffer as scratch.
pub(super) trait LossFn:
    Fn(usize, &Forward, &mut [[f32; 3]], &mut [[f32; 3]], &mut FeatureGrad) -> Terms
{
}
impl<F: Fn(usize, &Forward, &mut [[f32; 3]], &mut [[f32; 3]], &mut FeatureGrad) -> Terms> LossFn
    for F
{
}

/// Joint `j`'s position in the body frame of row `r` (the position dims of one frame):
/// root-relative in the root's heading, less the pelvis height.
#[inline]
fn body_position(r: &[f32], j: usize) -> [f32; 3] {
    let k = 4 + 3 * (j - 1);
    [r[k], r[k + 1] - r[3], r[k + 2]]
}

/// The joint-path targets of one sequence as `(distance sum, count)` in metres, and, with
/// `weight`, their gradient added to `g` (world) and `direct.dx` (body, frame held).
fn joint_paths(
    seq: &SequenceControls,
    fwd: &Forward,
    n_joints: usize,
    unit: f32,
    direct: &mut FeatureGrad,
    weight: Option<f32>,
    g: &mut [[f32; 3]],
) -> (f64, usize) {
    let (mut sum, mut n) = (0.0f64, 0usize);
    let (world, body) = seq.paths();
    if let Some(w) = world {
        let (target, mask) = w.slices();
        for (i, _) in mask.iter().enumerate().filter(|(_, &on)| on) {
            let (d, dist) = metres_between(fwd.joints[i], &target[3 * i..3 * i + 3], unit);
            sum += f64::from(dist);
            n += 1;
            if let (Some(k), true) = (weight, dist > 0.0) {
                for (o, dc) in g[i].iter_mut().zip(d) {
                    *o += k * dc / dist;
                }
            }
        }
    }
    if let Some(bp) = body {
        let (target, mask) = bp.slices();
        let width = direct.width;
        for (i, _) in mask.iter().enumerate().filter(|(_, &on)| on) {
            let (t, j) = (i / n_joints, i % n_joints);
            let row = &direct.x[t * width..(t + 1) * width];
            let (d, dist) = metres_between(body_position(row, j), &target[3 * i..3 * i + 3], unit);
            sum += f64::from(dist);
            n += 1;
            if let (Some(k), true) = (weight, dist > 0.0) {
                let at = t * width + 4 + 3 * (j - 1);
                for (o, dc) in direct.dx[at..at + 3].iter_mut().zip(d) {
                    *o += k * dc / dist;
                }
            }
        }
    }
    (sum, n)
}

/// IKMo's loss of one sequence; writes `∂L/∂joints` into `g` (zeroed by the caller) and the
/// body paths' `∂L/∂x` into `direct`, and uses `traj_dirs` (`[T]`) as scratch; returns
/// `(L_traj, L_pose, α)`, `L_traj` over the pelvis trajectory and the joint paths together.
pub(super) fn ikmo_loss(
    b: usize,
    fwd: &Forward,
    skel: &Skeleton,
    c: &Controls,
    g: &mut [[f32; 3]],
    traj_dirs: &mut [[f32; 3]],
    direct: &mut FeatureGrad,
) -> (f32, f32, f32) {
    let n_joints = skel.n_joints();
    let unit = skel.units_per_metre;
    let frames = fwd.rot.len();
    let joints = &fwd.joints;
    let seq = SequenceControls::of(c, b);
    let (traj, traj_mask, pose, pose_mask) = seq.slices();
    let used = seq.keyframe_joints(n_joints);
    let (mut traj_sum, mut traj_n) = (0.0f64, 0usize);
    let (mut pose_sum, mut pose_n) = (0.0f64, 0usize);
    // First pass: the distances and the unit error directions (the trajectory's in
    // `traj_dirs`, the pose's in `g`, scaled once α is known).
    for t in 0..frames {
        let root = joints[t * n_joints];
        let traj_point = traj_mask[t].then(|| [traj[3 * t], traj[3 * t + 1], traj[3 * t + 2]]);
        if let Some(target) = traj_point {
            let (d, n) = metres_between(root, &target, unit);
            traj_sum += f64::from(n);
            traj_n += 1;
            traj_dirs[t] = if n > 0.0 {
                [d[0] / n, d[1] / n, d[2] / n]
            } else {
                [0.0; 3]
            };
        }
        let n_used = used.count(t);
        if pose_mask[t] && n_used > 0 {
            let counts = used.frame(t);
            let frame = &pose[t * 3 * n_joints..(t + 1) * 3 * n_joints];
            let delta = align_offset(root, [frame[0], frame[1], frame[2]], traj_point);
            let mut frame_sum = 0.0f64;
            let gt = &mut g[t * n_joints..(t + 1) * n_joints];
            for (j, ((target, p), dir)) in frame
                .chunks_exact(3)
                .zip(&joints[t * n_joints..(t + 1) * n_joints])
                .zip(gt)
                .enumerate()
            {
                if counts.is_some_and(|m| !m[j]) {
                    continue;
                }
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
            pose_sum += frame_sum / n_used as f64;
            pose_n += 1;
        }
    }
    let (path_sum, path_n) = joint_paths(&seq, fwd, n_joints, unit, direct, None, g);
    let pelvis_n = traj_n;
    traj_sum += path_sum;
    traj_n += path_n;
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
        for t in (0..frames).filter(|&t| pose_mask[t]) {
            let n_used = used.count(t);
            if n_used == 0 {
                continue;
            }
            let w = ((1.0 - alpha) / (pose_n as f64 * n_used as f64)) as f32 / unit;
            let counts = used.frame(t);
            let (mut sx, mut sz) = (0.0f32, 0.0f32);
            let gt = &mut g[t * n_joints..(t + 1) * n_joints];
            for (j, gj) in gt.iter_mut().enumerate() {
                if counts.is_some_and(|m| !m[j]) {
                    continue;
                }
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
        if pelvis_n > 0 {
            for t in (0..frames).filter(|&t| traj_mask[t]) {
                let (d, gt) = (traj_dirs[t], &mut g[t * n_joints]);
                for k in 0..3 {
                    gt[k] += w * d[k];
                }
            }
        }
        if path_n > 0 {
            joint_paths(&seq, fwd, n_joints, unit, direct, Some(w), g);
        }
    }
    (l_traj as f32, l_pose as f32, alpha as f32)
}

/// OmniControl's loss of one sequence; writes `∂L/∂joints` into `g` (zeroed by the
/// caller); returns `(L, 0, 0)`.
pub(super) fn joints_loss(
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
        let (d, n) = metres_between(p, h, unit);
        total += f64::from(n);
        if n > 0.0 {
            g[i] = [d[0] / n / unit, d[1] / n / unit, d[2] / n / unit];
        }
    }
    (total as f32, 0.0, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alpha_is_the_share_of_the_trajectory_loss() {
        assert_eq!(adaptive_alpha(1.0, 3.0), 0.25);
        assert_eq!(adaptive_alpha(0.0, 0.0), 0.5);
        assert_eq!(adaptive_alpha(2.0, 0.0), 1.0);
    }
}
