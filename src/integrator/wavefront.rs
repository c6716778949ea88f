//! One wavefront of paths, traced bounce by bounce: the seed's iterative path tracer
//! (version 1.2i) with every ray of a bounce handed to the backend in one batch.

use super::{RenderSettings, Strategy};
use crate::accel::{Backend, Coherence, Hit, Ray};
use crate::bsdf::{Bsdf, LambertianX8};
use crate::camera::Camera;
use crate::geometry::{Frame, FrameX8};
use crate::light::{LightCollection, LightSample};
use crate::material::Material;
use crate::sampler::{pixel_key, SampleStream};
use crate::sampling::{balance_weight, Pdf};
use crate::scene::{Interaction, Scene};
use crate::simd::{f32x8, select, Vec3x8, LANES};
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
    lanes: Lanes,
    /// Whether Lambertian vertices are shaded in lanes (always, but for the test that they
    /// give the scalar code's bits).
    pub(super) use_lanes: bool,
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
            lanes: Lanes::EMPTY,
            use_lanes: true,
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
    /// ray) and, if `continue_paths`, one BSDF sample (the next ray). Vertices on untextured
    /// Lambertian surfaces wait in `lanes` and are shaded eight at a time (`shade_lanes`);
    /// the others, one by one (`shade_vertex`). Both give the same bits.
    #[inline(always)]
    fn shade(&mut self, depth: u32, continue_paths: bool) {
        let (scene, settings) = (self.scene, self.settings);
        let (lights, strategy) = (&scene.lights, settings.strategy);
        let base = CAMERA_DIMS + (depth - 1) * DIMS_PER_VERTEX;
        // Roulette follows the BSDF sample of vertex depth−1 (from rr_depth on; never a camera
        // ray) and uses that vertex's dimension.
        let roulette = (depth > settings.rr_depth.max(1)).then(|| base - DIMS_PER_VERTEX + DIM_ROULETTE);
        let use_lanes = self.use_lanes;
        let Wavefront { paths, live, rays, hits, next_live, next_rays, shadow_rays, shadow_values, lanes, .. } = self;
        next_live.clear();
        next_rays.clear();
        shadow_rays.clear();
        shadow_values.clear();
        let vertex = Vertex { scene, strategy, base, continue_paths };
        let mut out = Outputs { next_live, next_rays, shadow_rays, shadow_values };
        scene.prefetch_hits(hits);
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
            let material = scene.material(hit.prim);
            // Only an emitting material's triangles are lights: the others skip the lookup of
            // the triangle's light, a cache miss per hit in a large scene.
            if material.emission.is_some() {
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
            }
            if depth > settings.max_depth {
                continue;
            }
            if let Some(dim) = roulette {
                let survival = state.throughput.max_element().min(MAX_ROULETTE_SURVIVAL);
                #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN survival ends the path.
                if !(state.stream.get(dim) < survival) {
                    if state.features_pending {
                        // Only after a specular chain longer than rr_depth.
                        let it = scene.interaction(hit, -ray.dir);
                        record_features(state, depth, hit, ray, &it, &material.bsdf(it.uv));
                    }
                    continue;
                }
                state.throughput /= survival;
            }
            // Feature vertices stay scalar: they are few (a path's first smooth one).
            match material.lambertian_albedo() {
                Some(albedo) if use_lanes && !state.features_pending => {
                    lanes.push(path, *hit, -ray.dir, albedo);
                    if lanes.len == LANES {
                        shade_lanes(&vertex, lanes, paths, &mut out);
                    }
                }
                _ => shade_vertex(&vertex, state, path, depth, hit, ray, material, &mut out),
            }
        }
        if lanes.len > 0 {
            shade_lanes(&vertex, lanes, paths, &mut out);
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

/// What every vertex of one `shade` call shares.
struct Vertex<'s> {
    scene: &'s Scene,
    strategy: Strategy,
    /// The vertex's first random dimension.
    base: u32,
    continue_paths: bool,
}

/// Where a vertex puts the rays it makes: the next rays with their paths, and the shadow
/// rays with their paths and the radiance each adds if unoccluded.
struct Outputs<'o> {
    next_live: &'o mut Vec<u32>,
    next_rays: &'o mut Vec<Ray>,
    shadow_rays: &'o mut Vec<Ray>,
    shadow_values: &'o mut Vec<(u32, Vec3A)>,
}

