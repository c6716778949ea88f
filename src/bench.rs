//! Throughput workloads shared by `fastpt bench` and the criterion benches: the same rays
//! on every backend, so their figures compare directly.

use crate::accel::{Backend, Coherence, Hit, Ray};
use crate::camera::Camera;
use crate::sampling::{square_to_triangle, square_to_uniform_sphere, Distribution1D, Rng};
use crate::scene::Scene;
use rayon::prelude::*;
use std::time::Instant;

/// Secondary-ray-like rays: from area-uniform points on the scene's surfaces, uniform
/// directions, offset off their surface by the error bound.
pub fn incoherent_rays(scene: &Scene, count: usize, seed: u64) -> Vec<Ray> {
    let areas: Vec<f32> = scene
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| scene.positions[i as usize]);
            0.5 * (b - a).cross(c - a).length()
        })
        .collect();
    let Some(pick) = Distribution1D::new(&areas) else { return Vec::new() };
    (0..count as u64)
        .map(|i| {
            let rng = Rng::new(seed, i, 0);
            let (tri, _) = pick.sample(rng.get(0));
            let [a, b, c] = scene.triangles[tri].map(|v| scene.positions[v as usize]);
            let [b0, b1, b2] = square_to_triangle(rng.get2(1));
            let p = crate::geometry::ErrPoint::from_barycentric(a, b, c, b0, b1, b2);
            let dir = square_to_uniform_sphere(rng.get2(3));
            let n = (b - a).cross(c - a).normalize();
            Ray { org: p.offset_towards(n, dir), tmin: 0.0, dir, tmax: f32::INFINITY, origin: tri as u32 }
        })
        .collect()
}

/// One camera ray per pixel, in 4×4 pixel blocks (the order the integrator traces them in).
pub fn camera_rays(camera: &Camera) -> Vec<Ray> {
    crate::camera::pixels_in_blocks(0..camera.width, 0..camera.height).into_iter().map(|(x, y)| camera.ray(x, y, [0.5, 0.5])).collect()
}

/// Rays per batch handed to the backend, as in the integrator's wavefronts.
pub const BATCH: usize = 4096;

/// Closest-hit queries over `rays` in parallel batches; returns the hits.
pub fn intersect_all(backend: &dyn Backend, rays: &[Ray], coherence: Coherence) -> Vec<Hit> {
    let mut hits = vec![Hit::MISS; rays.len()];
    hits.par_chunks_mut(BATCH).zip(rays.par_chunks(BATCH)).for_each(|(h, r)| backend.intersect(r, h, coherence));
    hits
}

/// Occlusion queries over `rays` in parallel batches.
pub fn occluded_all(backend: &dyn Backend, rays: &[Ray]) -> Vec<bool> {
    let mut blocked = vec![false; rays.len()];
    blocked.par_chunks_mut(BATCH).zip(rays.par_chunks(BATCH)).for_each(|(b, r)| backend.occluded(r, b));
    blocked
}

/// Shadow-ray-like segments: the incoherent rays, cut to 0.5× the distance to what they hit.
/// Every one is free, the slowest case of an any-hit query (it searches the whole segment), so
/// they time occlusion but cannot check it; tests/backend_equivalence.rs builds its own mix.
pub fn shadow_segments(rays: &[Ray], hits: &[Hit]) -> Vec<Ray> {
    rays.iter().zip(hits).map(|(r, h)| Ray { tmax: if h.is_hit() { 0.5 * h.t } else { 1e30 }, ..*r }).collect()
}

/// Median seconds of `rounds` timed runs of `f` (after one warm-up run).
pub fn median_seconds(rounds: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut times: Vec<f64> = (0..rounds.max(1))
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}
