//! Loading: numpy-written fixtures (see tests/fixtures/make_fixtures.py), features through
//! ikmo-kin, BVH forward kinematics against hand-computed positions, and clear errors.

mod common;

use std::path::PathBuf;

use glam::Vec3;
use ikmo_viewer::load::{self, bvh, LoadOptions};
use ikmo_viewer::motion::SkeletonKind;

fn fixture(name: &str) -> PathBuf {
    common::crate_dir().join("tests/fixtures").join(name)
}

/// The fixtures' formula: joints[t, j, k] = t/100 + j/10 + k.
fn formula(t: usize, j: usize) -> Vec3 {
    let base = t as f32 / 100.0 + j as f32 / 10.0;
    Vec3::new(base, base + 1.0, base + 2.0)
}

fn close(a: Vec3, b: Vec3) -> bool {
    (a - b).abs().max_element() < 1e-5
}

fn load(name: &str) -> ikmo_viewer::Result<load::Loaded> {
    load::load(&fixture(name), &LoadOptions::default())
}

#[test]
fn joints_npy_float32() {
    let m = load("joints22_f32.npy").unwrap().motion;
    assert_eq!((m.n_frames, m.n_joints()), (6, 22));
    assert_eq!(m.kind, SkeletonKind::HumanMl3d);
    assert_eq!(m.fps, 20.0);
    for t in 0..6 {
        for j in 0..22 {
            assert!(close(m.frame(t)[j], formula(t, j)), "t={t} j={j}");
        }
    }
}

#[test]
fn kit_joints_are_millimetres_and_float64_is_read() {
    let m = load("joints21_f64_mm.npy").unwrap().motion;
    assert_eq!(m.kind, SkeletonKind::Kit);
    assert_eq!(m.fps, 12.5);
    assert!(close(m.frame(4)[20], formula(4, 20)));
    // An explicit unit overrides the skeleton's.
    let opts = LoadOptions {
        units_per_metre: Some(1.0),
        ..LoadOptions::default()
    };
    let m = load::load(&fixture("joints21_f64_mm.npy"), &opts)
        .unwrap()
        .motion;
    assert!(close(m.frame(1)[2] / 1000.0, formula(1, 2)));
}

#[test]
fn batched_joints_squeeze() {
    let m = load("joints22_batch.npy").unwrap().motion;
    assert_eq!(m.n_frames, 4);
    assert!(close(m.frame(3)[21], formula(3, 21)));
}

#[test]
fn ikmo_npz_with_controls() {
    let m = load("motion.npz").unwrap().motion;
    assert_eq!((m.n_frames, m.n_joints()), (7, 22));
    assert_eq!(m.text, "a person waves \u{e0} la fran\u{e7}aise");
    assert_eq!(m.keyframes(), vec![2, 5]);
    let traj = m.traj.as_ref().unwrap();
    assert_eq!(traj.mask, vec![false, true, true, true, false, false, true]);
    assert!(close(traj.points[3], formula(3, 0)));
    assert!(close(m.key_pose(5).unwrap()[7], formula(5, 7) * 2.0));
    assert!(m.key_pose(4).is_none());
    assert!(close(m.frame(6)[9], formula(6, 9)));
}

#[test]
fn uncompressed_kit_npz() {
    let m = load("plain_kit.npz").unwrap().motion;
    assert_eq!(m.kind, SkeletonKind::Kit);
    assert!(m.traj.is_none() && m.poses.is_none());
    assert!(close(m.frame(2)[3], formula(2, 3)));
}

#[test]
fn features_go_through_ikmo_kin() {
    // Features of a motion standing still at 0.9 m: the pelvis must come back at that height.
    let skel = &ikmo_kin::HUMANML3D;
    let d = skel.layout().dim;
    let t = 5;
    let mut feats = vec![0.0f32; t * d];
    for f in 0..t {
        feats[f * d + 3] = 0.9;
        // Left hip 10 cm to the side of the pelvis (root-relative positions start at dim 4).
        feats[f * d + 4] = 0.1;
    }
    let dir = tempdir();
    let path = dir.join("feats.npy");
    write_npy_f32(&path, &[t, d], &feats);
    let m = load::load(&path, &LoadOptions::default()).unwrap().motion;
    assert_eq!((m.n_frames, m.n_joints()), (t, 22));
    let expected = ikmo_kin::recover_joints(
        ndarray::Array3::from_shape_vec((1, t, d), feats)
            .unwrap()
            .view(),
        skel,
    )
    .unwrap();
    for f in 0..t {
        for j in 0..22 {
            let e = Vec3::new(
                expected[[0, f, j, 0]],
                expected[[0, f, j, 1]],
                expected[[0, f, j, 2]],
            );
            assert!(close(m.frame(f)[j], e));
        }
        assert!((m.root(f).y - 0.9).abs() < 1e-6);
    }
}