impl Outputs<'_> {
    /// A shadow ray from `org` towards light sample `ls`, adding `value` to `path` if unoccluded.
    #[inline(always)]
    fn shadow(&mut self, state: &mut PathState, path: u32, prim: u32, org: Vec3A, ls: &LightSample, value: Vec3A) {
        self.shadow_rays.push(match ls.target {
            Some(end) => Ray { org, tmin: 0.0, dir: end - org, tmax: SHADOW_END, origin: prim },
            None => Ray { org, tmin: 0.0, dir: ls.wi, tmax: f32::INFINITY, origin: prim },
        });
        self.shadow_values.push((path, value));
        state.rays += 1;
    }

    /// `path`'s next ray, from `org` along `dir`, chosen with density `pdf` at the vertex `p`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn next(&mut self, state: &mut PathState, path: u32, prim: u32, p: Vec3A, org: Vec3A, dir: Vec3A, pdf: Pdf) {
        state.bsdf_pdf = pdf;
        state.origin = p;
        self.next_rays.push(Ray { org, tmin: 0.0, dir, tmax: f32::INFINITY, origin: prim });
        self.next_live.push(path);
        state.rays += 1;
    }
}

/// One light sample (if the BSDF has a smooth lobe) and one BSDF sample (if `continue_paths`)
/// at the vertex `hit` of `path`, which arrived along `ray`, on `material`: any BSDF, one path
/// at a time.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn shade_vertex(v: &Vertex, state: &mut PathState, path: u32, depth: u32, hit: &Hit, ray: &Ray, material: &Material, out: &mut Outputs) {
    let (scene, strategy, base, stream) = (v.scene, v.strategy, v.base, state.stream);
    let lights = &scene.lights;
    // Camera and BSDF-sampled directions are unit already.
    let wo_world = -ray.dir;
    let it = scene.interaction(hit, wo_world);
    let ng = it.ng;
    let frame = Frame::from_normal(it.ns);
    let wo = frame.to_local(wo_world);
    let bsdf = material.bsdf(it.uv);
    if state.features_pending {
        record_features(state, depth, hit, ray, &it, &bsdf);
    }
    let origins = it.p.origins(ng);

    if bsdf.lobes().has_smooth() {
        if let Some(ls) = light_sample(lights, &stream, base, it.p.p) {
            let wi = frame.to_local(ls.wi);
            // Shading and geometry must agree on wi's side, or light would leak.
            if wi.z * ls.wi.dot(ng) > 0.0 {
                let f = bsdf.eval(wo, wi);
                let weight = light_weight(strategy, ls.pdf, || bsdf.pdf(wo, wi));
                let value = state.throughput * f * ls.radiance * (weight / ls.pdf.value());
                if value != Vec3A::ZERO {
                    out.shadow(state, path, hit.prim, origins.towards(ls.wi), &ls, value);
                }
            }
        }
    }

    if !v.continue_paths {
        return;
    }
    let u_lobe = if bsdf.uses_lobe_sample() { stream.get(base + DIM_BSDF_LOBE) } else { 0.0 };
    let Some(bs) = bsdf.sample(wo, u_lobe, stream.get2(base + DIM_BSDF_DIR)) else {
        return;
    };
    let wi = frame.to_world(bs.wi);
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN direction is rejected.
    if !(bs.wi.z * wi.dot(ng) > 0.0) {
        return;
    }
    state.throughput *= bs.weight;
    out.next(state, path, hit.prim, it.p.p, origins.towards(wi), wi, bs.pdf);
}

/// The light sample of the vertex at `p` whose random dimensions start at `base`. It draws
/// only what the collection reads: hashes are a measurable share of a vertex.
#[inline(always)]
fn light_sample(lights: &LightCollection, stream: &SampleStream, base: u32, p: Vec3A) -> Option<LightSample> {
    let u_select = if lights.uses_select_sample() { stream.get(base + DIM_LIGHT_SELECT) } else { 0.0 };
    let u_point = if lights.uses_point_sample() { stream.get2(base + DIM_LIGHT_POINT) } else { [0.0; 2] };
    lights.sample(u_select, u_point, p)
}

/// Vertices on untextured Lambertian surfaces, waiting to be shaded eight at a time.
struct Lanes {
    paths: [u32; LANES],
    hits: [Hit; LANES],
    wo: [Vec3A; LANES],
    albedo: [Vec3A; LANES],
    len: usize,
}

