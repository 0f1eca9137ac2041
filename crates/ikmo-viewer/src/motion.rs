//! A motion as the viewer holds it: global joint positions in metres, the skeleton's bones, and
//! the controls (target trajectory, keyframe poses) that produced it.

use std::path::{Path, PathBuf};

use glam::Vec3;

use crate::error::{Result, ViewerError};

/// Which skeleton a motion uses; sets the bone radii of the drawn body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkeletonKind {
    /// HumanML3D's 22 SMPL body joints.
    HumanMl3d,
    /// KIT-ML's 21 MMM joints.
    Kit,
    /// Any other hierarchy (BVH files).
    Custom,
}

/// Trajectory targets: where the pelvis was asked to be, at the frames that have a target.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// One target per frame (metres); meaningful only where `mask` is set.
    pub points: Vec<Vec3>,
    /// Frames with a target.
    pub mask: Vec<bool>,
}

/// Keyframe poses used as controls.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyPoses {
    /// `[T * J]` joint targets (metres), meaningful only at frames where `mask` is set.
    pub joints: Vec<Vec3>,
    /// Frames with a keyframe pose.
    pub mask: Vec<bool>,
}

/// One motion, ready to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// The file it came from.
    pub source: PathBuf,
    /// A short label (the file stem).
    pub label: String,
    /// The skeleton family.
    pub kind: SkeletonKind,
    /// Joint names, index = joint id.
    pub joint_names: Vec<String>,
    /// Parent of each joint (`None` for roots).
    pub parents: Vec<Option<usize>>,
    /// `[T * J]` global joint positions in metres, Y up.
    pub joints: Vec<Vec3>,
    /// Frame count `T`.
    pub n_frames: usize,
    /// Frames per second.
    pub fps: f32,
    /// The text prompt, when the file has one.
    pub text: String,
    /// Trajectory targets, when the file has any.
    pub traj: Option<Trajectory>,
    /// Keyframe pose targets, when the file has any.
    pub poses: Option<KeyPoses>,
}

