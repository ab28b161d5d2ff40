//! The renderer's one error type.

/// Why a render (or an encode) failed.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No graphics adapter was found: the server should keep serving the study without renders
    /// and show `hint` (which Debian packages to install) at start-up and on render endpoints.
    #[error("no graphics adapter found: {hint}")]
    NoAdapter {
        /// What to install, e.g. `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri`.
        hint: String,
    },
    /// An adapter exists but the device could not be created or reported an error.
    #[error("graphics device error: {0}")]
    Device(String),
    /// Width or height outside 1..=max (the adapter's largest texture, at most 8192).
    #[error("image size {width}x{height} is not supported (each side must be 1..={max})")]
    InvalidSize {
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
        /// Largest side supported.
        max: u32,
    },
    /// The frame's data is inconsistent, e.g. a point cloud with more values than positions.
    #[error("invalid frame: {0}")]
    InvalidFrame(String),
    /// Reading the rendered image back from the device failed.
    #[error("readback failed: {0}")]
    Readback(String),
    /// JPEG or PNG encoding failed.
    #[error("image encoding failed: {0}")]
    Encode(String),
    /// PNG decoding failed (the bytes are not a PNG this crate reads).
    #[error("image decoding failed: {0}")]
    Decode(String),
}

/// What to install when no adapter is found, for Debian and Ubuntu.
pub(crate) const INSTALL_HINT: &str = "install Mesa's software renderers: \
apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri (OpenGL ES through EGL, llvmpipe) \
or apt-get install mesa-vulkan-drivers (Vulkan, lavapipe)";
