//! Measurement: everything behind `raywave bench` and `raywave tradeoff`. These modules may
//! import every part of the renderer; no part of the renderer imports them.
//!
//! - [`bench`]: the `raywave bench` command line and its ray-throughput, BVH-build, memory,
//!   cold-start, Whitted, instancing and shape benchmarks;
//! - `precision`, `scaling`, `specialisation`: the `bench precision`, `bench scaling` and
//!   `bench composition` studies;
//! - [`extremes`]: the ray families of issue 11 (far, tiny, grazing, badly scaled) with
//!   their higher-precision references and scoring (`tests/extremes.rs`);
//! - `robustness`: the same trade on the robustness axis, the extremes suite's wrong
//!   answers against its time per precision, ray origin and triangle test (`bench
//!   robustness`, `tradeoff --robustness`);
//! - [`tradeoff`]: the speed-for-accuracy sweep (`raywave tradeoff`, `bench tradeoff`);
//! - `adaptive`: adaptive against uniform sampling at equal FLIP (`bench adaptive`);
//! - `workloads`: what they share (UV spheres, ray sets, timing a tracer, medians, tables,
//!   plots). It imports none of the others.

mod adaptive;
pub mod bench;
pub mod extremes;
mod precision;
mod robustness;
mod scaling;
mod specialisation;
pub mod tradeoff;
mod workloads;

pub use bench::BenchArgs;
pub use tradeoff::TradeoffArgs;
