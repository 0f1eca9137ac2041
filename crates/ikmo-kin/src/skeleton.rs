//! Skeleton tables of the two datasets the field uses, in one place.
//!
//! Python reads these through `ikmo._kin.skeleton_table`, so nothing here is typed twice.

use crate::error::KinError;

/// A kinematic skeleton as HumanML3D's `paramUtil` defines it, plus the facts the feature
/// representation and the metrics need (feet, facing joints, units, frame rate).
#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    /// Short name, `"humanml3d"` or `"kit"`.
    pub name: &'static str,
    /// Joint names, index = joint id.
    pub joint_names: &'static [&'static str],
    /// Parent of each joint; the root's parent is `None`.
    pub parents: &'static [Option<usize>],
    /// Unit direction of each bone in the rest pose (HumanML3D's `raw_offsets`).
    pub raw_offsets: &'static [[f32; 3]],
    /// Kinematic chains, each starting at an already-placed joint (HumanML3D's `kinematic_chain`).
    pub chains: &'static [&'static [usize]],
    /// Left foot joints (ankle, toe) used for foot contacts.
    pub feet_left: [usize; 2],
    /// Right foot joints (ankle, toe) used for foot contacts.
    pub feet_right: [usize; 2],
    /// `[right hip, left hip, right shoulder, left shoulder]`, used to find the facing direction.
    pub face_joints: [usize; 4],
    /// The two lower-leg joints whose bone lengths set the retargeting scale.
    pub lower_legs: [usize; 2],
    /// The joints whose horizontal speed the foot-skating metric watches (GMD/OmniControl).
    pub skating_feet: [usize; 2],
    /// Length units per metre: 1 for HumanML3D (metres), 1000 for KIT (millimetres).
    pub units_per_metre: f32,
    /// Frame rate of the processed dataset.
    pub fps: f32,
    /// Longest sequence the dataset uses, in frames.
    pub max_frames: usize,
    /// Bone offsets of the retargeting target skeleton, when one ships with ikmo.
    pub target_offsets: Option<&'static [[f32; 3]]>,
    /// Squared per-frame foot displacement below which a foot counts as in contact.
    pub contact_threshold: f32,
}

/// Where each group of values sits in a feature vector of a skeleton with `J` joints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeatureLayout {
    /// Joint count `J`.
    pub n_joints: usize,
    /// Root y-rotation velocity (1 value).
    pub root_rot_vel: usize,
    /// Root linear xz velocity in the root frame (2 values).
    pub root_lin_vel: usize,
    /// Root height (1 value).
    pub root_height: usize,
    /// Root-relative joint positions of joints `1..J` (`3(J-1)` values).
    pub ric: usize,
    /// 6D rotations of joints `1..J` (`6(J-1)` values).
    pub rot: usize,
    /// Local joint velocities of all joints (`3J` values).
    pub local_vel: usize,
    /// Foot contacts (4 values: left ankle, left toe, right ankle, right toe).
    pub contacts: usize,
    /// Total width, 263 for 22 joints and 251 for 21.
    pub dim: usize,
}

impl FeatureLayout {
    /// The layout of a skeleton with `n_joints` joints.
    #[must_use]
    pub const fn for_joints(n_joints: usize) -> Self {
        let ric = 4;
        let rot = ric + 3 * (n_joints - 1);
        let local_vel = rot + 6 * (n_joints - 1);
        let contacts = local_vel + 3 * n_joints;
        Self {
            n_joints,
            root_rot_vel: 0,
            root_lin_vel: 1,
            root_height: 3,
            ric,
            rot,
            local_vel,
            contacts,
            dim: contacts + 4,
        }
    }

    /// Number of leading dims that move joint positions (rotation velocity, root velocity,
    /// root height and the root-relative positions); the rest never change `recover_joints`.
    #[must_use]
    pub const fn position_dims(&self) -> usize {
        self.rot
    }
}

