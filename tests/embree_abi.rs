//! The Embree ABI guard. Each query struct sits at the start of a 64-byte-aligned arena filled
//! with a canary word, and a query context is followed by guard words. After rays that hit,
//! every word past the C size of the 4.4 struct (RTCRayHit 96, RTCRayHit4/8/16 336/672/1344,
//! RTCRay(N) 48·N bytes) must still be the canary, the context's guard words must be intact,
//! and hit fields must hold the values Embree computes, so that every offset we read is right.
#![cfg(feature = "embree")]

use fastpt::accel::embree::{self, EmbreeBackend, QueryContext, RayHitPacket, RayLanes, RayPacket, ValidMask, INVALID_ID};
use fastpt::accel::{Backend, BuildOptions, Coherence, Hit, Mesh, Quality, Ray};
use glam::Vec3A;

/// Memory the library must leave alone.
const FILL: u32 = 0xA5A5_A5A5;
/// Words after the query context: a 4-byte (4.2) context would leak this into `inst_prim_id`.
const GUARD: u32 = 0xC0FF_EE00;

#[repr(C, align(64))]
struct Arena([u32; 512]);

#[repr(C)]
struct GuardedContext {
    context: QueryContext,
    guard: [u32; 14],
}

const POSITIONS: [Vec3A; 4] = [Vec3A::new(-1.0, -1.0, 0.0), Vec3A::new(1.0, -1.0, 0.0), Vec3A::new(1.0, 1.0, 0.0), Vec3A::new(-1.0, 1.0, 0.0)];
/// Triangle 0 is the half of the square where x + y < 0.
const INDICES: [[u32; 3]; 2] = [[0, 1, 3], [1, 2, 3]];

fn square(options: BuildOptions) -> EmbreeBackend {
    embree::build(&Mesh { positions: POSITIONS.to_vec().into(), indices: INDICES.to_vec().into() }, options).expect("embree build")
}

/// A ray down onto the square at a point that differs per lane; the hit is at t = 1.
fn lane_ray(lane: usize) -> Ray {
    let (x, y) = (-0.85 + 0.11 * lane as f32, 0.3 - 0.07 * lane as f32);
    Ray { org: Vec3A::new(x, y, 2.0), tmin: 0.0, dir: Vec3A::new(0.0, 0.0, -2.0), tmax: f32::INFINITY, origin: Ray::NO_ORIGIN }
}

fn expected_prim(ray: &Ray) -> u32 {
    u32::from(ray.org.x + ray.org.y >= 0.0)
}

fn set_lane<const N: usize>(lanes: &mut RayLanes<N>, lane: usize, ray: &Ray) {
    (lanes.org_x[lane], lanes.org_y[lane], lanes.org_z[lane]) = (ray.org.x, ray.org.y, ray.org.z);
    (lanes.dir_x[lane], lanes.dir_y[lane], lanes.dir_z[lane]) = (ray.dir.x, ray.dir.y, ray.dir.z);
    (lanes.tnear[lane], lanes.tfar[lane], lanes.time[lane]) = (ray.tmin, ray.tmax, 0.0);
    (lanes.mask[lane], lanes.id[lane], lanes.flags[lane]) = (u32::MAX, ray.origin, 0);
}

/// `p = (1-u-v)·p0 + u·p1 + v·p2` must be the point at `t` on the ray.
fn assert_on_triangle(ray: &Ray, prim: u32, t: f32, u: f32, v: f32) {
    let [a, b, c] = INDICES[prim as usize].map(|i| POSITIONS[i as usize]);
    let p = (1.0 - u - v) * a + u * b + v * c;
    let q = ray.org + t * ray.dir;
    assert!((p - q).length() < 1e-5, "barycentrics ({u}, {v}) of triangle {prim} give {p}, ray gives {q}");
}

fn assert_untouched(arena: &Arena, from_byte: usize, what: &str) {
    if let Some(w) = (from_byte / 4..arena.0.len()).find(|&w| arena.0[w] != FILL) {
        panic!("Embree wrote {:#x} at byte {} past the {from_byte}-byte {what}", arena.0[w], w * 4);
    }
}

