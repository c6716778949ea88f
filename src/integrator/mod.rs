//! The integrator: tiles in parallel, each rendered as wavefronts of path segments
//! (`wavefront`), accumulated into a `Film` deterministically.

pub(crate) mod wavefront;

use wavefront::Wavefront;
use crate::accel::Backend;
use crate::camera::Camera;
use crate::film::Film;
use crate::sampler::Sampler;
use crate::scene::Scene;
use glam::{DVec3, Vec3A};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// Which estimators contribute direct light. `Mis` is the product; the others exist to test
/// that all three agree.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Strategy {
    /// Balance-heuristic MIS of light and BSDF sampling.
    #[default]
    Mis,
    /// Light sampling only (BSDF-sampled hits on lights count only after delta events).
    Light,
    /// BSDF sampling only (delta lights, which only light sampling finds, still count).
    Bsdf,
}

#[derive(Clone, Debug)]
pub struct RenderSettings {
    pub spp: u32,
    /// Scattering vertices per path, each with a light sample: 0 is emitted light only.
    pub max_depth: u32,
    /// The first vertex at which Russian roulette may end a path.
    pub rr_depth: u32,
    pub seed: u64,
    pub strategy: Strategy,
    pub sampler: Sampler,
    /// Worker threads; `None` uses every core.
    pub threads: Option<usize>,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings { spp: 16, max_depth: 8, rr_depth: 3, seed: 0, strategy: Strategy::Mis, sampler: Sampler::default(), threads: None }
    }
}

#[derive(Clone, Copy, Debug, Default)]
pub struct RenderStats {
    pub seconds: f64,
    pub samples: u64,
    pub rays: u64,
    /// Path samples whose value was NaN or infinite, counted and replaced by zero.
    pub non_finite: u64,
}

const TILE: u32 = 16;
/// Paths in flight per tile pass: large enough for full packets, small enough for cache.
const WAVEFRONT_PATHS: u32 = 4096;

/// A pixel's running sums, kept in f64 so a long render loses no precision.
#[derive(Clone, Copy, Default)]
struct PixelSums {
    sum: DVec3,
    sum_sq: DVec3,
}

/// Worker threads (`None`: one per core), each with flush-to-zero and denormals-are-zero set.
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, crate::error::Error> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .start_handler(|_| crate::accel::set_flush_denormals())
        .build()
        .map_err(|e| crate::error::Error::msg(format!("cannot start worker threads: {e}")))
}

