//! bdpm: bidirectional path tracing with photon maps, the per-pixel noise components of
//! its three-term variance law, and the ray counts that remove that noise fastest.

pub mod arch;
pub mod atomic;
pub mod camera_pass;
pub mod cli;
pub mod exr_io;
pub mod figures;
pub mod geometry;
pub mod light_paths;
pub mod material;
pub mod mis;
pub mod noise;
pub mod offset;
pub mod optimise;
pub mod path_tracer;
pub mod photon_map;
pub mod plan;
pub mod reference;
pub mod render;
pub mod rng;
pub mod scene;
pub mod shard;
pub mod timing;
#[cfg(feature = "viewer")]
pub mod viewer;