const HUMANML3D_NAMES: [&str; 22] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
];

const HUMANML3D_PARENTS: [Option<usize>; 22] = [
    None,
    Some(0),
    Some(0),
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(4),
    Some(5),
    Some(6),
    Some(7),
    Some(8),
    Some(9),
    Some(9),
    Some(9),
    Some(12),
    Some(13),
    Some(14),
    Some(16),
    Some(17),
    Some(18),
    Some(19),
];

const HUMANML3D_RAW_OFFSETS: [[f32; 3]; 22] = [
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, 1.0],
    [0.0, 1.0, 0.0],
    [1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
];

const HUMANML3D_CHAINS: [&[usize]; 5] = [
    &[0, 2, 5, 8, 11],
    &[0, 1, 4, 7, 10],
    &[0, 3, 6, 9, 12, 15],
    &[9, 14, 17, 19, 21],
    &[9, 13, 16, 18, 20],
];

/// Bone offsets of HumanML3D motion 012314, frame 0 (`new_joints/012314.npy`): the target
/// skeleton every motion is retargeted to (raw direction times bone length, metres).
const HUMANML3D_TARGET_OFFSETS: [[f32; 3]; 22] = [
    [0.0, 0.0, 0.0],
    [0.10307395, 0.0, 0.0],
    [-0.10988335, 0.0, 0.0],
    [0.0, 0.13156825, 0.0],
    [0.0, -0.39362314, 0.0],
    [0.0, -0.39018813, 0.0],
    [0.0, 0.14319026, 0.0],
    [0.0, -0.43243298, 0.0],
    [0.0, -0.42564332, 0.0],
    [0.0, 0.05736471, 0.0],
    [0.0, 0.0, 0.14338174],
    [0.0, 0.0, 0.14941867],
    [0.0, 0.21936, 0.0],
    [0.13748683, 0.0, 0.0],
    [-0.14338283, 0.0, 0.0],
    [0.0, 0.0, 0.10303927],
    [0.0, -0.13161398, 0.0],
    [0.0, -0.12298431, 0.0],
    [0.0, -0.25683984, 0.0],
    [0.0, -0.26309186, 0.0],
    [0.0, -0.26601186, 0.0],
    [0.0, -0.2698763, 0.0],
];

const KIT_NAMES: [&str; 21] = [
    "root",
    "pelvis",
    "thorax",
    "lower_neck",
    "head",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_metatarsal",
    "right_toe",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_metatarsal",
    "left_toe",
];

const KIT_PARENTS: [Option<usize>; 21] = [
    None,
    Some(0),
    Some(1),
    Some(2),
    Some(3),
    Some(3),
    Some(5),
    Some(6),
    Some(3),
    Some(8),
    Some(9),
    Some(0),
    Some(11),
    Some(12),
    Some(13),
    Some(14),
    Some(0),
    Some(16),
    Some(17),
    Some(18),
    Some(19),
];

