//! The Embree 4 backend. Camera rays go as coherent packets of the kernels' native width
//! (16-wide: the 4×4 pixel blocks of a coherent batch; 8-wide: half blocks), shadow rays as
//! occlusion packets of that width, other rays at the width that measured fastest for
//! incoherent rays.
//!
//! Our ray segment is the open `(tmin, tmax)`; Embree's tests are closed at `tfar` (Möller, the
//! default: `tnear < t <= tfar`) or at both ends (Plücker, with `robust`: `tnear <= t <= tfar`).
//! The ends matter: a ray spawned exactly on an axis-aligned plane with `tmin = 0` hits its own
//! plane at exactly t = 0 under `robust` (13.5% of the Cornell box's incoherent rays), and a
//! shadow ray can end exactly on its light. So `tfar = next_down(tmax)`, and under `robust`
//! `tnear = next_up(tmin)`, at least the smallest normal float (DAZ reads a subnormal as 0);
//! that is the open interval exactly. Embree requires `tmin >= 0`.
//!
//! A ray never hits its `origin` triangle (`Backend`'s rule): the triangle goes in the lane's
//! `id`, where an argument filter rejects it. Occlusion queries of rays that leave a triangle
//! run with the filter; a closest hit runs without, and is traced again with it only if it
//! found the ray's own triangle.
//!
//! embree4-rs is not used: its device and scene handles are private (so no error callback, no
//! device properties, no packets), its `Device::try_new` passes an unterminated config string,
//! its every call polls `rtcGetDeviceError` through an enum that 4.3+ can overflow, and its
//! `intersect_1` writes past a 4.2-sized `RTCRayHit`. The lifecycle is embree4-sys calls here.

mod ffi;

pub use ffi::{check_version, HitLanes, QueryContext, RayHitPacket, RayLanes, RayPacket, ValidMask, INVALID_ID, LAYOUT_VERSIONS};

use crate::accel::{Backend, BuildOptions, Coherence, Hit, Mesh, Quality, Ray};
use crate::error::Error;
use embree4_sys as sys;
use glam::Vec3A;
use std::ffi::CString;
use wide::f32x4;

/// Packet width for incoherent closest-hit batches. On random rays through a 1M-triangle sphere,
/// rtcIntersect8 beat rtcIntersect1 by 12-14% (1 and 2 threads) and matched 4 and 16.
const INCOHERENT_WIDTH: usize = 8;

pub struct EmbreeBackend {
    scene: ffi::Scene,
    robust: bool,
    /// The kernels trace 16-wide packets natively (AVX-512); see `Backend::occluded` below.
    native16: bool,
    description: String,
}

/// Builds the BVH over `mesh`, on a device that passed the layout version check.
pub fn build(mesh: &Mesh, options: BuildOptions) -> Result<EmbreeBackend, Error> {
    let vertices = mesh.positions.len();
    if let Some(i) = mesh.indices.iter().position(|t| t.iter().any(|&v| v as usize >= vertices)) {
        return Err(Error::msg(format!("embree: triangle {i} has index {:?} past the {vertices} vertices", mesh.indices[i])));
    }
    let device = new_device()?;
    let (quality, name) = match options.quality {
        Quality::Low => (sys::RTCBuildQuality::LOW, "low"),
        Quality::Medium => (sys::RTCBuildQuality::MEDIUM, "medium"),
        Quality::High => (sys::RTCBuildQuality::HIGH, "high"),
    };
    let flags = if options.robust { sys::RTCSceneFlags::ROBUST } else { sys::RTCSceneFlags::NONE };
    let description = format!("embree {} ({}), quality {name}, robust {}", version(&device), isa(&device), if options.robust { "on" } else { "off" });
    let native16 = device.property(sys::RTCDeviceProperty::NATIVE_RAY16_SUPPORTED) != 0;
    let scene = ffi::Scene::new(device, mesh, quality, flags)?;
    Ok(EmbreeBackend { scene, robust: options.robust, native16, description })
}

/// The library's version and the ISA its kernels run, e.g. "Embree 4.4.0, AVX512 kernels".
pub fn version_info() -> Result<String, Error> {
    let device = new_device()?;
    Ok(format!("Embree {}, {} kernels; linked from {}", version(&device), isa(&device), env!("FASTPT_EMBREE_ORIGIN")))
}

