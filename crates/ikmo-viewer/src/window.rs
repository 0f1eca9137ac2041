//! The interactive viewer: a winit window, the scene drawn with wgpu, and egui controls
//! (play/pause, timeline scrubbing, speed, frame counter, display toggles, side by side).
//!
//! Mouse: left drag orbits, right/middle drag (or shift + left) pans, the wheel zooms.
//! Keys: space play/pause, left/right step, Home/End, O onion skin, F follow, R reset view,
//! S side by side, +/- speed, Q/Esc quit.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use glam::Vec3;
use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::{ElementState, KeyEvent, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use crate::camera::OrbitCamera;
use crate::compose::{self, Style};
use crate::error::{Result, ViewerError};
use crate::gpu::{AdapterChoice, Gpu};
use crate::headless;
use crate::motion::Motion;
use crate::overlay::Overlay;
use crate::render::{Renderer, Targets, ViewGpu, MSAA};
use crate::scene::{self, Scene};

/// Viewer options from the command line.
#[derive(Debug, Clone)]
pub struct Options {
    /// Initial window size.
    pub size: (u32, u32),
    /// Display style (onion skin, overlays, camera, labels).
    pub style: Style,
    /// Close after this many drawn frames (smoke tests).
    pub exit_after: Option<u64>,
    /// Save the last frame there before closing.
    pub screenshot: Option<PathBuf>,
}

/// Opens the viewer on `motions` (one, or two side by side) and runs until the window closes.
///
/// # Errors
/// [`ViewerError::Gpu`] when there is no display or no adapter can present to it.
pub fn run(motions: Vec<Motion>, opts: Options) -> Result<()> {
    if motions.is_empty() {
        return Err(ViewerError::usage("inputs", "nothing to show"));
    }
    let event_loop = EventLoop::new().map_err(|e| {
        ViewerError::Gpu(format!(
            "cannot open a window ({e}); the viewer needs a display (set DISPLAY, or run under xvfb-run); \
             `ikmo-viewer render` works without one"
        ))
    })?;
    event_loop.set_control_flow(ControlFlow::Wait);
    let mut app = App::new(motions, opts);
    event_loop
        .run_app(&mut app)
        .map_err(|e| ViewerError::Gpu(format!("window event loop: {e}")))?;
    app.result
}

struct Surface {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    gpu: Gpu,
    renderer: Renderer,
    targets: Targets,
    views: Vec<ViewGpu>,
    overlay: Overlay,
    egui: egui_winit::State,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Drag {
    Orbit,
    Pan,
}

struct App {
    motions: Vec<Motion>,
    opts: Options,
    style: Style,
    gfx: Option<Surface>,
    result: Result<()>,
    // Playback.
    playing: bool,
    time: f64,
    speed: f32,
    looping: bool,
    last_tick: Instant,
    // Display.
    show_keyframes: bool,
    side_by_side: bool,
    follow: bool,
    camera: OrbitCamera,
    home: OrbitCamera,
    light_azimuth: f32,
    // Input.
    drag: Option<Drag>,
    cursor: Option<(f64, f64)>,
    shift: bool,
    viewport: [f32; 4],
    frames_drawn: u64,
}

impl App {
    fn new(motions: Vec<Motion>, opts: Options) -> Self {
        let style = opts.style.clone();
        let refs: Vec<&Motion> = motions.iter().collect();
        let n = if motions.len() > 1 { 2.0 } else { 1.0 };
        let aspect = opts.size.0 as f32 / n / opts.size.1 as f32;
        let home = compose::video_camera(&refs, &style, aspect);
        Self {
            style,
            gfx: None,
            result: Ok(()),
            playing: opts.exit_after.is_none(),
            time: 0.0,
            speed: 1.0,
            looping: true,
            last_tick: Instant::now(),
            show_keyframes: true,
            side_by_side: motions.len() > 1,
            follow: false,
            camera: home,
            home,
            light_azimuth: home.azimuth,
            drag: None,
            cursor: None,
            shift: false,
            viewport: [0.0, 0.0, opts.size.0 as f32, opts.size.1 as f32],
            frames_drawn: 0,
            motions,
            opts,
        }
    }

    fn fps(&self) -> f32 {
        self.motions[0].fps
    }

    fn n_frames(&self) -> usize {
        self.motions.iter().map(|m| m.n_frames).max().unwrap_or(1)
    }

    fn frame(&self) -> usize {
        ((self.time * f64::from(self.fps())).floor() as usize).min(self.n_frames() - 1)
    }

    fn set_frame(&mut self, f: usize) {
        self.time = (f.min(self.n_frames() - 1) as f64 + 0.5) / f64::from(self.fps());
    }

    fn tick(&mut self) {
        let now = Instant::now();
        let dt = now.duration_since(self.last_tick).as_secs_f64().min(0.25);
        self.last_tick = now;
        if !self.playing {
            return;
        }
        self.time += dt * f64::from(self.speed);
        let end = self.n_frames() as f64 / f64::from(self.fps());
        if self.time >= end {
            if self.looping {
                self.time %= end;
            } else {
                self.time = end - 1e-6;
                self.playing = false;
            }
        }
    }

    fn init(&mut self, event_loop: &ActiveEventLoop) -> Result<()> {
        let title = format!(
            "ikmo viewer - {}",
            self.motions
                .iter()
                .map(|m| m.label.as_str())
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let attrs = Window::default_attributes()
            .with_title(title)
            .with_inner_size(PhysicalSize::new(self.opts.size.0, self.opts.size.1));
        let window = Arc::new(
            event_loop
                .create_window(attrs)
                .map_err(|e| ViewerError::Gpu(format!("cannot create a window: {e}")))?,
        );
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let surface = instance
            .create_surface(Arc::clone(&window))
            .map_err(|e| ViewerError::Gpu(format!("cannot draw into the window: {e}")))?;
        let gpu = Gpu::new(instance, AdapterChoice::Any, Some(&surface))?;
        let size = window.inner_size();
        let mut config = surface
            .get_default_config(&gpu.adapter, size.width.max(1), size.height.max(1))
            .ok_or_else(|| {
                ViewerError::Gpu(format!("{} cannot present to this window", gpu.describe()))
            })?;
        let caps = surface.get_capabilities(&gpu.adapter);
        // Prefer a non-sRGB format: the scene shaders encode sRGB, and egui expects gamma space.
        if let Some(f) = caps.formats.iter().find(|f| !f.is_srgb()) {
            config.format = *f;
        }
        config.present_mode = wgpu::PresentMode::AutoVsync;
        surface.configure(&gpu.device, &config);
        let renderer = Renderer::new(&gpu.device, config.format, MSAA);
        let targets = Targets::new(
            &gpu.device,
            config.format,
            (config.width, config.height),
            MSAA,
        );
        let overlay = Overlay::new(&gpu.device, config.format);
        let max_side = gpu.device.limits().max_texture_dimension_2d as usize;
        let egui = egui_winit::State::new(
            overlay.ctx.clone(),
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            Some(max_side),
        );
        self.gfx = Some(Surface {
            window,
            surface,
            config,
            gpu,
            renderer,
            targets,
            views: Vec::new(),
            overlay,
            egui,
        });
        Ok(())
    }

    fn resize(&mut self, size: PhysicalSize<u32>) {
        if let Some(g) = &mut self.gfx {
            if size.width == 0 || size.height == 0 {
                return;
            }
            g.config.width = size.width;
            g.config.height = size.height;
            g.surface.configure(&g.gpu.device, &g.config);
            g.targets = Targets::new(
                &g.gpu.device,
                g.config.format,
                (size.width, size.height),
                MSAA,
            );
        }
    }

    /// The scenes of the current frame, one per viewport.
    fn scenes(&self) -> Result<Vec<Scene>> {
        let t = self.frame();
        let refs: Vec<&Motion> = self.motions.iter().collect();
        let ground = scene::ground_height(&refs);
        let mut out = Vec::new();
        for (i, m) in self.motions.iter().enumerate() {
            let keys = compose::keyframes(m, &self.style)?;
            let step = (m.fps / 5.0).round().max(1.0) as usize;
            let trail = if self.style.onion {
                self.style.trail
            } else {
                0
            };
            let mut palette = self.style.palette;
            if i == 1 && !self.side_by_side {
                // Overlaid: tell the second motion apart by its body and path colours.
                palette.body = [196, 110, 80];
                palette.root_path = [70, 140, 200];
            }
            let mut bodies = scene::animation_bodies(
                t.min(m.n_frames - 1),
                &keys,
                trail,
                step,
                self.show_keyframes,
                &palette,
            );
            if self.style.key_targets {
                bodies.extend(compose::target_bodies(m, &palette));
            }
            out.push(scene::build(
                m,
                &bodies,
                self.style.overlays,
                &palette,
                ground,
            ));
        }
        if !self.side_by_side && out.len() > 1 {
            let second = out.pop().expect("two scenes");
            out[0].merge(&second);
        }
        Ok(out)
    }

    fn ui(&mut self, ui: &mut egui::Ui) {
        let n = self.n_frames();
        let fps = self.fps();
        egui::Panel::bottom("timeline").show(ui, |ui| {
            ui.add_space(4.0);
            ui.horizontal(|ui| {
                if ui
                    .button(if self.playing { "Pause" } else { "Play" })
                    .clicked()
                {
                    self.playing = !self.playing;
                    if self.playing && self.frame() + 1 >= n && !self.looping {
                        self.time = 0.0;
                    }
                }
                if ui
                    .button("|<")
                    .on_hover_text("First frame (Home)")
                    .clicked()
                {
                    self.set_frame(0);
                }
                if ui
                    .button("<")
                    .on_hover_text("Previous frame (Left)")
                    .clicked()
                {
                    self.playing = false;
                    self.set_frame(self.frame().saturating_sub(1));
                }
                if ui.button(">").on_hover_text("Next frame (Right)").clicked() {
                    self.playing = false;
                    self.set_frame(self.frame() + 1);
                }
                let mut f = self.frame();
                let width = (ui.available_width() - 390.0).max(120.0);
                ui.spacing_mut().slider_width = width;
                if ui
                    .add(egui::Slider::new(&mut f, 0..=n - 1).show_value(false))
                    .changed()
                {
                    self.set_frame(f);
                }
                ui.monospace(format!(
                    "{:>4} / {}  {:6.2} s",
                    self.frame(),
                    n - 1,
                    self.frame() as f32 / fps
                ));
                ui.separator();
                ui.label("speed");
                egui::ComboBox::from_id_salt("speed")
                    .selected_text(format!("{}x", self.speed))
                    .width(60.0)
                    .show_ui(ui, |ui| {
                        for s in [0.1, 0.25, 0.5, 1.0, 1.5, 2.0, 4.0] {
                            ui.selectable_value(&mut self.speed, s, format!("{s}x"));
                        }
                    });
                ui.checkbox(&mut self.looping, "loop");
            });
            ui.add_space(4.0);
        });
        egui::Panel::left("display")
            .default_size(210.0)
            .show(ui, |ui| {
                ui.heading("Display");
                ui.checkbox(&mut self.style.onion, "Onion skin (O)");
                ui.add_enabled(
                    self.style.onion,
                    egui::Slider::new(&mut self.style.trail, 1..=30).text("ghosts"),
                );
                ui.checkbox(&mut self.show_keyframes, "Keyframes");
                ui.checkbox(&mut self.style.key_targets, "Keyframe targets");
                ui.checkbox(&mut self.style.overlays.trajectory, "Target trajectory");
                ui.checkbox(&mut self.style.overlays.root_path, "Root path");
                ui.checkbox(&mut self.style.overlays.shadows, "Shadows");
                if self.motions.len() > 1 {
                    ui.checkbox(&mut self.side_by_side, "Side by side (S)");
                }
                ui.checkbox(&mut self.follow, "Follow the body (F)");
                if ui.button("Reset view (R)").clicked() {
                    self.camera = self.home;
                }
                ui.separator();
                for m in &self.motions {
                    ui.strong(&m.label);
                    let keys = m.keyframes();
                    ui.label(format!(
                        "{} frames at {} fps, {} joints",
                        m.n_frames,
                        m.fps,
                        m.n_joints()
                    ));
                    if !keys.is_empty() {
                        ui.label(format!("keyframes: {keys:?}"));
                    }
                    if let Some(t) = &m.traj {
                        ui.label(format!(
                            "trajectory targets: {}",
                            t.mask.iter().filter(|&&x| x).count()
                        ));
                    }
                    if !m.text.is_empty() {
                        ui.label(
                            egui::RichText::new(format!("\u{201c}{}\u{201d}", m.text)).italics(),
                        );
                    }
                    ui.add_space(6.0);
                }
            });
        // What is left is the 3D view.
        let r = ui.available_rect_before_wrap();
        let ppp = ui.ctx().pixels_per_point();
        let viewport = [
            r.min.x * ppp,
            r.min.y * ppp,
            r.width() * ppp,
            r.height() * ppp,
        ];
        if viewport[2] != self.viewport[2] || viewport[3] != self.viewport[3] {
            // Refit the home view to the panels' real shape; keep a view the user has moved.
            let panels = if self.side_by_side {
                self.motions.len() as f32
            } else {
                1.0
            };
            let aspect = viewport[2] / panels / viewport[3].max(1.0);
            let refs: Vec<&Motion> = self.motions.iter().collect();
            let home = compose::video_camera(&refs, &self.style, aspect);
            if self.camera == self.home {
                self.camera = home;
            }
            self.home = home;
        }
        self.viewport = viewport;
    }

    fn redraw(&mut self) -> Result<()> {
        self.tick();
        if self.follow {
            let m = &self.motions[0];
            let p = m.root(self.frame());
            self.camera.target = self.camera.target.lerp(Vec3::new(p.x, p.y, p.z), 0.15);
        }
        let Some(mut g) = self.gfx.take() else {
            return Ok(());
        };
        let result = self.draw(&mut g);
        self.gfx = Some(g);
        result
    }

    fn draw(&mut self, g: &mut Surface) -> Result<()> {
        let raw = g.egui.take_egui_input(&g.window);
        let ctx = g.overlay.ctx.clone();
        let out = ctx.run_ui(raw, |ui| self.ui(ui));
        g.egui
            .handle_platform_output(&g.window, out.platform_output.clone());
        let scenes = self.scenes()?;
        let [vx, vy, vw, vh] = self.viewport;
        let size = (g.config.width, g.config.height);
        let (vx, vy) = (
            vx.clamp(0.0, size.0 as f32 - 1.0),
            vy.clamp(0.0, size.1 as f32 - 1.0),
        );
        let vw = vw.min(size.0 as f32 - vx).max(1.0);
        let vh = vh.min(size.1 as f32 - vy).max(1.0);
        while g.views.len() < scenes.len() {
            g.views.push(g.renderer.view(&g.gpu.device));
        }
        let n = scenes.len() as f32;
        for (i, s) in scenes.iter().enumerate() {
            let x0 = (vx + vw * i as f32 / n).floor() + if i > 0 { 2.0 } else { 0.0 };
            let x1 = (vx + vw * (i as f32 + 1.0) / n).floor();
            let rect = [x0, vy.floor(), (x1 - x0).max(1.0), vh.floor().max(1.0)];
            let look = crate::render::Look::default();
            g.renderer.prepare(
                &g.gpu.device,
                &g.gpu.queue,
                &mut g.views[i],
                s,
                &self.camera,
                self.light_azimuth,
                &look,
                rect,
            );
        }
        let mut encoder = g
            .gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("window frame"),
            });
        // egui's texture changes are applied before anything can skip the frame.
        let prepared = g
            .overlay
            .prepare(&g.gpu.device, &g.gpu.queue, &mut encoder, size, out);
        let frame = match g.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(f)
            | wgpu::CurrentSurfaceTexture::Suboptimal(f) => f,
            other => {
                g.overlay.finish(prepared);
                g.gpu.queue.submit([encoder.finish()]);
                return match other {
                    wgpu::CurrentSurfaceTexture::Validation => Err(ViewerError::Gpu(
                        "the window surface reported a validation error".into(),
                    )),
                    wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                        g.surface.configure(&g.gpu.device, &g.config);
                        g.window.request_redraw();
                        Ok(())
                    }
                    _ => Ok(()),
                };
            }
        };
        let view = frame
            .texture
            .create_view(&wgpu::TextureViewDescriptor::default());
        self.draw_into(g, &mut encoder, &view, scenes.len(), &prepared);
        let last = self
            .opts
            .exit_after
            .is_some_and(|n| self.frames_drawn + 1 >= n);
        let shot = if last && self.opts.screenshot.is_some() {
            let texture = g.gpu.device.create_texture(&wgpu::TextureDescriptor {
                label: Some("screenshot"),
                size: wgpu::Extent3d {
                    width: size.0,
                    height: size.1,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: g.config.format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
                view_formats: &[],
            });
            let shot_view = texture.create_view(&wgpu::TextureViewDescriptor::default());
            self.draw_into(g, &mut encoder, &shot_view, scenes.len(), &prepared);
            Some(texture)
        } else {
            None
        };
        g.overlay.finish(prepared);
        g.window.pre_present_notify();
        match shot {
            Some(texture) => {
                let row = headless::padded_row(size.0);
                let buffer = g.gpu.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("screenshot"),
                    size: u64::from(row) * u64::from(size.1),
                    usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                    mapped_at_creation: false,
                });
                let rgba = headless::read_back(&g.gpu, encoder, &texture, &buffer, row, size)?;
                g.gpu.queue.present(frame);
                if let Some(path) = &self.opts.screenshot {
                    headless::write_png(path, size, &rgba)?;
                }
            }
            None => {
                g.gpu.queue.submit([encoder.finish()]);
                g.gpu.queue.present(frame);
            }
        }
        g.gpu.check()?;
        self.frames_drawn += 1;
        Ok(())
    }

    fn draw_into(
        &self,
        g: &Surface,
        encoder: &mut wgpu::CommandEncoder,
        target: &wgpu::TextureView,
        n_views: usize,
        prepared: &crate::overlay::Prepared,
    ) {
        g.renderer.encode_shadows(encoder, &g.views[..n_views]);
        {
            let mut pass = g.targets.begin(encoder, target);
            for v in &g.views[..n_views] {
                g.renderer.draw(&mut pass, v);
            }
        }
        g.overlay.draw(encoder, target, prepared);
    }

    fn key(&mut self, event: &KeyEvent, event_loop: &ActiveEventLoop) {
        if event.state != ElementState::Pressed {
            return;
        }
        match &event.logical_key {
            Key::Named(NamedKey::Space) => self.playing = !self.playing,
            Key::Named(NamedKey::ArrowRight) => {
                self.playing = false;
                self.set_frame(self.frame() + 1);
            }
            Key::Named(NamedKey::ArrowLeft) => {
                self.playing = false;
                self.set_frame(self.frame().saturating_sub(1));
            }
            Key::Named(NamedKey::Home) => self.set_frame(0),
            Key::Named(NamedKey::End) => self.set_frame(self.n_frames() - 1),
            Key::Named(NamedKey::Escape) => event_loop.exit(),
            Key::Character(c) => match c.as_str() {
                "o" | "O" => self.style.onion = !self.style.onion,
                "f" | "F" => self.follow = !self.follow,
                "r" | "R" => self.camera = self.home,
                "s" | "S" if self.motions.len() > 1 => self.side_by_side = !self.side_by_side,
                "+" | "=" => self.speed = (self.speed * 2.0).min(8.0),
                "-" => self.speed = (self.speed / 2.0).max(0.0625),
                "q" | "Q" => event_loop.exit(),
                _ => {}
            },
            _ => {}
        }
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.gfx.is_some() {
            return;
        }
        if let Err(e) = self.init(event_loop) {
            self.result = Err(e);
            event_loop.exit();
            return;
        }
        self.last_tick = Instant::now();
        if let Some(g) = &self.gfx {
            g.window.request_redraw();
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let Some(g) = &mut self.gfx else { return };
        let response = g.egui.on_window_event(&g.window, &event);
        if response.repaint {
            g.window.request_redraw();
        }
        let egui_wants_pointer = g.overlay.ctx.egui_wants_pointer_input();
        let egui_wants_keys = g.overlay.ctx.egui_wants_keyboard_input();
        let window = Arc::clone(&g.window);
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(size) => {
                self.resize(size);
                window.request_redraw();
            }
            WindowEvent::RedrawRequested => {
                if let Err(e) = self.redraw() {
                    self.result = Err(e);
                    event_loop.exit();
                    return;
                }
                if self.opts.exit_after.is_some_and(|n| self.frames_drawn >= n) {
                    event_loop.exit();
                }
            }
            WindowEvent::ModifiersChanged(m) => self.shift = m.state().shift_key(),
            WindowEvent::KeyboardInput { event, .. } if !response.consumed && !egui_wants_keys => {
                self.key(&event, event_loop);
                window.request_redraw();
            }
            WindowEvent::MouseInput { state, button, .. } => {
                if state == ElementState::Released {
                    self.drag = None;
                } else if !egui_wants_pointer && !response.consumed {
                    self.drag = match button {
                        MouseButton::Left if self.shift => Some(Drag::Pan),
                        MouseButton::Left => Some(Drag::Orbit),
                        MouseButton::Right | MouseButton::Middle => Some(Drag::Pan),
                        _ => None,
                    };
                }
            }
            WindowEvent::CursorMoved { position, .. } => {
                if let (Some(drag), Some((x0, y0))) = (self.drag, self.cursor) {
                    let (dx, dy) = ((position.x - x0) as f32, (position.y - y0) as f32);
                    let h = self.viewport[3].max(1.0);
                    match drag {
                        Drag::Orbit => self.camera.orbit(dx * 0.006, dy * 0.006),
                        Drag::Pan => self.camera.pan(dx / h, dy / h),
                    }
                    window.request_redraw();
                }
                self.cursor = Some((position.x, position.y));
            }
            WindowEvent::MouseWheel { delta, .. } if !egui_wants_pointer => {
                let lines = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y,
                    MouseScrollDelta::PixelDelta(p) => p.y as f32 / 60.0,
                };
                self.camera.zoom(0.9f32.powf(lines));
                window.request_redraw();
            }
            _ => {}
        }
    }

    fn about_to_wait(&mut self, _event_loop: &ActiveEventLoop) {
        if let Some(g) = &self.gfx {
            if self.playing || self.follow || self.opts.exit_after.is_some() {
                g.window.request_redraw();
            }
        }
    }
}
