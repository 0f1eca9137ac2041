//! # ikmo-kin — the kinematics core of ikmo
//!
//! Everything that turns HumanML3D/KIT-ML feature vectors into joints and back, places
//! keyframe poses (the paper's `Align`), scores control and foot skating, and computes the
//! Motion Optimization loss with its gradient. Pure Rust, batched over sequences with rayon;
//! Python sees it as `ikmo._kin` (feature `python`).
//!
//! ## Conventions
//! * Y is up, characters face +Z at frame 0 after processing, left is +X (HumanML3D).
//! * Arrays are `[B, T, ...]`: batch, frames, then joints/features. Lengths are in the
//!   skeleton's units (metres for HumanML3D, millimetres for KIT); metrics and losses are
//!   always reported in metres.
//! * Quaternions are `[w, x, y, z]`.
//! * The feature layout (263 = 4 + 63 + 126 + 66 + 4 for 22 joints) is [`FeatureLayout`].
//!
//! ## Parity
//! `recover_joints` and `features_from_joints` follow HumanML3D's `recover_from_ric` and
//! `process_file` operation by operation, quirks included (see [`process`]); the metrics
//! follow OmniControl's evaluation code. The tests in `tests/` and the Python suite check
//! them against vectors computed by the original code.
//!
//! ## Errors
//! Every public function returns [`Result`]; nothing panics on user input.

pub mod align;
pub mod error;
pub mod guidance;
pub mod metrics;
pub mod plant;
pub mod process;
pub mod quat;
pub mod recover;
pub mod skeleton;

#[cfg(feature = "python")]
mod python;

pub use align::{align_offset, align_pose};
pub use error::{KinError, Result};
pub use guidance::{
    adaptive_alpha, descend, guidance_loss_grad, joint_loss_grad, Controls, Descent,
    GuidanceOutput, JointTargets, Objective,
};
pub use metrics::{control_errors, pose_dist, skating_ratio};
pub use plant::{plant_descend, PlantDescent};
pub use process::{features_from_joints, process_sequence, ProcessOptions};
pub use recover::recover_joints;
pub use skeleton::{FeatureLayout, Skeleton, HUMANML3D, KIT};
