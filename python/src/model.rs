//! `hilewm.WorldModel`'s Rust half: a backend behind the `WorldModel` seam, called with
//! numpy arrays under the names of `hilewm forward` (emb, low_final, low_cost, high_subgoals,
//! high_cost, macro_latents).
use crate::arrays::{dims, out, slice};
use crate::errors::{compute, lib};
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{CandShape, ChunkShape, Frames, Latents, Precision, WorldModel};
use hilewm::model::load::LoadedWeights;
use hilewm::weights::TensorFile;
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::{Mutex, MutexGuard};

/// A backend the GIL can be released around: both of ours are `Send`.
pub type Backend = Box<dyn WorldModel + Send>;

#[pyclass(module = "hilewm._hilewm", name = "Model")]
pub struct Model {
    backend: Mutex<Backend>,
    /// The file it came from, for repr and errors.
    #[pyo3(get)]
    path: String,
    /// "cpu" or "gpu" (what `auto` chose).
    #[pyo3(get)]
    backend_name: String,
    /// Set when `auto` fell back to the CPU: why.
    #[pyo3(get)]
    note: Option<String>,
}

/// Opens `backend` ("cpu", "gpu", "auto") on `w`, as `hilewm --backend` does.
fn open(w: &LoadedWeights, backend: &str, threads: usize, precision: Precision) -> hilewm::Result<(Backend, Option<String>)> {
    let cpu = || -> hilewm::Result<Backend> { Ok(Box::new(CpuBackend::with_precision(w, threads, precision)?)) };
    match backend {
        "cpu" => Ok((cpu()?, None)),
        "gpu" => Ok((gpu(w, precision)?, None)),
        "auto" => match gpu(w, precision) {
            Ok(b) => Ok((b, None)),
            Err(e) => Ok((cpu()?, Some(format!("backend='auto': no usable GPU ({e}); using the CPU backend")))),
        },
        other => Err(hilewm::Error::input(format!("backend: expected 'cpu', 'gpu' or 'auto', got {other:?}"))),
    }
}

#[cfg(feature = "gpu")]
fn gpu(w: &LoadedWeights, precision: Precision) -> hilewm::Result<Backend> {
    let opts = hilewm::backend::GpuOptions { precision, ..Default::default() };
    Ok(Box::new(hilewm::backend::gpu::GpuBackend::new(w, opts)?))
}

#[cfg(not(feature = "gpu"))]
fn gpu(_: &LoadedWeights, _: Precision) -> hilewm::Result<Backend> {
    Err(hilewm::Error::input(
        "this hilewm Python package was built without the GPU backend (rebuild with the `gpu` feature: docs/python.md)",
    ))
}

impl Model {
    pub fn lock(&self) -> MutexGuard<'_, Backend> {
        // A poisoned lock means a panic mid-call, already reported; the backend holds no
        // half-written state a later call reads (every call writes its own outputs).
        self.backend.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// `[rows, D]` latents from an argument.
pub fn latents(name: &str, a: &PyReadonlyArrayDyn<'_, f32>) -> PyResult<Latents> {
    let (s, shape) = slice(name, a)?;
    dims(name, &shape, 2, "[E, D]")?;
    lib(name, Latents::new(shape[0], shape[1], s.to_vec()))
}

/// The candidate shape of a `[E, N, h, width]` argument.
pub fn cand_shape(name: &str, shape: &[usize]) -> PyResult<CandShape> {
    dims(name, shape, 4, "[E, N, h, width]")?;
    Ok(CandShape { envs: shape[0], cands: shape[1], horizon: shape[2], dim: shape[3] })
}

#[pymethods]
impl Model {
    #[new]
    #[pyo3(signature = (path, backend="cpu", precision="f32", threads=0))]
    fn new(py: Python<'_>, path: String, backend: &str, precision: &str, threads: usize) -> PyResult<Self> {
        let precision = lib("precision", Precision::parse(precision))?;
        let (threads, _) = hilewm::backend::cpu::usable_threads(threads);
        let (b, note) = compute(py, "hilewm.load", || {
            let w = lib("hilewm.load", LoadedWeights::load(&path))?;
            lib("hilewm.load", open(&w, backend, threads, precision))
        })?;
        let backend_name = b.describe().backend;
        Ok(Model { backend: Mutex::new(b), path, backend_name, note })
    }

    /// (latent D, action-block width A, image size, macro width d_l or None for a LeWM file).
    fn dims(&self) -> (usize, usize, usize, Option<usize>) {
        let b = self.lock();
        let c = b.config();
        (c.latent_dim(), c.block_dim(), c.encoder.image_size(), c.high.as_ref().map(|h| h.macro_encoder.latent_dim))
    }

    /// The model config as JSON text.
    fn config_json(&self) -> String {
        self.lock().config().to_json().to_string()
    }