/// `FASTPT_EMBREE_CONFIG` passes rtcNewDevice options through, e.g. `verbose=2` or `isa=avx2`.
/// Embree's `threads=N` is process-wide, not per device.
fn new_device() -> Result<ffi::Device, Error> {
    let config = std::env::var("FASTPT_EMBREE_CONFIG").unwrap_or_default();
    let config = CString::new(config).map_err(|_| Error::msg("FASTPT_EMBREE_CONFIG must not contain a NUL byte"))?;
    ffi::Device::new(&config)
}

fn version(device: &ffi::Device) -> String {
    let v = device.property(sys::RTCDeviceProperty::VERSION);
    format!("{}.{}.{}", v / 10000, v / 100 % 100, v % 100)
}

/// Embree reports native 16/8/4-wide packets exactly when it runs AVX-512/AVX(2)/SSE kernels
/// (compiled in and allowed by the CPU and `isa=`); CPUID splits AVX from AVX2 and SSE2 from
/// SSE4.2, assuming the library has the newer target built in, as release builds do.
fn isa(device: &ffi::Device) -> &'static str {
    use sys::RTCDeviceProperty as P;
    let native = |p| device.property(p) != 0;
    #[cfg(target_arch = "x86_64")]
    let (avx2, sse42) = (is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"), is_x86_feature_detected!("sse4.2"));
    #[cfg(not(target_arch = "x86_64"))]
    let (avx2, sse42) = (false, false);
    if native(P::NATIVE_RAY16_SUPPORTED) {
        "AVX512"
    } else if native(P::NATIVE_RAY8_SUPPORTED) {
        if avx2 {
            "AVX2"
        } else {
            "8-wide"
        }
    } else if native(P::NATIVE_RAY4_SUPPORTED) {
        if sse42 {
            "SSE4.2"
        } else {
            "4-wide"
        }
    } else {
        "scalar"
    }
}

#[inline]
fn query_flags(coherence: Coherence) -> u32 {
    match coherence {
        Coherence::Coherent => ffi::QUERY_FLAG_COHERENT,
        Coherence::Incoherent => ffi::QUERY_FLAG_INCOHERENT,
    }
}

impl<const N: usize> RayLanes<N> {
    /// The first `rays.len()` (at most N) lanes. `closed_start`: the scene's test accepts
    /// t == tnear (the robust one), so start one ulp on.
    #[inline]
    fn set(&mut self, rays: &[Ray], closed_start: bool) {
        // A full packet goes four rays at a time through 4×4 transposes (a ray's fields to
        // lanes): 13% fewer instructions than a field at a time, the same lanes.
        if rays.len() == N && N.is_multiple_of(4) {
            for (quad, rays) in rays.chunks_exact(4).enumerate() {
                self.set_quad(4 * quad, rays.try_into().expect("chunks of four"));
            }
        } else {
            // At most N rays (`take` lets the compiler drop the lanes' bounds checks).
            for (lane, ray) in rays.iter().take(N).enumerate() {
                self.set_lane(lane, ray);
            }
        }
        // Apart, so that the loop above does not test `closed_start` at every ray.
        if closed_start {
            for (tnear, ray) in self.tnear.iter_mut().zip(rays) {
                *tnear = ray.tmin.next_up().max(f32::MIN_POSITIVE);
            }
        }
    }

    /// Lanes `lane..lane + 4` from four rays: `set_lane`'s values, transposed in registers.
    #[inline(always)]
    fn set_quad(&mut self, lane: usize, rays: &[Ray; 4]) {
        #[inline(always)]
        fn row(v: Vec3A, w: f32) -> f32x4 {
            f32x4::from(v.extend(w).to_array())
        }
        let [r0, r1, r2, r3] = rays;
        let [org_x, org_y, org_z, tnear] = f32x4::transpose([row(r0.org, r0.tmin), row(r1.org, r1.tmin), row(r2.org, r2.tmin), row(r3.org, r3.tmin)]);
        let [dir_x, dir_y, dir_z, tmax] = f32x4::transpose([row(r0.dir, r0.tmax), row(r1.dir, r1.tmax), row(r2.dir, r2.tmax), row(r3.dir, r3.tmax)]);
        let lanes = lane..lane + 4;
        self.org_x[lanes.clone()].copy_from_slice(org_x.as_array());
        self.org_y[lanes.clone()].copy_from_slice(org_y.as_array());
        self.org_z[lanes.clone()].copy_from_slice(org_z.as_array());
        self.tnear[lanes.clone()].copy_from_slice(tnear.as_array());
        self.dir_x[lanes.clone()].copy_from_slice(dir_x.as_array());
        self.dir_y[lanes.clone()].copy_from_slice(dir_y.as_array());
        self.dir_z[lanes.clone()].copy_from_slice(dir_z.as_array());
        for (k, &t) in tmax.as_array().iter().enumerate() {
            self.tfar[lane + k] = tfar(t);
            self.id[lane + k] = rays[k].origin;
        }
    }

