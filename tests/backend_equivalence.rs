//! Embree and the pure-Rust BVH must agree: per ray (hit/miss, primitive, t, barycentrics,
//! occlusion) on several scenes, and per image (the mean difference, whole and per block).
#![cfg(feature = "embree")]

use crate::common::{image_mean, render_with, scene_path};
use fastpt::accel::Backend;
use fastpt::accel::{self, BackendKind, BuildOptions, Coherence, Hit, Mesh, Ray};
use fastpt::bench::{incoherent_rays, intersect_all, occluded_all};
use fastpt::sampling::{square_to_uniform_sphere, Rng};
use fastpt::scene::{ExtraLights, Scene};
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
fn tolerances(tri: [Vec3A; 3], ray: &Ray) -> (f32, f32) {
    (t_tolerance(tri, ray, 1e-5), t_tolerance(tri, ray, 1e-4))
}

/// `floor` or the aspect's error bound, whichever is larger, over cos θ.
fn t_tolerance([a, b, c]: [Vec3A; 3], ray: &Ray, floor: f32) -> f32 {
    let n = (b - a).cross(c - a);
    let longest = (b - a).length().max((c - b).length()).max((a - c).length());
    let magnitude = a.abs().max(b.abs()).max(c.abs()).max(ray.org.abs()).max_element().max(longest);
    let bound = 32.0 * f32::EPSILON * longest * magnitude / n.length();
    let cos = n.normalize().dot(ray.dir.normalize()).abs();
    floor.max(bound) / cos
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
    occlusion: Occlusion,
}

/// Occlusion queries over segments built so that both answers occur, most of them known.
#[derive(Default)]
struct Occlusion {
    segments: usize,
    /// Both backends say occluded / both say free.
    blocked: usize,
    free: usize,
    /// Occluded on one backend only.
    bvh_only: usize,
    embree_only: usize,
    /// Answers contradicting the construction: a segment ending before both backends' closest
    /// hit is free, one reaching past both is occluded, one on a ray that hits nothing is free.
    wrong: usize,
    /// Answers contradicting `Backend::occluded`'s open interval on a segment ending just short
    /// of the backend's own closest hit (free) or just past it (occluded).
    end_wrong: usize,
    /// Of the edge-grazing segments, disagreements that no edge or grazing incidence explains.
    unexplained: usize,
}

impl Occlusion {
    /// Queries `segments` on both backends; `known` gives the answer by construction, if any.
    fn add(&mut self, bvh: &dyn Backend, embree: &dyn Backend, segments: &[Ray], known: Option<&[bool]>) -> Vec<(bool, bool)> {
        let (a, b) = (occluded_all(bvh, segments), occluded_all(embree, segments));
        self.segments += segments.len();
        for (i, (&x, &y)) in a.iter().zip(&b).enumerate() {
            match (x, y) {
                (true, true) => self.blocked += 1,
                (false, false) => self.free += 1,
                (true, false) => self.bvh_only += 1,
                (false, true) => self.embree_only += 1,
            }
            if let Some(known) = known {
                self.wrong += (x != known[i]) as usize + (y != known[i]) as usize;
            }
        }
        a.into_iter().zip(b).collect()
    }
}

fn compare(positions: &[Vec3A], indices: &[[u32; 3]], rays: &[Ray], coherence: Coherence) -> Agreement {
    let mesh = Mesh { positions: positions.to_vec().into(), indices: indices.to_vec().into() };
    let bvh = accel::build(BackendKind::Bvh, &mesh, BuildOptions::default()).unwrap();
    let embree = accel::build(BackendKind::Embree, &mesh, BuildOptions::default()).unwrap();
    let a = intersect_all(bvh.as_ref(), rays, coherence);
    let b = intersect_all(embree.as_ref(), rays, coherence);
    let tri = |h: &Hit| indices[h.prim as usize].map(|i| positions[i as usize]);
    let mut out = Agreement {
        rays: rays.len(),
        hit_disagree: 0,
        worst_edge: 0.0,
        prim_disagree: 0,
        worst_t: 0.0,
        worst_uv: 0.0,
        worst_t_ratio: 0.0,
        worst_uv_ratio: 0.0,
        occlusion: Occlusion::default(),
    };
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
    out.occlusion = occlusion(bvh.as_ref(), embree.as_ref(), positions, indices, rays, &a, &b);
    out
}

/// How far short of or past a surface a segment must end for `Backend::occluded` to be free or
/// blocked by it, relative to t or, for short rays, the origin's magnitude over |dir| (the
/// resolution of the hit point), over |cos θ| (or the sliver bound of `tolerances`, if
/// larger). Both backends compare a scaled t against
/// tmax·det: 4 ε was the least that held on the Cornell box; 16 ε leaves room.
const END_MARGIN: f32 = 16.0 * f32::EPSILON;

