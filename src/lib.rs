//! bdpm: bidirectional path tracing with photon maps, the per-pixel noise components of
//! its three-term variance law, and the ray counts that remove that noise fastest.
//!
//! The modules are the stages of a pipeline, each using only the stages below it (a test,
//! `tests/layers.rs`, reads every file's imports and fails on a circle or an upward import):
//!
//! - `arch`, `rng`: processor features and memory, random numbers (used by every stage);
//! - `noise`: the statistics of the three-term law, independent of how samples are made;
//! - `scene`: what is rendered, and how a ray meets it;
//! - `trace`: the light transport of one iteration;
//! - `render`: the progressive render, its settings and per-pixel accumulation;
//! - `output`: the files bdpm reads and writes;
//! - `analysis`: what a render's accumulated moments say: the report, the suggestion;
//! - `viewer` and `cli`: the two front ends (`bdpm view` opens the viewer from the command line).

pub mod arch;
pub mod rng;
pub mod signal;

pub mod noise;

pub mod scene;

pub mod trace;

pub mod render;

pub mod output;

pub mod analysis;

#[cfg(feature = "viewer")]
pub mod viewer;

pub mod cli;
