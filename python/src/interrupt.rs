//! Ctrl-C inside long library runs: a `WorldModel` that looks at Python's signals before
//! every call it passes on, so a solve or an evaluation (which call the model once per solver
//! iteration) stops at the next call with the `KeyboardInterrupt` kept for the caller.
use hilewm::backend::{BackendInfo, CallBytes, CandShape, Candidates, ChunkShape, Codebook, Frames, Latents, Level, Precision, WorldModel};
use hilewm::model::config::ModelConfig;
use hilewm::{Error, Result};
use pyo3::prelude::*;

pub struct Interruptible<'a> {
    inner: &'a mut dyn WorldModel,
    /// The signal's exception once one came; every later call fails too.
    pub signal: Option<PyErr>,
}

impl<'a> Interruptible<'a> {
    pub fn new(inner: &'a mut dyn WorldModel) -> Self {
        Interruptible { inner, signal: None }
    }

    fn check(&mut self) -> Result<()> {
        if self.signal.is_none() {
            self.signal = Python::attach(|py| py.check_signals()).err();
        }
        match self.signal {
            Some(_) => Err(Error::input("interrupted (KeyboardInterrupt)")),
            None => Ok(()),
        }
    }

    /// `r`, unless a signal came: then its exception.
    pub fn result<T>(self, r: PyResult<T>) -> PyResult<T> {
        match self.signal {
            Some(e) => Err(e),
            None => r,
        }
    }
}

impl WorldModel for Interruptible<'_> {
    fn describe(&self) -> BackendInfo {
        self.inner.describe()
    }
    fn config(&self) -> &ModelConfig {
        self.inner.config()
    }
    fn precision(&self) -> Precision {
        self.inner.precision()
    }
    fn encode(&mut self, frames: &Frames) -> Result<Latents> {
        self.check()?;
        self.inner.encode(frames)
    }
    fn costs(&mut self, level: Level, ctx: &Latents, goal: &Latents, cands: Candidates) -> Result<Vec<f32>> {
        self.check()?;
        self.inner.costs(level, ctx, goal, cands)
    }
    fn rollout(&mut self, level: Level, ctx: &Latents, cands: Candidates) -> Result<Latents> {
        self.check()?;
        self.inner.rollout(level, ctx, cands)
    }
    fn encode_macros(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<Vec<f32>> {
        self.check()?;
        self.inner.encode_macros(chunks, lens, shape)
    }
    fn macro_codebook(&self) -> Option<Codebook> {
        self.inner.macro_codebook()
    }
    fn call_bytes(&self, shape: CandShape, level: Level) -> CallBytes {
        self.inner.call_bytes(shape, level)
    }
}