    #[inline(always)]
    fn set_lane(&mut self, lane: usize, ray: &Ray) {
        (self.org_x[lane], self.org_y[lane], self.org_z[lane]) = (ray.org.x, ray.org.y, ray.org.z);
        (self.dir_x[lane], self.dir_y[lane], self.dir_z[lane]) = (ray.dir.x, ray.dir.y, ray.dir.z);
        self.tnear[lane] = ray.tmin;
        self.tfar[lane] = tfar(ray.tmax);
        self.id[lane] = ray.origin;
    }
}

impl<const N: usize> RayHitPacket<N> {
    /// Embree writes the hit fields only on a hit, so a miss reads back as Hit::MISS without
    /// a branch (misses are frequent and unpredictable).
    #[inline]
    fn clear_hits(&mut self) {
        self.hit.geom_id = [INVALID_ID; N];
        self.hit.prim_id = [Hit::MISS.prim; N];
        self.hit.u = [Hit::MISS.u; N];
        self.hit.v = [Hit::MISS.v; N];
    }

    /// Lane `lane`'s hit. One geometry, so primID is the triangle.
    #[inline]
    fn hit(&self, lane: usize) -> Hit {
        let prim = self.hit.prim_id[lane];
        let t = if prim == Hit::MISS.prim { Hit::MISS.t } else { self.ray.tfar[lane] };
        Hit { t, prim, u: self.hit.u[lane], v: self.hit.v[lane] }
    }
}

/// Whether any ray leaves a triangle, so that the query needs the filter that rejects it.
#[inline]
fn leaving(rays: &[Ray]) -> bool {
    rays.iter().any(|r| r.origin != Ray::NO_ORIGIN)
}

/// Where Embree's segment ends for our open one (see the module docs). Below a positive
/// `tmax` (finite or infinite), the next float down is the bit pattern one lower: every ray
/// takes that path, without `next_down`'s tests for NaN, −∞ and zero.
#[inline]
fn tfar(tmax: f32) -> f32 {
    if tmax > 0.0 {
        f32::from_bits(tmax.to_bits() - 1)
    } else {
        tmax.next_down()
    }
}

impl EmbreeBackend {
    /// One packet of N (1, 4, 8 or 16) closest-hit queries: the raw call behind `intersect`,
    /// public for the ABI test and the width benchmarks. The lanes go to Embree as they are (no
    /// open-interval mapping, no filter for the lanes' own triangles); set `hit.geom_id` to
    /// INVALID_ID first.
    #[inline]
    pub fn intersect_packet<const N: usize>(
        &self,
        context: &mut QueryContext,
        valid: &ValidMask<N>,
        packet: &mut RayHitPacket<N>,
        coherence: Coherence,
    ) {
        self.scene.intersect(valid, packet, context, query_flags(coherence), false);
    }

    /// One packet of N occlusion queries; occluded lanes come back with `tfar == -inf`.
    /// `leaving`: each lane's `id` is the triangle its ray leaves, which does not occlude it.
    #[inline]
    pub fn occluded_packet<const N: usize>(&self, context: &mut QueryContext, valid: &ValidMask<N>, packet: &mut RayPacket<N>, leaving: bool) {
        self.scene.occluded(valid, packet, context, leaving);
    }

    /// `Backend::intersect` at packet width N; consecutive rays share a packet.
    pub fn intersect_n<const N: usize>(&self, rays: &[Ray], hits: &mut [Hit], coherence: Coherence) {
        assert_eq!(rays.len(), hits.len(), "one hit slot per ray");
        let mut context = QueryContext::default();
        let mut packet = RayHitPacket { ray: RayLanes::<N>::EMPTY, hit: HitLanes::EMPTY };
        let full = ValidMask::first(N);
        for (rays, hits) in rays.chunks(N).zip(hits.chunks_mut(N)) {
            packet.ray.set(rays, self.robust);
            packet.clear_hits();
            let valid = if rays.len() == N { &full } else { &ValidMask::first(rays.len()) };
            self.intersect_packet(&mut context, valid, &mut packet, coherence);
            for (lane, (ray, hit)) in rays.iter().zip(hits.iter_mut()).enumerate() {
                *hit = packet.hit(lane);
                if hit.prim == ray.origin && hit.is_hit() {
                    *hit = self.without_own_triangle(ray);
                }
            }
        }
    }

