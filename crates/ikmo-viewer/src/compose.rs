//! From motions and options to panels: which frames a figure shows, which are keyframes, where
//! the camera goes, and the labels. Shared by `render` (PNG and video) and the tests.

use glam::Vec3;

use crate::camera::{side_on_azimuth, OrbitCamera};
use crate::error::Result;
use crate::frames;
use crate::motion::Motion;
use crate::overlay::{Anchor, Label};
use crate::scene::{self, BodyDraw, Overlays, Palette, Scene};

/// What a figure or video shows and how.
#[derive(Debug, Clone, PartialEq)]
pub struct Style {
    /// Frame selection (`a:b:step`, lists); `None`: with `onion`, evenly spaced ghosts plus the
    /// keyframes, without it the keyframes and the last frame.
    pub frames: Option<String>,
    /// Earlier frames more transparent.
    pub onion: bool,
    /// How many ghosts an onion-skin figure shows when `frames` is not given.
    pub ghosts: usize,
    /// Extra frames to highlight as keyframes (for files without a pose mask).
    pub highlight: Option<String>,
    /// Trajectory, root path, shadows.
    pub overlays: Overlays,
    /// Azimuth and elevation in degrees; `None`: side-on to the travel.
    pub view: Option<(f32, f32)>,
    /// Multiplies the fitted camera distance.
    pub zoom: f32,
    /// Colours.
    pub palette: Palette,
    /// Panel labels for side-by-side renders (default: file names).
    pub labels: Vec<String>,
    /// Print the text prompt under the figure.
    pub caption: bool,
    /// Ghost trail length in videos with `onion`.
    pub trail: usize,
    /// Also draw the keyframe control poses (the targets), faint purple, beside the generated ones.
    pub key_targets: bool,
}

impl Default for Style {
    fn default() -> Self {
        Self {
            frames: None,
            onion: false,
            ghosts: 12,
            highlight: None,
            overlays: Overlays::default(),
            view: None,
            zoom: 1.0,
            palette: Palette::default(),
            labels: Vec::new(),
            caption: false,
            trail: 6,
            key_targets: false,
        }
    }
}

/// Keyframes of `m`: its pose mask plus `--highlight`.
///
/// # Errors
/// A usage error for a bad `--highlight` selection.
pub fn keyframes(m: &Motion, style: &Style) -> Result<Vec<usize>> {
    let mut k = m.keyframes();
    if let Some(spec) = &style.highlight {
        k.extend(frames::parse(spec, m.n_frames, "--highlight")?);
        k.sort_unstable();
        k.dedup();
    }
    Ok(k)
}

/// The frames a still figure of `m` draws.
///
/// # Errors
/// A usage error for a bad `--frames` selection.
pub fn figure_frames(m: &Motion, style: &Style, keys: &[usize]) -> Result<Vec<usize>> {
    let mut f = match &style.frames {
        Some(spec) => frames::parse(spec, m.n_frames, "--frames")?,
        // Onion skin: evenly spaced ghosts; solid bodies: only the keyframes and the last pose,
        // which stay readable without transparency.
        None if style.onion => {
            let mut f = frames::evenly_spaced(m.n_frames, style.ghosts);
            f.extend_from_slice(keys);
            f
        }
        None => {
            let mut f = keys.to_vec();
            f.push(m.n_frames - 1);
            f
        }
    };
    f.sort_unstable();
    f.dedup();
    Ok(f)
}

/// The camera showing every scene's extent in panels of `aspect`.
#[must_use]
pub fn camera_for(
    motions: &[&Motion],
    scenes: &[&Scene],
    style: &Style,
    aspect: f32,
) -> OrbitCamera {
    let points: Vec<Vec3> = scenes
        .iter()
        .flat_map(|s| s.extent.iter().copied())
        .collect();
    let (azimuth, elevation) = match style.view {
        Some((az, el)) => (az.to_radians(), el.to_radians()),
        None => {
            let m = motions[0];
            let path: Vec<Vec3> = (0..m.n_frames).map(|t| m.root(t)).collect();
            let (az, roundness) = side_on_azimuth(&path, scene::facing(m, 0));
            // Higher for paths that turn (circles, letters), lower for straight walks.
            (az, (20.0 + 18.0 * roundness).to_radians())
        }
    };
    // Leave room for the labels above and the caption below.
    let top = motions.len() > 1 || !style.labels.is_empty();
    let bottom = style.caption && motions.iter().any(|m| !m.text.trim().is_empty());
    let fill = if top || bottom { 0.78 } else { 0.88 };
    let mut cam = OrbitCamera::fit(&points, azimuth, elevation, aspect, fill);
    cam.distance *= style.zoom;
    let shift = match (top, bottom) {
        (true, false) => 0.05,
        (false, true) => -0.05,
        _ => 0.0,
    };
    cam.pan(0.0, shift);
    cam
}

