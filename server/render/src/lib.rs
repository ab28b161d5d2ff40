//! Off-screen rendering for attune: plain scene primitives and point clouds in, RGBA/JPEG/PNG out.
//!
//! The server streams pictures of the robot scene and of learned models to participants' browsers.
//! This crate draws them with wgpu, with or without a GPU (Mesa's lavapipe or llvmpipe on a
//! CPU-only machine), and knows nothing of robots: the app turns states into [`Shape`]s and
//! learned features into a [`PointCloud`].
//!
//! One [`Renderer`] per process, shared by every session. When no adapter exists
//! [`Renderer::new`] returns [`RenderError::NoAdapter`] whose hint names the packages to install,
//! so the server can keep serving the study without pictures.
//!
//! ```no_run
//! use attune_render::{CameraPreset, Frame, Renderer, Shape};
//!
//! let renderer = Renderer::new()?;
//! let frame = Frame {
//!     shapes: vec![Shape::Sphere { center: [0.0, 0.0, 0.1], radius: 0.1, color: [0.8, 0.2, 0.1] }],
//!     ground_z: 0.0,
//!     ..Frame::default()
//! };
//! let image = renderer.render(&frame, &CameraPreset::Front.camera(), 320, 180)?;
//! let jpeg = image.to_jpeg(80)?;
//! assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
//! # Ok::<(), attune_render::RenderError>(())
//! ```
//!
//! The data types and encoders need no adapter:
//!
//! ```
//! use attune_render::{viridis, Camera, CameraPreset, Image};
//!
//! let top = CameraPreset::Top.camera();
//! assert!(top.pitch < 90.0);
//! assert_eq!(Camera { pitch: 120.0, ..top }.clamped().pitch, 89.0);
//! let img = Image { width: 2, height: 1, rgba: vec![255; 8] };
//! assert_eq!(Image::read_png(&img.to_png()?)?, img);
//! assert!(viridis(1.0)[0] > viridis(0.0)[0]);
//! # Ok::<(), attune_render::RenderError>(())
//! ```
#![deny(missing_docs)]

pub mod bench;
mod cloud_shadow;
mod error;
pub mod fxaa;
mod image;
mod instances;
mod legend;
mod mesh;
mod pipelines;
mod renderer;
mod scene;

pub use crate::error::RenderError;
pub use crate::image::Image;
pub use crate::renderer::{Antialiasing, BACKEND_PREFERENCE, Renderer, RendererOptions};
pub use crate::scene::{
    Camera, CameraPreset, Frame, Legend, PointCloud, Shape, linear_to_srgb, srgb_to_linear, viridis, viridis_srgb,
};
/// wgpu, re-exported so callers can name [`wgpu::Backends`] for [`Renderer::with_backends`].
pub use wgpu;

#[cfg(test)]
mod tests {
    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn renderer_is_send_and_sync() {
        assert_send_sync::<crate::Renderer>();
    }
}
