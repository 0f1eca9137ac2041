//! Helpers of the integration tests: a tolerance assertion and seeded synthetic motions
//! built by forward kinematics on a skeleton's own bones (so every length is known).

#![allow(dead_code)] // each test binary uses a different part

use ikmo_kin::{Controls, Skeleton};
use ndarray::{Array1, Array2, Array3, Array4};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// `assert_close!(a, b, tol)`: `|a − b| ≤ tol` for two numbers (compared in f64), or for every
/// pair of two equally long iterables of numbers, naming the worst index on failure. An
/// optional format string and arguments add context.
#[macro_export]
macro_rules! assert_close {
    ($a:expr, $b:expr, $tol:expr $(,)?) => {
        $crate::common::check_close(&$a, &$b, f64::from($tol), String::new)
    };
    ($a:expr, $b:expr, $tol:expr, $($ctx:tt)+) => {
        $crate::common::check_close(&$a, &$b, f64::from($tol), || format!($($ctx)+))
    };
}

/// What [`assert_close!`] compares: a number, or a collection of numbers in a fixed order.
pub trait Numbers {
    /// The values, as f64.
    fn values(&self) -> Vec<f64>;
}

macro_rules! scalar {
    ($($t:ty),*) => {$(
        impl Numbers for $t {
            fn values(&self) -> Vec<f64> {
                vec![f64::from(*self)]
            }
        }
    )*};
}
scalar!(f32, f64);

impl<T: Copy + Into<f64>> Numbers for [T] {
    fn values(&self) -> Vec<f64> {
        self.iter().map(|&v| v.into()).collect()
    }
}

impl<T: Copy + Into<f64>, const N: usize> Numbers for [T; N] {
    fn values(&self) -> Vec<f64> {
        self.as_slice().values()
    }
}

impl<T: Copy + Into<f64>> Numbers for Vec<T> {
    fn values(&self) -> Vec<f64> {
        self.as_slice().values()
    }
}

impl<T: Copy + Into<f64>, S: ndarray::Data<Elem = T>, D: ndarray::Dimension> Numbers
    for ndarray::ArrayBase<S, D>
{
    fn values(&self) -> Vec<f64> {
        self.iter().map(|&v| v.into()).collect()
    }
}

/// The body of [`assert_close!`].
#[track_caller]
pub fn check_close<A: Numbers + ?Sized, B: Numbers + ?Sized>(
    a: &A,
    b: &B,
    tol: f64,
    context: impl FnOnce() -> String,
) {
    let (a, b) = (a.values(), b.values());
    assert_eq!(a.len(), b.len(), "{}: lengths differ", context());
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .enumerate()
        .fold(
            (0, 0.0f64),
            |w, (i, d)| {
                if d > w.1 || d.is_nan() {
                    (i, d)
                } else {
                    w
                }
            },
        );
    assert!(
        worst.1 <= tol && a.iter().chain(&b).all(|v| !v.is_nan()),
        "{}: |{} - {}| = {} > {tol} at index {}",
        context(),
        a[worst.0],
        b[worst.0],
        worst.1,
        worst.0
    );
}

/// Rotation matrix of a rotation vector (Rodrigues).
fn rotation(v: [f64; 3]) -> [[f64; 3]; 3] {
    let theta = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if theta < 1e-12 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let k = [v[0] / theta, v[1] / theta, v[2] / theta];
    let (s, c) = theta.sin_cos();
    let t = 1.0 - c;
    [
        [
            c + k[0] * k[0] * t,
            k[0] * k[1] * t - k[2] * s,
            k[0] * k[2] * t + k[1] * s,
        ],
        [
            k[1] * k[0] * t + k[2] * s,
            c + k[1] * k[1] * t,
            k[1] * k[2] * t - k[0] * s,
        ],
        [
            k[2] * k[0] * t - k[1] * s,
            k[2] * k[1] * t + k[0] * s,
            c + k[2] * k[2] * t,
        ],
    ]
}

fn matmul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

fn apply(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
}

