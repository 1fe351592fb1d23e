//! A call's one submit: its programs recorded in order into one encoder (timestamped when
//! profiling), then the call's only readback.
use super::context::{poisoned, GpuContext};
use super::device::map_read;
use super::program::Program;
use crate::Result;

impl GpuContext {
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
