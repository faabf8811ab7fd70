//! raywave: a ray tracer that runs as a wavefront of Vulkan compute shaders written in WGSL.
//!
//! Data flows one way: [`scene`] (validated plain data) -> [`bvh`] (flat GPU arrays) ->
//! [`shaders`] (compose the WGSL the scene needs, naga -> SPIR-V) -> [`gpu`] (the Vulkan
//! facade, the only `unsafe`) -> [`render`] / [`query`] -> [`output`] (tone map, PNG/EXR).

pub mod bvh;
pub mod error;
pub mod files;
pub mod gpu;
pub mod layout;
pub mod measure;
pub mod output;
pub mod parts;
pub mod query;
pub mod rayfile;
pub mod render;
pub mod reorder;
pub mod scene;
pub mod shaders;

pub use error::{Error, Result};
pub use layout::{Hit, Ray, NO_HIT};
pub use query::{trace, SpawnTo, Tracer};
