//! Headless renders of fixed motions, compared with the PNGs in tests/golden/ within a tolerance,
//! and checks that the paper's colours land where the geometry projects.
//!
//! The renders use the software adapter (Mesa's lavapipe: `apt-get install mesa-vulkan-drivers`).
//! Regenerate the golden images after an intended change to the look with
//!
//!     IKMO_UPDATE_GOLDEN=1 cargo test -p ikmo-viewer --test golden
//!
//! and look at them before committing. A failed comparison writes the render and a difference
//! image to target/golden-failures/. On a machine without any Vulkan driver these tests fail
//! with instructions; IKMO_VIEWER_SKIP_GPU_TESTS=1 skips them there.

mod common;

use std::path::PathBuf;

use glam::{Vec3, Vec4Swizzles};
use ikmo_viewer::compose::{self, Style};
use ikmo_viewer::gpu::{AdapterChoice, Gpu};
use ikmo_viewer::headless::{Offscreen, Panel};
use ikmo_viewer::motion::Motion;
use ikmo_viewer::scene::Overlays;

/// The software adapter, or `None` when the tests are told to skip without one.
fn gpu() -> Option<Gpu> {
    match Gpu::headless(AdapterChoice::Software) {
        Ok(g) => Some(g),
        Err(e) if std::env::var_os("IKMO_VIEWER_SKIP_GPU_TESTS").is_some() => {
            eprintln!("skipping: {e}");
            None
        }
        Err(e) => panic!(
            "{e}\n(set IKMO_VIEWER_SKIP_GPU_TESTS=1 to skip the render tests on this machine)"
        ),
    }
}

struct Render {
    pixels: Vec<u8>,
    size: (u32, u32),
    camera: ikmo_viewer::camera::OrbitCamera,
}

fn render(gpu: &Gpu, motions: &[&Motion], style: &Style, size: (u32, u32)) -> Render {
    let aspect = size.0 as f32 / motions.len() as f32 / size.1 as f32;
    let (scenes, camera) = compose::figure(motions, style, aspect).unwrap();
    let panels: Vec<Panel<'_>> = scenes
        .iter()
        .map(|s| Panel {
            scene: s,
            camera,
            light_azimuth: camera.azimuth,
        })
        .collect();
    let labels = compose::labels(motions, style, size, None);
    let mut off = Offscreen::new(gpu, size, ikmo_viewer::render::MSAA).unwrap();
    let pixels = off.render(gpu, &panels, &labels).unwrap();
    Render {
        pixels,
        size,
        camera,
    }
}

fn golden_dir() -> PathBuf {
    common::crate_dir().join("tests/golden")
}

fn failures_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map_or_else(|| common::crate_dir().join("../../target"), PathBuf::from);
    target.join("golden-failures")
}

/// Compares with tests/golden/`name`.png within a tolerance: the mean channel difference must
/// stay under 0.5, at most 2 % of the pixels may differ by more than 8 in a channel, and at most
/// 0.5 % by more than 48. Anti-aliasing and driver versions move edges by a fraction of a
/// pixel; a changed colour, opacity, pose or camera fails.
fn check_golden(name: &str, r: &Render) {
    let path = golden_dir().join(format!("{name}.png"));
    if std::env::var_os("IKMO_UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all(golden_dir()).unwrap();
        // Best compression keeps the committed images small.
        let file = std::fs::File::create(&path).unwrap();
        let enc = image::codecs::png::PngEncoder::new_with_quality(
            std::io::BufWriter::new(file),
            image::codecs::png::CompressionType::Best,
            image::codecs::png::FilterType::Adaptive,
        );
        image::ImageEncoder::write_image(
            enc,
            &r.pixels,
            r.size.0,
            r.size.1,
            image::ExtendedColorType::Rgba8,
        )
        .unwrap();
        eprintln!("updated {}", path.display());
        return;
    }
    let golden = image::open(&path)
        .unwrap_or_else(|e| {
            panic!(
                "{}: {e} (regenerate with IKMO_UPDATE_GOLDEN=1)",
                path.display()
            )
        })
        .to_rgba8();
    assert_eq!(golden.dimensions(), r.size, "{name}: size changed");
    let mut sum = 0u64;
    let (mut over8, mut over48) = (0usize, 0usize);
    let mut diff = vec![0u8; r.pixels.len()];
    for (i, (a, b)) in r
        .pixels
        .chunks(4)
        .zip(golden.as_raw().chunks(4))
        .enumerate()
    {
        let d = (0..3).map(|c| a[c].abs_diff(b[c])).max().unwrap_or(0);
        sum += (0..3).map(|c| u64::from(a[c].abs_diff(b[c]))).sum::<u64>();
        over8 += usize::from(d > 8);
        over48 += usize::from(d > 48);
        let v = d.saturating_mul(4);
        diff[i * 4..i * 4 + 4].copy_from_slice(&[v, v, v, 255]);
    }
    let n = (r.size.0 * r.size.1) as f64;
    let mean = sum as f64 / (n * 3.0);
    let (s8, s48) = (over8 as f64 / n * 100.0, over48 as f64 / n * 100.0);
    eprintln!(
        "{name}: mean difference {mean:.3}; {s8:.2} % of pixels off by > 8, {s48:.2} % by > 48"
    );
    if mean > 0.5 || s8 > 2.0 || s48 > 0.5 {
        let dir = failures_dir();
        std::fs::create_dir_all(&dir).unwrap();
        let got = dir.join(format!("{name}.png"));
        image::save_buffer(
            &got,
            &r.pixels,
            r.size.0,
            r.size.1,
            image::ExtendedColorType::Rgba8,
        )
        .unwrap();
        image::save_buffer(
            dir.join(format!("{name}.diff.png")),
            &diff,
            r.size.0,
            r.size.1,
            image::ExtendedColorType::Rgba8,
        )
        .unwrap();
        panic!(
            "{name}: differs from {} (mean {mean:.2}; {s8:.2} % of pixels off by > 8, {s48:.2} % by > 48); \
             render and difference saved in {}",
            path.display(),
            dir.display()
        );
    }
}

