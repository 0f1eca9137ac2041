//! Opening motion files: ikmo `.npz`, joints or features `.npy`, and BVH.
//!
//! | input | shape | skeleton |
//! |---|---|---|
//! | `.npz` from `ikmo generate` | `joints [T,J,3]` (+ controls) | its `skeleton` key, else from `J` |
//! | `.npy` joints | `[T,22,3]`, `[T,21,3]` (or `[1,T,J,3]`) | HumanML3D / KIT (or `--skeleton`) |
//! | `.npy` features | `[T,263]`, `[T,251]` (de-normalised) | HumanML3D / KIT, joints through `ikmo-kin` |
//! | `.bvh` | any hierarchy | its own; units guessed from the figure's height unless given |

pub mod bvh;
pub mod npy;

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use glam::Vec3;
use ikmo_kin::Skeleton;

use crate::error::{Result, ViewerError};
use crate::motion::{KeyPoses, Motion, SkeletonKind, Trajectory};
use npy::{shape_text, Array};

/// How to interpret files whose contents leave something open.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadOptions {
    /// Length units per metre of the file (1 = metres, 100 = cm, 1000 = mm). `None`: the
    /// skeleton's own (KIT is millimetres), or for BVH a guess from the figure's height.
    pub units_per_metre: Option<f32>,
    /// Skeleton name for `.npy` inputs (`humanml3d`, `kit`); `None`: from the array's shape.
    pub skeleton: Option<String>,
    /// Frame rate override.
    pub fps: Option<f32>,
}

/// A loaded motion and the notes worth telling the user (assumed units and the like).
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The motion.
    pub motion: Motion,
    /// Assumptions made while loading, one sentence each.
    pub notes: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Npz,
    Npy,
    Bvh,
}

fn detect(path: &Path) -> Result<Format> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    match ext.as_str() {
        "npz" => return Ok(Format::Npz),
        "npy" => return Ok(Format::Npy),
        "bvh" => return Ok(Format::Bvh),
        _ => {}
    }
    let mut head = [0u8; 9];
    let mut file = std::fs::File::open(path).map_err(|e| ViewerError::io(path, e))?;
    let n = file.read(&mut head).map_err(|e| ViewerError::io(path, e))?;
    let head = &head[..n];
    if head.starts_with(b"PK\x03\x04") {
        Ok(Format::Npz)
    } else if head.starts_with(b"\x93NUMPY") {
        Ok(Format::Npy)
    } else if head.eq_ignore_ascii_case(b"HIERARCHY") {
        Ok(Format::Bvh)
    } else {
        Err(ViewerError::format(
            path,
            "unknown format; the viewer reads ikmo .npz, joints or features .npy, and .bvh files",
        ))
    }
}

/// Loads one motion file.
///
/// # Errors
/// [`ViewerError`] naming the file and the field at fault.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Loaded> {
    if !path.exists() {
        return Err(ViewerError::io(
            path,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such file"),
        ));
    }
    if path.is_dir() {
        return Err(ViewerError::format(
            path,
            "is a directory, not a motion file",
        ));
    }
    if let Some(u) = opts.units_per_metre {
        if !(u.is_finite() && u > 0.0) {
            return Err(ViewerError::usage(
                "--units-per-metre",
                format!("must be positive, got {u}"),
            ));
        }
    }
    if let Some(f) = opts.fps {
        if !(f.is_finite() && f > 0.0) {
            return Err(ViewerError::usage(
                "--fps",
                format!("must be positive, got {f}"),
            ));
        }
    }
    let mut notes = Vec::new();
    let motion = match detect(path)? {
        Format::Npz => from_npz(path, &npy::read_npz(path)?, opts)?,
        Format::Npy => from_npy(path, &npy::read_npy(path)?, opts)?,
        Format::Bvh => from_bvh(path, &bvh::read(path)?, opts, &mut notes)?,
    };
    let h = motion.figure_height();
    if !(0.3..=3.5).contains(&h) {
        notes.push(format!(
            "{}: the figure is {h:.3} m tall at frame 0 after unit conversion; if that is wrong, \
             pass --units-per-metre (features must be de-normalised)",
            path.display()
        ));
    }
    Ok(Loaded { motion, notes })
}