const KIT_RAW_OFFSETS: [[f32; 3]; 21] = [
    [0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [1.0, 0.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [1.0, 0.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, 1.0],
    [-1.0, 0.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, -1.0, 0.0],
    [0.0, 0.0, 1.0],
    [0.0, 0.0, 1.0],
];

const KIT_CHAINS: [&[usize]; 5] = [
    &[0, 11, 12, 13, 14, 15],
    &[0, 16, 17, 18, 19, 20],
    &[0, 1, 2, 3, 4],
    &[3, 5, 6, 7],
    &[3, 8, 9, 10],
];

/// HumanML3D: 22 SMPL body joints, metres, Y up, facing +Z, 20 fps, 263-dim features.
pub static HUMANML3D: Skeleton = Skeleton {
    name: "humanml3d",
    joint_names: &HUMANML3D_NAMES,
    parents: &HUMANML3D_PARENTS,
    raw_offsets: &HUMANML3D_RAW_OFFSETS,
    chains: &HUMANML3D_CHAINS,
    feet_left: [7, 10],
    feet_right: [8, 11],
    face_joints: [2, 1, 17, 16],
    lower_legs: [5, 8],
    skating_feet: [10, 11],
    units_per_metre: 1.0,
    fps: 20.0,
    max_frames: 196,
    target_offsets: Some(&HUMANML3D_TARGET_OFFSETS),
    contact_threshold: 0.002,
};

/// KIT-ML: 21 MMM joints, millimetres, Y up, 12.5 fps, 251-dim features.
pub static KIT: Skeleton = Skeleton {
    name: "kit",
    joint_names: &KIT_NAMES,
    parents: &KIT_PARENTS,
    raw_offsets: &KIT_RAW_OFFSETS,
    chains: &KIT_CHAINS,
    feet_left: [19, 20],
    feet_right: [14, 15],
    face_joints: [11, 16, 5, 8],
    lower_legs: [17, 18],
    skating_feet: [15, 20],
    units_per_metre: 1000.0,
    fps: 12.5,
    max_frames: 196,
    target_offsets: None,
    contact_threshold: 0.05,
};

impl Skeleton {
    /// Joint count.
    #[must_use]
    pub fn n_joints(&self) -> usize {
        self.parents.len()
    }

    /// The feature layout of this skeleton.
    #[must_use]
    pub fn layout(&self) -> FeatureLayout {
        FeatureLayout::for_joints(self.n_joints())
    }

    /// Looks a skeleton up by name (`"humanml3d"`/`"t2m"`/`"smpl22"`, or `"kit"`).
    ///
    /// # Errors
    /// [`KinError::UnknownSkeleton`] for any other name.
    pub fn from_name(name: &str) -> Result<&'static Skeleton, KinError> {
        match name.to_ascii_lowercase().as_str() {
            "humanml3d" | "humanml" | "t2m" | "smpl22" => Ok(&HUMANML3D),
            "kit" | "kit-ml" | "kitml" => Ok(&KIT),
            _ => Err(KinError::UnknownSkeleton(name.to_string())),
        }
    }

    /// The skeleton with `n_joints` joints (22 → HumanML3D, 21 → KIT).
    ///
    /// # Errors
    /// [`KinError::Shape`] for any other count.
    pub fn from_joint_count(
        arg: &'static str,
        n_joints: usize,
    ) -> Result<&'static Skeleton, KinError> {
        match n_joints {
            22 => Ok(&HUMANML3D),
            21 => Ok(&KIT),
            n => Err(KinError::Shape {
                arg,
                expected: "22 (HumanML3D) or 21 (KIT) joints".into(),
                got: format!("{n} joints"),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_follow_the_chains() {
        for skel in [&HUMANML3D, &KIT] {
            for chain in skel.chains {
                for w in chain.windows(2) {
                    assert_eq!(
                        skel.parents[w[1]],
                        Some(w[0]),
                        "{} joint {}",
                        skel.name,
                        w[1]
                    );
                }
            }
            assert_eq!(skel.joint_names.len(), skel.n_joints());
            assert_eq!(skel.raw_offsets.len(), skel.n_joints());
        }
    }

    #[test]
    fn layouts_have_the_dataset_widths() {
        assert_eq!(HUMANML3D.layout().dim, 263);
        assert_eq!(KIT.layout().dim, 251);
        assert_eq!(HUMANML3D.layout().position_dims(), 67);
    }

    #[test]
    fn target_offsets_point_along_the_raw_directions() {
        let t = HUMANML3D.target_offsets.unwrap();
        for (off, raw) in t.iter().zip(HUMANML3D.raw_offsets) {
            let len = (off[0] * off[0] + off[1] * off[1] + off[2] * off[2]).sqrt();
            for k in 0..3 {
                assert!((off[k] - raw[k] * len).abs() < 1e-6);
            }
        }
    }
}
