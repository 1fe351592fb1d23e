//! The jobs a front runs, one library entry each: [`evaluate::run`] (one cell over seeds),
//! [`sweep::run`] (a grid into a results file), [`report::run`] (merged results files into
//! tables, plots and GIFs), [`diagnose::run`] (the high-level forecast errors) and
//! [`bench::run`] (throughput figures).
//!
//! Each takes a request struct of plain fields (paths, numbers, a resolved config) and an
//! `on: &mut dyn FnMut(Event)` callback, and returns its results as values. Nothing here
//! prints: what a user should see while a job runs (progress, a finished cell, a note such as
//! a backend fallback) arrives as an [`Event`], and the front decides how to show it (the CLI
//! draws a bar and prints lines; Python may call back into user code). A front therefore only
//! parses its arguments into a request, calls, and prints.
pub mod bench;
pub mod diagnose;
pub mod event;
pub mod evaluate;
pub mod inputs;
pub mod recording;
pub mod report;
pub mod results;
pub mod slurm;
pub mod sweep;

pub use event::{ignore, Event, Gif};
