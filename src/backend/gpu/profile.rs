//! Per-kernel GPU times from timestamp queries (a begin/end pair around each dispatch's own
//! pass), summed per stage, as a table and as a Chrome trace (`chrome://tracing`, Perfetto).
use crate::{Error, Result};
use std::collections::BTreeMap;

const SET: u32 = 4096; // queries per set (wgpu's maximum), two per dispatch

#[derive(Clone, Debug)]
pub struct KernelTime {
    pub kernel: &'static str,
    pub stage: String,
    /// Start in ns on the device clock, relative to the first recorded dispatch.
    pub start_ns: f64,
    pub dur_ns: f64,
}

/// (name, dispatches, total ms).
pub type Sum = (String, usize, f64);

pub struct Profiler {
    sets: Vec<wgpu::QuerySet>,
    resolve: Option<wgpu::Buffer>,
    read: Option<wgpu::Buffer>,
    pending: Vec<(&'static str, String)>,
    period_ns: f64,
    origin: Option<u64>,
    pub records: Vec<KernelTime>,
}

impl Profiler {
    pub fn new(queue: &wgpu::Queue) -> Self {
        Profiler { sets: Vec::new(), resolve: None, read: None, pending: Vec::new(), period_ns: queue.get_timestamp_period() as f64, origin: None, records: Vec::new() }
    }

    /// Query slots for the next dispatch: (set, begin index, end index). Sets are created
    /// lazily by `prepare`; a dispatch beyond prepared capacity goes untimed.
    pub(crate) fn next(&mut self, kernel: &'static str, stage: &str) -> Option<(wgpu::QuerySet, u32, u32)> {
        let i = self.pending.len() as u32;
        let set = self.sets.get((2 * i / SET) as usize)?.clone();
        self.pending.push((kernel, stage.to_string()));
        let a = (2 * i) % SET;
        Some((set, a, a + 1))
    }

    /// Makes room for `dispatches` timed dispatches in the coming submit.
    pub(crate) fn prepare(&mut self, device: &wgpu::Device, dispatches: usize) {
        let need = (2 * dispatches).div_ceil(SET as usize);
        while self.sets.len() < need {
            self.sets.push(device.create_query_set(&wgpu::QuerySetDescriptor { label: Some("timestamps"), ty: wgpu::QueryType::Timestamp, count: SET }));
        }
        let bytes = (self.sets.len() as u64) * SET as u64 * 8;
        if self.resolve.as_ref().map(|b| b.size()) != Some(bytes) && bytes > 0 {
            self.resolve = Some(device.create_buffer(&wgpu::BufferDescriptor { label: Some("ts resolve"), size: bytes, usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC, mapped_at_creation: false }));
            self.read = Some(device.create_buffer(&wgpu::BufferDescriptor { label: Some("ts read"), size: bytes, usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST, mapped_at_creation: false }));
        }
    }

    /// After the passes: resolve the used queries and copy them to the mappable buffer.
    pub(crate) fn resolve(&self, enc: &mut wgpu::CommandEncoder) {
        let (Some(res), Some(read)) = (&self.resolve, &self.read) else { return };
        let used = 2 * self.pending.len() as u32;
        for (s, set) in self.sets.iter().enumerate() {
            let lo = s as u32 * SET;
            if lo >= used {
                break;
            }
            let n = (used - lo).min(SET);
            enc.resolve_query_set(set, 0..n, res, lo as u64 * 8);
        }
        enc.copy_buffer_to_buffer(res, 0, read, 0, used as u64 * 8);
    }

    /// After the submit completed: turns the timestamps into records.
    pub(crate) fn collect(&mut self, dev: &super::device::GpuDevice) -> Result<()> {
        let n = self.pending.len();
        if n == 0 {
            return Ok(());
        }
        let read = self.read.as_ref().ok_or_else(|| Error::Gpu("profiler has no read buffer".into()))?;
        let bytes = (2 * n * 8) as u64;
        let ticks: Vec<u64> = super::device::map_read(dev, read, bytes, |b| bytemuck::cast_slice::<u8, u64>(b).to_vec())?;
        let origin = *self.origin.get_or_insert(ticks[0]);
        for (i, (kernel, stage)) in self.pending.drain(..).enumerate() {
            let (a, b) = (ticks[2 * i], ticks[2 * i + 1]);
            self.records.push(KernelTime {
                kernel,
                stage,
                start_ns: a.wrapping_sub(origin) as i64 as f64 * self.period_ns,
                dur_ns: b.saturating_sub(a) as f64 * self.period_ns,
            });
        }
        Ok(())
    }

    /// Per-stage and per-kernel sums: (name, dispatches, total ms).
    pub fn summary(&self) -> (Vec<Sum>, Vec<Sum>) {
        let sum = |key: &dyn Fn(&KernelTime) -> String| {
            let mut m: BTreeMap<String, (usize, f64)> = BTreeMap::new();
            for r in &self.records {
                let e = m.entry(key(r)).or_default();
                e.0 += 1;
                e.1 += r.dur_ns / 1e6;
            }
            let mut v: Vec<_> = m.into_iter().map(|(k, (c, t))| (k, c, t)).collect();
            v.sort_by(|a, b| b.2.total_cmp(&a.2));
            v
        };
        (sum(&|r| r.stage.clone()), sum(&|r| r.kernel.to_string()))
    }

    pub fn table(&self) -> String {
        let (stages, kernels) = self.summary();
        let total: f64 = stages.iter().map(|s| s.2).sum();
        let mut out = format!("GPU time by stage ({} dispatches, {:.3} ms)\n", self.records.len(), total);
        out += &format!("{:<28} {:>10} {:>12} {:>7}\n", "stage", "dispatches", "ms", "%");
        for (name, c, t) in &stages {
            out += &format!("{:<28} {:>10} {:>12.3} {:>6.1}%\n", name, c, t, 100.0 * t / total.max(1e-12));
        }
        out += &format!("{:<28} {:>10} {:>12} {:>7}\n", "kernel", "dispatches", "ms", "%");
        for (name, c, t) in &kernels {
            out += &format!("{:<28} {:>10} {:>12.3} {:>6.1}%\n", name, c, t, 100.0 * t / total.max(1e-12));
        }
        out
    }

    /// Chrome trace event JSON: one complete ("X") event per dispatch, one track per stage.
    pub fn chrome_trace(&self) -> serde_json::Value {
        let mut tids: BTreeMap<&str, usize> = BTreeMap::new();
        for r in &self.records {
            let n = tids.len();
            tids.entry(r.stage.as_str()).or_insert(n);
        }
        let mut events: Vec<serde_json::Value> = tids
            .iter()
            .map(|(s, t)| serde_json::json!({"name": "thread_name", "ph": "M", "pid": 0, "tid": t, "args": {"name": s}}))
            .collect();
        for r in &self.records {
            events.push(serde_json::json!({
                "name": r.kernel, "cat": r.stage, "ph": "X", "pid": 0, "tid": tids[r.stage.as_str()],
                "ts": r.start_ns / 1e3, "dur": r.dur_ns / 1e3,
            }));
        }
        serde_json::json!({ "traceEvents": events, "displayTimeUnit": "ms" })
    }

    pub fn write_chrome_trace(&self, path: &std::path::Path) -> Result<()> {
        let s = serde_json::to_string(&self.chrome_trace()).map_err(|e| Error::Gpu(format!("trace JSON: {e}")))?;
        std::fs::write(path, s).map_err(|e| Error::io(path, e))
    }

    pub fn clear(&mut self) {
        self.records.clear();
        self.origin = None;
    }
}
