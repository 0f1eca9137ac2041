//! Text and UI drawn over the scene with egui: labels and captions in headless renders, and the
//! window's controls. Both end in [`Overlay::paint_output`].

use egui::{Align2, Color32, FontId, LayerId, Order, Pos2, Rect, Vec2};

/// Where a label's position refers to on its text box.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Anchor {
    /// Top-left corner.
    TopLeft,
    /// Middle of the top edge.
    TopCenter,
    /// Middle of the bottom edge.
    BottomCenter,
}

/// A line (or wrapped paragraph) of text.
#[derive(Debug, Clone, PartialEq)]
pub struct Label {
    /// The text.
    pub text: String,
    /// Position in pixels.
    pub pos: [f32; 2],
    /// Which point of the text box sits at `pos`.
    pub anchor: Anchor,
    /// Font size in pixels.
    pub size: f32,
    /// sRGB colour.
    pub color: [u8; 3],
    /// Wrap width in pixels, if the text may wrap.
    pub wrap: Option<f32>,
}

/// egui's context and wgpu renderer.
pub struct Overlay {
    /// The egui context (the window drives it with input; headless renders only paint).
    pub ctx: egui::Context,
    renderer: egui_wgpu::Renderer,
}

impl Overlay {
    /// An overlay drawing into targets of `format`.
    #[must_use]
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat) -> Self {
        let ctx = egui::Context::default();
        ctx.set_visuals(egui::Visuals::light());
        let renderer =
            egui_wgpu::Renderer::new(device, format, egui_wgpu::RendererOptions::default());
        Self { ctx, renderer }
    }

    /// Paints `labels` over `target` (already holding the scene).
    pub fn paint_labels(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        target: &wgpu::TextureView,
        size: (u32, u32),
        labels: &[Label],
    ) {
        if labels.is_empty() {
            return;
        }
        let raw = egui::RawInput {
            screen_rect: Some(Rect::from_min_size(
                Pos2::ZERO,
                Vec2::new(size.0 as f32, size.1 as f32),
            )),
            ..Default::default()
        };
        let out = self.ctx.run_ui(raw, |ui| {
            let painter = ui
                .ctx()
                .layer_painter(LayerId::new(Order::Foreground, egui::Id::unique("labels")));
            for l in labels {
                let color = Color32::from_rgb(l.color[0], l.color[1], l.color[2]);
                let galley = painter.layout(
                    l.text.clone(),
                    FontId::proportional(l.size),
                    color,
                    l.wrap.unwrap_or(f32::INFINITY),
                );
                let anchor = match l.anchor {
                    Anchor::TopLeft => Align2::LEFT_TOP,
                    Anchor::TopCenter => Align2::CENTER_TOP,
                    Anchor::BottomCenter => Align2::CENTER_BOTTOM,
                };
                let rect = anchor.anchor_size(Pos2::new(l.pos[0], l.pos[1]), galley.size());
                painter.galley(rect.min, galley, color);
            }
        });
        self.paint_output(device, queue, encoder, target, size, out);
    }

    /// Uploads and draws one egui frame's output over `target`.
    pub fn paint_output(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        target: &wgpu::TextureView,
        size: (u32, u32),
        out: egui::FullOutput,
    ) {
        let prepared = self.prepare(device, queue, encoder, size, out);
        self.draw(encoder, target, &prepared);
        self.finish(prepared);
    }

    /// Tessellates one egui frame and uploads its textures and buffers.
    pub fn prepare(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        size: (u32, u32),
        mut out: egui::FullOutput,
    ) -> Prepared {
        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [size.0, size.1],
            pixels_per_point: out.pixels_per_point,
        };
        // Take the texture changes out: egui asserts that none is dropped unapplied.
        let set = std::mem::take(&mut out.textures_delta.set);
        let free = std::mem::take(&mut out.textures_delta.free);
        let prims = self
            .ctx
            .tessellate(std::mem::take(&mut out.shapes), out.pixels_per_point);
        for (id, deltas) in &set {
            for delta in deltas {
                self.renderer.update_texture(device, queue, *id, delta);
            }
        }
        let extra = self
            .renderer
            .update_buffers(device, queue, encoder, &prims, &screen);
        if !extra.is_empty() {
            queue.submit(extra);
        }
        Prepared {
            prims,
            screen,
            free: free.into_iter().collect(),
        }
    }

    /// Draws a prepared frame over `target` (may be called for several targets).
    pub fn draw(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        target: &wgpu::TextureView,
        prepared: &Prepared,
    ) {
        let pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("overlay"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: target,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Load,
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        let mut pass = pass.forget_lifetime();
        self.renderer
            .render(&mut pass, &prepared.prims, &prepared.screen);
    }

    /// Frees the textures egui no longer needs.
    pub fn finish(&mut self, prepared: Prepared) {
        for id in &prepared.free {
            self.renderer.free_texture(id);
        }
    }
}

/// One egui frame, ready to draw.
pub struct Prepared {
    prims: Vec<egui::ClippedPrimitive>,
    screen: egui_wgpu::ScreenDescriptor,
    free: Vec<egui::TextureId>,
}
