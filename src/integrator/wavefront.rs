//! One wavefront of paths, traced bounce by bounce: the seed's iterative path tracer
//! (version 1.2i) with every ray of a bounce handed to the backend in one batch.

use super::{RenderSettings, Strategy};
use crate::accel::{Backend, Coherence, Hit, Ray};
use crate::bsdf::Bsdf;
use crate::camera::Camera;
use crate::geometry::Frame;
use crate::sampler::{pixel_key, SampleStream};
use crate::sampling::{balance_weight, Pdf};
use crate::scene::{Interaction, Scene};
use glam::Vec3A;

/// Random dimensions: 2 for the pixel jitter, then a fixed block per scattering vertex
/// (offsets from its base). A 2-D draw takes two dimensions. The sampler tests read these.
pub(crate) const DIM_JITTER: u32 = 0;
pub(crate) const CAMERA_DIMS: u32 = 2;
pub(crate) const DIM_LIGHT_SELECT: u32 = 0;
pub(crate) const DIM_LIGHT_POINT: u32 = 1;
pub(crate) const DIM_BSDF_LOBE: u32 = 3;
pub(crate) const DIM_BSDF_DIR: u32 = 4;
pub(crate) const DIM_ROULETTE: u32 = 6;
pub(crate) const DIMS_PER_VERTEX: u32 = 7;

/// Shadow rays end this fraction of their length short of the light point, so the light's
/// own surface (or a coplanar one) never occludes it; relative, so scale-invariant.
const SHADOW_END: f32 = 1.0 - 1e-4;

const MAX_ROULETTE_SURVIVAL: f32 = 0.95;

/// The first non-delta vertex a camera path reaches, following mirror and glass chains as
/// Cycles does (so a reflection gets the mirrored object's albedo): what a denoiser is guided
/// by. Zero where the path leaves the scene or ends first; `depth` is the camera ray's hit
/// distance (infinite for a miss).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathFeatures {
    pub albedo: Vec3A,
    /// The world-space shading normal, turned to face the ray that found it.
    pub normal: Vec3A,
    pub depth: f32,
    /// What the camera ray itself found: the emission of the surface it hit, or the
    /// environment. It has no Monte Carlo noise beyond the pixel footprint's, so the
    /// denoiser leaves it out (`denoise::denoise`).
    pub emitted: Vec3A,
}

impl PathFeatures {
    const NONE: PathFeatures = PathFeatures { albedo: Vec3A::ZERO, normal: Vec3A::ZERO, depth: f32::INFINITY, emitted: Vec3A::ZERO };
}

struct PathState {
    stream: SampleStream,
    throughput: Vec3A,
    radiance: Vec3A,
    /// Density of the BSDF sample that made the current ray, for MIS at its hit.
    bsdf_pdf: Pdf,
    /// The vertex the current ray left, for the light density of what it hits.
    origin: Vec3A,
    /// Rays traced for this path so far: its cost, which adaptive sampling weighs.
    rays: u32,
    features: PathFeatures,
    /// Whether `features` still waits for its vertex (only when the render asks for them).
    features_pending: bool,
}

pub struct Wavefront<'a> {
    scene: &'a Scene,
    pub camera: &'a Camera,
    backend: &'a dyn Backend,
    pub settings: &'a RenderSettings,
    paths: Vec<PathState>,
    /// `pixel_key` of each pixel of the current run.
    pixel_keys: Vec<u64>,
    /// Live paths: index into `paths`, with the ray each is on and what it hit.
    live: Vec<u32>,
    rays: Vec<Ray>,
    hits: Vec<Hit>,
    next_live: Vec<u32>,
    next_rays: Vec<Ray>,
    shadow_rays: Vec<Ray>,
    /// Per shadow ray, its path and the radiance it adds if unoccluded.
    shadow_values: Vec<(u32, Vec3A)>,
    occluded: Vec<bool>,
    /// Rays traced so far, for the throughput report.
    pub rays_traced: u64,
}

impl<'a> Wavefront<'a> {
    pub fn new(scene: &'a Scene, camera: &'a Camera, backend: &'a dyn Backend, settings: &'a RenderSettings) -> Self {
        Wavefront {
            scene,
            camera,
            backend,
            settings,
            paths: Vec::new(),
            pixel_keys: Vec::new(),
            live: Vec::new(),
            rays: Vec::new(),
            hits: Vec::new(),
            next_live: Vec::new(),
            next_rays: Vec::new(),
            shadow_rays: Vec::new(),
            shadow_values: Vec::new(),
            occluded: Vec::new(),
            rays_traced: 0,
        }
    }

