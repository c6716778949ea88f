//! The Embree ABI as a 4.3/4.4 library uses it, not as embree4-sys's bundled 4.2 headers declare it.
//!
//! embree4-sys is used for calls whose signatures have not changed. What has changed is declared
//! here: ray/hit structs that are supersets of every 4.0–4.4 layout, the 8-byte query context,
//! the argument structs with the optional `minWidthDistanceFactor`, and the functions that hand
//! back an `RTCError`, which 4.3+ can set to values embree4-sys's Rust enum cannot hold.

use crate::accel::Mesh;
use crate::error::Error;
use embree4_sys as sys;
use glam::Vec3A;
use std::ffi::{c_char, c_void, CStr};
use std::ptr;
use std::sync::Mutex;

pub const INVALID_ID: u32 = u32::MAX;

/// Layouts here are supersets of the Embree 4.0–4.4 headers. 4.3 grew the hit structs and the
/// query context within 4.x, so a newer minor may do so again and is refused until checked.
pub const LAYOUT_VERSIONS: std::ops::Range<isize> = 40000..40500;

/// `RTC_MAX_INSTANCE_LEVEL_COUNT` of the 4.4 wheel and Debian 13's 4.3.3 (the default build).
const LEVELS: usize = 1;

/// `RTCRay`, `RTCRay4/8/16`, one lane per index. Unchanged since 4.0.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct RayLanes<const N: usize> {
    pub org_x: [f32; N],
    pub org_y: [f32; N],
    pub org_z: [f32; N],
    pub tnear: [f32; N],
    pub dir_x: [f32; N],
    pub dir_y: [f32; N],
    pub dir_z: [f32; N],
    pub time: [f32; N],
    pub tfar: [f32; N],
    pub mask: [u32; N],
    pub id: [u32; N],
    pub flags: [u32; N],
}

impl<const N: usize> RayLanes<N> {
    /// All lanes at the origin with a full ray mask (Embree skips lanes whose mask misses).
    pub const EMPTY: Self = RayLanes {
        org_x: [0.0; N],
        org_y: [0.0; N],
        org_z: [0.0; N],
        tnear: [0.0; N],
        dir_x: [0.0; N],
        dir_y: [0.0; N],
        dir_z: [0.0; N],
        time: [0.0; N],
        tfar: [0.0; N],
        mask: [u32::MAX; N],
        id: [INVALID_ID; N],
        flags: [0; N],
    };
}

/// `RTCHit`, `RTCHit4/8/16` as 4.3+ builds with `RTC_GEOMETRY_INSTANCE_ARRAY` have them.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct HitLanes<const N: usize> {
    pub ng_x: [f32; N],
    pub ng_y: [f32; N],
    pub ng_z: [f32; N],
    pub u: [f32; N],
    pub v: [f32; N],
    pub prim_id: [u32; N],
    pub geom_id: [u32; N],
    pub inst_id: [[u32; N]; LEVELS],
    /// Absent from the 4.2 headers: every hit writes it, one word per lane past a 4.2 struct.
    pub inst_prim_id: [[u32; N]; LEVELS],
}

/// `RTCRayHit` (N = 1) and `RTCRayHitN`. Align 64 satisfies every width (16 needs 64), and the
/// hit part starts at 48·N bytes, as in C. Sizes: 128/384/704/1344 bytes ≥ C's 96/336/672/1344.
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug)]
pub struct RayHitPacket<const N: usize> {
    pub ray: RayLanes<N>,
    pub hit: HitLanes<N>,
}

impl<const N: usize> HitLanes<N> {
    pub const EMPTY: Self = HitLanes {
        ng_x: [0.0; N],
        ng_y: [0.0; N],
        ng_z: [0.0; N],
        u: [0.0; N],
        v: [0.0; N],
        prim_id: [INVALID_ID; N],
        geom_id: [INVALID_ID; N],
        inst_id: [[INVALID_ID; N]; LEVELS],
        inst_prim_id: [[INVALID_ID; N]; LEVELS],
    };
}

