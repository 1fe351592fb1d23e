//! Datasets of PushT episodes, action statistics and the evaluation protocol's episode sampling
//! (docs/pusht.md sections 6-7). Knows nothing of models; uses `env::pusht` for states,
//! the scripted expert (collection) and the renderer.
//!
//! Row layout: an episode of `L` rows holds states `s_0..s_{L-1}` and the actions taken from
//! them; the last row's action is NaN (no action follows the final state), so statistics and
//! action spans skip it.
//!
//! Files: one safetensors file per shard, with tensors `state` f32 [N,7], `action` f32 [N,2],
//! `episode_idx` i64 [N], `step_idx` i64 [N], `ep_len` i64 [E], `ep_offset` i64 [E] (offset of
//! the episode's first row within the file), optional `pixels` u8 [N,P,P,3], and
//! `action_mean` / `action_std` f32 [2]. Numpy reads them with `safetensors.numpy.load_file`.
//! A directory dataset is `index.json` plus `shard-NNNNN.safetensors` files (see [`collect`]).
mod collect;
mod dataset;
mod eval;
mod index;
mod io;
pub mod sim;

pub use collect::{collect, episode_seed, CollectOptions, CollectReport};
pub use index::{read_index, CollectParams, Index};
pub use dataset::{ActionStats, Dataset, Frames};
pub use eval::{eval_frames, sample_eval_episodes, EvalEpisode};
pub use io::{checksum, read_dataset, read_dataset_file, write_atomic, write_dataset};
