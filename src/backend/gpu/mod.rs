//! The wgpu backend: device selection, WGSL kernels (`shaders/`), programs of cached kernel
//! calls replayed with one submit per call, activation arenas, timestamp profiling.
pub mod backend;
pub mod bench;
pub mod device;
pub mod encoders;
pub mod kernels;
pub mod profile;
pub mod program;
pub mod rollout;
pub mod weights;

use crate::{Error, Result};
use device::GpuDevice;
use kernels::PipelineCache;
use profile::Profiler;
use program::Program;
use std::sync::{Arc, Mutex};

pub use backend::{GpuBackend, GpuOptions};
pub use device::{list_adapters, AdapterSummary};

/// Environment variable: when "1", a missing adapter fails GPU tests instead of skipping them.
pub const REQUIRE_GPU_ENV: &str = "HILEWM_REQUIRE_GPU";

const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_DST).union(wgpu::BufferUsages::COPY_SRC);

/// A device with its pipeline cache and the few buffers every call shares.
pub struct GpuContext {
    pub dev: GpuDevice,
    pub pipelines: PipelineCache,
    /// Bound where a kernel's optional input is unused (bindings cannot be empty).
    pub dummy: wgpu::Buffer,
    staging: Mutex<Option<wgpu::Buffer>>,
    profiler: Mutex<Option<Profiler>>,
}

impl GpuContext {
    pub fn open(adapter: Option<&str>) -> Result<Arc<Self>> {
        let dev = GpuDevice::open(adapter)?;
        let dummy = dev.device.create_buffer(&wgpu::BufferDescriptor { label: Some("dummy"), size: 16, usage: STORAGE, mapped_at_creation: false });
        Ok(Arc::new(GpuContext { dev, pipelines: PipelineCache::default(), dummy, staging: Mutex::new(None), profiler: Mutex::new(None) }))
    }

    /// Turns per-kernel timestamp profiling on (where the adapter has timestamp queries).
    pub fn set_profiling(&self, on: bool) -> Result<()> {
        if on && !self.dev.has_timestamps() {
            return Err(Error::Gpu(format!("{} has no timestamp queries; cannot profile", self.dev.summary.label())));
        }
        *self.profiler.lock().map_err(poisoned)? = on.then(|| Profiler::new(&self.dev.queue));
        Ok(())
    }

    /// Runs `f` on the profiler, if profiling is on.
    pub fn with_profiler<T>(&self, f: impl FnOnce(&mut Profiler) -> T) -> Option<T> {
        self.profiler.lock().ok()?.as_mut().map(f)
    }

    /// A storage buffer of at least `bytes` (never zero-sized).
    pub fn buffer(&self, label: &str, bytes: u64) -> wgpu::Buffer {
        self.dev.device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size: bytes.max(16).next_multiple_of(4), usage: STORAGE, mapped_at_creation: false })
    }

    pub fn upload<T: bytemuck::Pod>(&self, label: &str, data: &[T]) -> wgpu::Buffer {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        let b = self.buffer(label, bytes.len() as u64);
        if !bytes.is_empty() {
            self.write(&b, 0, bytes);
        }
        b
    }

    /// Queues a write (takes effect at the next submit, before its commands). Pads to 4 bytes.
    pub fn write(&self, buf: &wgpu::Buffer, offset: u64, bytes: &[u8]) {
        if bytes.len().is_multiple_of(4) {
            self.dev.queue.write_buffer(buf, offset, bytes);
        } else {
            let mut v = bytes.to_vec();
            v.resize(bytes.len().next_multiple_of(4), 0);
            self.dev.queue.write_buffer(buf, offset, &v);
        }
    }

    /// One submit: records `programs` in order into one encoder, then (optionally) copies
    /// `read_bytes` of `read` back to the host: the call's only readback.
    pub fn run(&self, programs: &[&Program], read: Option<(&wgpu::Buffer, u64)>) -> Result<Vec<f32>> {
        let dev = &self.dev;
        let mut enc = dev.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("hilewm call") });
        let mut prof = self.profiler.lock().map_err(poisoned)?;
        if let Some(p) = prof.as_mut() {
            p.prepare(&dev.device, programs.iter().map(|p| p.dispatches()).sum());
        }
        for p in programs {
            p.record(&mut enc, prof.as_mut());
        }
        if let Some(p) = prof.as_ref() {
            p.resolve(&mut enc);
        }
        let mut staging = self.staging.lock().map_err(poisoned)?;
        if let Some((src, bytes)) = read.filter(|r| r.1 > 0) {
            if staging.as_ref().is_none_or(|s| s.size() < bytes) {
                *staging = Some(dev.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("staging"),
                    size: bytes.next_power_of_two().min(dev.limits.max_buffer_size).max(bytes).max(256),
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }));
            }
            if let Some(s) = staging.as_ref() {
                enc.copy_buffer_to_buffer(src, 0, s, 0, bytes);
            }
        }
        dev.queue.submit([enc.finish()]);
        dev.wait()?;
        dev.take_errors()?;
        if let Some(p) = prof.as_mut() {
            p.collect(dev)?;
        }
        match (read.filter(|r| r.1 > 0), staging.as_ref()) {
            (Some((_, bytes)), Some(s)) => map_read(dev, s, bytes, |b| bytemuck::cast_slice::<u8, f32>(b).to_vec()),
            _ => Ok(Vec::new()),
        }
    }

    /// Convenience for tests and one-off reads: the first `len` f32 of `buf` (one submit).
    pub fn read_f32(&self, buf: &wgpu::Buffer, len: usize) -> Result<Vec<f32>> {
        self.run(&[], Some((buf, (len * 4) as u64)))
    }
}

fn poisoned<T>(_: T) -> Error {
    Error::Gpu("GPU context lock poisoned by an earlier panic".into())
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
    let status = slot.lock().map_err(poisoned)?.take();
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