fn skeleton_by_name(path: &Path, name: &str) -> Result<&'static Skeleton> {
    Skeleton::from_name(name).map_err(|e| ViewerError::field(path, "skeleton", e.to_string()))
}

fn kind_of(skel: &Skeleton) -> SkeletonKind {
    if skel.name == "kit" {
        SkeletonKind::Kit
    } else {
        SkeletonKind::HumanMl3d
    }
}

fn names_of(skel: &Skeleton) -> Vec<String> {
    skel.joint_names.iter().map(|s| (*s).to_string()).collect()
}

fn to_points(v: &[f32], scale: f32) -> Vec<Vec3> {
    v.chunks_exact(3)
        .map(|c| Vec3::new(c[0], c[1], c[2]) * scale)
        .collect()
}

/// Joints of a `[T, D]` feature array, through `ikmo-kin`.
fn recover(path: &Path, field: &str, feats: &[f32], t: usize, skel: &Skeleton) -> Result<Vec<f32>> {
    let d = skel.layout().dim;
    let arr = ndarray::Array3::from_shape_vec((1, t, d), feats.to_vec())
        .map_err(|e| ViewerError::field(path, field, e.to_string()))?;
    let joints = ikmo_kin::recover_joints(arr.view(), skel)
        .map_err(|e| ViewerError::field(path, field, e.to_string()))?;
    Ok(joints.iter().copied().collect())
}

/// The skeleton of a `[T, J, 3]` joints array, given or from `J`.
fn skeleton_for_joints(
    path: &Path,
    field: &str,
    j: usize,
    opts: &LoadOptions,
) -> Result<&'static Skeleton> {
    let skel = match &opts.skeleton {
        Some(name) => skeleton_by_name(path, name)?,
        None => Skeleton::from_joint_count("joints", j).map_err(|_| {
            ViewerError::field(
                path,
                field,
                format!("{j} joints; expected 22 (HumanML3D) or 21 (KIT), or a BVH file for other skeletons"),
            )
        })?,
    };
    if skel.n_joints() != j {
        return Err(ViewerError::field(
            path,
            field,
            format!(
                "{j} joints, but the {} skeleton has {}",
                skel.name,
                skel.n_joints()
            ),
        ));
    }
    Ok(skel)
}

fn float_array(path: &Path, name: &str, a: &Array) -> Result<Vec<f32>> {
    a.as_f32()
        .ok_or_else(|| ViewerError::field(path, name, "expected numbers, found strings"))
}

fn from_npy(path: &Path, a: &Array, opts: &LoadOptions) -> Result<Motion> {
    let values = float_array(path, "array", a)?;
    let (t, joints, skel) = match *a.shape.as_slice() {
        [t, j, 3] => (t, values, skeleton_for_joints(path, "array", j, opts)?),
        [1, t, j, 3] => (t, values, skeleton_for_joints(path, "array", j, opts)?),
        [t, d] => {
            let skel = match &opts.skeleton {
                Some(name) => skeleton_by_name(path, name)?,
                None => [&ikmo_kin::HUMANML3D, &ikmo_kin::KIT]
                    .into_iter()
                    .find(|s| s.layout().dim == d)
                    .ok_or_else(|| {
                        ViewerError::field(
                            path,
                            "array",
                            format!(
                                "shape {}: expected joints [T, 22|21, 3] or features [T, 263|251]",
                                a.shape_text()
                            ),
                        )
                    })?,
            };
            if skel.layout().dim != d {
                return Err(ViewerError::field(
                    path,
                    "array",
                    format!(
                        "{d} feature dims, but {} features have {}",
                        skel.name,
                        skel.layout().dim
                    ),
                ));
            }
            (t, recover(path, "array", &values, t, skel)?, skel)
        }
        _ => {
            return Err(ViewerError::field(
                path,
                "array",
                format!(
                    "shape {}: expected joints [T, 22|21, 3] or features [T, 263|251]",
                    a.shape_text()
                ),
            ))
        }
    };
    if t == 0 {
        return Err(ViewerError::field(
            path,
            "array",
            "the motion has no frames",
        ));
    }
    let scale = 1.0 / opts.units_per_metre.unwrap_or(skel.units_per_metre);
    Motion::new(
        path,
        kind_of(skel),
        names_of(skel),
        skel.parents.to_vec(),
        to_points(&joints, scale),
        opts.fps.unwrap_or(skel.fps),
        String::new(),
        None,
        None,
    )
}

