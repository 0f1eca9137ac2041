//! `ikmo-viewer`: `render` (PNG or video, no display needed), `view` (interactive window) and
//! `info` (what a file holds, as JSON).

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{Args, Parser, Subcommand};

use ikmo_viewer::compose::{self, Style};
use ikmo_viewer::error::{Result, ViewerError};
use ikmo_viewer::gpu::{AdapterChoice, Gpu};
use ikmo_viewer::headless::{self, Offscreen, Panel, VideoWriter};
use ikmo_viewer::load::{self, LoadOptions};
use ikmo_viewer::motion::Motion;
use ikmo_viewer::scene::{self, Overlays};
use ikmo_viewer::{frames, window};

#[derive(Parser)]
#[command(
    name = "ikmo-viewer",
    version,
    about = "View and render ikmo motions (.npz, joints/features .npy, .bvh)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a still figure (PNG) or a video without a display.
    Render(RenderArgs),
    /// Open the interactive viewer (orbit/pan/zoom, timeline, onion skin, side by side).
    View(ViewArgs),
    /// Print what a motion file holds, as JSON.
    Info(InfoArgs),
}

#[derive(Args)]
struct InputArgs {
    /// Motion file(s): one, or two to show side by side (e.g. ours and a baseline).
    #[arg(required = true, num_args = 1..=2)]
    inputs: Vec<PathBuf>,
    /// Length units per metre of the input (1 metres, 100 cm, 1000 mm); default: the skeleton's
    /// own (KIT is mm), or a guess from the figure's height for BVH.
    #[arg(long)]
    units_per_metre: Option<f32>,
    /// Skeleton of .npy inputs (humanml3d, kit); default: from the array's shape.
    #[arg(long)]
    skeleton: Option<String>,
    /// Frame-rate override.
    #[arg(long)]
    fps: Option<f32>,
}

#[derive(Args)]
struct StyleArgs {
    /// Frames to draw (figures) or to play (videos): a:b:step, a:b, single frames, comma lists.
    #[arg(long)]
    frames: Option<String>,
    /// Onion skin: earlier frames more transparent (videos: a fading trail).
    #[arg(long)]
    onion: bool,
    /// How many ghosts an onion-skin figure shows when --frames is not given (keyframes come on
    /// top). Without --onion and --frames a figure shows the keyframes and the last frame.
    #[arg(long, default_value_t = 12)]
    ghosts: usize,
    /// Frames to highlight as keyframes in addition to the file's pose mask.
    #[arg(long)]
    highlight: Option<String>,
    /// Hide the target trajectory.
    #[arg(long)]
    no_trajectory: bool,
    /// Hide the generated root path.
    #[arg(long)]
    no_root_path: bool,
    /// No contact shadows.
    #[arg(long)]
    no_shadows: bool,
    /// Camera azimuth,elevation in degrees (default: side-on to the travel direction).
    #[arg(long, value_name = "AZ,EL")]
    view: Option<String>,
    /// Camera distance factor (below 1 is closer).
    #[arg(long, default_value_t = 1.0)]
    zoom: f32,
    /// Panel label (repeat for the second input); default: the file names when side by side.
    #[arg(long)]
    label: Vec<String>,
    /// Print the text prompt under the figure.
    #[arg(long)]
    caption: bool,
    /// Also draw the keyframe control poses (the file's `poses`), faint purple, to compare
    /// with the generated poses at those frames.
    #[arg(long)]
    key_targets: bool,
    /// Ghosts trailing the body in videos and the viewer with --onion.
    #[arg(long, default_value_t = 6)]
    trail: usize,
}

#[derive(Args)]
struct RenderArgs {
    #[command(flatten)]
    input: InputArgs,
    /// Output PNG.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Output video (.mp4, .mov, .mkv, .webm, .gif), encoded by ffmpeg.
    #[arg(long)]
    video: Option<PathBuf>,
    /// Image size in pixels.
    #[arg(long, default_value = "1280x720", value_name = "WxH")]
    size: String,
    /// Samples per pixel: 4 anti-aliases edges, 1 is faster (drafts, long videos).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=4))]
    samples: u32,
    /// Use a hardware adapter when there is one (default: the software adapter, same pixels everywhere).
    #[arg(long)]
    gpu: bool,
    /// Print nothing but errors.
    #[arg(short, long)]
    quiet: bool,
    #[command(flatten)]
    style: StyleArgs,
}

#[derive(Args)]
struct ViewArgs {
    #[command(flatten)]
    input: InputArgs,
    /// Window size in pixels.
    #[arg(long, default_value = "1280x800", value_name = "WxH")]
    size: String,
    /// Close after drawing this many frames (smoke tests).
    #[arg(long)]
    exit_after: Option<u64>,
    /// With --exit-after: save the last frame (scene and controls) as a PNG.
    #[arg(long)]
    screenshot: Option<PathBuf>,
    #[command(flatten)]
    style: StyleArgs,
}