    /// (backend, device, [(key, value)]).
    fn describe(&self) -> (String, String, Vec<(String, String)>) {
        let d = self.lock().describe();
        (d.backend, d.device, d.details)
    }

    fn precision(&self) -> String {
        self.lock().precision().to_string()
    }

    /// pixels u8 [B,H,W,3] -> emb [B,D].
    fn encode<'py>(&self, py: Python<'py>, pixels: PyReadonlyArrayDyn<'py, u8>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (s, shape) = slice("pixels", &pixels)?;
        dims("pixels", &shape, 4, "[B, H, W, 3]")?;
        let frames = Frames { count: shape[0], height: shape[1], width: shape[2], data: s.to_vec() };
        if shape[3] != 3 {
            return Err(PyValueError::new_err(format!("pixels: expected shape [B, H, W, 3], got {shape:?}")));
        }
        let z = compute(py, "encode", || lib("encode", self.lock().encode(&frames)))?;
        out(py, vec![z.rows, z.dim], z.data)
    }

    /// context [E,D] + actions [E,N,h,A] -> low_final [E,N,D].
    fn rollout<'py>(&self, py: Python<'py>, context: PyReadonlyArrayDyn<'py, f32>, actions: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let ctx = latents("context", &context)?;
        let (a, shape) = slice("actions", &actions)?;
        let shape = cand_shape("actions", &shape)?;
        let z = compute(py, "rollout", || lib("rollout", self.lock().low_rollout(&ctx, a, shape)))?;
        out(py, vec![shape.envs, shape.cands, z.dim], z.data)
    }

    /// context + goal [E,D] + actions -> low_cost [E,N].
    fn cost<'py>(&self, py: Python<'py>, context: PyReadonlyArrayDyn<'py, f32>, goal: PyReadonlyArrayDyn<'py, f32>, actions: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (ctx, g) = (latents("context", &context)?, latents("goal", &goal)?);
        let (a, shape) = slice("actions", &actions)?;
        let shape = cand_shape("actions", &shape)?;
        let c = compute(py, "cost", || lib("cost", self.lock().low_costs(&ctx, &g, a, shape)))?;
        out(py, vec![shape.envs, shape.cands], c)
    }

    /// context [E,D] + macros [E,N,h,d_l] -> high_subgoals [E,N,h,D].
    fn high_rollout<'py>(&self, py: Python<'py>, context: PyReadonlyArrayDyn<'py, f32>, macros: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let ctx = latents("context", &context)?;
        let (m, shape) = slice("macros", &macros)?;
        let shape = cand_shape("macros", &shape)?;
        let z = compute(py, "high_rollout", || lib("high_rollout", self.lock().high_rollout(&ctx, m, shape)))?;
        out(py, vec![shape.envs, shape.cands, shape.horizon, z.dim], z.data)
    }

    /// context + goal + macros -> high_cost [E,N].
    fn high_cost<'py>(&self, py: Python<'py>, context: PyReadonlyArrayDyn<'py, f32>, goal: PyReadonlyArrayDyn<'py, f32>, macros: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (ctx, g) = (latents("context", &context)?, latents("goal", &goal)?);
        let (m, shape) = slice("macros", &macros)?;
        let shape = cand_shape("macros", &shape)?;
        let c = compute(py, "high_cost", || lib("high_cost", self.lock().high_costs(&ctx, &g, m, shape)))?;
        out(py, vec![shape.envs, shape.cands], c)
    }

    /// chunks [B,L,A] + chunk_lens [B] -> macro_latents [B,d_l].
    fn macro_latents<'py>(&self, py: Python<'py>, chunks: PyReadonlyArrayDyn<'py, f32>, chunk_lens: Vec<u32>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (c, shape) = slice("chunks", &chunks)?;
        dims("chunks", &shape, 3, "[B, L, A]")?;
        let shape = ChunkShape { batch: shape[0], max_len: shape[1], dim: shape[2] };
        let l = compute(py, "macro_latents", || lib("macro_latents", self.lock().encode_macros(c, &chunk_lens, shape)))?;
        let width = l.len() / shape.batch.max(1);
        out(py, vec![shape.batch, width], l)
    }

    /// The `hilewm forward` contract itself: a dict of input arrays by name -> a dict of outputs.
    fn forward<'py>(&self, py: Python<'py>, inputs: &Bound<'py, PyDict>) -> PyResult<Bound<'py, PyDict>> {
        let mut file = TensorFile::new();
        for (k, v) in inputs.iter() {
            let name: String = k.extract()?;
            file.insert(name.clone(), crate::tensors::entry(&name, &v)?);
        }
        let written = compute(py, "forward", || lib("forward", hilewm::backend::forward::forward(self.lock().as_mut(), &file)))?;
        crate::tensors::to_dict(py, &written)
    }
}