/// `RTCRay`/`RTCRayN` for occlusion queries.
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug)]
pub struct RayPacket<const N: usize>(pub RayLanes<N>);

/// The `valid` lane mask of the packet calls: -1 traces the lane, 0 skips it.
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug)]
pub struct ValidMask<const N: usize>(pub [i32; N]);

impl<const N: usize> ValidMask<N> {
    /// The first `n` lanes, for a packet that the end of a batch leaves partly empty.
    #[inline]
    pub fn first(n: usize) -> Self {
        ValidMask(std::array::from_fn(|lane| if lane < n { -1 } else { 0 }))
    }
}

/// `RTCRayQueryContext` of a 4.3+ instance-array build: 8 bytes, where 4.2's is 4. Embree copies
/// both words into every hit, so a 4-byte one leaks the next stack word into `inst_prim_id`.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct QueryContext {
    pub inst_id: [u32; LEVELS],
    pub inst_prim_id: [u32; LEVELS],
}

impl Default for QueryContext {
    /// What `rtcInitRayQueryContext` does.
    fn default() -> Self {
        QueryContext { inst_id: [INVALID_ID; LEVELS], inst_prim_id: [INVALID_ID; LEVELS] }
    }
}

pub const QUERY_FLAG_INCOHERENT: u32 = 0;
pub const QUERY_FLAG_COHERENT: u32 = 1 << 16;
/// `RTC_RAY_QUERY_FLAG_INVOKE_ARGUMENT_FILTER`: the arguments' filter runs for every geometry.
const QUERY_FLAG_INVOKE_ARGUMENT_FILTER: u32 = 1 << 1;
const FEATURE_FLAG_ALL: u32 = u32::MAX;

/// `RTCIntersectArguments` and `RTCOccludedArguments` (same layout), including the trailing
/// `minWidthDistanceFactor` that builds with `RTC_MIN_WIDTH` read.
#[repr(C)]
struct QueryArguments {
    flags: u32,
    feature_mask: u32,
    context: *mut QueryContext,
    filter: *const c_void,
    callback: *const c_void,
    min_width_distance_factor: f32,
}

impl QueryArguments {
    /// `leaving`: the lanes' `id`s hold the triangles their rays leave, which `reject_origin`
    /// rejects; without, no filter runs.
    fn new(context: &mut QueryContext, flags: u32, leaving: bool) -> Self {
        let (flags, filter) =
            if leaving { (flags | QUERY_FLAG_INVOKE_ARGUMENT_FILTER, reject_origin as *const c_void) } else { (flags, ptr::null()) };
        QueryArguments { flags, feature_mask: FEATURE_FLAG_ALL, context, filter, callback: ptr::null(), min_width_distance_factor: 0.0 }
    }
}

/// `RTCFilterFunctionNArguments`. `ray` and `hit` point to `RTCRayN` and `RTCHitN`: N lanes
/// of each field in turn (for a single ray, N = 1).
#[repr(C)]
struct FilterArguments {
    valid: *mut i32,
    geometry_user: *mut c_void,
    context: *mut QueryContext,
    ray: *const u32,
    hit: *const u32,
    n: u32,
}

/// The argument filter: rejects each candidate hit on the triangle that its ray leaves, held
/// in the ray's `id` (`Backend`'s rule; `Ray::NO_ORIGIN` is `INVALID_ID`, which no hit has).
unsafe extern "C" fn reject_origin(args: *const FilterArguments) {
    // SAFETY: Embree passes valid arguments whose arrays hold `n` lanes of every field, and
    // `n` is a packet width: 1 (rtcIntersect1, rtcOccluded1), 4, 8 or 16.
    unsafe {
        let args = &*args;
        // Embree passes the whole packet even for one candidate: a constant width with
        // unaliased arrays compares all lanes at once (a lane at a time was 3% of a render).
        match args.n {
            16 => reject_lanes::<16>(args),
            8 => reject_lanes::<8>(args),
            4 => reject_lanes::<4>(args),
            _ => reject_lanes::<1>(args),
        }
    }
}