    /// Traces one path per `(slot, sample)` of `paths`: sample `sample` of pixel
    /// `pixels[slot]`; returns their radiance, the rays each traced and (with
    /// `settings.features`) their features, in that order.
    // Always inlined (as are the stages below), so each instruction-set copy of the tile
    // renderer in `integrator` compiles its own.
    #[inline(always)]
    pub fn run(&mut self, pixels: &[(u32, u32)], paths: &[(u32, u32)]) -> impl Iterator<Item = (Vec3A, u32, PathFeatures)> + '_ {
        let (seed, sampler, features) = (self.settings.seed, self.settings.sampler, self.settings.features);
        self.paths.clear();
        self.rays.clear();
        self.pixel_keys.clear();
        self.pixel_keys.extend(pixels.iter().map(|&(x, y)| pixel_key(seed, y as u64 * self.camera.width as u64 + x as u64)));
        for &(slot, sample) in paths {
            let (x, y) = pixels[slot as usize];
            let stream = sampler.stream(self.pixel_keys[slot as usize], sample);
            self.rays.push(self.camera.ray(x, y, stream.get2(DIM_JITTER)));
            self.paths.push(PathState {
                stream,
                throughput: Vec3A::ONE,
                radiance: Vec3A::ZERO,
                bsdf_pdf: Pdf::Discrete(1.0),
                origin: Vec3A::ZERO,
                rays: 1,
                features: PathFeatures::NONE,
                features_pending: features,
            });
        }
        self.live.clear();
        self.live.extend(0..self.paths.len() as u32);
        self.trace_rays(Coherence::Coherent);
        let max_depth = self.settings.max_depth;
        for depth in 1..=max_depth {
            if self.live.is_empty() {
                break;
            }
            // The last vertex's BSDF ray only looks for emission; skip it where none can be hit.
            let last = depth == max_depth;
            self.shade(depth, !last || self.scene.lights.has_hittable_emitters());
            self.trace_shadows();
            std::mem::swap(&mut self.rays, &mut self.next_rays);
            std::mem::swap(&mut self.live, &mut self.next_live);
            self.trace_rays(Coherence::Incoherent);
        }
        if !self.live.is_empty() {
            self.shade(max_depth + 1, false);
        }
        self.paths.iter().map(|p| (p.radiance, p.rays, p.features))
    }

    #[inline(always)]
    fn trace_rays(&mut self, coherence: Coherence) {
        // The backend writes every slot, so only new ones need a value.
        self.hits.resize(self.rays.len(), Hit::MISS);
        self.backend.intersect(&self.rays, &mut self.hits, coherence);
        self.rays_traced += self.rays.len() as u64;
    }

    /// Every live ray arrives at vertex `depth`: the emission it finds (MIS-weighted against
    /// light sampling at the vertex it left; weight 1 for camera rays, whose density is
    /// discrete), then, for `depth <= max_depth`, Russian roulette, one light sample (a shadow
    /// ray) and, if `continue_paths`, one BSDF sample (the next ray).
    #[inline(always)]
    fn shade(&mut self, depth: u32, continue_paths: bool) {
        let (scene, settings) = (self.scene, self.settings);
        let (lights, strategy) = (&scene.lights, settings.strategy);
        let base = CAMERA_DIMS + (depth - 1) * DIMS_PER_VERTEX;
        // Roulette follows the BSDF sample of vertex depth−1 (from rr_depth on; never a camera
        // ray) and uses that vertex's dimension.
        let roulette = (depth > settings.rr_depth.max(1)).then(|| base - DIMS_PER_VERTEX + DIM_ROULETTE);
        let Wavefront { paths, live, rays, hits, next_live, next_rays, shadow_rays, shadow_values, .. } = self;
        next_live.clear();
        next_rays.clear();
        shadow_rays.clear();
        shadow_values.clear();
        for ((&path, ray), hit) in live.iter().zip(rays.iter()).zip(hits.iter()) {
            let state = &mut paths[path as usize];
            if !hit.is_hit() {
                let le = lights.environment_radiance();
                if le != Vec3A::ZERO {
                    let weight = bsdf_weight(strategy, state.bsdf_pdf, || lights.pdf_environment());
                    let emitted = state.throughput * le * weight;
                    state.radiance += emitted;
                    if depth == 1 && state.features_pending {
                        state.features.emitted = emitted;
                    }
                }
                continue;
            }
            let le = lights.emitted(hit.prim, ray.dir);
            if le != Vec3A::ZERO {
                let p_light = || lights.pdf_triangle(hit.prim, state.origin, ray.org + hit.t * ray.dir, ray.dir);
                let weight = bsdf_weight(strategy, state.bsdf_pdf, p_light);
                let emitted = state.throughput * le * weight;
                state.radiance += emitted;
                if depth == 1 && state.features_pending {
                    state.features.emitted = emitted;
                }
            }
            if depth > settings.max_depth {
                continue;
            }
            let stream = state.stream;
            if let Some(dim) = roulette {
                let survival = state.throughput.max_element().min(MAX_ROULETTE_SURVIVAL);
                #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN survival ends the path.
                if !(stream.get(dim) < survival) {
                    if state.features_pending {
                        // Only after a specular chain longer than rr_depth.
                        let it = scene.interaction(hit, -ray.dir);
                        record_features(state, depth, hit, ray, &it, &scene.materials[it.material as usize].bsdf(it.uv));
                    }
                    continue;
                }
                state.throughput /= survival;
            }

            // Camera and BSDF-sampled directions are unit already.
            let wo_world = -ray.dir;
            let it = scene.interaction(hit, wo_world);
            let ng = it.ng;
            let frame = Frame::from_normal(it.ns);
            let wo = frame.to_local(wo_world);
            let bsdf = scene.materials[it.material as usize].bsdf(it.uv);
            if state.features_pending {
                record_features(state, depth, hit, ray, &it, &bsdf);
            }
            let origins = it.p.origins(ng);

            if bsdf.lobes().has_smooth() {
                // Draw only what the collection reads: hashes are a measurable share of a vertex.
                let u_select = if lights.uses_select_sample() { stream.get(base + DIM_LIGHT_SELECT) } else { 0.0 };
                let u_point = if lights.uses_point_sample() { stream.get2(base + DIM_LIGHT_POINT) } else { [0.0; 2] };
                let sample = lights.sample(u_select, u_point, it.p.p);
                if let Some(ls) = sample {
                    let wi = frame.to_local(ls.wi);
                    // Shading and geometry must agree on wi's side, or light would leak.
                    if wi.z * ls.wi.dot(ng) > 0.0 {
                        let f = bsdf.eval(wo, wi);
                        let weight = light_weight(strategy, ls.pdf, || bsdf.pdf(wo, wi));
                        let value = state.throughput * f * ls.radiance * (weight / ls.pdf.value());
                        if value != Vec3A::ZERO {
                            let org = origins.towards(ls.wi);
                            shadow_rays.push(match ls.target {
                                Some(end) => Ray { org, tmin: 0.0, dir: end - org, tmax: SHADOW_END, origin: hit.prim },
                                None => Ray { org, tmin: 0.0, dir: ls.wi, tmax: f32::INFINITY, origin: hit.prim },
                            });
                            shadow_values.push((path, value));
                            state.rays += 1;
                        }
                    }
                }
            }

            if !continue_paths {
                continue;
            }
            let u_lobe = if bsdf.uses_lobe_sample() { stream.get(base + DIM_BSDF_LOBE) } else { 0.0 };
            let Some(bs) = bsdf.sample(wo, u_lobe, stream.get2(base + DIM_BSDF_DIR)) else {
                continue;
            };
            let wi = frame.to_world(bs.wi);
            #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN direction is rejected.
            if !(bs.wi.z * wi.dot(ng) > 0.0) {
                continue;
            }
            state.throughput *= bs.weight;
            state.bsdf_pdf = bs.pdf;
            state.origin = it.p.p;
            next_rays.push(Ray { org: origins.towards(wi), tmin: 0.0, dir: wi, tmax: f32::INFINITY, origin: hit.prim });
            next_live.push(path);
            state.rays += 1;
        }
    }

    #[inline(always)]
    fn trace_shadows(&mut self) {
        self.occluded.resize(self.shadow_rays.len(), false);
        self.backend.occluded(&self.shadow_rays, &mut self.occluded);
        self.rays_traced += self.shadow_rays.len() as u64;
        for (&blocked, &(path, value)) in self.occluded.iter().zip(&self.shadow_values) {
            if !blocked {
                self.paths[path as usize].radiance += value;
            }
        }
    }
}

