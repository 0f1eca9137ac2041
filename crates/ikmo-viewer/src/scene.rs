//! What to draw, as GPU-ready instances: bodies as capsules (keyframes purple, the other frames
//! grey ghosts whose opacity grows with time, as in the paper's figures), the target trajectory
//! as a green curve on the ground, the generated root path, and the ground itself.

use std::ops::Range;

use bytemuck::{Pod, Zeroable};
use glam::{Vec2, Vec3};

use crate::motion::{Motion, SkeletonKind};

/// One capsule (a sphere when `a == b`): GPU instance layout.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Capsule {
    /// First end.
    pub a: [f32; 3],
    /// Radius.
    pub radius: f32,
    /// Second end.
    pub b: [f32; 3],
    /// Shadow strength (0 = casts none).
    pub shadow: f32,
    /// Linear RGBA.
    pub color: [f32; 4],
}

/// A flat stroke on the ground (a segment with round caps, a disc, or a ring).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Stroke {
    /// Start (x, z).
    pub a: [f32; 2],
    /// End (x, z).
    pub b: [f32; 2],
    /// Half the width.
    pub half_width: f32,
    /// Inner radius for rings, 0 for solid strokes.
    pub inner: f32,
    /// Height above the ground, to keep layers apart.
    pub lift: f32,
    /// Unused (alignment).
    pub pad: f32,
    /// Linear RGBA.
    pub color: [f32; 4],
}

/// A translucent body: a range of [`Scene::ghost_capsules`] drawn as one layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Ghost {
    /// Its capsules.
    pub range: Range<u32>,
    /// Centre, for back-to-front sorting.
    pub centre: Vec3,
}

/// The ground disc: height, centre and radius (the grid fades out towards the rim).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ground {
    /// Height of the floor.
    pub y: f32,
    /// Centre (x, z).
    pub centre: Vec2,
    /// Radius.
    pub radius: f32,
}

/// Everything one viewport draws.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Solid capsules.
    pub opaque: Vec<Capsule>,
    /// Capsules of translucent bodies, grouped by [`Scene::ghosts`].
    pub ghost_capsules: Vec<Capsule>,
    /// Translucent bodies.
    pub ghosts: Vec<Ghost>,
    /// Ground strokes (trajectory, root path, markers), in drawing order.
    pub strokes: Vec<Stroke>,
    /// The floor.
    pub ground: Ground,
    /// Points the camera must see (bodies and paths).
    pub extent: Vec<Vec3>,
    /// How many bodies (poses) are drawn.
    pub bodies: usize,
}

/// Colours, in sRGB as people pick them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Palette {
    /// Keyframe bodies (the paper's purple).
    pub keyframe: [u8; 3],
    /// Other frames (the paper's grey).
    pub ghost: [u8; 3],
    /// The current frame of an animation.
    pub body: [u8; 3],
    /// Target trajectory.
    pub target: [u8; 3],
    /// Generated root path.
    pub root_path: [u8; 3],
}

impl Default for Palette {
    fn default() -> Self {
        Self {
            keyframe: [142, 92, 216],
            ghost: [150, 150, 155],
            body: [88, 124, 168],
            target: [40, 190, 70],
            root_path: [232, 136, 52],
        }
    }
}

/// Opacity of the earliest ghost of an onion-skin figure; the latest is [`GHOST_ALPHA_LAST`].
pub const GHOST_ALPHA_FIRST: f32 = 0.12;
/// Opacity of the latest ghost.
pub const GHOST_ALPHA_LAST: f32 = 0.85;