impl Motion {
    /// Builds a motion and checks that every array agrees with the skeleton and is finite.
    ///
    /// # Errors
    /// [`ViewerError::Field`] naming the array and the first bad entry.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        source: &Path,
        kind: SkeletonKind,
        joint_names: Vec<String>,
        parents: Vec<Option<usize>>,
        joints: Vec<Vec3>,
        fps: f32,
        text: String,
        traj: Option<Trajectory>,
        poses: Option<KeyPoses>,
    ) -> Result<Self> {
        let n_joints = parents.len();
        if n_joints == 0 {
            return Err(ViewerError::field(source, "skeleton", "has no joints"));
        }
        if joint_names.len() != n_joints {
            return Err(ViewerError::field(
                source,
                "skeleton",
                format!("{} names for {} joints", joint_names.len(), n_joints),
            ));
        }
        for (j, p) in parents.iter().enumerate() {
            if let Some(p) = *p {
                if p >= j {
                    return Err(ViewerError::field(
                        source,
                        "skeleton",
                        format!(
                            "joint {j} has parent {p}; parents must come before their children"
                        ),
                    ));
                }
            }
        }
        if joints.is_empty() || !joints.len().is_multiple_of(n_joints) {
            return Err(ViewerError::field(
                source,
                "joints",
                format!(
                    "{} positions is not a whole number of {}-joint frames",
                    joints.len(),
                    n_joints
                ),
            ));
        }
        let n_frames = joints.len() / n_joints;
        if let Some(i) = joints.iter().position(|p| !p.is_finite()) {
            return Err(ViewerError::field(
                source,
                "joints",
                format!(
                    "non-finite value at frame {}, joint {}",
                    i / n_joints,
                    i % n_joints
                ),
            ));
        }
        if !(fps.is_finite() && fps > 0.0) {
            return Err(ViewerError::field(
                source,
                "fps",
                format!("must be a positive number, got {fps}"),
            ));
        }
        if let Some(t) = &traj {
            check_mask(source, "traj_mask", &t.mask, n_frames)?;
            if t.points.len() != n_frames {
                return Err(ViewerError::field(
                    source,
                    "traj",
                    format!("expected {n_frames} points, got {}", t.points.len()),
                ));
            }
            if let Some(f) = (0..n_frames).find(|&f| t.mask[f] && !t.points[f].is_finite()) {
                return Err(ViewerError::field(
                    source,
                    "traj",
                    format!("non-finite target at frame {f}"),
                ));
            }
        }
        if let Some(k) = &poses {
            check_mask(source, "pose_mask", &k.mask, n_frames)?;
            if k.joints.len() != n_frames * n_joints {
                return Err(ViewerError::field(
                    source,
                    "poses",
                    format!(
                        "expected [{n_frames}, {n_joints}, 3], got {} positions",
                        k.joints.len()
                    ),
                ));
            }
            for f in (0..n_frames).filter(|&f| k.mask[f]) {
                if let Some(j) = (0..n_joints).find(|&j| !k.joints[f * n_joints + j].is_finite()) {
                    return Err(ViewerError::field(
                        source,
                        "poses",
                        format!("non-finite target at frame {f}, joint {j}"),
                    ));
                }
            }
        }
        let label = source.file_stem().map_or_else(
            || "motion".to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        Ok(Self {
            source: source.to_path_buf(),
            label,
            kind,
            joint_names,
            parents,
            joints,
            n_frames,
            fps,
            text,
            traj,
            poses,
        })
    }

    /// Joint count `J`.
    #[must_use]
    pub fn n_joints(&self) -> usize {
        self.parents.len()
    }

    /// The joints of frame `t` (clamped to the last frame).
    #[must_use]
    pub fn frame(&self, t: usize) -> &[Vec3] {
        let t = t.min(self.n_frames - 1);
        let j = self.n_joints();
        &self.joints[t * j..(t + 1) * j]
    }

    /// The root (first joint) position at frame `t`.
    #[must_use]
    pub fn root(&self, t: usize) -> Vec3 {
        self.frame(t)[0]
    }

    /// Frames with a keyframe pose, in order.
    #[must_use]
    pub fn keyframes(&self) -> Vec<usize> {
        self.poses
            .as_ref()
            .map(|k| (0..self.n_frames).filter(|&f| k.mask[f]).collect())
            .unwrap_or_default()
    }

    /// The keyframe target pose at frame `t`, when there is one.
    #[must_use]
    pub fn key_pose(&self, t: usize) -> Option<&[Vec3]> {
        let k = self.poses.as_ref()?;
        let j = self.n_joints();
        (t < self.n_frames && k.mask[t]).then(|| &k.joints[t * j..(t + 1) * j])
    }

    /// The lowest joint height over the whole motion.
    #[must_use]
    pub fn min_height(&self) -> f32 {
        self.joints
            .iter()
            .map(|p| p.y)
            .fold(f32::INFINITY, f32::min)
    }

    /// The figure's height at frame 0 (highest minus lowest joint), used for unit sanity checks.
    #[must_use]
    pub fn figure_height(&self) -> f32 {
        let f = self.frame(0);
        let hi = f.iter().map(|p| p.y).fold(f32::NEG_INFINITY, f32::max);
        let lo = f.iter().map(|p| p.y).fold(f32::INFINITY, f32::min);
        hi - lo
    }

    /// Duration in seconds.
    #[must_use]
    pub fn duration(&self) -> f32 {
        self.n_frames as f32 / self.fps
    }
}

fn check_mask(source: &Path, name: &str, mask: &[bool], n_frames: usize) -> Result<()> {
    if mask.len() == n_frames {
        Ok(())
    } else {
        Err(ViewerError::field(
            source,
            name,
            format!(
                "expected {n_frames} entries (one per frame), got {}",
                mask.len()
            ),
        ))
    }
}
