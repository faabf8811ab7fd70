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

    /// The device asked for (`DeviceChoice`) is not there or cannot be used; the message
    /// lists the devices there are.
    #[error("{0}")]
    DeviceChoice(String),

    /// A WGSL module failed to parse or validate; `msg` holds naga's report with file and line.
    #[error("shader {file}: {msg}")]
    Shader { file: String, msg: String },

    /// A GPU memory allocation failed.
    #[error("GPU memory allocation failed: {0}")]
    Allocation(String),

    /// The scene is valid but exceeds what the renderer supports (e.g. buffer size limits).
    #[error("unsupported: {0}")]
    Unsupported(String),

    /// A setting out of its range, or work over a limit (image size, memory), found before
    /// the work starts; the message says what, the limit and how to fix it.
    #[error("{0}")]
    Invalid(String),

    /// A file could not be read or written. The OS's reason is part of the message (and
    /// not a separate `source`, so that a chain of causes prints it once).
    #[error("{}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },

    #[error("{}: {msg}", path.display())]
    Image { path: PathBuf, msg: String },

    /// A model file read directly (glTF, PLY) is bad; `msg` names the object at fault
    /// (a glTF mesh, primitive, accessor, buffer or image).
    #[error("{}: {msg}", path.display())]
    Model { path: PathBuf, msg: String },
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        Error::Io { path: path.into(), error }
    }

    /// Whether the error is the input's fault (a scene, a setting, a file, a device
    /// choice, a limit) rather than the machine's or raywave's: the command line exits 2
    /// for these and 1 for the others.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Error::Scene { .. }
            | Error::DeviceChoice(_)
            | Error::Unsupported(_)
            | Error::Invalid(_)
            | Error::Image { .. }
            | Error::Model { .. } => true,
            // A full disk or quota is the machine's state: the same command succeeds with space.
            Error::Io { error, .. } => {
                !matches!(error.kind(), std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded)
            }
            Error::Vulkan { .. } | Error::NoDevice(_) | Error::Shader { .. } | Error::Allocation(_) => false,
        }
    }
}