/// sRGB byte to linear.
#[must_use]
pub fn linear(c: u8) -> f32 {
    let c = f32::from(c) / 255.0;
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// sRGB colour plus alpha as linear RGBA.
#[must_use]
pub fn rgba(c: [u8; 3], alpha: f32) -> [f32; 4] {
    [linear(c[0]), linear(c[1]), linear(c[2]), alpha]
}

/// How to draw one body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyDraw {
    /// Frame of the motion.
    pub frame: usize,
    /// sRGB colour.
    pub color: [u8; 3],
    /// Opacity; 1 draws it solid.
    pub alpha: f32,
    /// Draw the keyframe target pose (the control) instead of the generated pose.
    pub key_target: bool,
}

/// Which overlays to draw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Overlays {
    /// The target trajectory (green).
    pub trajectory: bool,
    /// The generated root path.
    pub root_path: bool,
    /// Shadows under the bodies.
    pub shadows: bool,
}

impl Default for Overlays {
    fn default() -> Self {
        Self {
            trajectory: true,
            root_path: true,
            shadows: true,
        }
    }
}

/// The bodies of a still figure: `frames` (keyframes among them purple and solid), the others
/// grey, translucent in time order when `onion` is set (the earliest the most transparent).
#[must_use]
pub fn figure_bodies(
    frames: &[usize],
    keyframes: &[usize],
    onion: bool,
    palette: &Palette,
) -> Vec<BodyDraw> {
    let others: Vec<usize> = frames
        .iter()
        .copied()
        .filter(|f| !keyframes.contains(f))
        .collect();
    let n = others.len();
    let mut out: Vec<BodyDraw> = others
        .iter()
        .enumerate()
        .map(|(i, &frame)| BodyDraw {
            frame,
            color: palette.ghost,
            alpha: if onion { ghost_alpha(i, n) } else { 1.0 },
            key_target: false,
        })
        .collect();
    out.extend(
        frames
            .iter()
            .filter(|f| keyframes.contains(f))
            .map(|&frame| BodyDraw {
                frame,
                color: palette.keyframe,
                alpha: 1.0,
                key_target: false,
            }),
    );
    out
}

/// Opacity of ghost `i` of `n` (time order).
#[must_use]
pub fn ghost_alpha(i: usize, n: usize) -> f32 {
    if n <= 1 {
        GHOST_ALPHA_LAST
    } else {
        GHOST_ALPHA_FIRST + (GHOST_ALPHA_LAST - GHOST_ALPHA_FIRST) * i as f32 / (n - 1) as f32
    }
}

/// The bodies of one animation frame: the current pose solid (purple on keyframes), with
/// `trail` earlier frames as fading ghosts every `step` frames, and the keyframes faintly.
#[must_use]
pub fn animation_bodies(
    current: usize,
    keyframes: &[usize],
    trail: usize,
    step: usize,
    show_keyframes: bool,
    palette: &Palette,
) -> Vec<BodyDraw> {
    let step = step.max(1);
    let mut out = Vec::new();
    if trail > 0 {
        let ghosts: Vec<usize> = (1..=trail)
            .rev()
            .filter_map(|k| current.checked_sub(k * step))
            .collect();
        let n = ghosts.len();
        out.extend(ghosts.iter().enumerate().map(|(i, &frame)| BodyDraw {
            frame,
            color: palette.ghost,
            alpha: GHOST_ALPHA_FIRST + (0.6 - GHOST_ALPHA_FIRST) * (i + 1) as f32 / n as f32,
            key_target: false,
        }));
    }
    if show_keyframes {
        out.extend(
            keyframes
                .iter()
                .filter(|&&k| k != current)
                .map(|&frame| BodyDraw {
                    frame,
                    color: palette.keyframe,
                    alpha: 0.3,
                    key_target: false,
                }),
        );
    }
    let is_key = keyframes.contains(&current);
    out.push(BodyDraw {
        frame: current,
        color: if is_key {
            palette.keyframe
        } else {
            palette.body
        },
        alpha: 1.0,
        key_target: false,
    });
    out
}

