//! Adapter discovery and device creation. A hardware adapter wins over a software one;
//! `--adapter NAME` / `HILEWM_ADAPTER` force one by (case-insensitive) substring of
//! "name (backend)". The instance reads `WGPU_BACKEND`, so `WGPU_BACKEND=vulkan|gl` picks
//! between lavapipe and llvmpipe, which share the name "llvmpipe".
use super::kernels::Elem;
use crate::backend::precision::Precision;
use crate::{Error, Result};
use std::sync::{Arc, Mutex};

/// Environment variable that forces an adapter (same matching as `--adapter`).
pub const ADAPTER_ENV: &str = "HILEWM_ADAPTER";

/// What we know about one adapter, for `hilewm info` and `describe()`.
#[derive(Clone, Debug)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub driver_info: String,
    pub software: bool,
    pub subgroup_sizes: (u32, u32),
    pub features: Vec<&'static str>,
    pub max_storage_binding: u64,
    pub max_buffer: u64,
    pub max_workgroup_storage: u32,
    pub max_invocations: u32,
    pub max_workgroups_per_dim: u32,
    pub max_storage_buffers_per_stage: u32,
}

impl AdapterSummary {
    fn of(adapter: &wgpu::Adapter) -> Self {
        let info = adapter.get_info();
        let lim = adapter.limits();
        let f = adapter.features();
        let mut features = Vec::new();
        for (flag, name) in [
            (wgpu::Features::TIMESTAMP_QUERY, "timestamp-query"),
            (wgpu::Features::SUBGROUP, "subgroups"),
            (wgpu::Features::SHADER_F16, "f16"),
        ] {
            if f.contains(flag) {
                features.push(name);
            }
        }
        AdapterSummary {
            name: info.name.clone(),
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: info.driver.clone(),
            driver_info: info.driver_info.clone(),
            software: info.device_type == wgpu::DeviceType::Cpu,
            subgroup_sizes: (info.subgroup_min_size, info.subgroup_max_size),
            features,
            max_storage_binding: lim.max_storage_buffer_binding_size,
            max_buffer: lim.max_buffer_size,
            max_workgroup_storage: lim.max_compute_workgroup_storage_size,
            max_invocations: lim.max_compute_invocations_per_workgroup,
            max_workgroups_per_dim: lim.max_compute_workgroups_per_dimension,
            max_storage_buffers_per_stage: lim.max_storage_buffers_per_shader_stage,
        }
    }

    /// "name (Backend)": the string `--adapter` matches against.
    pub fn label(&self) -> String {
        format!("{} ({})", self.name, self.backend)
    }

    /// Key-value lines for printing.
    pub fn details(&self) -> Vec<(String, String)> {
        let mib = |b: u64| format!("{} MiB", b >> 20);
        vec![
            ("adapter".into(), self.label()),
            ("device type".into(), self.device_type.clone()),
            ("driver".into(), format!("{} {}", self.driver, self.driver_info).trim().to_string()),
            ("features".into(), if self.features.is_empty() { "none of timestamp-query, subgroups, f16".into() } else { self.features.join(", ") }),
            ("subgroup size".into(), format!("{}..{}", self.subgroup_sizes.0, self.subgroup_sizes.1)),
            ("max storage binding".into(), mib(self.max_storage_binding)),
            ("max buffer".into(), mib(self.max_buffer)),
            ("max workgroup storage".into(), format!("{} B", self.max_workgroup_storage)),
            ("max invocations/workgroup".into(), self.max_invocations.to_string()),
            ("max workgroups/dim".into(), self.max_workgroups_per_dim.to_string()),
            ("max storage buffers/stage".into(), self.max_storage_buffers_per_stage.to_string()),
        ]
    }
}

/// Preference order: hardware first, software last; Vulkan/Metal/DX12 over GL.
fn rank(a: &AdapterSummary) -> (u32, u32) {
    let t = match a.device_type.as_str() {
        "DiscreteGpu" => 0,
        "IntegratedGpu" => 1,
        "VirtualGpu" => 2,
        "Other" => 3,
        _ => 4,
    };
    let b = match a.backend.as_str() {
        "Vulkan" | "Metal" | "Dx12" => 0,
        "Gl" => 1,
        _ => 2,
    };
    (t, b)
}

fn new_instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env())
}

/// Every adapter the instance sees, in enumeration order.
pub fn list_adapters() -> Vec<AdapterSummary> {
    let inst = new_instance();
    let adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
    adapters.iter().map(AdapterSummary::of).collect()
}