fn onion_style() -> Style {
    Style {
        onion: true,
        ghosts: 8,
        ..Style::default()
    }
}

#[test]
fn golden_onion_skin_figure() {
    let Some(gpu) = gpu() else { return };
    let m = common::controlled_walk(90, 2.5, &[30, 89]);
    let r = render(&gpu, &[&m], &onion_style(), (400, 225));
    check_golden("walk_onion", &r);
}

#[test]
fn golden_plain_frames_without_overlays() {
    let Some(gpu) = gpu() else { return };
    let m = common::controlled_walk(60, 0.0, &[]);
    let style = Style {
        frames: Some("0:60:15".into()),
        overlays: Overlays {
            trajectory: false,
            root_path: false,
            shadows: true,
        },
        view: Some((60.0, 15.0)),
        ..Style::default()
    };
    let r = render(&gpu, &[&m], &style, (320, 240));
    check_golden("walk_plain", &r);
}

#[test]
fn golden_side_by_side_with_labels() {
    let Some(gpu) = gpu() else { return };
    let a = common::controlled_walk(60, 2.0, &[40]);
    let b = common::controlled_walk(60, 0.0, &[40]);
    let style = Style {
        onion: true,
        ghosts: 5,
        labels: vec!["ours".into(), "baseline".into()],
        caption: true,
        ..Style::default()
    };
    let r = render(&gpu, &[&a, &b], &style, (512, 192));
    check_golden("side_by_side", &r);
}

fn is_green(p: &[u8]) -> bool {
    let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
    g > r + 50 && g > b + 50
}

fn is_purple(p: &[u8]) -> bool {
    let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
    b > g + 50 && r > g + 20
}

/// Pixel position of a world point.
fn project(r: &Render, p: Vec3) -> Option<(f32, f32)> {
    let vp = r.camera.view_proj(r.size.0 as f32 / r.size.1 as f32);
    let c = vp * p.extend(1.0);
    if c.w <= 0.0 {
        return None;
    }
    let ndc = c.xyz() / c.w;
    Some((
        (ndc.x * 0.5 + 0.5) * r.size.0 as f32,
        (0.5 - ndc.y * 0.5) * r.size.1 as f32,
    ))
}

fn pixel(r: &Render, x: i32, y: i32) -> Option<&[u8]> {
    if x < 0 || y < 0 || x >= r.size.0 as i32 || y >= r.size.1 as i32 {
        return None;
    }
    let i = (y as usize * r.size.0 as usize + x as usize) * 4;
    Some(&r.pixels[i..i + 4])
}

fn any_near(r: &Render, at: (f32, f32), radius: i32, test: fn(&[u8]) -> bool) -> bool {
    let (cx, cy) = (at.0.round() as i32, at.1.round() as i32);
    (-radius..=radius)
        .any(|dy| (-radius..=radius).any(|dx| pixel(r, cx + dx, cy + dy).is_some_and(test)))
}

fn distance_to_polyline(p: (f32, f32), line: &[(f32, f32)]) -> f32 {
    line.windows(2)
        .map(|w| {
            let (a, b) = (glam::Vec2::from(w[0]), glam::Vec2::from(w[1]));
            let q = glam::Vec2::from(p);
            let ab = b - a;
            let t = ((q - a).dot(ab) / ab.length_squared().max(1e-9)).clamp(0.0, 1.0);
            (a + ab * t).distance(q)
        })
        .fold(f32::INFINITY, f32::min)
}