/// `reject_origin` for `N` lanes: `id` is RTCRayN's 11th field (after org, tnear, dir, time,
/// tfar and mask) and `primID` RTCHitN's 6th (after Ng, u and v), unchanged since 4.0.
///
/// SAFETY: `args` holds `N` lanes of each field, and Embree reads `valid` only after the call.
#[inline(always)]
unsafe fn reject_lanes<const N: usize>(args: &FilterArguments) {
    let (origins, prims, valid) =
        unsafe { (&*(args.ray.add(10 * N) as *const [u32; N]), &*(args.hit.add(5 * N) as *const [u32; N]), &mut *(args.valid as *mut [i32; N])) };
    for lane in 0..N {
        valid[lane] &= -i32::from(origins[lane] != prims[lane]);
    }
}

type ErrorFunction = unsafe extern "C" fn(user: *mut c_void, code: u32, message: *const c_char);

unsafe extern "C" {
    /// Declared with a `u32` return: Embree 4.3+ has error codes past embree4-sys's enum.
    fn rtcGetDeviceError(device: sys::RTCDevice) -> u32;
    /// Declared with a `u32` code in the callback, for the same reason.
    fn rtcSetDeviceErrorFunction(device: sys::RTCDevice, f: Option<ErrorFunction>, user: *mut c_void);
}

fn error_name(code: u32) -> String {
    const NAMES: [&str; 8] = [
        "NONE",
        "UNKNOWN",
        "INVALID_ARGUMENT",
        "INVALID_OPERATION",
        "OUT_OF_MEMORY",
        "UNSUPPORTED_CPU",
        "CANCELLED",
        "LEVEL_ZERO_RAYTRACING_SUPPORT_MISSING",
    ];
    NAMES.get(code as usize).map_or_else(|| format!("error {code}"), |n| format!("RTC_ERROR_{n}"))
}

/// Keeps the first error Embree reports, so nothing on the tracing path polls `rtcGetDeviceError`.
type ErrorSlot = Mutex<Option<String>>;

unsafe extern "C" fn record_error(user: *mut c_void, code: u32, message: *const c_char) {
    // SAFETY: `user` is the `ErrorSlot` registered in `Device::new`, which outlives the device;
    // `message` is a NUL-terminated string Embree owns for the duration of the call.
    let (slot, message) = unsafe { (&*(user as *const ErrorSlot), CStr::from_ptr(message)) };
    let text = format!("embree: {}: {}", error_name(code), message.to_string_lossy());
    // Never panic across the C boundary: a poisoned slot still takes the message.
    let mut first = slot.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    first.get_or_insert(text);
}

pub struct Device {
    handle: sys::RTCDevice,
    errors: Box<ErrorSlot>,
}

impl Device {
    pub fn new(config: &CStr) -> Result<Device, Error> {
        // SAFETY: `config` is NUL-terminated (embree4-rs's `Device::try_new` passes a &str that
        // is not). On failure Embree records the error for the null device.
        let handle = unsafe { sys::rtcNewDevice(config.as_ptr()) };
        if handle.is_null() {
            let code = unsafe { rtcGetDeviceError(ptr::null_mut()) };
            return Err(Error::msg(format!("embree: rtcNewDevice({config:?}) failed: {}", error_name(code))));
        }
        let device = Device { handle, errors: Box::default() };
        let slot = &*device.errors as *const ErrorSlot as *mut c_void;
        // SAFETY: the slot is heap-allocated and dropped only after rtcReleaseDevice (field drop
        // order follows `Drop::drop`), so the pointer stays valid for every callback.
        unsafe { rtcSetDeviceErrorFunction(handle, Some(record_error), slot) };
        let version = device.property(sys::RTCDeviceProperty::VERSION);
        check_version(version)?;
        Ok(device)
    }

    pub fn property(&self, property: sys::RTCDeviceProperty) -> isize {
        // SAFETY: a live device; every property we ask for exists since 4.0.
        unsafe { sys::rtcGetDeviceProperty(self.handle, property) }
    }