/// Scenes and a shared camera for a still figure of each motion (side by side when several).
///
/// # Errors
/// Usage errors for bad frame selections.
pub fn figure(
    motions: &[&Motion],
    style: &Style,
    aspect: f32,
) -> Result<(Vec<Scene>, OrbitCamera)> {
    let ground = scene::ground_height(motions);
    let mut scenes = Vec::new();
    for m in motions {
        let keys = keyframes(m, style)?;
        let frames = figure_frames(m, style, &keys)?;
        let mut bodies = scene::figure_bodies(&frames, &keys, style.onion, &style.palette);
        if style.key_targets {
            bodies.extend(target_bodies(m, &style.palette));
        }
        scenes.push(scene::build(
            m,
            &bodies,
            style.overlays,
            &style.palette,
            ground,
        ));
    }
    let refs: Vec<&Scene> = scenes.iter().collect();
    let cam = camera_for(motions, &refs, style, aspect);
    Ok((scenes, cam))
}

/// The camera of a video: fitted to every frame of every motion, fixed for the whole clip.
#[must_use]
pub fn video_camera(motions: &[&Motion], style: &Style, aspect: f32) -> OrbitCamera {
    let ground = scene::ground_height(motions);
    let scenes: Vec<Scene> = motions
        .iter()
        .map(|m| {
            let every: Vec<usize> = frames::evenly_spaced(m.n_frames, 24);
            let bodies = scene::figure_bodies(&every, &[], false, &style.palette);
            scene::build(m, &bodies, style.overlays, &style.palette, ground)
        })
        .collect();
    let refs: Vec<&Scene> = scenes.iter().collect();
    camera_for(motions, &refs, style, aspect)
}

/// The bodies of video frame `t` of `m` (clamped to its last frame).
///
/// # Errors
/// Usage errors for a bad `--highlight`.
pub fn video_bodies(m: &Motion, style: &Style, t: usize) -> Result<Vec<BodyDraw>> {
    let keys = keyframes(m, style)?;
    let step = (m.fps / 5.0).round().max(1.0) as usize;
    let trail = if style.onion { style.trail } else { 0 };
    let mut bodies = scene::animation_bodies(
        t.min(m.n_frames - 1),
        &keys,
        trail,
        step,
        true,
        &style.palette,
    );
    if style.key_targets {
        bodies.extend(target_bodies(m, &style.palette));
    }
    Ok(bodies)
}

/// The keyframe control poses of `m` (from its `poses` array), as faint purple bodies.
#[must_use]
pub fn target_bodies(m: &Motion, palette: &scene::Palette) -> Vec<BodyDraw> {
    m.keyframes()
        .into_iter()
        .map(|frame| BodyDraw {
            frame,
            color: palette.keyframe,
            alpha: 0.35,
            key_target: true,
        })
        .collect()
}

/// Labels of `n` side-by-side panels in an image of `size`, plus the caption.
#[must_use]
pub fn labels(
    motions: &[&Motion],
    style: &Style,
    size: (u32, u32),
    counter: Option<String>,
) -> Vec<Label> {
    let (w, h) = (size.0 as f32, size.1 as f32);
    let n = motions.len().max(1) as f32;
    let font = (h / 26.0).clamp(11.0, 48.0);
    let mut out = Vec::new();
    if motions.len() > 1 || !style.labels.is_empty() {
        for (i, m) in motions.iter().enumerate() {
            let text = style
                .labels
                .get(i)
                .cloned()
                .unwrap_or_else(|| m.label.clone());
            out.push(Label {
                text,
                pos: [w * (i as f32 + 0.5) / n, font * 0.6],
                anchor: Anchor::TopCenter,
                size: font,
                color: [40, 44, 52],
                wrap: None,
            });
        }
    }
    if style.caption {
        if let Some(text) = motions
            .iter()
            .map(|m| m.text.trim())
            .find(|t| !t.is_empty())
        {
            out.push(Label {
                text: format!("\u{201c}{text}\u{201d}"),
                pos: [w * 0.5, h - font * 0.6],
                anchor: Anchor::BottomCenter,
                size: font * 0.85,
                color: [60, 64, 72],
                wrap: Some(w * 0.9),
            });
        }
    }
    if let Some(c) = counter {
        out.push(Label {
            text: c,
            pos: [font * 0.6, font * 0.5],
            anchor: Anchor::TopLeft,
            size: font * 0.75,
            color: [90, 94, 100],
            wrap: None,
        });
    }
    out
}
