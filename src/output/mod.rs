//! The files bdpm reads and writes: the EXR snapshot and the references and NB maps read back,
//! the PNG figures, shard state files, and the atomic writing that never leaves a half-written
//! file. Uses `render` (what a snapshot holds) and the stages below it; never the analysis.

pub mod atomic;
pub mod exr;
pub mod figures;
pub mod shard;