    /// Fails with the first error Embree reported since the last check.
    pub fn check(&self, doing: &str) -> Result<(), Error> {
        let mut first = self.errors.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        first.take().map_or(Ok(()), |e| Err(Error::msg(format!("{e} (while {doing})"))))
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: our one reference; scenes hold their own.
        unsafe { sys::rtcReleaseDevice(self.handle) };
    }
}

/// Refuses libraries whose structs may be larger than ours, including any Embree 5.
pub fn check_version(version: isize) -> Result<(), Error> {
    if LAYOUT_VERSIONS.contains(&version) {
        return Ok(());
    }
    let (major, minor, patch) = (version / 10000, version / 100 % 100, version % 100);
    Err(Error::msg(format!(
        "embree: the library is Embree {major}.{minor}.{patch}, but fastpt's ray/hit layouts are \
         checked for 4.0 to 4.4 only (a newer library may write past them); use Embree 4.4 \
         from scripts/setup-embree, or build with --no-default-features"
    )))
}

/// A committed scene of one triangle geometry; the only state in which it can be traced.
pub struct Scene {
    handle: sys::RTCScene,
    // Released after the scene (Drop::drop runs first), keeping its error slot alive until then.
    device: Device,
    /// The arrays the scene's geometry reads in place (shared buffers): freed after the scene.
    mesh: Mesh,
}

// SAFETY: Embree allows rtcIntersect*/rtcOccluded* on a committed scene from any number of
// threads at once, nothing mutates the scene after `Scene::new` returns, Embree handles are not
// tied to the thread that made them, and the error slot is a Mutex.
unsafe impl Send for Scene {}
unsafe impl Sync for Scene {}

impl Scene {
    pub fn new(device: Device, mesh: &Mesh, quality: sys::RTCBuildQuality, flags: sys::RTCSceneFlags) -> Result<Scene, Error> {
        // SAFETY: a live device; a null scene is checked before use.
        let handle = unsafe { sys::rtcNewScene(device.handle) };
        // The argument filter of rays that leave a triangle (`reject_origin`) runs only in
        // scenes built for it.
        let flags = flags | sys::RTCSceneFlags::FILTER_FUNCTION_IN_ARGUMENTS;
        if handle.is_null() {
            device.check("creating the scene")?;
            return Err(Error::msg("embree: rtcNewScene returned null"));
        }
        let scene = Scene { handle, device, mesh: mesh.clone() };
        // SAFETY: a live scene; enum values exist in every 4.x.
        unsafe {
            sys::rtcSetSceneBuildQuality(handle, quality);
            sys::rtcSetSceneFlags(handle, flags);
        }
        if !mesh.indices.is_empty() {
            scene.attach_triangles(quality)?;
        }
        // SAFETY: a live scene with committed geometry.
        unsafe { sys::rtcCommitScene(handle) };
        scene.device.check("building the BVH")?;
        Ok(scene)
    }

