//! What a render's accumulated moments say: the timing model, the optimiser of the ray counts,
//! the plan and suggestion made from them, and the error against a reference. Uses `output` to
//! read references, and the stages below; the command line and the viewer present it.

pub mod bias;
pub mod mixture;
pub mod optimise;
pub mod pilot;
pub mod plan;
pub mod radius;
pub mod reference;
pub mod report;
pub mod robust;
pub mod text;
pub mod timing;
