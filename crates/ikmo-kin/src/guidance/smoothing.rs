//! Temporal smoothing of a descent step's update (see [`TemporalSmoothing`]).

/// Feature dims `0..3` of both layouts: the root's rotational and linear (x/z) velocity.
pub const ROOT_VELOCITY_DIMS: usize = 3;

/// Feature dim of the root height in both layouts; the joint positions follow it.
pub(super) const ROOT_HEIGHT_DIM: usize = 3;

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

    /// Which frames' joint positions get an update: the keyframes and the frames within
    /// reach of one (every other frame's sources have weight 0).
    #[must_use]
    pub fn local_support(&self) -> Vec<bool> {
        self.local
            .iter()
            .map(|&[(_, wa), (_, wb)]| wa != 0.0 || wb != 0.0)
            .collect()
    }

    /// Smooths `u` (`[T, width]` row-major) along time into `out`. With `rows` (a superset
    /// of [`Self::local_support`]), the frames it does not mark get only their root dims:
    /// their joint positions' update is zero.
    pub fn apply(&self, u: &[f32], width: usize, out: &mut [f32], rows: Option<&[bool]>) {
        let row = |t: usize| &u[t * width..(t + 1) * width];
        for ((t, dst), (height, local)) in out
            .chunks_exact_mut(width)
            .enumerate()
            .zip(self.height.iter().zip(&self.local))
        {
            dst[..ROOT_VELOCITY_DIMS].copy_from_slice(&row(t)[..ROOT_VELOCITY_DIMS]);
            let [(a, wa), (b, wb)] = *height;
            dst[ROOT_HEIGHT_DIM] = wa * row(a)[ROOT_HEIGHT_DIM] + wb * row(b)[ROOT_HEIGHT_DIM];
            if rows.is_some_and(|m| !m[t]) {
                continue;
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_keeps_controlled_frames_own_update_and_spreads_it_to_the_rest() {
        let (frames, width) = (21, 6);
        let u: Vec<f32> = (0..frames * width)
            .map(|i| (i as f32 * 0.37).sin())
            .collect();
        // Every frame controlled: nothing is mixed, the update passes through.
        let all = vec![true; frames];
        let mut out = vec![0.0; frames * width];
        TemporalSmoothing::new(3.0, &all, &all).apply(&u, width, &mut out, None);
        assert_eq!(out, u);
        // One keyframe at frame 10 with an update there only: it keeps it, and the frames
        // around it follow with the Gaussian's weight.
        let mut lone = vec![0.0; frames * width];
        lone[10 * width..11 * width].copy_from_slice(&[0.1, 0.2, 0.3, 1.0, 2.0, -1.0]);
        let marked: Vec<bool> = (0..frames).map(|t| t == 10).collect();
        TemporalSmoothing::new(3.0, &marked, &marked).apply(&lone, width, &mut out, None);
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
        TemporalSmoothing::new(3.0, &marked, &marked).apply(&u, width, &mut out, None);
        let g = |d: f32| (-d * d / 18.0).exp();
        for k in ROOT_HEIGHT_DIM..width {
            let expected = g(1.0) * 0.75 * u[10 * width + k] + g(3.0) * 0.25 * u[14 * width + k];
            assert!((out[11 * width + k] - expected).abs() < 1e-6);
        }
        assert!(out[..width].iter().skip(ROOT_HEIGHT_DIM).all(|&v| v == 0.0));
    }
}
