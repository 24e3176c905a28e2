//! The light transport of one iteration: light paths and the photon map built from them, the
//! camera pass that merges camera paths with the map under MIS, and the path tracer used as
//! an independent reference. Uses `noise` (the per-pixel gather), `scene` and the base modules;
//! knows nothing of iterations, outputs or the front ends.

pub mod camera_pass;
pub mod light_paths;
pub mod mis;
pub mod path_tracer;
pub mod photon_map;