/// Radius of the bone ending at joint `child` (named `name`) of a skeleton of `kind`.
fn bone_radius(kind: SkeletonKind, name: &str) -> f32 {
    let n = name.to_ascii_lowercase();
    let side = n
        .trim_start_matches("left_")
        .trim_start_matches("right_")
        .trim_start_matches("left")
        .trim_start_matches("right");
    match kind {
        SkeletonKind::HumanMl3d => match side {
            "hip" => 0.050,
            "spine1" => 0.060,
            "spine2" => 0.064,
            "spine3" => 0.066,
            "neck" => 0.044,
            "head" => 0.040,
            "collar" => 0.042,
            "shoulder" => 0.040,
            "elbow" => 0.036,
            "wrist" => 0.029,
            "knee" => 0.048,
            "ankle" => 0.038,
            "foot" => 0.030,
            _ => 0.034,
        },
        SkeletonKind::Kit => match side {
            "pelvis" => 0.062,
            "thorax" => 0.066,
            "lower_neck" => 0.048,
            "head" => 0.040,
            "shoulder" => 0.042,
            "elbow" => 0.036,
            "wrist" => 0.029,
            "hip" => 0.050,
            "knee" => 0.048,
            "ankle" => 0.038,
            "metatarsal" => 0.030,
            "toe" => 0.024,
            _ => 0.034,
        },
        // BVH naming (Mixamo, CMU and friends): the bone is named by the joint it ends at.
        SkeletonKind::Custom => {
            let has = |k: &str| n.contains(k);
            if n.ends_with("_end") {
                0.024
            } else if has("toe") {
                0.026
            } else if has("foot") || has("ankle") {
                0.038
            } else if has("forearm") || has("elbow") {
                0.036
            } else if has("hand") || has("wrist") {
                0.029
            } else if has("upleg") || has("thigh") || has("hip") {
                0.050
            } else if has("leg") || has("knee") || has("shin") {
                0.048
            } else if has("arm") || has("shoulder") || has("clavicle") || has("collar") {
                0.040
            } else if has("spine") || has("chest") || has("back") || has("torso") || has("abdomen")
            {
                0.062
            } else if has("neck") {
                0.044
            } else {
                0.034
            }
        }
    }
}

/// Per-skeleton body geometry: a radius per bone, plus a head sphere and hand blobs.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyStyle {
    /// Radius of the bone from `parents[j]` to `j` (0 for roots).
    pub bone_radius: Vec<f32>,
    /// The head joint and the sphere's radius.
    pub head: Option<(usize, f32)>,
    /// Wrist joints that get a small sphere (skeletons without hand joints).
    pub hands: Vec<usize>,
}

impl BodyStyle {
    /// The style of `motion`'s skeleton.
    #[must_use]
    pub fn of(motion: &Motion) -> Self {
        let bone_radius = motion
            .joint_names
            .iter()
            .zip(&motion.parents)
            .map(|(n, p)| {
                if p.is_some() {
                    bone_radius(motion.kind, n)
                } else {
                    0.0
                }
            })
            .collect();
        let lower: Vec<String> = motion
            .joint_names
            .iter()
            .map(|n| n.to_ascii_lowercase())
            .collect();
        let head = lower.iter().position(|n| n == "head").map(|j| (j, 0.098));
        // Wrists that end a chain (BVH end sites do not count) get a small hand.
        let has_children = |j: usize| {
            motion
                .parents
                .iter()
                .zip(&lower)
                .any(|(p, n)| *p == Some(j) && !n.ends_with("_end"))
        };
        let hands = lower
            .iter()
            .enumerate()
            .filter(|(j, n)| n.contains("wrist") && !has_children(*j))
            .map(|(j, _)| j)
            .collect();
        Self {
            bone_radius,
            head,
            hands,
        }
    }
}