/// Index of the adapter to use: the forced one (flag, else env) or the best ranked. An OpenGL
/// adapter is chosen only when asked for (`gl_asked`: `WGPU_BACKEND` names GL) or forced by
/// name: wgpu's GL backend panics when a context is used from several threads at once
/// ("Could not lock adapter context"), which a busy machine running the tests does.
pub fn choose(adapters: &[AdapterSummary], forced: Option<&str>, gl_asked: bool) -> Result<usize> {
    if adapters.is_empty() {
        return Err(Error::Gpu(format!(
            "no GPU adapter found (WGPU_BACKEND={}); for a software adapter install Debian's \
             mesa-vulkan-drivers and libvulkan1 (lavapipe), or use --backend cpu",
            std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "unset".into())
        )));
    }
    if let Some(want) = forced.filter(|s| !s.trim().is_empty()) {
        let w = want.trim().to_lowercase();
        return adapters.iter().position(|a| a.label().to_lowercase().contains(&w)).ok_or_else(|| {
            let seen: Vec<String> = adapters.iter().map(|a| a.label()).collect();
            Error::Gpu(format!("no adapter matches {want:?}; adapters seen: {}", seen.join(", ")))
        });
    }
    let allowed = |a: &AdapterSummary| gl_asked || a.backend != "Gl";
    (0..adapters.len()).filter(|&i| allowed(&adapters[i])).min_by_key(|&i| (rank(&adapters[i]), i)).ok_or_else(|| {
        let seen: Vec<String> = adapters.iter().map(|a| a.label()).collect();
        Error::Gpu(format!(
            "only OpenGL adapters found ({}), which hilewm does not pick by itself: wgpu's GL backend \
             panics when used from several threads; install Debian's mesa-vulkan-drivers and libvulkan1 \
             (lavapipe), set WGPU_BACKEND=gl (or --adapter NAME) to use GL anyway, or use --backend cpu",
            seen.join(", ")
        ))
    })
}

/// Whether `WGPU_BACKEND` asks for OpenGL (wgpu's names for it: gl, gles, opengl).
pub fn gl_asked() -> bool {
    std::env::var("WGPU_BACKEND")
        .map(|v| v.to_lowercase().split(',').any(|b| matches!(b.trim(), "gl" | "gles" | "opengl")))
        .unwrap_or(false)
}

/// The forced adapter name: the flag if given, else `HILEWM_ADAPTER`.
pub fn forced_adapter(flag: Option<&str>) -> Option<String> {
    flag.map(str::to_string).or_else(|| std::env::var(ADAPTER_ENV).ok()).filter(|s| !s.trim().is_empty())
}

/// An open device plus what was granted. Device errors are collected, not panicked on:
/// callers check `take_errors()` after each submit.
pub struct GpuDevice {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub summary: AdapterSummary,
    pub limits: wgpu::Limits,
    pub features: wgpu::Features,
    errors: Arc<Mutex<Vec<String>>>,
}

impl GpuDevice {
    /// Opens the chosen adapter (see `choose`) with its real limits and whichever of
    /// timestamp queries, subgroups and f16 it offers.
    pub fn open(adapter_flag: Option<&str>) -> Result<Self> {
        let inst = new_instance();
        let adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
        let summaries: Vec<AdapterSummary> = adapters.iter().map(AdapterSummary::of).collect();
        let forced = forced_adapter(adapter_flag);
        let idx = choose(&summaries, forced.as_deref(), gl_asked())?;
        let adapter = &adapters[idx];
        let wanted = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SUBGROUP | wgpu::Features::SHADER_F16;
        let features = adapter.features() & wanted;
        let limits = adapter.limits();
        let desc = wgpu::DeviceDescriptor {
            label: Some("hilewm"),
            required_features: features,
            required_limits: limits.clone(),
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::Gpu(format!("could not open {}: {e}", summaries[idx].label())))?;
        let errors: Arc<Mutex<Vec<String>>> = Arc::default();
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        Ok(GpuDevice { device, queue, summary: summaries[idx].clone(), limits, features, errors })
    }

    /// The operand element type of `precision` on this device, or why it cannot run it.
    pub fn operands(&self, precision: Precision) -> Result<Elem> {
        operands_for(&self.summary.label(), self.features, precision)
    }

    pub fn has_timestamps(&self) -> bool {
        self.features.contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Device errors raised since the last call, as one `Error::Gpu`.
    pub fn take_errors(&self) -> Result<()> {
        let mut v = self.errors.lock().map_err(|_| Error::Gpu("device error log poisoned".into()))?;
        if v.is_empty() {
            return Ok(());
        }
        let msg = v.join("; ");
        v.clear();
        Err(Error::Gpu(msg))
    }

    /// Blocks until all submitted work is done.
    pub fn wait(&self) -> Result<()> {
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| Error::Gpu(format!("device poll failed: {e}")))?;
        Ok(())
    }
}

