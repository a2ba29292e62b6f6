//! The device context: adapter choice, the limits a plan needs, and errors that would otherwise
//! be panics (uncaptured validation errors, out-of-memory, device loss) turned into typed
//! [`crate::error::Error`]s.
//!
//! Adapter choice: every adapter the instance sees ([`AdapterOptions::backends`] restricts the
//! backends, by default Vulkan, Metal and DX12; [`AdapterOptions::name`] keeps only adapters whose
//! name contains it, case-insensitively), ranked discrete > integrated > virtual > other >
//! software (CPU). A software adapter (Mesa lavapipe, SwiftShader, WARP) is chosen only when no
//! hardware one is left and the caller allows it, or when the options name one.

use crate::error::{Error, Result};
use crate::options::{AdapterOptions, GemmVariant};
use std::sync::{Arc, Mutex};

/// The instance for `opts`' backends. GL is left out unless asked for: probing it through EGL
/// prints warnings on headless machines and it offers nothing the kernels need.
fn instance(opts: &AdapterOptions) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = match &opts.backends {
        Some(list) => wgpu::Backends::from_comma_list(list),
        None => wgpu::Backends::PRIMARY,
    };
    wgpu::Instance::new(desc)
}

pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    let name = info.name.to_lowercase();
    info.device_type == wgpu::DeviceType::Cpu || ["llvmpipe", "lavapipe", "swiftshader", "warp"].iter().any(|s| name.contains(s))
}

/// Whether plans for this adapter use the register-only GEMM (`gemm_direct`) rather than the
/// workgroup-tiled one: with [`GemmVariant::Auto`], yes on software adapters only.
pub fn prefer_direct_gemm(info: &wgpu::AdapterInfo, gemm: GemmVariant) -> bool {
    match gemm {
        GemmVariant::Tiled => false,
        GemmVariant::Direct => true,
        GemmVariant::Auto => is_software(info),
    }
}

fn rank(info: &wgpu::AdapterInfo) -> u32 {
    if is_software(info) {
        return 4;
    }
    match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        _ => 3,
    }
}

/// The adapters `opts` allows, best first.
fn candidates(instance: &wgpu::Instance, opts: &AdapterOptions) -> Vec<wgpu::Adapter> {
    let mut all = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    if let Some(want) = &opts.name {
        let want = want.to_lowercase();
        all.retain(|a| a.get_info().name.to_lowercase().contains(&want));
    }
    all.sort_by_key(|a| rank(&a.get_info()));
    all
}

/// Whether an adapter `opts` allows would be used by `Backend::Auto`: a hardware one, or any
/// when the options restrict the adapters (naming backends or an adapter is a choice).
pub fn auto_adapter_available(opts: &AdapterOptions) -> bool {
    let explicit = opts.backends.is_some() || opts.name.is_some();
    candidates(&instance(opts), opts).iter().any(|a| explicit || !is_software(&a.get_info()))
}

/// What an adapter offers the kernels.
#[derive(Clone, Debug)]
pub struct AdapterFeatures {
    /// The adapter's name as the driver reports it.
    pub name: String,
    /// Name, API, type and driver (as the adapter list prints it).
    pub describe: String,
    /// A software adapter (device type CPU, or llvmpipe/lavapipe, SwiftShader, WARP by name).
    pub software: bool,
    /// `shader-f16` is supported (needed for f16 precision).
    pub f16: bool,
    /// Subgroup operations are supported.
    pub subgroups: bool,
    /// Smallest and largest subgroup size.
    pub subgroup_sizes: (u32, u32),
    /// Timestamp queries are supported (device-side timing of the compute passes).
    pub timestamps: bool,
    /// The cooperative-matrix configurations (`MxNxK a->c`), empty without the feature.
    pub cooperative_matrix: Vec<String>,
    /// Largest storage-buffer binding, in bytes.
    pub max_binding: u64,
    /// Largest buffer, in bytes.
    pub max_buffer: u64,
}

