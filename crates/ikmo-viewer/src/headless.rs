//! Rendering without a display: an offscreen target read back to memory, written as PNG or piped
//! into ffmpeg. Outputs are written to a temporary file beside the target and renamed, so an
//! interrupted render leaves nothing half-written.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

use crate::camera::OrbitCamera;
use crate::error::{Result, ViewerError};
use crate::gpu::Gpu;
use crate::overlay::{Label, Overlay};
use crate::render::{Look, Renderer, Targets, ViewGpu};
use crate::scene::Scene;

/// The colour format of offscreen renders (the shaders encode sRGB themselves).
pub const FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;

/// One viewport of a frame: a scene and the camera that sees it.
pub struct Panel<'a> {
    /// What to draw.
    pub scene: &'a Scene,
    /// From where.
    pub camera: OrbitCamera,
    /// Azimuth of the key light.
    pub light_azimuth: f32,
}

/// An offscreen renderer of a fixed size.
pub struct Offscreen {
    /// Image size.
    pub size: (u32, u32),
    renderer: Renderer,
    targets: Targets,
    texture: wgpu::Texture,
    view: wgpu::TextureView,
    readback: wgpu::Buffer,
    padded_row: u32,
    views: Vec<ViewGpu>,
    overlay: Option<Overlay>,
    /// Background and floor.
    pub look: Look,
}

impl Offscreen {
    /// Sets up an offscreen target of `size` on `gpu`, drawing with `samples` per pixel (1 or 4).
    ///
    /// # Errors
    /// [`ViewerError::Usage`] when the size exceeds what the adapter supports.
    pub fn new(gpu: &Gpu, size: (u32, u32), samples: u32) -> Result<Self> {
        let max = gpu.device.limits().max_texture_dimension_2d;
        if size.0 == 0 || size.1 == 0 || size.0 > max || size.1 > max {
            return Err(ViewerError::usage(
                "--size",
                format!(
                    "{}x{} is outside 1..={max} pixels per side on this adapter",
                    size.0, size.1
                ),
            ));
        }
        let device = &gpu.device;
        let renderer = Renderer::new(device, FORMAT, samples);
        let targets = Targets::new(device, FORMAT, size, samples);
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("frame"),
            size: wgpu::Extent3d {
                width: size.0,
                height: size.1,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        let padded_row = padded_row(size.0);
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: u64::from(padded_row) * u64::from(size.1),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        Ok(Self {
            size,
            renderer,
            targets,
            texture,
            view,
            readback,
            padded_row,
            views: Vec::new(),
            overlay: None,
            look: Look::default(),
        })
    }

    /// Renders `panels` side by side (equal widths) with `labels` on top; returns tight RGBA8.
    ///
    /// # Errors
    /// [`ViewerError::Gpu`] when the device reports an error or the read-back fails.
    pub fn render(&mut self, gpu: &Gpu, panels: &[Panel<'_>], labels: &[Label]) -> Result<Vec<u8>> {
        let device = &gpu.device;
        while self.views.len() < panels.len() {
            self.views.push(self.renderer.view(device));
        }
        let (w, h) = self.size;
        let n = panels.len().max(1) as u32;
        for (i, p) in panels.iter().enumerate() {
            // Panels after the first start 2 px later: the gap shows the clear colour as a divider.
            let x0 = w * i as u32 / n + if i > 0 { 2 } else { 0 };
            let x1 = w * (i as u32 + 1) / n;
            let rect = [x0 as f32, 0.0, (x1 - x0) as f32, h as f32];
            self.renderer.prepare(
                device,
                &gpu.queue,
                &mut self.views[i],
                p.scene,
                &p.camera,
                p.light_azimuth,
                &self.look,
                rect,
            );
        }
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("frame"),
        });
        self.renderer
            .encode_shadows(&mut encoder, &self.views[..panels.len()]);
        {
            let mut pass = self.targets.begin(&mut encoder, &self.view);
            for v in &self.views[..panels.len()] {
                self.renderer.draw(&mut pass, v);
            }
        }
        if !labels.is_empty() {
            let overlay = self
                .overlay
                .get_or_insert_with(|| Overlay::new(device, FORMAT));
            overlay.paint_labels(
                device,
                &gpu.queue,
                &mut encoder,
                &self.view,
                self.size,
                labels,
            );
        }
        read_back(
            gpu,
            encoder,
            &self.texture,
            &self.readback,
            self.padded_row,
            self.size,
        )
    }
}

