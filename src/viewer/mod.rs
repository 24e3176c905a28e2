//! The desktop viewer (eframe + wgpu): live image, noise-component maps, suggestions,
//! charts and EXR snapshots over a render worker thread.

pub mod app;
mod browser;
pub mod charts;
mod image_view;
mod panels;
pub mod snapshot;
mod suggest_panel;
pub mod views;
pub mod worker;

pub use app::{run, App};