    /// Attaches the scene's `mesh`, which outlives its geometry, as shared buffers.
    fn attach_triangles(&self, quality: sys::RTCBuildQuality) -> Result<(), Error> {
        let (device, mesh) = (&self.device, &self.mesh);
        // SAFETY: a live device.
        let geometry = unsafe { sys::rtcNewGeometry(device.handle, sys::RTCGeometryType::TRIANGLE) };
        if geometry.is_null() {
            device.check("creating the triangle geometry")?;
            return Err(Error::msg("embree: rtcNewGeometry returned null"));
        }
        // FLOAT3 items are read as three f32s at the buffer's stride: glam's Vec3A is those
        // three and a padding lane, 16 bytes (the stride Embree recommends), so the last vertex
        // can be read with a 16-byte load, as a shared vertex buffer must allow.
        const { assert!(size_of::<Vec3A>() == 16 && size_of::<[u32; 3]>() == 12) };
        // SAFETY: `geometry` is live until the release below; each slice is `len` items of
        // `size_of::<T>()` bytes, 4-byte aligned, and the scene keeps it alive (`mesh`) and
        // unchanged (behind an Arc) for as long as Embree may read it.
        unsafe fn share<T>(geometry: sys::RTCGeometry, kind: sys::RTCBufferType, format: sys::RTCFormat, data: &[T]) {
            unsafe { sys::rtcSetSharedGeometryBuffer(geometry, kind, 0, format, data.as_ptr().cast(), 0, size_of::<T>(), data.len()) };
        }
        unsafe {
            share(geometry, sys::RTCBufferType::VERTEX, sys::RTCFormat::FLOAT3, &mesh.positions);
            share(geometry, sys::RTCBufferType::INDEX, sys::RTCFormat::UINT3, &mesh.indices);
        }
        let shared = device.check("sharing the triangles");
        if shared.is_ok() {
            // SAFETY: both buffers are set; the scene takes its own reference on attach.
            unsafe {
                sys::rtcSetGeometryBuildQuality(geometry, quality);
                sys::rtcCommitGeometry(geometry);
                sys::rtcAttachGeometry(self.handle, geometry);
            }
        }
        // SAFETY: drops our reference only.
        unsafe { sys::rtcReleaseGeometry(geometry) };
        shared?;
        device.check("uploading the triangles")
    }

    /// Closest hit for the lanes `valid` marks (ignored for N = 1). Misses keep
    /// `hit.geom_id == INVALID_ID`, which the caller must set beforehand. `leaving`: no hit
    /// on the triangle in a lane's `id` is taken.
    #[inline]
    pub fn intersect<const N: usize>(
        &self,
        valid: &ValidMask<N>,
        packet: &mut RayHitPacket<N>,
        context: &mut QueryContext,
        flags: u32,
        leaving: bool,
    ) {
        const { assert!(matches!(N, 1 | 4 | 8 | 16)) };
        let mut args = QueryArguments::new(context, flags, leaving);
        let (v, p, a) = (valid.0.as_ptr(), packet as *mut RayHitPacket<N>, &mut args as *mut QueryArguments);
        // SAFETY: the scene is committed; `packet` is at least as large as the library's
        // RTCRayHitN and aligned for it (the version check keeps it so); the casts only rename
        // the 4.2 pointer types embree4-sys declares.
        unsafe {
            match N {
                1 => sys::rtcIntersect1(self.handle, p.cast(), a.cast()),
                4 => sys::rtcIntersect4(v, self.handle, p.cast(), a.cast()),
                8 => sys::rtcIntersect8(v, self.handle, p.cast(), a.cast()),
                _ => sys::rtcIntersect16(v, self.handle, p.cast(), a.cast()),
            }
        }
    }

    /// Occlusion for the lanes `valid` marks: Embree sets `tfar` to -inf where occluded.
    /// `leaving` as in `intersect`.
    #[inline]
    pub fn occluded<const N: usize>(&self, valid: &ValidMask<N>, packet: &mut RayPacket<N>, context: &mut QueryContext, leaving: bool) {
        const { assert!(matches!(N, 1 | 4 | 8 | 16)) };
        let mut args = QueryArguments::new(context, QUERY_FLAG_INCOHERENT, leaving);
        let (v, p, a) = (valid.0.as_ptr(), packet as *mut RayPacket<N>, &mut args as *mut QueryArguments);
        // SAFETY: as in `intersect`; ray structs are unchanged since 4.0.
        unsafe {
            match N {
                1 => sys::rtcOccluded1(self.handle, p.cast(), a.cast()),
                4 => sys::rtcOccluded4(v, self.handle, p.cast(), a.cast()),
                8 => sys::rtcOccluded8(v, self.handle, p.cast(), a.cast()),
                _ => sys::rtcOccluded16(v, self.handle, p.cast(), a.cast()),
            }
        }
    }
}

impl Drop for Scene {
    fn drop(&mut self) {
        // SAFETY: our one reference to a live scene.
        unsafe { sys::rtcReleaseScene(self.handle) };
    }
}
