//! The library's error type: one clear sentence at the API boundary.

use std::path::PathBuf;

pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad scene input, located in its file. `line` and `col` are 1-based.
    #[error("{}:{line}:{col}: {msg}", path.display())]
    Scene { path: PathBuf, line: usize, col: usize, msg: String },

    /// A Vulkan call failed; `call` names it (e.g. "vkCreateComputePipelines").
    #[error("Vulkan call {call} failed: {result}")]
    Vulkan { call: &'static str, result: ash::vk::Result },

    /// No Vulkan loader or no usable device.
    #[error("{0}")]
    NoDevice(String),

    /// A WGSL module failed to parse or validate; `msg` holds naga's report with file and line.
    #[error("shader {file}: {msg}")]
    Shader { file: String, msg: String },

    /// A GPU memory allocation failed.
    #[error("GPU memory allocation failed: {0}")]
    Allocation(String),

    /// The scene is valid but exceeds what the renderer supports (e.g. buffer size limits).
    #[error("unsupported: {0}")]
    Unsupported(String),

    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },

    #[error("{}: {msg}", path.display())]
    Image { path: PathBuf, msg: String },
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
}
