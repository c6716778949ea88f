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
// Test support, not part of the product's API. The statistics, for the unit tests (tests/
// compile the file in themselves); the fuzz targets' entry points, for the unit test that
// replays the corpus and, through the `fuzz` feature, for the cargo-fuzz crate.
#[cfg(any(test, feature = "fuzz"))]
pub mod fuzz;
#[cfg(test)]
pub mod testing;