fn intersect_guarded<const N: usize>(backend: &EmbreeBackend, lanes: usize, coherence: Coherence) {
    let c_size = match N {
        1 => 96,
        4 => 336,
        8 => 672,
        _ => 1344,
    };
    assert!(size_of::<RayHitPacket<N>>() >= c_size);
    let mut arena = Arena([FILL; 512]);
    let mut context = GuardedContext { context: QueryContext::default(), guard: [GUARD; 14] };
    // SAFETY: the arena is 64-byte aligned and larger than the packet, and every field of the
    // packet is a u32 or f32, for which any bit pattern is valid.
    let packet = unsafe { &mut *(arena.0.as_mut_ptr() as *mut RayHitPacket<N>) };
    for lane in 0..lanes {
        set_lane(&mut packet.ray, lane, &lane_ray(lane));
        packet.hit.geom_id[lane] = INVALID_ID;
    }
    backend.intersect_packet(&mut context.context, &ValidMask::first(lanes), packet, coherence);
    for lane in 0..lanes {
        let (ray, hit) = (lane_ray(lane), &packet.hit);
        assert_eq!(hit.geom_id[lane], 0, "lane {lane} of {N} missed");
        assert_eq!(hit.prim_id[lane], expected_prim(&ray), "lane {lane} of {N}");
        assert!((packet.ray.tfar[lane] - 1.0).abs() < 1e-6, "t = {}", packet.ray.tfar[lane]);
        assert_on_triangle(&ray, hit.prim_id[lane], packet.ray.tfar[lane], hit.u[lane], hit.v[lane]);
        // Embree's unnormalised geometric normal of a z = 0 triangle.
        assert!(hit.ng_x[lane] == 0.0 && hit.ng_y[lane] == 0.0 && hit.ng_z[lane] != 0.0);
        assert_eq!(hit.inst_id[0][lane], INVALID_ID);
        // Copied from our context (4.3+) or not written at all (4.0-4.2): never a guard word.
        assert!([INVALID_ID, FILL].contains(&hit.inst_prim_id[0][lane]), "{:#x}", hit.inst_prim_id[0][lane]);
    }
    for lane in lanes..N {
        assert_eq!(packet.hit.geom_id[lane], FILL, "invalid lane {lane} of {N} was written");
        assert_eq!(packet.ray.tfar[lane].to_bits(), FILL, "invalid lane {lane} of {N} was written");
    }
    assert_untouched(&arena, c_size, &format!("RTCRayHit{N}"));
    assert_eq!(context.guard, [GUARD; 14], "Embree wrote past the query context");
    assert_eq!(context.context.inst_id, [INVALID_ID]);
    assert_eq!(context.context.inst_prim_id, [INVALID_ID]);
}

fn occluded_guarded<const N: usize>(backend: &EmbreeBackend, lanes: usize) {
    let c_size = 48 * N;
    assert!(size_of::<RayPacket<N>>() >= c_size);
    let mut arena = Arena([FILL; 512]);
    let mut context = GuardedContext { context: QueryContext::default(), guard: [GUARD; 14] };
    // SAFETY: as in `intersect_guarded`.
    let packet = unsafe { &mut *(arena.0.as_mut_ptr() as *mut RayPacket<N>) };
    // Odd lanes stop short of the square, so only even lanes are occluded.
    let ray = |lane: usize| Ray { tmax: if lane % 2 == 1 { 0.5 } else { 1.5 }, ..lane_ray(lane) };
    for lane in 0..lanes {
        set_lane(&mut packet.0, lane, &ray(lane));
    }
    backend.occluded_packet(&mut context.context, &ValidMask::first(lanes), packet, false);
    for lane in 0..lanes {
        let expected = if lane % 2 == 1 { 0.5 } else { f32::NEG_INFINITY };
        assert_eq!(packet.0.tfar[lane], expected, "lane {lane} of {N}");
    }
    for lane in lanes..N {
        assert_eq!(packet.0.tfar[lane].to_bits(), FILL, "invalid lane {lane} of {N} was written");
    }
    assert_untouched(&arena, c_size, &format!("RTCRay{N}"));
    assert_eq!(context.guard, [GUARD; 14], "Embree wrote past the query context");
}

#[test]
fn canaries_survive_hits_at_every_width() {
    for options in [BuildOptions::default(), BuildOptions { robust: true, quality: Quality::High }] {
        let backend = square(options);
        for coherence in [Coherence::Incoherent, Coherence::Coherent] {
            intersect_guarded::<1>(&backend, 1, coherence);
            for lanes in [4, 3] {
                intersect_guarded::<4>(&backend, lanes, coherence);
            }
            for lanes in [8, 5] {
                intersect_guarded::<8>(&backend, lanes, coherence);
            }
            for lanes in [16, 9] {
                intersect_guarded::<16>(&backend, lanes, coherence);
            }
        }
        occluded_guarded::<1>(&backend, 1);
        occluded_guarded::<4>(&backend, 3);
        occluded_guarded::<8>(&backend, 8);
        occluded_guarded::<16>(&backend, 16);
        occluded_guarded::<16>(&backend, 11);
    }
}