impl Lanes {
    const EMPTY: Lanes = Lanes { paths: [0; LANES], hits: [Hit::MISS; LANES], wo: [Vec3A::ZERO; LANES], albedo: [Vec3A::ZERO; LANES], len: 0 };

    #[inline(always)]
    fn push(&mut self, path: u32, hit: Hit, wo: Vec3A, albedo: Vec3A) {
        let i = self.len;
        (self.paths[i], self.hits[i], self.wo[i], self.albedo[i]) = (path, hit, wo, albedo);
        self.len += 1;
    }
}

/// `shade_vertex` for the `lanes.len` waiting Lambertian vertices, which it empties: hit reconstruction, the
/// shading frame, BSDF evaluation and sampling, the MIS weights and the next rays' origins in
/// eight lanes, with the scalar code's bits. Light sampling (any light kind, a
/// data-dependent choice) and the random draws stay per path.
#[inline(always)]
fn shade_lanes(v: &Vertex, lanes: &mut Lanes, paths: &mut [PathState], out: &mut Outputs) {
    let (scene, base) = (v.scene, v.base);
    let n = lanes.len;
    // Unused lanes repeat lane 0, so that they compute harmless values; nothing reads them.
    // Their paths too: what a longer wavefront left there may be out of this one's range.
    for i in n..LANES {
        (lanes.paths[i], lanes.hits[i], lanes.wo[i], lanes.albedo[i]) = (lanes.paths[0], lanes.hits[0], lanes.wo[0], lanes.albedo[0]);
    }
    let wo_world = Vec3x8::from_lanes(&lanes.wo);
    let it = scene.interactions_x8(&lanes.hits, wo_world);
    let frame = FrameX8::from_normal(it.ns);
    let wo = frame.to_local(wo_world);
    let origins = it.p.origins(it.ng);
    let p = it.p.p.lanes();

    let mut samples: [Option<LightSample>; LANES] = [None; LANES];
    let mut u_dir = [[0.0; LANES]; 2];
    for i in 0..n {
        let stream = &paths[lanes.paths[i] as usize].stream;
        samples[i] = light_sample(&scene.lights, stream, base, p[i]);
        if v.continue_paths {
            [u_dir[0][i], u_dir[1][i]] = stream.get2(base + DIM_BSDF_DIR);
        }
    }
    let u_dir = [f32x8::from(u_dir[0]), f32x8::from(u_dir[1])];
    let lambertian = LambertianX8 { albedo: Vec3x8::from_lanes(&lanes.albedo) };
    let lights = LightLanes::new(&samples);
    let mut throughput = [Vec3A::ZERO; LANES];
    for (t, &path) in throughput.iter_mut().zip(&lanes.paths) {
        *t = paths[path as usize].throughput;
    }
    let throughput = Vec3x8::from_lanes(&throughput);
    let wi = frame.to_local(lights.wi);
    let (f, bsdf_pdf) = lambertian.eval_pdf(wo, wi);
    let weight = light_weight_x8(v.strategy, &lights, bsdf_pdf);
    let value = (throughput * f * lights.radiance).scale(weight / lights.pdf);
    let lit = (lights.valid & (wi.z * lights.wi.dot(it.ng)).simd_gt(f32x8::ZERO) & value.non_zero()).to_bitmask();
    let (value, shadow_org) = (value.lanes(), origins.towards(lights.wi).lanes());

    // An `if`, not `bool::then`: its closure may stay out of line, without the copy's features.
    let next = if v.continue_paths {
        let bs = lambertian.sample(wo, u_dir);
        let wi = frame.to_world(bs.wi);
        let valid = bs.valid & (bs.wi.z * wi.dot(it.ng)).simd_gt(f32x8::ZERO);
        Some((valid.to_bitmask(), wi.lanes(), origins.towards(wi).lanes(), bs.pdf.to_array()))
    } else {
        None
    };

    for i in 0..n {
        let (path, prim) = (lanes.paths[i], lanes.hits[i].prim);
        let state = &mut paths[path as usize];
        if lit & (1 << i) != 0 {
            let ls = samples[i].as_ref().expect("a lit lane has a light sample");
            out.shadow(state, path, prim, shadow_org[i], ls, value[i]);
        }
        if let Some((valid, wi, org, pdf)) = &next {
            if valid & (1 << i) != 0 {
                state.throughput *= lanes.albedo[i];
                out.next(state, path, prim, p[i], org[i], wi[i], Pdf::SolidAngle(pdf[i]));
            }
        }
    }
    lanes.len = 0;
}