/// Copies `texture` (RGBA8 or BGRA8, `size`) into `buffer` (rows of `padded_row` bytes), waits,
/// and returns tight RGBA8 rows.
///
/// # Errors
/// [`ViewerError::Gpu`] when the device reports an error or the map fails.
pub fn read_back(
    gpu: &Gpu,
    mut encoder: wgpu::CommandEncoder,
    texture: &wgpu::Texture,
    buffer: &wgpu::Buffer,
    padded_row: u32,
    size: (u32, u32),
) -> Result<Vec<u8>> {
    let (w, h) = size;
    encoder.copy_texture_to_buffer(
        wgpu::TexelCopyTextureInfo {
            texture,
            mip_level: 0,
            origin: wgpu::Origin3d::ZERO,
            aspect: wgpu::TextureAspect::All,
        },
        wgpu::TexelCopyBufferInfo {
            buffer,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(padded_row),
                rows_per_image: Some(h),
            },
        },
        wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
    gpu.queue.submit([encoder.finish()]);
    let slice = buffer.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    gpu.device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| ViewerError::Gpu(format!("waiting for the frame: {e}")))?;
    rx.recv()
        .map_err(|_| ViewerError::Gpu("the read-back never finished".into()))?
        .map_err(|e| ViewerError::Gpu(format!("reading the frame back: {e}")))?;
    gpu.check()?;
    let bgra = matches!(
        texture.format(),
        wgpu::TextureFormat::Bgra8Unorm | wgpu::TextureFormat::Bgra8UnormSrgb
    );
    let mut out = Vec::with_capacity((w * h * 4) as usize);
    {
        let data = slice
            .get_mapped_range()
            .map_err(|e| ViewerError::Gpu(format!("reading the frame back: {e}")))?;
        for row in data.chunks(padded_row as usize).take(h as usize) {
            out.extend_from_slice(&row[..(w * 4) as usize]);
        }
    }
    buffer.unmap();
    if bgra {
        for px in out.chunks_exact_mut(4) {
            px.swap(0, 2);
        }
    }
    Ok(out)
}

