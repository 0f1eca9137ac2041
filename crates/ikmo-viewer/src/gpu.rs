//! The wgpu instance, adapter and device, with device errors collected instead of panicking.

use std::sync::{Arc, Mutex};

use crate::error::{Result, ViewerError};

/// Which adapter to ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdapterChoice {
    /// The software (fallback) adapter, e.g. Mesa's lavapipe: the same pixels on every machine,
    /// no display or GPU needed. The default for headless renders.
    Software,
    /// The best adapter there is (a GPU when present), falling back to software.
    Any,
}

/// A device ready to draw with.
pub struct Gpu {
    /// The instance (needed to make window surfaces).
    pub instance: wgpu::Instance,
    /// The adapter.
    pub adapter: wgpu::Adapter,
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    errors: Arc<Mutex<Vec<String>>>,
}

impl Gpu {
    /// Opens an adapter and device; `surface` (for windows) must be presentable by it.
    ///
    /// # Errors
    /// [`ViewerError::Gpu`] when no adapter matches, with what to install.
    pub fn new(
        instance: wgpu::Instance,
        choice: AdapterChoice,
        surface: Option<&wgpu::Surface<'_>>,
    ) -> Result<Self> {
        let ask = |fallback: bool| {
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: fallback,
                compatible_surface: surface,
                apply_limit_buckets: false,
            }))
        };
        let adapter = match choice {
            AdapterChoice::Software => ask(true),
            AdapterChoice::Any => ask(false).or_else(|_| ask(true)),
        }
        .map_err(|e| {
            ViewerError::Gpu(format!(
                "no {}graphics adapter ({e}). For headless rendering install Mesa's software Vulkan \
                 driver (Debian/Ubuntu: apt-get install mesa-vulkan-drivers libvulkan1)",
                if choice == AdapterChoice::Software { "software " } else { "" }
            ))
        })?;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("ikmo-viewer"),
            required_features: wgpu::Features::empty(),
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| {
            ViewerError::Gpu(format!(
                "cannot open a device on {}: {e}",
                adapter.get_info().name
            ))
        })?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        Ok(Self {
            instance,
            adapter,
            device,
            queue,
            errors,
        })
    }

    /// A headless device (no window system).
    ///
    /// # Errors
    /// See [`Gpu::new`].
    pub fn headless(choice: AdapterChoice) -> Result<Self> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        Self::new(instance, choice, None)
    }

    /// The adapter's name and backend, for logs.
    #[must_use]
    pub fn describe(&self) -> String {
        let i = self.adapter.get_info();
        format!("{} ({:?}, {:?})", i.name, i.backend, i.device_type)
    }

    /// Fails with the first device error reported since the last check.
    ///
    /// # Errors
    /// [`ViewerError::Gpu`] with the device's message.
    pub fn check(&self) -> Result<()> {
        let mut v = self
            .errors
            .lock()
            .map_err(|_| ViewerError::Gpu("error log poisoned".into()))?;
        let first = v.drain(..).next();
        match first {
            Some(e) => Err(ViewerError::Gpu(e)),
            None => Ok(()),
        }
    }
}
