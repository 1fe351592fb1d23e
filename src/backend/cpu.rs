//! CPU backend: batched, multi-threaded, over the reference math of `model`.
