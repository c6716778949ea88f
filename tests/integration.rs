//! The end-to-end tests, one module per file beside this one, in one test binary: 24 binaries
//! each linked fastpt and its dependencies again, and ran one after another, so the Slurm
//! test's waits on its daemons held up the whole suite.

mod common;

mod adaptive;
mod backend_equivalence;
mod bad_input;
mod cli;
mod compare;
mod converge;
mod delta_lights;
mod delta_mix;
mod denoise;
mod determinism;
mod embree_abi;
mod estimators;
mod extremes;
mod farm;
mod features;
mod furnace;
mod glass_reference;
mod light_sampling;
mod progressive;
mod sampler;
mod scene_cache;
mod slurm;
mod watertight;