/// Occlusion on four kinds of segment along and around `rays`, whose closest hits are `a`
/// (bvh) and `b` (embree):
/// - ending at half the nearer hit (free) and at twice the farther (occluded), where both
///   backends hit; unbounded where neither does (free);
/// - ending just short of each backend's own hit (free) and just past it (occluded), on that
///   backend alone, by `END_MARGIN`;
/// - from points in space to points on triangle edges, ending 0.1% short of or past the edge;
/// - in a triangle's plane through a point on its edge, tangent to the surface.
///
/// The last two are decided by rounding where they graze an edge or lie in a plane, so there
/// the backends may differ, but only on a segment whose closest hit on the occluding backend
/// lies within the t tolerance of its triangle's edge (`tolerances`: at grazing incidence a
/// hit's place along the ray is uncertain by 1/|cos θ| times its distance from the plane).
fn occlusion(bvh: &dyn Backend, embree: &dyn Backend, positions: &[Vec3A], indices: &[[u32; 3]], rays: &[Ray], a: &[Hit], b: &[Hit]) -> Occlusion {
    let mut out = Occlusion::default();
    let (mut segments, mut known) = (Vec::new(), Vec::new());
    for ((ray, ha), hb) in rays.iter().zip(a).zip(b) {
        match (ha.is_hit(), hb.is_hit()) {
            (true, true) => {
                segments.extend([Ray { tmax: 0.5 * ha.t.min(hb.t), ..*ray }, Ray { tmax: 2.0 * ha.t.max(hb.t), ..*ray }]);
                known.extend([false, true]);
            }
            (false, false) => {
                segments.push(*ray);
                known.push(false);
            }
            // A hit/miss disagreement, which `compare` bounds.
            _ => {}
        }
    }
    out.add(bvh, embree, &segments, Some(&known));

    // Near the end, by the margin within which rounding decides (see `Backend::occluded`).
    let tri = |i: usize| indices[i].map(|v| positions[v as usize]);
    for (backend, hits) in [(bvh, a), (embree, b)] {
        let ends: Vec<Ray> = rays
            .iter()
            .zip(hits)
            .filter(|(_, h)| h.is_hit())
            .flat_map(|(r, h)| {
                let margin = t_tolerance(tri(h.prim as usize), r, END_MARGIN) * h.t.max(r.org.abs().max_element() / r.dir.length());
                [Ray { tmax: h.t - margin, ..*r }, Ray { tmax: h.t + margin, ..*r }]
            })
            .collect();
        let got = occluded_all(backend, &ends);
        out.end_wrong += got.iter().enumerate().filter(|&(i, &o)| o != (i % 2 == 1)).count();
    }

    let (lo, hi) = positions.iter().fold((Vec3A::splat(f32::MAX), Vec3A::splat(f32::MIN)), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    let reach = 0.3 * (hi - lo).length();
    let grazing: Vec<Ray> = (0..rays.len() as u64 / 2)
        .map(|i| {
            let rng = Rng::new(11, i, 0);
            let [p0, p1, p2] = tri(((rng.get(0) * indices.len() as f32) as usize).min(indices.len() - 1));
            let (s, e) = [(p0, p1), (p1, p2), (p2, p0)][(i % 3) as usize];
            let on_edge = s + rng.get(1) * (e - s);
            let w = if i % 4 == 3 {
                // Tangent: in the triangle's plane, across the edge.
                let n = (p1 - p0).cross(p2 - p0);
                n.cross(square_to_uniform_sphere(rng.get2(2))).normalize_or_zero()
            } else {
                square_to_uniform_sphere(rng.get2(2))
            };
            let tmax = match i % 4 {
                0 => 0.999,
                3 => 2.0,
                _ => 1.001,
            };
            Ray { org: on_edge - reach * w, tmin: 0.0, dir: reach * w, tmax, origin: Ray::NO_ORIGIN }
        })
        .filter(|r| r.dir != Vec3A::ZERO)
        .collect();
    let answers = out.add(bvh, embree, &grazing, None);
    let disagreeing: Vec<(Ray, bool)> = grazing.iter().zip(answers).filter(|(_, (x, y))| x != y).map(|(r, (x, _))| (*r, x)).collect();
    for (backend, by_bvh) in [(bvh, true), (embree, false)] {
        let segs: Vec<Ray> = disagreeing.iter().filter(|(_, x)| *x == by_bvh).map(|(r, _)| *r).collect();
        for (seg, h) in segs.iter().zip(intersect_all(backend, &segs, Coherence::Incoherent)) {
            let explained = h.is_hit() && {
                let t = tri(h.prim as usize);
                edge_distance(seg.org + h.t * seg.dir, t) <= tolerances(t, seg).0 * h.t * seg.dir.length()
            };
            out.unexplained += !explained as usize;
        }
    }
    out
}

fn check(name: &str, positions: &[Vec3A], indices: &[[u32; 3]], incoherent: Vec<Ray>, coherent: Vec<Ray>) {
    for (kind, rays, coherence) in [("incoherent", incoherent, Coherence::Incoherent), ("coherent", coherent, Coherence::Coherent)] {
        let r = compare(positions, indices, &rays, coherence);
        let allowed = r.rays / 10_000;
        let o = &r.occlusion;
        println!(
            "{name} {kind}: {} rays; hit/miss disagree {} (worst edge distance {:.2e}·t); prim disagree {}; worst Δt/t {:.2e} ({:.2} of tolerance); worst Δuv {:.2e} ({:.2} of tolerance)",
            r.rays, r.hit_disagree, r.worst_edge, r.prim_disagree, r.worst_t, r.worst_t_ratio, r.worst_uv, r.worst_uv_ratio
        );
        println!(
            "{name} {kind}: {} segments, {} occluded and {} free on both, occluded on bvh only {} and on embree only {} ({} unexplained); {} contradict the construction, {} the open interval",
            o.segments, o.blocked, o.free, o.bvh_only, o.embree_only, o.unexplained, o.wrong, o.end_wrong
        );
        assert!(r.hit_disagree <= allowed && r.worst_edge <= 1e-5, "{name} {kind}: hit/miss");
        assert!(r.prim_disagree <= allowed, "{name} {kind}: primitive ids");
        assert!(r.worst_t_ratio <= 1.0 && r.worst_uv_ratio <= 1.0, "{name} {kind}: t and barycentrics");
        // Both answers in bulk, so a backend stuck on either one fails.
        assert!(o.blocked >= o.segments / 5 && o.free >= o.segments / 5, "{name} {kind}: occlusion test is one-sided");
        assert!(o.wrong == 0 && o.end_wrong == 0, "{name} {kind}: occlusion of known segments");
        assert!(o.unexplained == 0, "{name} {kind}: occlusion disagrees off the edges");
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
            Ray { org, tmin: 0.0, dir, tmax: f32::INFINITY, origin: Ray::NO_ORIGIN }
        })
        .collect();
    check("slivers", &positions, &indices, incoherent, coherent_rays(Vec3A::new(0.05, 0.02, 3.0), Vec3A::ZERO, 320));
}