#[test]
fn version_guard() {
    for ok in [40000, 40200, 40303, 40400, 40499] {
        assert!(embree::check_version(ok).is_ok(), "{ok} refused");
    }
    for bad in [31305, 40500, 50000, 50102] {
        let message = embree::check_version(bad).err().map(|e| e.to_string());
        assert!(message.is_some_and(|m| m.contains("4.0 to 4.4")), "{bad} accepted");
    }
    let info = embree::version_info().expect("the linked library passes the guard");
    assert!(info.starts_with("Embree 4."), "{info}");
}

/// The batch paths over rays that hit, miss the square, or stop short of it, in batches that
/// leave the last packet partial.
#[test]
fn batches_map_hits_back() {
    let backend = square(BuildOptions::default());
    let rays: Vec<Ray> = (0..37)
        .map(|i| {
            let ray = lane_ray(i % 16);
            match i % 5 {
                0 => Ray { org: ray.org + Vec3A::new(3.0, 0.0, 0.0), ..ray },
                1 => Ray { tmax: 0.9, ..ray },
                2 => Ray { tmin: 1.1, ..ray },
                _ => ray,
            }
        })
        .collect();
    let hits_square = |i: usize| i % 5 >= 3;
    let check = |hits: &[Hit], path: &str| {
        for (i, (ray, hit)) in rays.iter().zip(hits).enumerate() {
            if hits_square(i) {
                assert_eq!(hit.prim, expected_prim(ray), "{path}: ray {i}");
                assert_on_triangle(ray, hit.prim, hit.t, hit.u, hit.v);
            } else {
                assert_eq!(*hit, Hit::MISS, "{path}: ray {i}");
            }
        }
    };
    let mut hits = vec![Hit { t: 7.0, prim: 7, u: 7.0, v: 7.0 }; rays.len()];
    for coherence in [Coherence::Coherent, Coherence::Incoherent] {
        backend.intersect(&rays, &mut hits, coherence);
        check(&hits, &format!("Backend::intersect {coherence:?}"));
    }
    backend.intersect_n::<4>(&rays, &mut hits, Coherence::Incoherent);
    check(&hits, "intersect_n::<4>");
    backend.intersect_n::<8>(&rays, &mut hits, Coherence::Incoherent);
    check(&hits, "intersect_n::<8>");
    let mut occluded = vec![false; rays.len()];
    backend.occluded(&rays, &mut occluded);
    assert!(occluded.iter().enumerate().all(|(i, &o)| o == hits_square(i)), "{occluded:?}");
    backend.occluded_n::<1>(&rays, &mut occluded);
    assert!(occluded.iter().enumerate().all(|(i, &o)| o == hits_square(i)), "{occluded:?}");
}

/// A ray never hits the triangle it leaves (`Backend`), at every packet width: closest hits
/// are traced again past it, and the occlusion filter reads each lane's origin and hit
/// triangle at the right offsets. Rays leaving the triangle they would hit miss; rays leaving
/// the other one, or none, hit.
#[test]
fn rays_never_hit_the_triangle_they_leave_at_any_width() {
    for robust in [false, true] {
        let backend = square(BuildOptions { robust, quality: Quality::Medium });
        let rays: Vec<Ray> = (0..37)
            .map(|i| {
                let ray = lane_ray(i % 16);
                let origin = match i % 3 {
                    0 => expected_prim(&ray),
                    1 => 1 - expected_prim(&ray),
                    _ => Ray::NO_ORIGIN,
                };
                Ray { origin, ..ray }
            })
            .collect();
        let hits_square = |i: usize| !i.is_multiple_of(3);
        let mut hits = vec![Hit::MISS; rays.len()];
        let mut check = |run: &dyn Fn(&mut [Hit]), path: &str| {
            run(&mut hits);
            for (i, (ray, hit)) in rays.iter().zip(&hits).enumerate() {
                let want = if hits_square(i) { expected_prim(ray) } else { Hit::MISS.prim };
                assert_eq!(hit.prim, want, "robust {robust}, {path}: ray {i} leaving {}", ray.origin);
            }
        };
        check(&|h| backend.intersect_n::<1>(&rays, h, Coherence::Incoherent), "intersect_n::<1>");
        check(&|h| backend.intersect_n::<4>(&rays, h, Coherence::Incoherent), "intersect_n::<4>");
        check(&|h| backend.intersect(&rays, h, Coherence::Incoherent), "8 wide");
        check(&|h| backend.intersect(&rays, h, Coherence::Coherent), "16 wide");
        let mut occluded = vec![false; rays.len()];
        for (width, run) in [
            (1, EmbreeBackend::occluded_n::<1> as fn(&EmbreeBackend, &[Ray], &mut [bool])),
            (4, EmbreeBackend::occluded_n::<4>),
            (16, EmbreeBackend::occluded_n::<16>),
        ] {
            run(&backend, &rays, &mut occluded);
            assert!(occluded.iter().enumerate().all(|(i, &o)| o == hits_square(i)), "robust {robust}, occluded_n::<{width}>: {occluded:?}");
        }
    }
}

