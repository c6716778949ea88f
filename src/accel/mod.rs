//! Ray-tracing backends. Every query crosses this seam in batches, so a backend
//! can trace packets (Embree) or parallel single rays (obvhs) behind it.

mod bvh;
#[cfg(feature = "embree")]
pub mod embree;
pub mod triangle;

pub use bvh::BvhBackend;

use crate::error::Error;
use glam::Vec3A;
use std::sync::Arc;

/// A ray segment `org + t·dir` for `t` in `(tmin, tmax)`. `dir` need not be unit length.
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub org: Vec3A,
    pub tmin: f32,
    pub dir: Vec3A,
    pub tmax: f32,
    /// The triangle the ray leaves, which no query reports (see `Backend`), or `NO_ORIGIN`.
    pub origin: u32,
}

impl Ray {
    /// `origin` of a ray that leaves no triangle (a camera ray).
    pub const NO_ORIGIN: u32 = u32::MAX;
}

/// Closest-hit record. Barycentrics follow Embree: `p = (1-u-v)·p0 + u·p1 + v·p2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub prim: u32,
    pub u: f32,
    pub v: f32,
}

impl Hit {
    pub const MISS: Hit = Hit { t: f32::INFINITY, prim: u32::MAX, u: 0.0, v: 0.0 };

    #[inline]
    pub fn is_hit(&self) -> bool {
        self.prim != u32::MAX
    }
}

/// How a batch was generated. Coherent batches (camera rays in 4×4 pixel blocks)
/// let packet backends use coherent traversal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Coherence {
    Coherent,
    Incoherent,
}

/// The triangle soup every backend is built from. Triangle `i` is `indices[i]`,
/// and hit `prim` ids index this list. Shared, so that a backend can read the scene's own
/// arrays rather than keep a copy (Embree does: 26 MB less at 1.3M triangles).
#[derive(Clone, Debug)]
pub struct Mesh {
    pub positions: Arc<Vec<Vec3A>>,
    pub indices: Arc<Vec<[u32; 3]>>,
}

/// Build-time options that trade build time and robustness for speed.
#[derive(Clone, Copy, Debug, Default)]
pub struct BuildOptions {
    /// Embree's `RTC_SCENE_FLAG_ROBUST`; the bvh backend is always watertight.
    pub robust: bool,
    pub quality: Quality,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Quality {
    Low,
    #[default]
    Medium,
    High,
}

/// Neither query reports a hit on the ray's `origin` triangle. Triangles are flat, so a ray
/// leaving one can never meet it again, but the spawn offset (`geometry::ErrPoint::origins`)
/// bounds only the error of the hit point, not that of a backend's intersection arithmetic:
/// Embree's, on slivers whose vertices lie orders of magnitude apart, exceeds it (measured: 0.7%
/// of rays re-hit their own triangle; `tests/extremes.rs`). Both backends apply the rule alike.
pub trait Backend: Send + Sync {
    /// Closest hit for every ray; `hits[i]` becomes `Hit::MISS` where `rays[i]` hits nothing.
    fn intersect(&self, rays: &[Ray], hits: &mut [Hit], coherence: Coherence);
    /// `occluded[i]` is whether anything lies on `rays[i]` strictly inside `(tmin, tmax)`, to
    /// rounding: a segment ending within a few ulp of a surface (of its t, or for a short ray of
    /// the origin's coordinates over |dir|, over |cos θ|) may go either way, even at `tmax`
    /// equal to the t that `intersect` reports, as both backends test a scaled t against
    /// tmax·det. Shadow rays therefore end well short of the point they aim at.
    fn occluded(&self, rays: &[Ray], occluded: &mut [bool]);
    /// One line for `--version --verbose` and the bench report.
    fn describe(&self) -> String;
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    Bvh,
    Embree,
}

impl BackendKind {
    /// Embree where this build has it, else the BVH.
    pub const DEFAULT: BackendKind = if cfg!(feature = "embree") { BackendKind::Embree } else { BackendKind::Bvh };

    /// Whether this build has the backend: checked before the scene loads, so that the refusal
    /// is the only line a run prints (not after the scene's notes).
    pub fn check(self) -> Result<(), Error> {
        match self {
            BackendKind::Embree if !cfg!(feature = "embree") => {
                Err(Error::msg("--backend embree: this fastpt was built without the `embree` feature; use --backend bvh"))
            }
            _ => Ok(()),
        }
    }
}

/// Builds the chosen backend over `mesh`.
pub fn build(kind: BackendKind, mesh: &Mesh, options: BuildOptions) -> Result<Box<dyn Backend>, Error> {
    match kind {
        BackendKind::Bvh => Ok(Box::new(BvhBackend::build(mesh, options))),
        #[cfg(feature = "embree")]
        BackendKind::Embree => Ok(Box::new(embree::build(mesh, options)?)),
        #[cfg(not(feature = "embree"))]
        BackendKind::Embree => kind.check().map(|()| unreachable!("check() refuses Embree in this build")),
    }
}

/// Sets flush-to-zero and denormals-are-zero on the calling thread, as Embree asks; every
/// render thread does this, whatever the backend, so both backends compute alike.
pub fn set_flush_denormals() {
    #[cfg(target_arch = "x86_64")]
    {
        const FTZ: u32 = 1 << 15;
        const DAZ: u32 = 1 << 6;
        let mut csr: u32 = 0;
        // SAFETY: stmxcsr/ldmxcsr only read and write this thread's SSE control register
        // through a valid pointer to a local.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack, preserves_flags));
            csr |= FTZ | DAZ;
            std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, preserves_flags));
        }
    }
}