    /// The closest hit of a ray that hit the triangle it leaves (`Backend`'s rule), traced
    /// again with the filter that rejects that triangle. Self-hits are rare, so this is
    /// cheaper than the filter on every query, which runs on every candidate hit with the
    /// whole packet (+15% render time on the common scene; docs/PERFORMANCE.md).
    #[cold]
    fn without_own_triangle(&self, ray: &Ray) -> Hit {
        let mut packet = RayHitPacket { ray: RayLanes::<1>::EMPTY, hit: HitLanes::EMPTY };
        packet.ray.set(std::slice::from_ref(ray), self.robust);
        packet.clear_hits();
        self.scene.intersect(&ValidMask::first(1), &mut packet, &mut QueryContext::default(), ffi::QUERY_FLAG_INCOHERENT, true);
        packet.hit(0)
    }

    /// `Backend::occluded` at packet width N.
    pub fn occluded_n<const N: usize>(&self, rays: &[Ray], occluded: &mut [bool]) {
        assert_eq!(rays.len(), occluded.len(), "one result slot per ray");
        let mut context = QueryContext::default();
        let mut packet = RayPacket(RayLanes::<N>::EMPTY);
        let full = ValidMask::first(N);
        for (rays, occluded) in rays.chunks(N).zip(occluded.chunks_mut(N)) {
            packet.0.set(rays, self.robust);
            let ends = packet.0.tfar;
            let valid = if rays.len() == N { &full } else { &ValidMask::first(rays.len()) };
            self.occluded_packet(&mut context, valid, &mut packet, leaving(rays));
            for ((out, end), set) in occluded.iter_mut().zip(packet.0.tfar).zip(ends) {
                // Embree writes -inf into tfar on occlusion and leaves it alone otherwise, so any
                // change means occluded (comparing bits keeps NaN and -inf inputs unoccluded).
                *out = end.to_bits() != set.to_bits();
            }
        }
    }
}

impl Backend for EmbreeBackend {
    fn intersect(&self, rays: &[Ray], hits: &mut [Hit], coherence: Coherence) {
        match coherence {
            // Coherent batches come as 4×4 pixel blocks, 16 consecutive rays each. Where the
            // kernels are 8-wide, Embree emulates 16-wide packets: 8-wide ones (4×2 pixels)
            // traced the common scene in 5.2% fewer instructions, the same image.
            Coherence::Coherent if self.native16 => self.intersect_n::<16>(rays, hits, coherence),
            Coherence::Coherent => self.intersect_n::<8>(rays, hits, coherence),
            Coherence::Incoherent => self.intersect_n::<INCOHERENT_WIDTH>(rays, hits, coherence),
        }
    }

    fn occluded(&self, rays: &[Ray], occluded: &mut [bool]) {
        // 8-wide where the kernels are not 16-wide: on an AMD EPYC with AVX2 kernels, Embree
        // 4.4's emulated rtcOccluded16, called from two threads, lost a rayon job in 20–40% of
        // runs of tests/backend_equivalence.rs (a deadlock, or rayon's "entered unreachable
        // code"); with 8-wide (native) or 1-wide queries, in none of 14 and 26.
        if self.native16 {
            self.occluded_n::<16>(rays, occluded);
        } else {
            self.occluded_n::<8>(rays, occluded);
        }
    }

    fn describe(&self) -> String {
        self.description.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::tfar;

    #[test]
    fn tfar_is_next_down_bit_for_bit() {
        let specials = [0.0, -0.0, f32::from_bits(1), f32::MIN_POSITIVE, 1.0, 1.0 - 1e-4, f32::MAX, f32::INFINITY];
        let values = specials.iter().flat_map(|&x| [x, -x]).chain([f32::NAN, -f32::NAN, f32::from_bits(0x7fc0_0001)]);
        for x in values {
            assert_eq!(tfar(x).to_bits(), x.next_down().to_bits(), "{x:e} ({:#x})", x.to_bits());
        }
    }
}
