//! Embree and the pure-Rust BVH must agree: per ray (hit/miss, primitive, t, barycentrics,
//! occlusion) on several scenes, and per image (means and per-pixel z-tests).
#![cfg(feature = "embree")]

mod common;

use common::{image_mean, render_with, scene_path};
use fastpt::accel::{self, BackendKind, BuildOptions, Coherence, Hit, Mesh, Ray};
use fastpt::bench::{incoherent_rays, intersect_all, occluded_all, shadow_segments};
use fastpt::sampling::{square_to_uniform_sphere, Rng};
use fastpt::scene::{ExtraLights, Scene};
use fastpt::testing::pixel_z_test;
use glam::Vec3A;

/// Distance from `p` to the nearest edge of triangle `tri`.
fn edge_distance(p: Vec3A, [a, b, c]: [Vec3A; 3]) -> f32 {
    let seg = |s: Vec3A, e: Vec3A| {
        let d = e - s;
        let t = ((p - s).dot(d) / d.length_squared()).clamp(0.0, 1.0);
        (s + t * d - p).length()
    };
    seg(a, b).min(seg(b, c)).min(seg(c, a))
}

/// A sliver-heavy mesh: a fan of 20k needle triangles and a strip of 1:10⁴ slivers.
fn slivers() -> (Vec<Vec3A>, Vec<[u32; 3]>) {
    let mut positions = vec![Vec3A::ZERO];
    let mut indices = Vec::new();
    let n = 20_000;
    for i in 0..=n {
        let a = i as f32 / n as f32 * std::f32::consts::TAU;
        positions.push(Vec3A::new(a.cos(), a.sin(), 0.0));
    }
    for i in 0..n {
        indices.push([0, i + 1, i + 2]);
    }
    let base = positions.len() as u32;
    for i in 0..2_000u32 {
        let x = i as f32 * 1e-4;
        positions.push(Vec3A::new(x - 0.1, -1.0, 0.5));
        positions.push(Vec3A::new(x - 0.1, 1.0, 0.5 + 1e-3 * (i as f32).sin()));
    }
    for i in 0..1_999u32 {
        let (a, b, c, d) = (base + 2 * i, base + 2 * i + 1, base + 2 * i + 2, base + 2 * i + 3);
        indices.push([a, c, b]);
        indices.push([b, c, d]);
    }
    (positions, indices)
}

/// Tolerances for (t, barycentrics) on this hit: the nominal 1e-5 and 1e-4, or the error bound
/// of single-precision triangle tests where that is larger. Barycentrics and the plane's t solve
/// a linear system whose condition grows with the triangle's aspect (longest edge × coordinate
/// magnitude / twice the area, an absolute error of about ε·aspect) and with 1/cos θ at grazing
/// incidence (Embree's Möller–Trumbore test; ours is watertight).
fn tolerances([a, b, c]: [Vec3A; 3], ray: &Ray) -> (f32, f32) {
    let n = (b - a).cross(c - a);
    let longest = (b - a).length().max((c - b).length()).max((a - c).length());
    let magnitude = a.abs().max(b.abs()).max(c.abs()).max(ray.org.abs()).max_element().max(longest);
    let bound = 32.0 * f32::EPSILON * longest * magnitude / n.length();
    let cos = n.normalize().dot(ray.dir.normalize()).abs();
    (1e-5f32.max(bound) / cos, 1e-4f32.max(bound) / cos)
}

struct Agreement {
    rays: usize,
    hit_disagree: usize,
    worst_edge: f32,
    prim_disagree: usize,
    worst_t: f32,
    worst_uv: f32,
    /// Worst Δt and Δuv over their `tolerances`.
    worst_t_ratio: f32,
    worst_uv_ratio: f32,
    occlusion_disagree: usize,
}

fn compare(positions: &[Vec3A], indices: &[[u32; 3]], rays: &[Ray], coherence: Coherence) -> Agreement {
    let mesh = Mesh { positions, indices };
    let bvh = accel::build(BackendKind::Bvh, &mesh, BuildOptions::default()).unwrap();
    let embree = accel::build(BackendKind::Embree, &mesh, BuildOptions::default()).unwrap();
    let a = intersect_all(bvh.as_ref(), rays, coherence);
    let b = intersect_all(embree.as_ref(), rays, coherence);
    let tri = |h: &Hit| indices[h.prim as usize].map(|i| positions[i as usize]);
    let mut out = Agreement { rays: rays.len(), hit_disagree: 0, worst_edge: 0.0, prim_disagree: 0, worst_t: 0.0, worst_uv: 0.0, worst_t_ratio: 0.0, worst_uv_ratio: 0.0, occlusion_disagree: 0 };
    for ((ray, ha), hb) in rays.iter().zip(&a).zip(&b) {
        match (ha.is_hit(), hb.is_hit()) {
            (true, true) => {
                // Relative to t, or to the origin's magnitude for short rays: a hit point's
                // coordinates cannot be resolved more finely than their own ulp.
                let scale = ha.t.max(hb.t).max(ray.org.abs().max_element() / ray.dir.length());
                let dt = (ha.t - hb.t).abs() / scale;
                out.worst_t = out.worst_t.max(dt);
                let (t_tolerance, uv_tolerance) = tolerances(tri(ha), ray);
                if ha.prim == hb.prim {
                    let duv = (ha.u - hb.u).abs().max((ha.v - hb.v).abs());
                    out.worst_uv = out.worst_uv.max(duv);
                    out.worst_uv_ratio = out.worst_uv_ratio.max(duv / uv_tolerance);
                    out.worst_t_ratio = out.worst_t_ratio.max(dt / t_tolerance);
                } else if dt > t_tolerance {
                    out.prim_disagree += 1;
                }
            }
            (false, false) => {}
            (hit_a, _) => {
                out.hit_disagree += 1;
                let h = if hit_a { ha } else { hb };
                let p = ray.org + h.t * ray.dir;
                let rel = edge_distance(p, tri(h)) / (h.t * ray.dir.length());
                out.worst_edge = out.worst_edge.max(rel);
            }
        }
    }
    let shadows = shadow_segments(rays, &a);
    let oa = occluded_all(bvh.as_ref(), &shadows);
    let ob = occluded_all(embree.as_ref(), &shadows);
    out.occlusion_disagree = oa.iter().zip(&ob).filter(|(x, y)| x != y).count();
    out
}