fn from_npz(path: &Path, z: &BTreeMap<String, Array>, opts: &LoadOptions) -> Result<Motion> {
    let keys = || z.keys().cloned().collect::<Vec<_>>().join(", ");
    let skel_name = match z.get("skeleton") {
        Some(a) => Some(
            a.as_str()
                .ok_or_else(|| ViewerError::field(path, "skeleton", "expected a string"))?
                .to_string(),
        ),
        None => None,
    };
    let skel_name = opts.skeleton.clone().or(skel_name);
    let (t, joints, skel) = if let Some(a) = z.get("joints") {
        let &[t, j, 3] = a.shape.as_slice() else {
            return Err(ViewerError::field(
                path,
                "joints",
                format!("expected [T, J, 3], got {}", a.shape_text()),
            ));
        };
        let skel = match &skel_name {
            Some(n) => skeleton_by_name(path, n)?,
            None => skeleton_for_joints(path, "joints", j, opts)?,
        };
        if skel.n_joints() != j {
            return Err(ViewerError::field(
                path,
                "joints",
                format!(
                    "{j} joints, but the file's skeleton {:?} has {}",
                    skel.name,
                    skel.n_joints()
                ),
            ));
        }
        (t, float_array(path, "joints", a)?, skel)
    } else if let Some(a) = z.get("features") {
        let &[t, d] = a.shape.as_slice() else {
            return Err(ViewerError::field(
                path,
                "features",
                format!("expected [T, D], got {}", a.shape_text()),
            ));
        };
        let skel = match &skel_name {
            Some(n) => skeleton_by_name(path, n)?,
            None => {
                return Err(ViewerError::field(
                    path,
                    "skeleton",
                    "the file has features but no joints and no skeleton name",
                ))
            }
        };
        if skel.layout().dim != d {
            return Err(ViewerError::field(
                path,
                "features",
                format!(
                    "{d} dims, but {} features have {}",
                    skel.name,
                    skel.layout().dim
                ),
            ));
        }
        let f = float_array(path, "features", a)?;
        (t, recover(path, "features", &f, t, skel)?, skel)
    } else {
        return Err(ViewerError::format(
            path,
            format!(
                "not an ikmo motion file (no 'joints' or 'features' array; keys: {})",
                keys()
            ),
        ));
    };
    if t == 0 {
        return Err(ViewerError::field(
            path,
            "joints",
            "the motion has no frames",
        ));
    }
    let j = skel.n_joints();
    let scale = 1.0 / opts.units_per_metre.unwrap_or(skel.units_per_metre);

    let mask_of = |name: &str| -> Result<Option<Vec<bool>>> {
        match z.get(name) {
            None => Ok(None),
            Some(a) => {
                if a.shape != [t] {
                    return Err(ViewerError::field(
                        path,
                        name,
                        format!("expected ({t},), got {}", a.shape_text()),
                    ));
                }
                a.as_mask().map(Some).ok_or_else(|| {
                    ViewerError::field(path, name, "expected booleans, found strings")
                })
            }
        }
    };
    let traj = match z.get("traj") {
        None => None,
        Some(a) => {
            if a.shape != [t, 3] {
                return Err(ViewerError::field(
                    path,
                    "traj",
                    format!("expected ({t}, 3), got {}", a.shape_text()),
                ));
            }
            let points = to_points(&float_array(path, "traj", a)?, scale);
            let mask = mask_of("traj_mask")?.unwrap_or_else(|| vec![true; t]);
            mask.iter()
                .any(|&m| m)
                .then_some(Trajectory { points, mask })
        }
    };
    let poses = match z.get("poses") {
        None => None,
        Some(a) => {
            if a.shape != [t, j, 3] {
                return Err(ViewerError::field(
                    path,
                    "poses",
                    format!(
                        "expected {}, got {}",
                        shape_text(&[t, j, 3]),
                        a.shape_text()
                    ),
                ));
            }
            let joints = to_points(&float_array(path, "poses", a)?, scale);
            let mask = mask_of("pose_mask")?.unwrap_or_else(|| vec![true; t]);
            mask.iter().any(|&m| m).then_some(KeyPoses { joints, mask })
        }
    };
    let fps = match (opts.fps, z.get("fps")) {
        (Some(f), _) => f,
        (None, Some(a)) => a.as_scalar().ok_or_else(|| {
            ViewerError::field(
                path,
                "fps",
                format!("expected a number, got shape {}", a.shape_text()),
            )
        })?,
        (None, None) => skel.fps,
    };
    let text = z
        .get("text")
        .and_then(Array::as_str)
        .unwrap_or_default()
        .to_string();
    Motion::new(
        path,
        kind_of(skel),
        names_of(skel),
        skel.parents.to_vec(),
        to_points(&joints, scale),
        fps,
        text,
        traj,
        poses,
    )
}