/// Every adapter `opts` allows, best first, with its features.
pub fn adapter_features(opts: &AdapterOptions) -> Vec<AdapterFeatures> {
    candidates(&instance(opts), opts)
        .iter()
        .map(|a| {
            let info = a.get_info();
            let f = a.features();
            let l = a.limits();
            let coop = if f.contains(wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX) {
                a.cooperative_matrix_properties()
                    .iter()
                    .map(|p| format!("{}x{}x{} {:?}->{:?}", p.m_size, p.n_size, p.k_size, p.ab_type, p.cr_type))
                    .collect()
            } else {
                vec![]
            };
            AdapterFeatures {
                name: info.name.clone(),
                describe: describe_adapter(&info),
                software: is_software(&info),
                f16: f.contains(wgpu::Features::SHADER_F16),
                subgroups: f.contains(wgpu::Features::SUBGROUP),
                subgroup_sizes: (a.get_info().subgroup_min_size, a.get_info().subgroup_max_size),
                timestamps: f.contains(wgpu::Features::TIMESTAMP_QUERY),
                cooperative_matrix: coop,
                max_binding: l.max_storage_buffer_binding_size,
                max_buffer: l.max_buffer_size,
            }
        })
        .collect()
}

/// One line: name, backend and type of an adapter.
pub fn describe_adapter(info: &wgpu::AdapterInfo) -> String {
    let kind = if is_software(info) { "software".to_string() } else { format!("{:?}", info.device_type) };
    format!("{} ({:?}, {kind}, driver {} {})", info.name, info.backend, info.driver, info.driver_info)
}

/// A chosen adapter, before a device is requested.
pub struct AdapterChoice {
    pub adapter: wgpu::Adapter,
    pub info: wgpu::AdapterInfo,
}

/// The best adapter `opts` allows; with `hardware_only`, software adapters are skipped unless the
/// options restrict the adapters.
pub fn choose_adapter(opts: &AdapterOptions, hardware_only: bool) -> Result<AdapterChoice> {
    let instance = instance(opts);
    let all = candidates(&instance, opts);
    let filtered = opts.backends.is_some() || opts.name.is_some();
    let hardware_only = hardware_only && !filtered;
    let adapter = all.into_iter().find(|a| !(hardware_only && is_software(&a.get_info())));
    match adapter {
        Some(adapter) => {
            let info = adapter.get_info();
            Ok(AdapterChoice { adapter, info })
        }
        None if hardware_only => {
            Err(Error::NoAdapter("no hardware GPU adapter found (software adapters are not used here)".into()))
        }
        None => Err(Error::NoAdapter(format!(
            "no GPU adapter found{}; install a Vulkan driver (e.g. `apt-get install mesa-vulkan-drivers` \
             for the lavapipe software adapter)",
            match (&opts.backends, &opts.name) {
                (None, None) => String::new(),
                (b, n) => format!(
                    " matching{}{}",
                    b.as_ref().map(|b| format!(" backends `{b}`")).unwrap_or_default(),
                    n.as_ref().map(|n| format!(" name `{n}`")).unwrap_or_default()
                ),
            }
        ))),
    }
}

/// What a plan needs from the device.
#[derive(Clone, Debug)]
pub struct Needs {
    pub max_binding: u64,
    pub binding_tensor: String,
    pub max_buffer: u64,
    pub buffer_tensor: String,
    pub storage_buffers_per_stage: u32,
    pub workgroup_storage: u32,
    /// f16 storage (`SHADER_F16`).
    pub f16: bool,
    /// Subgroup operations (`SUBGROUP`).
    pub subgroups: bool,
    /// Cooperative matrices (`EXPERIMENTAL_COOPERATIVE_MATRIX`).
    pub cooperative_matrix: bool,
}

/// A device with its queue and the error slots its callbacks fill.
pub struct GpuContext {
    pub info: wgpu::AdapterInfo,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub limits: wgpu::Limits,
    pub timestamps: bool,
    uncaptured: Arc<Mutex<Option<Error>>>,
    lost: Arc<Mutex<Option<String>>>,
}