#[test]
fn trajectory_green_is_where_the_path_is() {
    let Some(gpu) = gpu() else { return };
    let m = common::controlled_walk(120, 3.0, &[]);
    // One body only, so little of the path is hidden.
    let style = Style {
        frames: Some("0".into()),
        ..Style::default()
    };
    let r = render(&gpu, &[&m], &style, (640, 360));
    let traj = m.traj.as_ref().unwrap();
    let ground = ikmo_viewer::scene::ground_height(&[&m]);
    let path: Vec<(f32, f32)> = traj
        .points
        .iter()
        .filter_map(|p| project(&r, Vec3::new(p.x, ground, p.z)))
        .collect();
    assert_eq!(path.len(), 120);
    // Along the path: green within 2 px of nearly every projected target.
    let hits = path
        .iter()
        .filter(|&&p| any_near(&r, p, 2, is_green))
        .count();
    assert!(
        hits as f32 >= 0.9 * path.len() as f32,
        "only {hits} of {} path points are green",
        path.len()
    );
    // Everywhere else: no green more than 8 px from the path.
    let mut green = 0;
    for y in 0..r.size.1 as i32 {
        for x in 0..r.size.0 as i32 {
            if pixel(&r, x, y).is_some_and(is_green) {
                green += 1;
                let d = distance_to_polyline((x as f32 + 0.5, y as f32 + 0.5), &path);
                assert!(
                    d < 8.0,
                    "green pixel at ({x}, {y}) is {d:.1} px from the path"
                );
            }
        }
    }
    assert!(green > 500, "{green}");

    // Without the trajectory there is no green at all.
    let off = Style {
        overlays: Overlays {
            trajectory: false,
            ..Overlays::default()
        },
        ..style
    };
    let r = render(&gpu, &[&m], &off, (640, 360));
    assert!(!r.pixels.chunks(4).any(is_green));
}

#[test]
fn keyframes_are_purple_and_others_are_not() {
    let Some(gpu) = gpu() else { return };
    let m = common::controlled_walk(100, 0.0, &[80]);
    let style = Style {
        frames: Some("10,80".into()),
        onion: true,
        ..Style::default()
    };
    let r = render(&gpu, &[&m], &style, (640, 360));
    let spine = |t: usize| m.frame(t)[6];
    let key = project(&r, spine(80)).unwrap();
    let other = project(&r, spine(10)).unwrap();
    assert!(
        any_near(&r, key, 3, is_purple),
        "no purple at the keyframe's spine {key:?}"
    );
    assert!(
        !any_near(&r, other, 6, is_purple),
        "purple at a non-key frame {other:?}"
    );
}

#[test]
fn earlier_ghosts_are_more_transparent() {
    let Some(gpu) = gpu() else { return };
    let m = common::controlled_walk(100, 0.0, &[]);
    let style = Style {
        frames: Some("5,50,95".into()),
        onion: true,
        ..Style::default()
    };
    let r = render(&gpu, &[&m], &style, (640, 360));
    // Grey ghosts over a near-white background: the more transparent, the brighter.
    let brightness = |t: usize| {
        let (x, y) = project(&r, m.frame(t)[6]).unwrap();
        let px = pixel(&r, x as i32, y as i32).unwrap();
        px.iter().take(3).map(|&c| u32::from(c)).sum::<u32>()
    };
    let (first, middle, last) = (brightness(5), brightness(50), brightness(95));
    assert!(first > middle && middle > last, "{first} {middle} {last}");
}

#[test]
fn keyframe_targets_are_drawn_where_the_controls_are() {
    let Some(gpu) = gpu() else { return };
    let mut m = common::controlled_walk(100, 0.0, &[50]);
    // Move the control pose 80 cm ahead of the generated one at the keyframe.
    let poses = m.poses.as_mut().unwrap();
    poses.joints.iter_mut().for_each(|p| p.z += 0.8);
    let target_spine = m.key_pose(50).unwrap()[6];
    let style = Style {
        frames: Some("50".into()),
        ..Style::default()
    };
    let without = render(&gpu, &[&m], &style, (480, 270));
    let with = render(
        &gpu,
        &[&m],
        &Style {
            key_targets: true,
            ..style
        },
        (480, 270),
    );
    let at = project(&with, target_spine).unwrap();
    let faint_purple = |p: &[u8]| {
        let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
        b > g + 25 && r > g + 8
    };
    assert!(
        any_near(&with, at, 3, faint_purple),
        "no target pose at {at:?}"
    );
    assert!(!any_near(&without, at, 3, faint_purple));
}