/// The GEMM / attention operand type of `precision` on an adapter `label` with `features`:
/// f16 needs shader-f16; bf16 has no WGSL type at all.
pub fn operands_for(label: &str, features: wgpu::Features, precision: Precision) -> Result<Elem> {
    match precision {
        Precision::F32 => Ok(Elem::F32),
        Precision::F16 if features.contains(wgpu::Features::SHADER_F16) => Ok(Elem::F16),
        Precision::F16 => Err(Error::Gpu(format!(
            "--precision f16: adapter {label} lacks the shader-f16 feature (wgpu::Features::SHADER_F16), so its shaders cannot hold f16; use --precision f32 or another adapter (hilewm info lists their features)"
        ))),
        Precision::Bf16 => Err(Error::Gpu(
            "--precision bf16: the GPU backend has no bf16 path: WGSL has no bf16 type; its reduced precision is --precision f16 (on an adapter with shader-f16)".into(),
        )),
    }
}

/// Maps the first `bytes` of a MAP_READ buffer, hands them to `f`, unmaps.
pub(crate) fn map_read<T>(dev: &GpuDevice, buf: &wgpu::Buffer, bytes: u64, f: impl FnOnce(&[u8]) -> T) -> Result<T> {
    let slot: Arc<Mutex<Option<std::result::Result<(), wgpu::BufferAsyncError>>>> = Arc::default();
    let s2 = slot.clone();
    buf.slice(..bytes).map_async(wgpu::MapMode::Read, move |r| {
        if let Ok(mut g) = s2.lock() {
            *g = Some(r);
        }
    });
    dev.wait()?;
    let status = slot.lock().map_err(|_| Error::Gpu("readback lock poisoned by an earlier panic".into()))?.take();
    match status {
        Some(Ok(())) => {}
        Some(Err(e)) => return Err(Error::Gpu(format!("readback failed: {e}"))),
        None => return Err(Error::Gpu("readback did not complete".into())),
    }
    let out = {
        let view = buf.slice(..bytes).get_mapped_range().map_err(|e| Error::Gpu(format!("readback map: {e}")))?;
        f(&view)
    };
    buf.unmap();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fake(name: &str, backend: &str, ty: &str) -> AdapterSummary {
        AdapterSummary {
            name: name.into(),
            backend: backend.into(),
            device_type: ty.into(),
            driver: String::new(),
            driver_info: String::new(),
            software: ty == "Cpu",
            subgroup_sizes: (8, 8),
            features: vec![],
            max_storage_binding: 1 << 27,
            max_buffer: 1 << 28,
            max_workgroup_storage: 16384,
            max_invocations: 256,
            max_workgroups_per_dim: 65535,
            max_storage_buffers_per_stage: 8,
        }
    }

    #[test]
    fn hardware_beats_software_and_vulkan_beats_gl() {
        let a = vec![fake("llvmpipe", "Gl", "Cpu"), fake("llvmpipe", "Vulkan", "Cpu"), fake("NVIDIA H100", "Vulkan", "DiscreteGpu")];
        assert_eq!(choose(&a, None, false).unwrap(), 2);
        assert_eq!(choose(&a[..2], None, false).unwrap(), 1);
        assert_eq!(choose(&a, Some("llvmpipe (gl"), false).unwrap(), 0);
        let e = choose(&a, Some("radeon"), false).unwrap_err().to_string();
        assert!(e.contains("radeon") && e.contains("NVIDIA H100 (Vulkan)"), "{e}");
        assert!(choose(&[], None, false).unwrap_err().to_string().contains("no GPU adapter"));
    }

    #[test]
    fn gl_is_chosen_only_when_asked_for() {
        let gl = vec![fake("llvmpipe", "Gl", "Cpu")];
        let e = choose(&gl, None, false).unwrap_err().to_string();
        assert!(e.contains("only OpenGL adapters") && e.contains("llvmpipe (Gl)") && e.contains("WGPU_BACKEND=gl"), "{e}");
        assert_eq!(choose(&gl, None, true).unwrap(), 0);
        assert_eq!(choose(&gl, Some("llvmpipe"), false).unwrap(), 0);
        let both = vec![fake("llvmpipe", "Gl", "Cpu"), fake("Intel UHD", "Gl", "IntegratedGpu"), fake("llvmpipe", "Vulkan", "Cpu")];
        assert_eq!(choose(&both, None, false).unwrap(), 2);
        assert_eq!(choose(&both, None, true).unwrap(), 1);
    }

    #[test]
    fn precisions_map_to_operands_or_say_what_is_missing() {
        let f16 = wgpu::Features::SHADER_F16;
        assert_eq!(operands_for("A", wgpu::Features::empty(), Precision::F32).unwrap(), Elem::F32);
        assert_eq!(operands_for("A", f16, Precision::F16).unwrap(), Elem::F16);
        let e = operands_for("Old GPU (Gl)", wgpu::Features::empty(), Precision::F16).unwrap_err().to_string();
        assert!(e.contains("Old GPU (Gl)") && e.contains("shader-f16"), "{e}");
        let e = operands_for("A", f16, Precision::Bf16).unwrap_err().to_string();
        assert!(e.contains("WGSL has no bf16 type"), "{e}");
    }
}