/// A plausible seeded motion `[T, J, 3]` in the skeleton's units on its target bones
/// (HumanML3D; KIT ships none, so its raw bone directions at 20 cm):
/// smooth sinusoidal joint rotations, a turning heading and a wandering root at hip height.
pub fn random_motion(skel: &Skeleton, frames: usize, seed: u64) -> Array3<f32> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let n = skel.n_joints();
    let unit = f64::from(skel.units_per_metre);
    // The target bones where the skeleton ships them, else its raw directions at 20 cm.
    let offsets: Vec<[f64; 3]> = match skel.target_offsets {
        Some(t) => t.iter().map(|o| o.map(f64::from)).collect(),
        None => skel
            .raw_offsets
            .iter()
            .map(|o| o.map(|v| f64::from(v) * 0.2 * unit))
            .collect(),
    };
    let waves: Vec<[(f64, f64, f64); 3]> = (0..n)
        .map(|_| {
            [0; 3].map(|_| {
                (
                    rng.random_range(0.5..2.0),
                    rng.random_range(0.0..std::f64::consts::TAU),
                    rng.random_range(0.05..0.4),
                )
            })
        })
        .collect();
    let (h0, turn) = (rng.random_range(-3.0..3.0), rng.random_range(-1.5..1.5));
    let mut root = [
        rng.random_range(-2.0..2.0),
        0.0,
        rng.random_range(-2.0..2.0),
    ];
    let mut out = Array3::zeros((frames, n, 3));
    for t in 0..frames {
        let s = t as f64 / frames.max(2) as f64;
        root[0] += rng.random_range(-0.02..0.02) + 0.01;
        root[2] += rng.random_range(-0.02..0.02) + 0.015;
        root[1] = 0.95 + 0.03 * (4.0 * std::f64::consts::PI * s).sin();
        let mut world = vec![[[0.0; 3]; 3]; n];
        let mut pos = vec![[0.0; 3]; n];
        for j in 0..n {
            let local = if j == 0 {
                rotation([0.0, h0 + turn * s, 0.0])
            } else {
                rotation(waves[j].map(|(f, p, a)| a * (std::f64::consts::TAU * f * s + p).sin()))
            };
            match skel.parents[j] {
                None => {
                    world[j] = local;
                    pos[j] = root.map(|v| v * unit);
                }
                Some(p) => {
                    world[j] = matmul(&world[p], &local);
                    let d = apply(&world[p], offsets[j]);
                    pos[j] = [0, 1, 2].map(|k| pos[p][k] + d[k]);
                }
            }
        }
        for j in 0..n {
            for k in 0..3 {
                out[[t, j, k]] = pos[j][k] as f32;
            }
        }
    }
    out
}

/// `count` seeded motions stacked into a batch `[B, T, J, 3]`.
pub fn random_batch(skel: &Skeleton, count: usize, frames: usize, seed: u64) -> Array4<f32> {
    let n = skel.n_joints();
    let mut out = Array4::zeros((count, frames, n, 3));
    for b in 0..count {
        out.index_axis_mut(ndarray::Axis(0), b)
            .assign(&random_motion(skel, frames, seed + b as u64));
    }
    out
}

/// What the guidance kernels take for one batch: normalised features `z` with the dataset's
/// statistics, and the arrays of its controls (each user fills them from its own seeds).
pub struct GuidanceInputs {
    pub z: Array3<f32>,
    pub mean: Array1<f32>,
    pub std: Array1<f32>,
    pub traj: Array3<f32>,
    pub traj_mask: Array2<bool>,
    pub pose: Array4<f32>,
    pub pose_mask: Array2<bool>,
    pub joint_mask: Array3<bool>,
}

impl GuidanceInputs {
    /// The controls, counting the joints of `joint_mask` where `masked`, else all of them.
    pub fn controls(&self, masked: bool) -> Controls<'_> {
        Controls {
            pose_joint_mask: masked.then(|| self.joint_mask.view()),
            ..Controls::new(
                self.traj.view(),
                self.traj_mask.view(),
                self.pose.view(),
                self.pose_mask.view(),
            )
        }
    }

    /// The features `z · std + mean`, for the kernels that take raw features.
    pub fn features(&self) -> Array3<f32> {
        &self.z * &self.std + &self.mean
    }
}
