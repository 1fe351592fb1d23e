//! PushT: physics, rendering, success, the CLI, datasets and episode sampling.
//! One test binary per area (each file below was its own binary): one build and link.
mod pusht_cli;
mod pusht_physics;
mod pusht_render;
mod pusht_success;
mod data_eval;
mod data_io;
mod expert;