#[derive(Args)]
struct InfoArgs {
    #[command(flatten)]
    input: InputArgs,
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let bad = || {
        ViewerError::usage(
            "--size",
            format!("{s:?}: expected WIDTHxHEIGHT, e.g. 1280x720"),
        )
    };
    let (w, h) = s
        .to_ascii_lowercase()
        .split_once('x')
        .map(|(a, b)| (a.trim().to_string(), b.trim().to_string()))
        .ok_or_else(bad)?;
    let w: u32 = w.parse().map_err(|_| bad())?;
    let h: u32 = h.parse().map_err(|_| bad())?;
    if !(16..=8192).contains(&w) || !(16..=8192).contains(&h) {
        return Err(ViewerError::usage(
            "--size",
            format!("{w}x{h}: each side must be 16..=8192 pixels"),
        ));
    }
    Ok((w, h))
}

fn parse_view(s: &str) -> Result<(f32, f32)> {
    let bad = || {
        ViewerError::usage(
            "--view",
            format!("{s:?}: expected AZIMUTH,ELEVATION in degrees, e.g. 30,20"),
        )
    };
    let (a, e) = s.split_once(',').ok_or_else(bad)?;
    let a: f32 = a.trim().parse().map_err(|_| bad())?;
    let e: f32 = e.trim().parse().map_err(|_| bad())?;
    if !(a.is_finite() && e.is_finite() && (-89.0..=89.0).contains(&e)) {
        return Err(bad());
    }
    Ok((a, e))
}

impl StyleArgs {
    fn style(&self) -> Result<Style> {
        if !(self.zoom.is_finite() && self.zoom > 0.0) {
            return Err(ViewerError::usage(
                "--zoom",
                format!("must be positive, got {}", self.zoom),
            ));
        }
        if self.ghosts == 0 {
            return Err(ViewerError::usage("--ghosts", "must be at least 1"));
        }
        Ok(Style {
            frames: self.frames.clone(),
            onion: self.onion,
            ghosts: self.ghosts,
            highlight: self.highlight.clone(),
            overlays: Overlays {
                trajectory: !self.no_trajectory,
                root_path: !self.no_root_path,
                shadows: !self.no_shadows,
            },
            view: self.view.as_deref().map(parse_view).transpose()?,
            zoom: self.zoom,
            labels: self.label.clone(),
            caption: self.caption,
            trail: self.trail,
            key_targets: self.key_targets,
            ..Style::default()
        })
    }
}

fn load_all(input: &InputArgs, quiet: bool) -> Result<Vec<Motion>> {
    let opts = LoadOptions {
        units_per_metre: input.units_per_metre,
        skeleton: input.skeleton.clone(),
        fps: input.fps,
    };
    input
        .inputs
        .iter()
        .map(|p| {
            let loaded = load::load(p, &opts)?;
            if !quiet {
                for n in &loaded.notes {
                    eprintln!("note: {n}");
                }
            }
            Ok(loaded.motion)
        })
        .collect()
}