/// Eight light samples as lanes; a missing sample is a lane outside `valid` with harmless
/// values (a unit direction, density 1).
struct LightLanes {
    wi: Vec3x8,
    radiance: Vec3x8,
    /// `Pdf::value`.
    pdf: f32x8,
    delta: f32x8,
    valid: f32x8,
}

impl LightLanes {
    // A loop, not `array::map`, as in `Vec3x8::from_lanes`.
    #[inline(always)]
    fn new(samples: &[Option<LightSample>; LANES]) -> LightLanes {
        const TRUE: f32 = f32::from_bits(u32::MAX);
        let (mut wi, mut radiance) = ([Vec3A::Z; LANES], [Vec3A::ZERO; LANES]);
        let (mut pdf, mut delta, mut valid) = ([1.0; LANES], [0.0; LANES], [0.0; LANES]);
        for (i, sample) in samples.iter().enumerate() {
            if let Some(s) = sample {
                (wi[i], radiance[i], pdf[i], valid[i]) = (s.wi, s.radiance, s.pdf.value(), TRUE);
                if s.pdf.is_delta() {
                    delta[i] = TRUE;
                }
            }
        }
        LightLanes {
            wi: Vec3x8::from_lanes(&wi),
            radiance: Vec3x8::from_lanes(&radiance),
            pdf: f32x8::from(pdf),
            delta: f32x8::from(delta),
            valid: f32x8::from(valid),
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

/// `light_weight` lane by lane, for the light samples `lights` whose BSDF densities are
/// `bsdf_pdf`: `balance_weight`'s delta, finite and infinite cases as masks.
#[inline(always)]
fn light_weight_x8(strategy: Strategy, lights: &LightLanes, bsdf_pdf: f32x8) -> f32x8 {
    let one = f32x8::ONE;
    match strategy {
        Strategy::Mis => {
            let w = lights.pdf / (lights.pdf + bsdf_pdf);
            select(lights.delta, one, select(w.is_finite(), w, f32x8::ZERO))
        }
        Strategy::Light => one,
        // p/(p + ∞) = 0 for a finite density.
        Strategy::Bsdf => select(lights.delta, one, f32x8::ZERO),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::light::Light;

    /// `PathFeatures::emitted`, which the denoiser leaves out, is what the camera ray itself
    /// found: the environment where it misses and the light where it hits that, as they are
    /// (a camera ray's MIS weight is 1); nothing where it hits a wall.
    #[test]
    fn the_emitted_feature_is_what_the_camera_ray_found() {
        const ENVIRONMENT: Vec3A = Vec3A::new(0.5, 0.25, 1.0);
        // Further back and lower than the scene's camera, it sees the light, walls and beyond the box.
        let flags = ["--width", "64", "--height", "64", "--eye", "278,100,-1100", "--look-at", "278,273,280", "--environment", "0.5,0.25,1"];
        let (mut job, backend) = crate::integrator::tests::scene_job("cornell-box/cornell-box.obj", &flags);
        job.settings.features = true;
        let mut wave = Wavefront::new(&job.scene, &job.camera, backend.as_ref(), &job.settings);
        let pixels = crate::camera::pixels_in_blocks(0..64, 0..64);
        let paths: Vec<(u32, u32)> = (0..pixels.len() as u32).map(|slot| (slot, 0)).collect();
        let light = job.scene.lights.lights().iter().find_map(|l| match l {
            Light::Triangle { radiance, .. } => Some(*radiance),
            _ => None,
        });
        let light = light.expect("the box's light");
        let (mut misses, mut lights, mut walls) = (0, 0, 0);
        for (_, _, features) in wave.run(&pixels, &paths) {
            if features.depth.is_infinite() {
                assert_eq!(features.emitted, ENVIRONMENT, "a camera ray that missed");
                misses += 1;
            } else if features.emitted == Vec3A::ZERO {
                walls += 1;
            } else {
                assert_eq!(features.emitted, light, "a camera ray on the light");
                lights += 1;
            }
        }
        eprintln!("{misses} misses, {walls} walls, {lights} on the light");
        assert!(misses > 100 && walls > 100 && lights > 0, "{misses} misses, {walls} walls, {lights} on the light");
    }
}