/// Bytes per row of a read-back buffer for images `width` wide (wgpu's 256-byte alignment).
#[must_use]
pub fn padded_row(width: u32) -> u32 {
    (width * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

/// A temporary path beside `target` that keeps its extension (ffmpeg and image pick the
/// format from it).
fn temp_beside(target: &Path) -> PathBuf {
    let name = target
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    let ext = target
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = format!(".{name}.{}.partial.{ext}", std::process::id());
    target.with_file_name(tmp)
}

fn ensure_parent(path: &Path) -> Result<()> {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => {
            std::fs::create_dir_all(p).map_err(|e| ViewerError::io(p, e))
        }
        _ => Ok(()),
    }
}

/// Writes RGBA8 pixels as a PNG, atomically.
///
/// # Errors
/// [`ViewerError::Io`] when the file cannot be written.
pub fn write_png(path: &Path, size: (u32, u32), rgba: &[u8]) -> Result<()> {
    ensure_parent(path)?;
    let tmp = temp_beside(path);
    let result = image::save_buffer_with_format(
        &tmp,
        rgba,
        size.0,
        size.1,
        image::ExtendedColorType::Rgba8,
        image::ImageFormat::Png,
    )
    .map_err(|e| ViewerError::io(path, std::io::Error::other(e.to_string())))
    .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| ViewerError::io(path, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Finds ffmpeg: `$IKMO_FFMPEG`, else `ffmpeg` on the PATH.
#[must_use]
pub fn ffmpeg_command() -> PathBuf {
    std::env::var_os("IKMO_FFMPEG").map_or_else(|| PathBuf::from("ffmpeg"), PathBuf::from)
}

/// A video being encoded by an ffmpeg child process from raw RGBA frames.
pub struct VideoWriter {
    child: Child,
    target: PathBuf,
    tmp: PathBuf,
    frame_bytes: usize,
    done: bool,
}

impl VideoWriter {
    /// Starts ffmpeg writing `target` (format from its extension) at `fps`.
    ///
    /// # Errors
    /// [`ViewerError::Video`] when ffmpeg is missing or the size is odd (H.264 needs even sizes).
    pub fn start(target: &Path, size: (u32, u32), fps: f32) -> Result<Self> {
        if size.0 % 2 == 1 || size.1 % 2 == 1 {
            return Err(ViewerError::usage(
                "--size",
                format!(
                    "{}x{}: videos need an even width and height",
                    size.0, size.1
                ),
            ));
        }
        ensure_parent(target)?;
        let tmp = temp_beside(target);
        let ext = target
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        let mut cmd = Command::new(ffmpeg_command());
        cmd.args([
            "-hide_banner",
            "-loglevel",
            "error",
            "-y",
            "-f",
            "rawvideo",
            "-pixel_format",
            "rgba",
        ])
        .args(["-video_size", &format!("{}x{}", size.0, size.1)])
        .args(["-framerate", &format!("{fps}")])
        .args(["-i", "-"]);
        match ext.as_str() {
            "mp4" | "mov" | "mkv" => {
                cmd.args([
                    "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "18", "-preset", "fast",
                ]);
                if ext != "mkv" {
                    cmd.args(["-movflags", "+faststart"]);
                }
            }
            "webm" => {
                cmd.args([
                    "-c:v",
                    "libvpx-vp9",
                    "-pix_fmt",
                    "yuv420p",
                    "-b:v",
                    "0",
                    "-crf",
                    "32",
                ]);
            }
            "gif" => {}
            other => {
                return Err(ViewerError::usage(
                    "--video",
                    format!(
                    "unsupported video extension {other:?}; use .mp4, .mov, .mkv, .webm or .gif"
                ),
                ))
            }
        }
        cmd.arg(&tmp)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let child = cmd.spawn().map_err(|e| {
            ViewerError::Video(format!(
                "cannot run {} ({e}); install ffmpeg (Debian/Ubuntu: apt-get install ffmpeg) or set IKMO_FFMPEG",
                ffmpeg_command().display()
            ))
        })?;
        Ok(Self {
            child,
            target: target.to_path_buf(),
            tmp,
            frame_bytes: (size.0 * size.1 * 4) as usize,
            done: false,
        })
    }

    /// Sends one frame.
    ///
    /// # Errors
    /// [`ViewerError::Video`] when ffmpeg stopped early.
    pub fn push(&mut self, rgba: &[u8]) -> Result<()> {
        debug_assert_eq!(rgba.len(), self.frame_bytes);
        let stdin = self
            .child
            .stdin
            .as_mut()
            .ok_or_else(|| ViewerError::Video("ffmpeg's input is closed".into()))?;
        if stdin.write_all(rgba).is_err() {
            return Err(self.failure("ffmpeg stopped reading frames"));
        }
        Ok(())
    }

    fn failure(&mut self, what: &str) -> ViewerError {
        drop(self.child.stdin.take());
        let mut err = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut err);
        }
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.tmp);
        self.done = true;
        ViewerError::Video(format!("{what}: {}", err.trim()))
    }

    /// Closes the stream, waits for ffmpeg, and moves the file into place.
    ///
    /// # Errors
    /// [`ViewerError::Video`] when ffmpeg fails.
    pub fn finish(mut self) -> Result<()> {
        drop(self.child.stdin.take());
        let mut err = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut err);
        }
        let status = self
            .child
            .wait()
            .map_err(|e| ViewerError::Video(format!("waiting for ffmpeg: {e}")))?;
        self.done = true;
        if !status.success() {
            let _ = std::fs::remove_file(&self.tmp);
            return Err(ViewerError::Video(format!(
                "ffmpeg failed ({status}): {}",
                err.trim()
            )));
        }
        std::fs::rename(&self.tmp, &self.target).map_err(|e| ViewerError::io(&self.target, e))
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if !self.done {
            let _ = self.child.kill();
            let _ = self.child.wait();
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);
static HANDLER: Once = Once::new();

/// Installs the Ctrl-C handler (once per process) that makes [`interrupted`] true, so long
/// renders stop cleanly and remove their partial output.
pub fn catch_interrupts() {
    HANDLER.call_once(|| {
        // Failing to install (another handler exists) only loses the clean stop.
        let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, Ordering::SeqCst));
    });
}

/// Whether Ctrl-C was pressed since [`catch_interrupts`].
#[must_use]
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}