/// `(tmin, tmax)` is open: a ray spawned on the plane with tmin = 0 does not hit it, under
/// either intersection test. At the segment's far ends Embree keeps the interval only to a
/// few ulps, since its interval test and the t it reports round differently (on an AMD EPYC
/// its packet kernels report t = 0.99999994 for this ray, yet miss it with tmax = 1 and hit
/// it with tmin = 0.99999994): so the ends are checked 4 ulps either side of the t reported,
/// for closest hits on both query paths and for occlusion. Rendering never depends on the
/// ulps: shadow rays stop 10⁻⁴ short of their target.
#[test]
fn segment_ends_are_open() {
    let ulps = |t: f32, n: i32| (0..n.abs()).fold(t, |t, _| if n > 0 { t.next_up() } else { t.next_down() });
    for robust in [false, true] {
        let backend = square(BuildOptions { robust, quality: Quality::Medium });
        let down = lane_ray(2);
        let mut all = [Hit::MISS; 8];
        backend.intersect(&[down; 8], &mut all, Coherence::Coherent);
        let t = all[0].t;
        assert!((t - 1.0).abs() <= 2.0 * f32::EPSILON, "robust {robust}: the square is at t = 1, not {t}");
        let on_plane = Ray { org: Vec3A::new(down.org.x, down.org.y, 0.0), ..down };
        let cases = [
            (Ray { dir: Vec3A::new(0.3, 0.2, -1.0), ..on_plane }, false),
            (Ray { dir: Vec3A::Z, ..on_plane }, false),
            (Ray { tmax: ulps(t, -4), ..down }, false),
            (Ray { tmin: ulps(t, 4), ..down }, false),
            (Ray { tmax: ulps(t, 4), ..down }, true),
            (Ray { tmin: ulps(t, -4), ..down }, true),
        ];
        let rays: Vec<Ray> = cases.iter().map(|c| c.0).collect();
        let mut hits = vec![Hit::MISS; rays.len()];
        let mut occluded = vec![false; rays.len()];
        for coherence in [Coherence::Coherent, Coherence::Incoherent] {
            backend.intersect(&rays, &mut hits, coherence);
            let got: Vec<bool> = hits.iter().map(Hit::is_hit).collect();
            assert_eq!(got, cases.map(|c| c.1), "robust {robust}, {coherence:?}, t = {t}: {hits:?}");
        }
        backend.occluded(&rays, &mut occluded);
        assert_eq!(occluded, cases.map(|c| c.1), "robust {robust}: occlusion");
    }
}

#[test]
fn build_options_and_bad_meshes() {
    let high = square(BuildOptions { robust: true, quality: Quality::High });
    let text = high.describe();
    assert!(text.starts_with("embree 4.") && text.ends_with("quality high, robust on"), "{text}");
    let boxed: Box<dyn Backend> = Box::new(square(BuildOptions { robust: false, quality: Quality::Low }));
    assert!(boxed.describe().ends_with("quality low, robust off"));

    let empty = embree::build(&Mesh { positions: Vec::new().into(), indices: Vec::new().into() }, BuildOptions::default()).unwrap();
    let mut hits = [Hit { t: 1.0, prim: 0, u: 0.0, v: 0.0 }; 3];
    empty.intersect(&[lane_ray(0); 3], &mut hits, Coherence::Incoherent);
    assert_eq!(hits, [Hit::MISS; 3]);

    let bad = embree::build(&Mesh { positions: POSITIONS.to_vec().into(), indices: vec![[0, 1, 4]].into() }, BuildOptions::default());
    assert!(bad.is_err());
}
