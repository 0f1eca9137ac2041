//! Deterministic test motions: a procedural walk of the HumanML3D target skeleton along an arc,
//! so golden images need no data files.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use glam::{Quat, Vec3};
use ikmo_viewer::motion::{KeyPoses, Motion, SkeletonKind, Trajectory};

/// Rest pose of the HumanML3D target skeleton (metres; arms hang down), with the head bone
/// turned up (HumanML3D's rest direction for it points forward).
pub fn rest_pose() -> Vec<Vec3> {
    let skel = &ikmo_kin::HUMANML3D;
    let offsets = skel.target_offsets.expect("HumanML3D ships target offsets");
    let mut j = vec![Vec3::ZERO; skel.n_joints()];
    for (i, p) in skel.parents.iter().enumerate() {
        if let Some(p) = *p {
            j[i] = j[p] + Vec3::from(offsets[i]);
        }
    }
    let len = Vec3::from(offsets[15]).length();
    j[15] = j[12] + Vec3::new(0.0, 0.9, 0.3).normalize() * len;
    j
}

fn rotate_chain(joints: &mut [Vec3], chain: &[usize], pivot: usize, q: Quat) {
    let c = joints[pivot];
    for &k in chain {
        joints[k] = c + q * (joints[k] - c);
    }
}

/// `frames` frames of walking along an arc (radius `radius` metres; 0 = straight line).
pub fn walk(frames: usize, radius: f32) -> Vec<Vec3> {
    let rest = rest_pose();
    let lowest = rest.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
    let mut out = Vec::with_capacity(frames * rest.len());
    let speed = 1.1 / 20.0; // metres per frame at 20 fps
    for t in 0..frames {
        let phase = t as f32 / 20.0 * std::f32::consts::TAU * 0.9;
        let mut j: Vec<Vec3> = rest.iter().map(|p| *p - Vec3::Y * lowest).collect();
        // Arms swing against the legs, slightly away from the body.
        let swing = 0.45 * phase.sin();
        rotate_chain(
            &mut j,
            &[18, 20],
            16,
            Quat::from_rotation_x(swing) * Quat::from_rotation_z(0.15),
        );
        rotate_chain(
            &mut j,
            &[19, 21],
            17,
            Quat::from_rotation_x(-swing) * Quat::from_rotation_z(-0.15),
        );
        rotate_chain(&mut j, &[20], 18, Quat::from_rotation_x(-0.4));
        rotate_chain(&mut j, &[21], 19, Quat::from_rotation_x(-0.4));
        // Legs: thigh swing and knee bend.
        for (hip, knee, ankle, foot, s) in [(1, 4, 7, 10, 1.0f32), (2, 5, 8, 11, -1.0)] {
            let a = 0.45 * s * phase.sin();
            rotate_chain(&mut j, &[knee, ankle, foot], hip, Quat::from_rotation_x(-a));
            let bend = 0.6 * (0.5 + 0.5 * (phase * s + 1.2).sin());
            rotate_chain(&mut j, &[ankle, foot], knee, Quat::from_rotation_x(bend));
        }
        // Place the body on the path, facing along it.
        let s = t as f32 * speed;
        let (pos, heading) = if radius > 0.0 {
            let th = s / radius;
            (
                Vec3::new(radius * th.sin(), 0.0, radius * (1.0 - th.cos())),
                th,
            )
        } else {
            (Vec3::new(0.0, 0.0, s), 0.0)
        };
        let bob = 0.02 * (2.0 * phase).cos();
        let q = Quat::from_rotation_y(heading);
        out.extend(j.iter().map(|p| pos + q * *p + Vec3::Y * bob));
    }
    // Feet on the floor.
    let lowest = out.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
    out.iter_mut().for_each(|p| p.y -= lowest);
    out
}

/// A walk with a trajectory target on every frame (the root's path, shifted 5 cm) and
/// keyframe poses at `keys`.
pub fn controlled_walk(frames: usize, radius: f32, keys: &[usize]) -> Motion {
    let skel = &ikmo_kin::HUMANML3D;
    let joints = walk(frames, radius);
    let j = skel.n_joints();
    let traj = Trajectory {
        points: (0..frames)
            .map(|t| joints[t * j] + Vec3::new(0.05, 0.0, 0.0))
            .collect(),
        mask: vec![true; frames],
    };
    let mut mask = vec![false; frames];
    for &k in keys {
        mask[k] = true;
    }
    let poses = KeyPoses {
        joints: joints.clone(),
        mask,
    };
    Motion::new(
        Path::new("walk.npz"),
        SkeletonKind::HumanMl3d,
        skel.joint_names.iter().map(|s| (*s).to_string()).collect(),
        skel.parents.to_vec(),
        joints,
        20.0,
        "a person walks along a curve".into(),
        Some(traj),
        Some(poses),
    )
    .expect("valid motion")
}

/// This crate's directory.
pub fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}