/// Appends the capsules of one pose.
fn push_body(
    out: &mut Vec<Capsule>,
    joints: &[Vec3],
    motion: &Motion,
    style: &BodyStyle,
    color: [f32; 4],
    shadow: f32,
) {
    for (j, p) in motion.parents.iter().enumerate() {
        if let Some(p) = *p {
            out.push(Capsule {
                a: joints[p].to_array(),
                radius: style.bone_radius[j],
                b: joints[j].to_array(),
                shadow,
                color,
            });
        }
    }
    if let Some((h, r)) = style.head {
        // The head joint sits low in the skull: centre the sphere a little above it.
        let up =
            motion.parents[h].map_or(Vec3::Y, |p| (joints[h] - joints[p]).normalize_or(Vec3::Y));
        let c = joints[h] + up * (r * 0.45);
        out.push(Capsule {
            a: c.to_array(),
            radius: r,
            b: c.to_array(),
            shadow,
            color,
        });
    }
    for &w in &style.hands {
        let c = joints[w];
        out.push(Capsule {
            a: c.to_array(),
            radius: 0.036,
            b: c.to_array(),
            shadow,
            color,
        });
    }
}

fn push_path(out: &mut Vec<Stroke>, points: &[Vec3], half_width: f32, lift: f32, color: [f32; 4]) {
    for w in points.windows(2) {
        out.push(Stroke {
            a: [w[0].x, w[0].z],
            b: [w[1].x, w[1].z],
            half_width,
            inner: 0.0,
            lift,
            pad: 0.0,
            color,
        });
    }
}

/// Where the floor is: at 0 (HumanML3D puts the feet there) unless the motion is far from it.
#[must_use]
pub fn ground_height(motions: &[&Motion]) -> f32 {
    let lowest = motions
        .iter()
        .map(|m| m.min_height())
        .fold(f32::INFINITY, f32::min);
    if lowest.is_finite() && lowest.abs() > 0.25 {
        lowest
    } else {
        0.0
    }
}

/// Builds the scene of `motion` with `bodies` and `overlays`; `ground_y` from [`ground_height`].
#[must_use]
pub fn build(
    motion: &Motion,
    bodies: &[BodyDraw],
    overlays: Overlays,
    palette: &Palette,
    ground_y: f32,
) -> Scene {
    let style = BodyStyle::of(motion);
    let mut opaque = Vec::new();
    let mut ghost_capsules = Vec::new();
    let mut ghosts = Vec::new();
    let mut extent = Vec::new();
    let shadow_on = if overlays.shadows { 1.0 } else { 0.0 };
    for body in bodies {
        let joints: &[Vec3] = if body.key_target {
            match motion.key_pose(body.frame) {
                Some(j) => j,
                None => continue,
            }
        } else {
            motion.frame(body.frame)
        };
        extent.extend_from_slice(joints);
        // The head sphere reaches past its joint; keep it inside the frame too.
        if let Some((h, r)) = style.head {
            extent.extend(
                [Vec3::Y, Vec3::X, Vec3::Z]
                    .iter()
                    .flat_map(|d| [joints[h] + *d * r * 1.5, joints[h] - *d * r]),
            );
        }
        let color = rgba(body.color, body.alpha);
        if body.alpha >= 0.999 {
            push_body(&mut opaque, joints, motion, &style, color, shadow_on);
        } else {
            let start = ghost_capsules.len() as u32;
            push_body(
                &mut ghost_capsules,
                joints,
                motion,
                &style,
                color,
                shadow_on * body.alpha,
            );
            let centre = joints.iter().copied().sum::<Vec3>() / joints.len() as f32;
            ghosts.push(Ghost {
                range: start..ghost_capsules.len() as u32,
                centre,
            });
        }
    }

    let mut strokes = Vec::new();
    let root: Vec<Vec3> = (0..motion.n_frames).map(|t| motion.root(t)).collect();
    if overlays.root_path && motion.n_frames > 1 {
        push_path(
            &mut strokes,
            &root,
            0.011,
            0.002,
            rgba(palette.root_path, 0.9),
        );
        extent.extend(root.iter().map(|p| Vec3::new(p.x, ground_y, p.z)));
    }
    if overlays.trajectory {
        if let Some(traj) = &motion.traj {
            let green = rgba(palette.target, 1.0);
            let n = motion.n_frames;
            // Runs of consecutive targets become a curve; lone targets a ring and a marker.
            let mut t = 0;
            while t < n {
                if !traj.mask[t] {
                    t += 1;
                    continue;
                }
                let start = t;
                while t + 1 < n && traj.mask[t + 1] {
                    t += 1;
                }
                let run = &traj.points[start..=t];
                if run.len() >= 2 {
                    push_path(&mut strokes, run, 0.022, 0.003, green);
                } else {
                    let p = run[0];
                    strokes.push(Stroke {
                        a: [p.x, p.z],
                        b: [p.x, p.z],
                        half_width: 0.075,
                        inner: 0.05,
                        lift: 0.003,
                        pad: 0.0,
                        color: green,
                    });
                    opaque.push(Capsule {
                        a: p.to_array(),
                        radius: 0.035,
                        b: p.to_array(),
                        shadow: shadow_on,
                        color: green,
                    });
                    extent.push(p);
                }
                extent.extend(run.iter().map(|p| Vec3::new(p.x, ground_y, p.z)));
                t += 1;
            }
        }
    }

    // Ground: a disc around everything drawn, large enough that its fade sits well outside.
    let (lo, hi) = extent.iter().fold(
        (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(Vec2::new(p.x, p.z)), hi.max(Vec2::new(p.x, p.z))),
    );
    let (centre, half) = if lo.x.is_finite() {
        ((lo + hi) * 0.5, ((hi - lo) * 0.5).length())
    } else {
        (Vec2::ZERO, 1.0)
    };
    let ground = Ground {
        y: ground_y,
        centre,
        radius: (half + 1.5) * 2.2,
    };
    Scene {
        opaque,
        ghost_capsules,
        ghosts,
        strokes,
        ground,
        extent,
        bodies: bodies.len(),
    }
}