fn from_bvh(
    path: &Path,
    b: &bvh::Bvh,
    opts: &LoadOptions,
    notes: &mut Vec<String>,
) -> Result<Motion> {
    let units = match opts.units_per_metre {
        Some(u) => u,
        None => {
            let j = b.names.len();
            let f0 = &b.positions[..j];
            let hi = f0.iter().map(|p| p.y).fold(f32::NEG_INFINITY, f32::max);
            let lo = f0.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
            let h = hi - lo;
            let (u, word) = if (30.0..400.0).contains(&h) {
                (100.0, "centimetres")
            } else if (400.0..4000.0).contains(&h) {
                (1000.0, "millimetres")
            } else if (12.0..30.0).contains(&h) {
                (100.0 / 2.54, "inches")
            } else {
                (1.0, "metres")
            };
            if u != 1.0 {
                notes.push(format!(
                    "{}: assuming the BVH is in {word} (the figure is {h:.1} units tall); \
                     pass --units-per-metre to override",
                    path.display()
                ));
            }
            u
        }
    };
    let scale = 1.0 / units;
    // Joints whose names match a known skeleton get its body proportions.
    let real: Vec<&str> = b
        .names
        .iter()
        .zip(&b.end_sites)
        .filter(|(_, e)| !**e)
        .map(|(n, _)| n.as_str())
        .collect();
    // Named like a known skeleton (in any order, as exporters walk the hierarchy depth
    // first): draw it with that skeleton's proportions.
    let mut names: Vec<String> = real.iter().map(|s| s.to_ascii_lowercase()).collect();
    names.sort_unstable();
    let same = |skel: &Skeleton| {
        let mut want: Vec<&str> = skel.joint_names.to_vec();
        want.sort_unstable();
        names.iter().map(String::as_str).eq(want)
    };
    let kind = if same(&ikmo_kin::HUMANML3D) {
        SkeletonKind::HumanMl3d
    } else if same(&ikmo_kin::KIT) {
        SkeletonKind::Kit
    } else {
        SkeletonKind::Custom
    };
    Motion::new(
        path,
        kind,
        b.names.clone(),
        b.parents.clone(),
        b.positions.iter().map(|p| *p * scale).collect(),
        opts.fps.unwrap_or(1.0 / b.frame_time),
        String::new(),
        None,
        None,
    )
}