fn tempdir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "ikmo-viewer-test-{}-{}",
        std::process::id(),
        rand_suffix()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn rand_suffix() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos()
}

/// A minimal npy writer for inputs the fixtures do not cover (format 1.0, little-endian f4).
fn write_npy_f32(path: &std::path::Path, shape: &[usize], data: &[f32]) {
    let dims: Vec<String> = shape.iter().map(ToString::to_string).collect();
    let shape_txt = if shape.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_txt}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(path, bytes).unwrap();
}

fn err(name: &str) -> String {
    load(name).map(|_| ()).unwrap_err().to_string()
}

#[test]
fn bad_files_are_named_errors() {
    let e = err("joints_24.npy");
    assert!(
        e.contains("joints_24.npy") && e.contains("24 joints"),
        "{e}"
    );
    let e = err("joints_fortran.npy");
    assert!(e.contains("Fortran"), "{e}");
    let e = err("object.npy");
    assert!(e.contains("unpickles"), "{e}");
    let e = err("no_joints.npz");
    assert!(e.contains("no 'joints'") && e.contains("something"), "{e}");
    let e = err("bad_mask.npz");
    assert!(e.contains("traj_mask") && e.contains("(7,)"), "{e}");
    let e = err("does_not_exist.npz");
    assert!(
        e.contains("does_not_exist.npz") && e.contains("no such file"),
        "{e}"
    );
}