/// The direction the body faces at frame `t` (from the hips and shoulders), if it can tell.
#[must_use]
pub fn facing(motion: &Motion, t: usize) -> Option<Vec3> {
    let lower: Vec<String> = motion
        .joint_names
        .iter()
        .map(|n| n.to_ascii_lowercase())
        .collect();
    let find = |side: &str, parts: &[&str]| {
        lower.iter().position(|n| {
            n.contains(side) && parts.iter().any(|p| n.contains(p)) && !n.ends_with("_end")
        })
    };
    let (l, r) = (
        find("left", &["hip", "upleg", "thigh"])?,
        find("right", &["hip", "upleg", "thigh"])?,
    );
    let j = motion.frame(t);
    let across = j[r] - j[l];
    let f = Vec3::Y.cross(across);
    let f = Vec3::new(f.x, 0.0, f.z);
    (f.length() > 1e-4).then(|| f.normalize())
}

impl Scene {
    /// Adds `other`'s drawing to this scene (two motions in one viewport).
    pub fn merge(&mut self, other: &Scene) {
        let offset = self.ghost_capsules.len() as u32;
        self.opaque.extend_from_slice(&other.opaque);
        self.ghost_capsules.extend_from_slice(&other.ghost_capsules);
        self.ghosts.extend(other.ghosts.iter().map(|g| Ghost {
            range: g.range.start + offset..g.range.end + offset,
            centre: g.centre,
        }));
        self.strokes.extend_from_slice(&other.strokes);
        self.extent.extend_from_slice(&other.extent);
        self.bodies += other.bodies;
        let (a, b) = (self.ground, other.ground);
        let centre = (a.centre + b.centre) * 0.5;
        let radius =
            (a.radius + a.centre.distance(centre)).max(b.radius + b.centre.distance(centre));
        self.ground = Ground {
            y: a.y,
            centre,
            radius,
        };
    }
}
