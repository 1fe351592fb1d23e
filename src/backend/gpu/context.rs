//! The device with its pipeline cache and the buffers every call shares (a call's one submit:
//! `submit`).
use super::device::GpuDevice;
use super::kernels::PipelineCache;
use super::profile::Profiler;
use crate::{Error, Result};
use std::sync::{Arc, Mutex};

const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_DST).union(wgpu::BufferUsages::COPY_SRC);

/// A device with its pipeline cache and the few buffers every call shares.
pub struct GpuContext {
    pub dev: GpuDevice,
    pub pipelines: PipelineCache,
    /// Bound where a kernel's optional input is unused (bindings cannot be empty).
    pub dummy: wgpu::Buffer,
    /// The readback buffer, grown to the largest read (`submit`).
    pub(super) staging: Mutex<Option<wgpu::Buffer>>,
    pub(super) profiler: Mutex<Option<Profiler>>,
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
}

pub(super) fn poisoned<T>(_: T) -> Error {
    Error::Gpu("GPU context lock poisoned by an earlier panic".into())
}