/// Renders `scene` as seen by `camera`. `progress` receives the number of samples completed
/// after each tile. The image is a pure function of the inputs and `settings.seed`.
pub fn render(
    scene: &Scene,
    camera: &Camera,
    backend: &dyn Backend,
    settings: &RenderSettings,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<(Film, RenderStats), crate::error::Error> {
    let pool = thread_pool(settings.threads)?;
    let start = Instant::now();
    let (w, h) = (camera.width, camera.height);
    let tiles_x = w.div_ceil(TILE);
    let tiles: Vec<(u32, u32)> = (0..tiles_x * h.div_ceil(TILE)).map(|t| ((t % tiles_x) * TILE, (t / tiles_x) * TILE)).collect();
    let waves: Vec<Mutex<Wavefront>> =
        (0..pool.current_num_threads()).map(|_| Mutex::new(Wavefront::new(scene, camera, backend, settings))).collect();
    let rays = AtomicU64::new(0);
    let non_finite = AtomicU64::new(0);
    let results: Vec<Vec<(u32, PixelSums)>> = pool.install(|| {
        tiles
            .par_iter()
            // One tile per job, so an idle thread can always steal the next tile.
            .with_max_len(1)
            .map(|&(x0, y0)| {
                // Each worker keeps its wavefront's buffers from tile to tile: allocating them
                // afresh per tile cost about 100 page faults and a regrowth of every buffer.
                let mut wave = waves[rayon::current_thread_index().unwrap_or(0)].lock().unwrap_or_else(|e| e.into_inner());
                let tile = render_tile_for_cpu(&mut wave, x0, y0);
                rays.fetch_add(tile.rays, Ordering::Relaxed);
                non_finite.fetch_add(tile.non_finite, Ordering::Relaxed);
                progress(tile.pixels.len() as u64 * settings.spp as u64);
                tile.pixels
            })
            .collect()
    });
    let n = settings.spp.max(1) as f64;
    let mut film = Film {
        width: w,
        height: h,
        mean: vec![Vec3A::ZERO; (w * h) as usize],
        variance_of_mean: vec![Vec3A::ZERO; (w * h) as usize],
    };
    for (index, sums) in results.into_iter().flatten() {
        let mean = sums.sum / n;
        let variance = if n > 1.0 { ((sums.sum_sq - n * mean * mean) / (n - 1.0)).max(DVec3::ZERO) } else { DVec3::ZERO };
        film.mean[index as usize] = mean.as_vec3().into();
        film.variance_of_mean[index as usize] = (variance / n).as_vec3().into();
    }
    let stats = RenderStats {
        seconds: start.elapsed().as_secs_f64(),
        samples: w as u64 * h as u64 * settings.spp as u64,
        rays: rays.into_inner(),
        non_finite: non_finite.into_inner(),
    };
    Ok((film, stats))
}

struct TileResult {
    pixels: Vec<(u32, PixelSums)>,
    rays: u64,
    non_finite: u64,
}

/// `render_tile` compiled for the widest vector extensions this CPU has (x86-64-v4, -v3 or the
/// baseline), chosen at run time so one binary runs everywhere. The copies compute the same
/// bits: Rust never contracts a multiply and an add into an FMA, and every other operation is
/// correctly rounded whatever its encoding.
fn render_tile_for_cpu(wave: &mut Wavefront, x0: u32, y0: u32) -> TileResult {
    #[cfg(target_arch = "x86_64")]
    if let Some(copy) = isa::COPIES.iter().find(|copy| (copy.supported)()) {
        // SAFETY: the CPU has every feature this copy was compiled for.
        return unsafe { (copy.render)(wave, x0, y0) };
    }
    render_tile(wave, x0, y0)
}

#[cfg(target_arch = "x86_64")]
mod isa {
    use super::*;

    /// One compiled copy of `render_tile`. `render` may be called only where `supported()`.
    pub struct Copy {
        pub supported: fn() -> bool,
        pub render: unsafe fn(&mut Wavefront, u32, u32) -> TileResult,
    }

    /// A copy whose run-time check and compile-time features come from one list, so the
    /// two cannot drift apart.
    macro_rules! copy {
        ($name:ident, [$($feature:tt),+]) => {
            mod $name {
                use super::*;

                pub fn supported() -> bool {
                    $(is_x86_feature_detected!($feature))&&+
                }

                $(#[target_feature(enable = $feature)])+
                pub unsafe fn render(wave: &mut Wavefront, x0: u32, y0: u32) -> TileResult {
                    render_tile(wave, x0, y0)
                }
            }
        };
    }

    copy!(v3, ["avx2", "fma", "bmi1", "bmi2", "lzcnt", "movbe", "f16c"]);
    copy!(v4, ["avx2", "fma", "bmi1", "bmi2", "lzcnt", "movbe", "f16c", "avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"]);

    /// Widest first (x86-64-v4, then -v3): the first supported copy is the one to run.
    pub const COPIES: [Copy; 2] = [
        Copy { supported: v4::supported, render: v4::render },
        Copy { supported: v3::supported, render: v3::render },
    ];
}

#[inline(always)]
fn render_tile(wave: &mut Wavefront, x0: u32, y0: u32) -> TileResult {
    let (camera, settings) = (wave.camera, wave.settings);
    let pixels = crate::camera::pixels_in_blocks(x0..(x0 + TILE).min(camera.width), y0..(y0 + TILE).min(camera.height));
    let mut sums = vec![PixelSums::default(); pixels.len()];
    let per_pass = (WAVEFRONT_PATHS / pixels.len() as u32).clamp(1, settings.spp.max(1));
    let mut non_finite = 0;
    let mut first = 0;
    while first < settings.spp {
        let count = per_pass.min(settings.spp - first);
        let mut radiance = wave.run(&pixels, first..first + count);
        // Paths are sample-major, so each pixel adds its samples in increasing order. Zip asks
        // `sums` first, so each pass stops at the end of one sample without consuming the next.
        for _ in 0..count {
            for (s, l) in sums.iter_mut().zip(radiance.by_ref()) {
                let l = if l.is_finite() {
                    l.as_dvec3()
                } else {
                    non_finite += 1;
                    DVec3::ZERO
                };
                s.sum += l;
                s.sum_sq += l * l;
            }
        }
        first += count;
    }
    let pixels = pixels.iter().zip(sums).map(|(&(x, y), s)| (y * camera.width + x, s)).collect();
    TileResult { pixels, rays: std::mem::take(&mut wave.rays_traced), non_finite }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use crate::accel::{BackendKind, BuildOptions};
    use clap::Parser;
    use std::path::Path;

    /// A tile's per-pixel sums, as bits.
    fn bits(tile: &TileResult) -> Vec<(u32, [u64; 6])> {
        let b = |v: DVec3| v.to_array().map(f64::to_bits);
        tile.pixels.iter().map(|(i, s)| (*i, [b(s.sum), b(s.sum_sq)].concat().try_into().unwrap())).collect()
    }

    #[test]
    fn every_instruction_set_copy_renders_the_same_bits() {
        // Scenes with every BSDF and light kind, so every code path runs in each copy.
        for rel in ["delta-mix/delta-mix.obj", "cornell-glass/cornell-glass.obj"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(rel);
            let argv = ["fastpt", path.to_str().unwrap(), "--width", "32", "--height", "32", "--spp", "16"];
            let options = crate::cli::Cli::try_parse_from(argv).unwrap().render;
            let job = crate::cli::prepare(&options, &crate::scene::load(&path).unwrap()).unwrap();
            let backend = crate::accel::build(BackendKind::Bvh, &job.scene.mesh(), BuildOptions::default()).unwrap();
            let (scene, camera, settings) = (&job.scene, &job.camera, &job.settings);
            let mut wave = Wavefront::new(scene, camera, backend.as_ref(), settings);
            for (x0, y0) in [(0, 0), (16, 16)] {
                let baseline = bits(&render_tile(&mut wave, x0, y0));
                let mut compared = 0;
                for (index, copy) in isa::COPIES.iter().enumerate().filter(|(_, copy)| (copy.supported)()) {
                    // SAFETY: the CPU has this copy's features.
                    let tile = unsafe { (copy.render)(&mut wave, x0, y0) };
                    assert!(bits(&tile) == baseline, "{rel}: copy {index} of isa::COPIES differs");
                    compared += 1;
                }
                eprintln!("{rel} tile ({x0}, {y0}): {compared} instruction-set copies agree bit for bit");
            }
        }
    }
}
