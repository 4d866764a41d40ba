//! `skin-frame`: shade deformed frames from the UV sample cache, with no ray tracing (the frame
//! half of paper 4.4: getScattUV, cachePointUV, getPoint).
//!
//! - [`resolve`]: cached (u,v) to (triangle, barycentrics) on a frame mesh (kiddo kd-tree per chart).
//! - [`lighting`]: ambient, point, spot and directional lights, shadow maps.
//! - [`scatter`]: front and back scatter per shading point from the cache.
//! - [`raster`] and [`shade`]: the camera image; [`materials`]: the glTF materials in it.
//! - [`output`]: EXR/PNG images, the scatter map, the CSV dump.
//! - [`renderer`]: one frame or a sequence, phase by phase; [`report`]: its timings and summary.
//!
//! Nothing in this crate traces a ray, and no tracer is among its dependencies.

pub mod lanes;
pub mod lighting;
pub mod materials;
pub mod output;
pub mod packed;
pub mod raster;
pub mod renderer;
pub mod report;
pub mod resolve;
pub mod scatter;
pub mod shade;
pub mod texture;

pub use renderer::{Frame, FrameSettings, Outputs, Renderer, Wants};
pub use report::{FrameReport, Timings};
pub use skin_core::frames::{frame_path, parse_frames};
use skin_core::SkinError;

/// Everything a frame job can fail on; each message names the file and the item.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error(transparent)]
    Skin(#[from] SkinError),
    #[error(transparent)]
    Texture(#[from] texture::TextureError),
    #[error(transparent)]
    Output(#[from] output::OutputError),
    #[error("{0}")]
    Input(String),
}