#[test]
fn corrupt_inputs_do_not_panic() {
    let dir = tempdir();
    // Truncated archive and truncated array.
    let whole = std::fs::read(fixture("motion.npz")).unwrap();
    for cut in [10, whole.len() / 2, whole.len() - 30] {
        let p = dir.join(format!("cut{cut}.npz"));
        std::fs::write(&p, &whole[..cut]).unwrap();
        assert!(load::load(&p, &LoadOptions::default()).is_err());
    }
    let npy = std::fs::read(fixture("joints22_f32.npy")).unwrap();
    let p = dir.join("cut.npy");
    std::fs::write(&p, &npy[..npy.len() - 7]).unwrap();
    let e = load::load(&p, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut.npy"), "{e}");
    // A header that claims far more data than the file holds must not allocate it.
    let header_len = u16::from_le_bytes([npy[8], npy[9]]) as usize;
    let header = String::from_utf8_lossy(&npy[10..10 + header_len])
        .trim_end()
        .replace("(6, 22, 3)", "(9999999999, 22, 3)");
    assert!(header.contains("9999999999") && header.len() < header_len);
    let mut lie = npy[..10].to_vec();
    lie.extend_from_slice(format!("{header:<width$}\n", width = header_len - 1).as_bytes());
    lie.extend_from_slice(&npy[10 + header_len..]);
    let p = dir.join("lie.npy");
    std::fs::write(&p, &lie).unwrap();
    let e = load::load(&p, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("more than the"), "{e}");
    // NaN joints.
    let mut data: Vec<f32> = (0..3 * 22 * 3).map(|i| i as f32 * 0.01).collect();
    data[22 * 3 + 5 * 3 + 1] = f32::NAN;
    let p = dir.join("nan.npy");
    write_npy_f32(&p, &[3, 22, 3], &data);
    let e = load::load(&p, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("frame 1, joint 5"), "{e}");
    // Unknown format.
    let p = dir.join("notes.txt");
    std::fs::write(&p, "hello").unwrap();
    let e = load::load(&p, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown format"), "{e}");
    // Random bytes with each extension.
    for ext in ["npz", "npy", "bvh"] {
        let p = dir.join(format!("noise.{ext}"));
        std::fs::write(
            &p,
            [0x93u8, 0x4e, 0xff, 0x00, 0x13, 0x37, 0x50, 0x4b].repeat(40),
        )
        .unwrap();
        assert!(load::load(&p, &LoadOptions::default()).is_err(), "{ext}");
    }
}

const BVH: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0.0 0.0 0.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0.0 50.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0.0 30.0 0.0
    }
  }
  JOINT LeftUpLeg
  {
    OFFSET 10.0 0.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftLeg
    {
      OFFSET 0.0 -90.0 0.0
      CHANNELS 3 Zrotation Xrotation Yrotation
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
0 95 0  0 0 0   0 0 0   0 0 0   0 0 0
10 95 0  0 90 0   90 0 0   0 0 0   0 0 0
";

#[test]
fn bvh_forward_kinematics() {
    let b = bvh::parse(BVH, std::path::Path::new("t.bvh")).unwrap();
    assert_eq!(
        b.names,
        ["Hips", "Spine", "Spine_end", "LeftUpLeg", "LeftLeg"]
    );
    assert_eq!(b.parents, [None, Some(0), Some(1), Some(0), Some(3)]);
    assert_eq!(b.n_frames, 2);
    let at = |f: usize, j: usize| b.positions[f * 5 + j];
    // Rest frame.
    assert!(close(at(0, 0), Vec3::new(0.0, 95.0, 0.0)));
    assert!(close(at(0, 2), Vec3::new(0.0, 175.0, 0.0)));
    assert!(close(at(0, 4), Vec3::new(10.0, 5.0, 0.0)));
    // Frame 1: root moved 10 in x and turned 90 degrees about X (Y goes to Z);
    // the spine bends 90 degrees about Z on top of that (Y goes to -X, then X stays X).
    assert!(close(at(1, 0), Vec3::new(10.0, 95.0, 0.0)));
    assert!(
        close(at(1, 1), Vec3::new(10.0, 95.0, 50.0)),
        "{:?}",
        at(1, 1)
    );
    assert!(
        close(at(1, 2), Vec3::new(-20.0, 95.0, 50.0)),
        "{:?}",
        at(1, 2)
    );
    assert!(
        close(at(1, 4), Vec3::new(20.0, 95.0, -90.0)),
        "{:?}",
        at(1, 4)
    );
}

#[test]
fn bvh_units_are_guessed_and_named() {
    let dir = tempdir();
    let p = dir.join("walk.bvh");
    std::fs::write(&p, BVH).unwrap();
    let loaded = load::load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(loaded.motion.fps, 25.0);
    assert!(
        loaded.notes.iter().any(|n| n.contains("centimetres")),
        "{:?}",
        loaded.notes
    );
    assert!(close(loaded.motion.frame(0)[2], Vec3::new(0.0, 1.75, 0.0)));
    assert_eq!(loaded.motion.kind, SkeletonKind::Custom);
}

#[test]
fn bad_bvh_reports_the_line() {
    let p = std::path::Path::new("bad.bvh");
    let broken = BVH.replace(
        "CHANNELS 3 Zrotation Xrotation Yrotation\n    End",
        "CHANNELS 3 Zrotation Xrotation Wobble\n    End",
    );
    let e = bvh::parse(&broken, p).unwrap_err().to_string();
    assert!(e.contains("line 9") && e.contains("Wobble"), "{e}");
    let short = BVH.replace("0 0 0   0 0 0\n10", "0 0 0\n10");
    let e = bvh::parse(&short, p).unwrap_err().to_string();
    assert!(e.contains("values expected"), "{e}");
    let e = bvh::parse("HIERARCHY\nROOT", p).unwrap_err().to_string();
    assert!(e.contains("end of file"), "{e}");
    let e = bvh::parse("hello", p).unwrap_err().to_string();
    assert!(e.contains("not a BVH"), "{e}");
    // Absurd nesting is refused, not a stack overflow.
    let mut deep = String::from("HIERARCHY\nROOT r {\nOFFSET 0 0 0\n");
    for i in 0..5000 {
        deep.push_str(&format!("JOINT j{i} {{\nOFFSET 0 1 0\n"));
    }
    let e = bvh::parse(&deep, p).unwrap_err().to_string();
    assert!(e.contains("nested deeper"), "{e}");
}