impl GpuContext {
    /// Request a device with the limits `needs` asks for (and timestamp queries when offered).
    pub fn new(choice: AdapterChoice, needs: &Needs) -> Result<GpuContext> {
        let AdapterChoice { adapter, info } = choice;
        let have = adapter.limits();
        let name = &info.name;
        if needs.max_binding > have.max_storage_buffer_binding_size {
            return Err(Error::DeviceLimits(format!(
                "adapter `{name}` allows storage bindings of {} bytes, but tensor `{}` needs {} bytes in one binding",
                have.max_storage_buffer_binding_size, needs.binding_tensor, needs.max_binding
            )));
        }
        if needs.max_buffer > have.max_buffer_size {
            return Err(Error::DeviceLimits(format!(
                "adapter `{name}` allows buffers of {} bytes, but the buffer holding `{}` needs {} bytes",
                have.max_buffer_size, needs.buffer_tensor, needs.max_buffer
            )));
        }
        if needs.storage_buffers_per_stage > have.max_storage_buffers_per_shader_stage
            || needs.workgroup_storage > have.max_compute_workgroup_storage_size
        {
            return Err(Error::DeviceLimits(format!(
                "adapter `{name}` offers {} storage buffers per stage and {} bytes of workgroup memory; the kernels need {} and {}",
                have.max_storage_buffers_per_shader_stage,
                have.max_compute_workgroup_storage_size,
                needs.storage_buffers_per_stage,
                needs.workgroup_storage
            )));
        }
        let mut limits = wgpu::Limits::downlevel_defaults();
        limits.max_storage_buffer_binding_size =
            needs.max_binding.max(limits.max_storage_buffer_binding_size.min(have.max_storage_buffer_binding_size));
        limits.max_buffer_size = needs.max_buffer.max(limits.max_buffer_size.min(have.max_buffer_size));
        limits.max_storage_buffers_per_shader_stage =
            needs.storage_buffers_per_stage.max(limits.max_storage_buffers_per_shader_stage);
        limits.max_compute_workgroup_storage_size = needs.workgroup_storage.max(limits.max_compute_workgroup_storage_size);
        limits.max_compute_invocations_per_workgroup = 256;
        limits.max_compute_workgroup_size_x = 256;
        limits.max_compute_workgroup_size_y = 256;
        limits.max_compute_workgroups_per_dimension = 65535;
        limits.min_storage_buffer_offset_alignment = have.min_storage_buffer_offset_alignment;
        limits.min_uniform_buffer_offset_alignment = have.min_uniform_buffer_offset_alignment;
        let timestamps = adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        let mut features = if timestamps { wgpu::Features::TIMESTAMP_QUERY } else { wgpu::Features::empty() };
        for (want, f, what) in [
            (needs.f16, wgpu::Features::SHADER_F16, "f16 shaders (SHADER_F16)"),
            (needs.subgroups, wgpu::Features::SUBGROUP, "subgroups"),
            (needs.cooperative_matrix, wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX, "cooperative matrices"),
        ] {
            if want {
                if !adapter.features().contains(f) {
                    return Err(Error::DeviceLimits(format!("adapter `{name}` has no {what}")));
                }
                features |= f;
            }
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("strajnet"),
            required_features: features,
            required_limits: limits.clone(),
            memory_hints: wgpu::MemoryHints::Performance,
            // SAFETY: the only experimental feature ever requested is cooperative matrices, used
            // by one kernel that is checked against the tiled GEMM at load (with a fallback).
            experimental_features: if needs.cooperative_matrix {
                unsafe { wgpu::ExperimentalFeatures::enabled() }
            } else {
                wgpu::ExperimentalFeatures::disabled()
            },
            ..Default::default()
        }))
        .map_err(|e| Error::DeviceLimits(format!("adapter `{name}` refused a device: {e}")))?;

        let uncaptured = Arc::new(Mutex::new(None));
        let lost = Arc::new(Mutex::new(None));
        {
            let slot = uncaptured.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                let mut s = slot.lock().unwrap_or_else(|p| p.into_inner());
                if s.is_none() {
                    *s = Some(match e {
                        wgpu::Error::OutOfMemory { .. } => Error::OutOfMemory(e.to_string()),
                        _ => Error::Validation(e.to_string()),
                    });
                }
            }));
            let slot = lost.clone();
            device.set_device_lost_callback(move |reason, msg| {
                // Drivers may give no message (a destroyed device has none).
                let text =
                    if msg.is_empty() { format!("device lost ({reason:?})") } else { format!("device lost ({reason:?}): {msg}") };
                *slot.lock().unwrap_or_else(|p| p.into_inner()) = Some(text);
            });
        }
        Ok(GpuContext { info, device, queue, limits, timestamps, uncaptured, lost })
    }

    pub fn describe(&self) -> String {
        describe_adapter(&self.info)
    }

    /// Any error the device reported asynchronously (device loss, uncaptured errors).
    pub fn take_error(&self) -> Result<()> {
        if let Some(m) = self.lost.lock().unwrap_or_else(|p| p.into_inner()).clone() {
            return Err(Error::DeviceLost(m));
        }
        if let Some(e) = self.uncaptured.lock().unwrap_or_else(|p| p.into_inner()).take() {
            return Err(e);
        }
        Ok(())
    }

    /// Run `f` inside out-of-memory and validation error scopes; an error in either is returned.
    pub fn scoped<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let v = pollster::block_on(val.pop());
        let o = pollster::block_on(oom.pop());
        if let Some(e) = o {
            return Err(Error::OutOfMemory(format!("{what}: out of device memory: {e}")));
        }
        if let Some(e) = v {
            // On a lost (or destroyed) device every call fails validation: say it was lost.
            // The loss callback runs in a poll.
            let _ = self.device.poll(wgpu::PollType::Poll);
            self.take_error()?;
            return Err(Error::Validation(format!("{what}: {e}")));
        }
        self.take_error()?;
        Ok(out)
    }

    /// Block until the queue is idle.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::DeviceLost(format!("waiting for the device: {e}")))?;
        self.take_error()
    }

    /// Map `buf` (MAP_READ) and copy out its first `bytes` bytes as f32.
    pub fn read_f32(&self, buf: &wgpu::Buffer, bytes: u64) -> Result<Vec<f32>> {
        Ok(bytemuck::pod_collect_to_vec::<u8, f32>(&self.read_bytes(buf, bytes)?))
    }

    /// How long a read-back waits for its map callback after the queue is idle (it comes at once
    /// unless the device is lost).
    const MAP_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

    /// Map `buf` (MAP_READ) and copy out its first `bytes` bytes.
    pub fn read_bytes(&self, buf: &wgpu::Buffer, bytes: u64) -> Result<Vec<u8>> {
        let slice = buf.slice(..bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        // Sessions on several threads share the device, and the callback runs on whichever
        // thread's poll picks it up: possibly another's, a moment after our own poll returned.
        // So wait for the callback itself (polling again meanwhile), up to a bound.
        let deadline = std::time::Instant::now() + Self::MAP_TIMEOUT;
        let mapped = loop {
            self.wait()?;
            match rx.recv_timeout(std::time::Duration::from_millis(10)) {
                Ok(r) => break r,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) if std::time::Instant::now() < deadline => continue,
                Err(_) => return Err(Error::DeviceLost("reading back results: the map request never completed".into())),
            }
        };
        if let Err(e) = mapped {
            return Err(Error::DeviceLost(format!("reading back results: {e}")));
        }
        let out = {
            let view = slice.get_mapped_range().map_err(|e| Error::DeviceLost(format!("reading back results: {e}")))?;
            view.to_vec()
        };
        buf.unmap();
        Ok(out)
    }

    /// Like [`Self::read_f32`] for u64 values (timestamps).
    pub fn read_u64(&self, buf: &wgpu::Buffer, bytes: u64) -> Result<Vec<u64>> {
        Ok(bytemuck::pod_collect_to_vec::<u8, u64>(&self.read_bytes(buf, bytes)?))
    }
}