fn render(args: &RenderArgs) -> Result<()> {
    let start = Instant::now();
    if args.output.is_none() && args.video.is_none() {
        return Err(ViewerError::usage(
            "--output",
            "give -o OUT.png, --video OUT.mp4, or both",
        ));
    }
    let size = parse_size(&args.size)?;
    let style = args.style.style()?;
    let motions = load_all(&args.input, args.quiet)?;
    let refs: Vec<&Motion> = motions.iter().collect();
    headless::catch_interrupts();
    let gpu = Gpu::headless(if args.gpu {
        AdapterChoice::Any
    } else {
        AdapterChoice::Software
    })?;
    if !matches!(args.samples, 1 | 4) {
        return Err(ViewerError::usage(
            "--samples",
            format!("must be 1 or 4, got {}", args.samples),
        ));
    }
    let mut off = Offscreen::new(&gpu, size, args.samples)?;
    let aspect = size.0 as f32 / refs.len() as f32 / size.1 as f32;

    if let Some(out) = &args.output {
        let (scenes, camera) = compose::figure(&refs, &style, aspect)?;
        let panels: Vec<Panel<'_>> = scenes
            .iter()
            .map(|s| Panel {
                scene: s,
                camera,
                light_azimuth: camera.azimuth,
            })
            .collect();
        let labels = compose::labels(&refs, &style, size, None);
        let pixels = off.render(&gpu, &panels, &labels)?;
        if headless::interrupted() {
            return Err(ViewerError::Interrupted);
        }
        headless::write_png(out, size, &pixels)?;
        if !args.quiet {
            let bodies: usize = scenes.iter().map(|s| s.bodies).sum();
            eprintln!(
                "wrote {} ({}x{}, {} frame{}{}) in {:.2} s on {}",
                out.display(),
                size.0,
                size.1,
                bodies,
                if bodies == 1 { "" } else { "s" },
                if style.onion { ", onion skin" } else { "" },
                start.elapsed().as_secs_f32(),
                gpu.describe(),
            );
        }
    }

    if let Some(out) = &args.video {
        let longest = refs.iter().map(|m| m.n_frames).max().unwrap_or(1);
        let play = match &style.frames {
            Some(spec) => frames::parse(spec, longest, "--frames")?,
            None => (0..longest).collect(),
        };
        let step = if play.len() > 1 { play[1] - play[0] } else { 1 };
        let fps = refs[0].fps / step.max(1) as f32;
        let camera = compose::video_camera(&refs, &style, aspect);
        let ground = scene::ground_height(&refs);
        let mut writer = VideoWriter::start(out, size, fps)?;
        let tty = std::io::stderr().is_terminal() && !args.quiet;
        for (i, &t) in play.iter().enumerate() {
            if headless::interrupted() {
                return Err(ViewerError::Interrupted);
            }
            let scenes: Vec<_> = refs
                .iter()
                .map(|m| {
                    let bodies = compose::video_bodies(m, &style, t)?;
                    Ok(scene::build(
                        m,
                        &bodies,
                        style.overlays,
                        &style.palette,
                        ground,
                    ))
                })
                .collect::<Result<_>>()?;
            let panels: Vec<Panel<'_>> = scenes
                .iter()
                .map(|s| Panel {
                    scene: s,
                    camera,
                    light_azimuth: camera.azimuth,
                })
                .collect();
            let counter = format!(
                "{:>4} / {}   {:5.2} s",
                t,
                longest - 1,
                t as f32 / refs[0].fps
            );
            let labels = compose::labels(&refs, &style, size, Some(counter));
            let pixels = off.render(&gpu, &panels, &labels)?;
            writer.push(&pixels)?;
            if tty {
                eprint!(
                    "\rrendering {} frame {}/{}",
                    out.display(),
                    i + 1,
                    play.len()
                );
            }
        }
        if tty {
            eprintln!();
        }
        if headless::interrupted() {
            return Err(ViewerError::Interrupted);
        }
        writer.finish()?;
        if !args.quiet {
            eprintln!(
                "wrote {} ({} frames at {fps} fps) in {:.2} s",
                out.display(),
                play.len(),
                start.elapsed().as_secs_f32()
            );
        }
    }
    Ok(())
}

fn view(args: &ViewArgs) -> Result<()> {
    let size = parse_size(&args.size)?;
    let style = args.style.style()?;
    let motions = load_all(&args.input, false)?;
    if args.screenshot.is_some() && args.exit_after.is_none() {
        return Err(ViewerError::usage("--screenshot", "needs --exit-after N"));
    }
    window::run(
        motions,
        window::Options {
            size,
            style,
            exit_after: args.exit_after,
            screenshot: args.screenshot.clone(),
        },
    )
}

fn json_str(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn info(args: &InfoArgs) -> Result<()> {
    let motions = load_all(&args.input, false)?;
    let items: Vec<String> = motions
        .iter()
        .map(|m| {
            let keys = m.keyframes();
            let traj = m.traj.as_ref().map_or(0, |t| t.mask.iter().filter(|&&x| x).count());
            format!(
                "{{\"path\": {}, \"frames\": {}, \"joints\": {}, \"fps\": {}, \"skeleton\": {}, \"keyframes\": [{}], \
                 \"trajectory_frames\": {}, \"height_m\": {:.4}, \"text\": {}}}",
                json_str(&m.source.to_string_lossy()),
                m.n_frames,
                m.n_joints(),
                m.fps,
                json_str(match m.kind {
                    ikmo_viewer::motion::SkeletonKind::HumanMl3d => "humanml3d",
                    ikmo_viewer::motion::SkeletonKind::Kit => "kit",
                    ikmo_viewer::motion::SkeletonKind::Custom => "custom",
                }),
                keys.iter().map(ToString::to_string).collect::<Vec<_>>().join(", "),
                traj,
                m.figure_height(),
                json_str(&m.text)
            )
        })
        .collect();
    if items.len() == 1 {
        println!("{}", items[0]);
    } else {
        println!("[{}]", items.join(", "));
    }
    Ok(())
}

fn main() -> ExitCode {
    // Bad input never panics (it is a ViewerError); a panic is a bug, so say so plainly.
    std::panic::set_hook(Box::new(|info| {
        eprintln!(
            "ikmo-viewer: internal error (a bug; please report it with the command line): {info}"
        );
    }));
    let cli = Cli::parse();
    if matches!(cli.command, Command::Render(_)) && std::env::var_os("NODEVICE_SELECT").is_none() {
        // Mesa's device-select layer only picks among GPUs, and on a headless machine it prints
        // a spurious Wayland error. Set while the process is still single-threaded.
        std::env::set_var("NODEVICE_SELECT", "1");
    }
    let result = match &cli.command {
        Command::Render(a) => render(a),
        Command::View(a) => view(a),
        Command::Info(a) => info(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ikmo-viewer: error: {e}");
            ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(1))
        }
    }
}