#[test]
fn backends_render_the_same_image() {
    let scene = scene_path("cornell-box/cornell-box.obj");
    let args = |seed: &'static str| ["--width", "64", "--height", "64", "--spp", "64", "--seed", seed];
    let (a, _) = render_with(&scene, &args("3"), BackendKind::Bvh);
    let (b, _) = render_with(&scene, &args("3"), BackendKind::Embree);
    let identical = a.mean.iter().zip(&b.mean).filter(|(x, y)| x == y).count();
    println!("same seed: bit-identical pixels {identical} of {}", a.mean.len());
    // Same seed: each pixel traces the same paths on both backends until their rounding sends
    // one apart, so the two images are strongly correlated and the variance that matters is
    // that of the per-pixel difference d. Pixels are independent and, if the backends agree,
    // each d has mean zero, so Σd² estimates Var(Σd) without bias and Σd / √Σd² is
    // asymptotically N(0, 1): |z| > 4 is a false alarm with probability 6e-5 per channel.
    // Over each 16×16 block too, for a difference confined to part of the image: Šidák α = 0.01
    // over 16 blocks × 3 channels is 2.1e-4 per block, |z| > 3.7. The test is sharp enough to
    // see rounding: hit points differ by up to 1e-5·t between the backends (the ray-by-ray
    // test), and where no path diverges that shifts shading by ~1e-7 one way (blocks reached
    // |z| = 8.7 at a mean difference of 1e-7), so a mean difference below 1e-4 of the image's
    // mean passes as rounding's.
    let test = |pixels: &mut dyn Iterator<Item = usize>, c: usize, limit: f64, what: &str| {
        let (mut n, mut sum, mut sum_sq) = (0.0, 0.0, 0.0);
        for i in pixels {
            let d = a.mean[i][c] as f64 - b.mean[i][c] as f64;
            (n, sum, sum_sq) = (n + 1.0, sum + d, sum_sq + d * d);
        }
        let z = if sum_sq > 0.0 { sum / sum_sq.sqrt() } else { 0.0 };
        let scale = image_mean(&a)[c].0;
        assert!(
            z.abs() <= limit || (sum / n).abs() <= 1e-4 * scale,
            "channel {c}, {what}: mean difference {:.3e} of {scale:.4}, z = {z:.2}",
            sum / n
        );
        (sum / n / scale, z)
    };
    for c in 0..3 {
        let (relative, z) = test(&mut (0..a.mean.len()), c, 4.0, "image");
        println!("channel {c}: relative mean difference {relative:.2e}, z = {z:.2}");
        for block in 0..16 {
            let (bx, by) = (block % 4 * 16, block / 4 * 16);
            test(&mut (0..256).map(|j| (by + j / 16) * 64 + bx + j % 16), c, 3.7, &format!("block {block}"));
        }
    }
}