/// Records what the denoiser's features see at the vertex `it` a path reached at `depth`:
/// the camera ray's distance, and the albedo and normal of the first vertex with a smooth
/// (non-delta) lobe.
#[inline(always)]
fn record_features(state: &mut PathState, depth: u32, hit: &Hit, ray: &Ray, it: &Interaction, bsdf: &Bsdf) {
    if depth == 1 {
        state.features.depth = hit.t;
    }
    if bsdf.lobes().has_smooth() {
        state.features.albedo = bsdf.albedo();
        state.features.normal = if it.ns.dot(ray.dir) > 0.0 { -it.ns } else { it.ns };
        state.features_pending = false;
    }
}

/// MIS weight of a light sample under `strategy`; `bsdf_pdf` gives the BSDF's density of it,
/// evaluated only where it matters (not for delta lights).
#[inline]
fn light_weight(strategy: Strategy, pdf: Pdf, bsdf_pdf: impl FnOnce() -> f32) -> f32 {
    match strategy {
        Strategy::Mis => balance_weight(pdf, bsdf_pdf),
        Strategy::Light => 1.0,
        Strategy::Bsdf => balance_weight(pdf, || f32::INFINITY),
    }
}

/// MIS weight of emission found by a BSDF sample; `light_pdf` gives light sampling's density
/// of it, evaluated only where it matters (not after a delta lobe).
#[inline]
fn bsdf_weight(strategy: Strategy, pdf: Pdf, light_pdf: impl FnOnce() -> f32) -> f32 {
    match strategy {
        Strategy::Mis => balance_weight(pdf, light_pdf),
        Strategy::Light => balance_weight(pdf, || f32::INFINITY),
        Strategy::Bsdf => 1.0,
    }
}