fn check(name: &str, positions: &[Vec3A], indices: &[[u32; 3]], incoherent: Vec<Ray>, coherent: Vec<Ray>) {
    for (kind, rays, coherence) in [("incoherent", incoherent, Coherence::Incoherent), ("coherent", coherent, Coherence::Coherent)] {
        let r = compare(positions, indices, &rays, coherence);
        let allowed = r.rays / 10_000;
        println!(
            "{name} {kind}: {} rays; hit/miss disagree {} (worst edge distance {:.2e}·t); prim disagree {}; worst Δt/t {:.2e} ({:.2} of tolerance); worst Δuv {:.2e} ({:.2} of tolerance); occlusion disagree {}",
            r.rays, r.hit_disagree, r.worst_edge, r.prim_disagree, r.worst_t, r.worst_t_ratio, r.worst_uv, r.worst_uv_ratio, r.occlusion_disagree
        );
        assert!(r.hit_disagree <= allowed && r.worst_edge <= 1e-5, "{name} {kind}: hit/miss");
        assert!(r.prim_disagree <= allowed, "{name} {kind}: primitive ids");
        assert!(r.worst_t_ratio <= 1.0 && r.worst_uv_ratio <= 1.0, "{name} {kind}: t and barycentrics");
        assert!(r.occlusion_disagree <= allowed, "{name} {kind}: occlusion");
    }
}

/// Camera-like rays: a 4×4-blocked grid from `eye` towards the scene's centre.
fn coherent_rays(eye: Vec3A, target: Vec3A, n: u32) -> Vec<Ray> {
    let desc = fastpt::camera::CameraDesc { eye, look_at: target, up: Vec3A::Y, fov: 50.0 };
    let camera = fastpt::camera::Camera::new(&desc, n, n).unwrap();
    fastpt::bench::camera_rays(&camera)
}

fn scene(rel: &str) -> Scene {
    let desc = fastpt::scene::load(&scene_path(rel)).unwrap();
    Scene::compile(&desc, &ExtraLights::default(), fastpt::light::LightSelect::Power)
}

#[test]
fn backends_agree_ray_by_ray() {
    for rel in ["cornell-box/cornell-box.obj", "displaced-sphere/displaced-sphere.obj"] {
        let s = scene(rel);
        let centre = 0.5 * (s.bounds.0 + s.bounds.1);
        let eye = centre + Vec3A::new(0.1, 0.2, 2.5) * (s.bounds.1 - s.bounds.0).length();
        check(rel, &s.positions, &s.triangles, incoherent_rays(&s, 100_000, 7), coherent_rays(eye, centre, 320));
    }
    let (positions, indices) = slivers();
    let incoherent: Vec<Ray> = (0..100_000u64)
        .map(|i| {
            let rng = Rng::new(5, i, 0);
            let org = Vec3A::new(rng.get(0) * 2.0 - 1.0, rng.get(1) * 2.0 - 1.0, 1.5 + rng.get(2));
            let mut dir = square_to_uniform_sphere(rng.get2(3));
            dir.z = -dir.z.abs();
            Ray { org, tmin: 0.0, dir, tmax: f32::INFINITY }
        })
        .collect();
    check("slivers", &positions, &indices, incoherent, coherent_rays(Vec3A::new(0.05, 0.02, 3.0), Vec3A::ZERO, 320));
}

#[test]
fn backends_render_the_same_image() {
    let scene = scene_path("cornell-box/cornell-box.obj");
    let args = ["--width", "64", "--height", "64", "--spp", "64", "--seed", "3"];
    let (a, _) = render_with(&scene, &args, BackendKind::Bvh);
    let (b, _) = render_with(&scene, &args, BackendKind::Embree);
    let (ma, mb) = (image_mean(&a), image_mean(&b));
    for c in 0..3 {
        let ((x, sx), (y, sy)) = (ma[c], mb[c]);
        // Same seed: the estimates are correlated, so this is conservative in their favour only
        // if they differ; a real bias of 3 standard errors would still show.
        assert!((x - y).abs() < 3.0 * (sx * sx + sy * sy).sqrt(), "channel {c}: {x} vs {y}");
    }
    let flat = |f: &fastpt::film::Film, v: bool| -> Vec<f64> {
        f.mean.iter().zip(&f.variance_of_mean).flat_map(|(m, s)| if v { s.to_array() } else { m.to_array() }).map(|x| x as f64).collect()
    };
    let z = pixel_z_test(&flat(&a, false), &flat(&a, true), &flat(&b, false), &flat(&b, true), 0.01);
    assert!(z.passed, "{z}");
    let identical = a.mean.iter().zip(&b.mean).filter(|(x, y)| x == y).count();
    println!("bit-identical pixels: {identical} of {} ({:.1}%)", a.mean.len(), 100.0 * identical as f64 / a.mean.len() as f64);
}

