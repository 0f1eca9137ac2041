//! ikmo's skeleton viewer and headless renderer.
//!
//! Opens ikmo motions (`.npz` from `ikmo generate`, joints or features `.npy`, BVH) and draws
//! them the way the IKMo paper's figures do: keyframes in purple, the other frames as grey
//! ghosts that grow more opaque with time, the target trajectory as a green curve on the ground.
//! [`headless`] renders PNGs and videos through a software adapter; [`window`] is the
//! interactive viewer (orbit camera, timeline, side by side).

pub mod camera;
pub mod compose;
pub mod error;
pub mod frames;
pub mod gpu;
pub mod headless;
pub mod load;
pub mod motion;
pub mod overlay;
pub mod render;
pub mod scene;
pub mod window;

pub use error::{Result, ViewerError};
pub use motion::Motion;
