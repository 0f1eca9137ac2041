//! Criterion benches of the kernels on seeded inputs: joint recovery, processing, the fused
//! guidance loss and gradient, and the fused descent, for batches of 32 to 256 sequences of
//! 196 frames (HumanML3D's longest). `cargo bench -p ikmo-kin`.

#[path = "../tests/common/mod.rs"]
mod common;

use common::GuidanceInputs;
use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion, Throughput};
use ikmo_kin::{
    descend, features_from_joints, guidance_loss_grad, recover_joints, Descent, Objective,
    ProcessOptions, HUMANML3D,
};
use ndarray::{Array1, Array2, Array3, Array4};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

const FRAMES: usize = 196;
const BATCHES: [usize; 3] = [32, 128, 256];

/// Seeded inputs of one batch size: normalised features, statistics and controls (a
/// trajectory point every 4th frame, a keyframe every 40th, a few joints masked out).
fn inputs(batch: usize) -> GuidanceInputs {
    let (d, j) = (HUMANML3D.layout().dim, HUMANML3D.n_joints());
    let mut rng = Pcg64::seed_from_u64(batch as u64);
    let mut u = |lo: f32, hi: f32| rng.random_range(lo..hi);
    GuidanceInputs {
        z: Array3::from_shape_fn((batch, FRAMES, d), |_| u(-1.0, 1.0)),
        mean: Array1::from_shape_fn(d, |i| if i == 3 { 0.95 } else { 0.0 }),
        std: Array1::from_shape_fn(d, |i| if i < 3 { 0.01 } else { 0.05 }),
        traj: Array3::from_shape_fn((batch, FRAMES, 3), |_| u(-2.0, 2.0)),
        traj_mask: Array2::from_shape_fn((batch, FRAMES), |(_, t)| t % 4 == 0),
        pose: Array4::from_shape_fn((batch, FRAMES, j, 3), |_| u(-1.0, 1.0)),
        pose_mask: Array2::from_shape_fn((batch, FRAMES), |(_, t)| t % 40 == 20),
        joint_mask: Array3::from_shape_fn((batch, FRAMES, j), |(_, _, k)| k % 5 != 3),
    }
}

fn bench_recover_and_process(c: &mut Criterion) {
    let mut group = c.benchmark_group("recover_joints");
    for batch in BATCHES {
        let features = inputs(batch).features();
        group.throughput(Throughput::Elements((batch * FRAMES) as u64));
        group.bench_with_input(BenchmarkId::from_parameter(batch), &features, |b, f| {
            b.iter(|| recover_joints(f.view(), &HUMANML3D).unwrap());
        });
    }
    group.finish();
    let mut group = c.benchmark_group("features_from_joints");
    let opts = ProcessOptions::for_skeleton(&HUMANML3D);
    for batch in BATCHES {
        let joints = recover_joints(inputs(batch).features().view(), &HUMANML3D).unwrap();
        group.throughput(Throughput::Elements((batch * FRAMES) as u64));
        group.bench_with_input(BenchmarkId::from_parameter(batch), &joints, |b, j| {
            b.iter(|| features_from_joints(j.view(), &HUMANML3D, &opts).unwrap());
        });
    }
    group.finish();
}

fn bench_guidance(c: &mut Criterion) {
    let mut group = c.benchmark_group("guidance_loss_grad");
    for batch in BATCHES {
        let inputs = inputs(batch);
        group.throughput(Throughput::Elements((batch * FRAMES) as u64));
        for masked in [false, true] {
            let id = BenchmarkId::new(if masked { "joint_mask" } else { "all_joints" }, batch);
            group.bench_with_input(id, &inputs, |b, i| {
                let controls = i.controls(masked);
                b.iter(|| {
                    guidance_loss_grad(
                        i.z.view(),
                        i.mean.view(),
                        i.std.view(),
                        &controls,
                        &HUMANML3D,
                    )
                    .unwrap()
                });
            });
        }
    }
    group.finish();
    let mut group = c.benchmark_group("descend_10_iters");
    group.sample_size(10);
    for batch in BATCHES {
        let inputs = inputs(batch);
        let step = Array1::from_elem(batch, 0.1f32);
        group.throughput(Throughput::Elements((batch * FRAMES * 10) as u64));
        group.bench_with_input(BenchmarkId::from_parameter(batch), &inputs, |b, i| {
            let objective = Objective::Ikmo(i.controls(false));
            let descent = Descent {
                step: step.view(),
                precondition: None,
                iters: 10,
                anneal: true,
                smooth_frames: 2.0,
            };
            b.iter_batched_ref(
                || i.z.clone(),
                |z| {
                    descend(
                        z.view_mut(),
                        i.mean.view(),
                        i.std.view(),
                        &objective,
                        &HUMANML3D,
                        &descent,
                    )
                    .unwrap()
                },
                BatchSize::LargeInput,
            );
        });
    }
    group.finish();
}

criterion_group!(benches, bench_recover_and_process, bench_guidance);
criterion_main!(benches);
