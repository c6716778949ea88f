//! fastpt: a physically based CPU path tracer. Scenes are OBJ+MTL; rays go to a backend
//! (Embree or a pure-Rust BVH) in batches; the integrator is an iterative MIS path tracer.

pub mod accel;
pub mod adaptive;
pub mod bench;
pub mod bsdf;
#[cfg(test)]
mod build_id;
pub mod camera;
pub mod cli;
pub mod compare;
pub mod converge;
pub mod denoise;
pub mod error;
pub mod film;
pub mod geometry;
mod heap;
pub mod integrator;
pub mod light;
pub mod material;
pub mod merge;
pub mod plot;
pub mod preset;
pub mod progress;
pub mod sampler;
pub mod sampling;
pub mod scene;
pub mod shard;
pub mod simd;
pub mod ssim;
pub mod state;
// Statistical test support: for this crate's tests and, through the `testing` feature that
// the dev-dependency on itself turns on, for tests/. Not part of the product's API.
#[cfg(any(test, feature = "testing"))]
pub mod testing;
