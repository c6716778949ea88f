//! The integrator: passes over the image, each rendering its tiles in parallel as
//! wavefronts of path segments (`wavefront`), accumulated into a `Film` deterministically.

pub(crate) mod wavefront;

use crate::accel::Backend;
use crate::adaptive::{self, Adaptive};
use crate::camera::Camera;
use crate::film::{Accumulator, Buffer, FeatureSums, Film, PassWeights, PixelSums, Share};
use crate::sampler::Sampler;
use crate::scene::Scene;
use crossbeam_utils::CachePadded;
use rayon::prelude::*;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;
pub use wavefront::PathFeatures;
use wavefront::Wavefront;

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
    /// Samples per pixel; with `time` or `adaptive`, the most any pixel takes.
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
    /// Render time budget in seconds: passes stop before it runs out.
    pub time: Option<f64>,
    /// Stop each pixel once it meets a target error.
    pub adaptive: Option<Adaptive>,
    /// Record each path's `wavefront::PathFeatures` (albedo, normal, depth) for the film.
    pub features: bool,
    /// The longest a uniform pass may be planned to take, in seconds, so that checkpoints
    /// between passes (`--checkpoint`) come at least this often.
    pub pass_seconds: Option<f64>,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            spp: 16,
            max_depth: 8,
            rr_depth: 3,
            seed: 0,
            strategy: Strategy::Mis,
            sampler: Sampler::default(),
            threads: None,
            time: None,
            adaptive: None,
            features: false,
            pass_seconds: None,
        }
    }
}

#[derive(Clone, Copy, Debug, Default)]
pub struct RenderStats {
    pub seconds: f64,
    pub samples: u64,
    pub rays: u64,
    /// Path samples whose value was NaN or infinite, counted and replaced by zero.
    pub non_finite: u64,
    pub passes: u32,
}

/// What a finished pass reports: the render's state, for progress bars and observers.
#[derive(Clone, Copy, Debug)]
pub struct PassReport {
    /// 1 for the first pass.
    pub pass: u32,
    /// Seconds since the render started.
    pub elapsed: f64,
    /// The fewest and the most samples any pixel has.
    pub spp_min: u32,
    pub spp_max: u32,
    pub pixels: usize,
    /// Pixels that meet the target error (adaptive renders; otherwise 0).
    pub converged: usize,
    /// Pixels that may take the next pass.
    pub active: usize,
}

/// Progress events: samples as tiles finish (from worker threads), and each finished pass.
pub enum Progress<'a> {
    Samples(u64),
    Pass(&'a PassReport),
}

const TILE: u32 = 16;
/// Jobs per worker thread a pass is cut into at least (see `jobs`).
const JOBS_PER_THREAD: u64 = 16;
/// Paths in flight per tile pass: large enough for full packets, small enough for cache.
const WAVEFRONT_PATHS: u32 = 4096;
/// The longest a pass may be planned to take, as a fraction of a time budget, so that a
/// mispredicted pass cannot overshoot the budget by much.
const MAX_PASS_FRACTION: f64 = 0.125;

/// Worker threads (`None`: one per core), each with flush-to-zero and denormals-are-zero set.
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, crate::error::Error> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .start_handler(|_| crate::accel::set_flush_denormals())
        .build()
        .map_err(|e| crate::error::Error::msg(format!("cannot start worker threads: {e}")))
}

/// Renders `scene` as seen by `camera`; see `render_observed`.
pub fn render(
    scene: &Scene,
    camera: &Camera,
    backend: &dyn Backend,
    settings: &RenderSettings,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(Film, RenderStats), crate::error::Error> {
    let film = Accumulator::with_features(camera.width, camera.height, settings.features).with_exponent(scene.lights.sum_exponent());
    let (film, stats) = render_observed(scene, camera, backend, settings, film, progress, &mut |_, _| ControlFlow::Continue(()))?;
    Ok((film.film(), stats))
}

/// Adds samples to `film` (new, or from an earlier render of the same scene and settings) in
/// passes over the whole image until every pixel has `settings.spp` samples, has met the
/// adaptive target, or the time budget (counted from this call) would run out. After each
/// pass `observe` sees the sums so far and may stop the render. The sums are a pure function
/// of the inputs, `settings.seed` and the samples each pixel took: pass sizes, tiles, threads
/// and where a render was resumed change no bit of them.
pub fn render_observed(
    scene: &Scene,
    camera: &Camera,
    backend: &dyn Backend,
    settings: &RenderSettings,
    mut film: Accumulator,
    progress: &(dyn Fn(Progress) + Sync),
    observe: &mut dyn FnMut(&PassReport, &Accumulator) -> ControlFlow<()>,
) -> Result<(Accumulator, RenderStats), crate::error::Error> {
    let pool = thread_pool(settings.threads)?;
    let start = Instant::now();
    let (w, h) = (camera.width, camera.height);
    let tiles_x = w.div_ceil(TILE);
    let tiles: Vec<(u32, u32)> = (0..tiles_x * h.div_ceil(TILE)).map(|t| ((t % tiles_x) * TILE, (t / tiles_x) * TILE)).collect();
    // Padded: unpadded, one cache line held a worker's job buffers and the start of the next
    // worker's lanes, which every Lambertian vertex writes.
    let workers: Vec<CachePadded<Mutex<Worker>>> =
        (0..pool.current_num_threads()).map(|_| CachePadded::new(Mutex::new(Worker::new(scene, camera, backend, settings)))).collect();
    assert_eq!((film.width, film.height), (w, h), "the film must have the camera's size");
    assert!(settings.adaptive.is_none() || film.pixels.iter().all(|p| p.count() == 0), "adaptive renders start afresh");
    let mut stats = RenderStats::default();
    let mut rate = None;
    while let Some(Pass { counts, shares, converged }) = next_pass(settings, &mut film, start.elapsed().as_secs_f64(), rate) {
        let pass_start = Instant::now();
        let rays = AtomicU64::new(0);
        let non_finite = AtomicU64::new(0);
        let pass_samples: u64 = counts.iter().map(|&c| c as u64).sum();
        let jobs = jobs(&tiles, w, h, &counts, pass_samples / (JOBS_PER_THREAD * pool.current_num_threads() as u64));
        let mut targets = job_targets(&jobs, w, &mut film, shares.as_deref());
        let counts_ref = &counts;
        pool.install(|| {
            jobs.par_iter()
                .zip(targets.par_iter_mut())
                // One job at a time, so an idle thread can always steal the next one.
                .with_max_len(1)
                .for_each(|(pixels, targets)| {
                    // Each worker keeps its wavefront and buffers from job to job: allocating
                    // them afresh per job cost a regrowth of every buffer.
                    let mut worker = workers[rayon::current_thread_index().unwrap_or(0)].lock().unwrap_or_else(|e| e.into_inner());
                    let Worker { wave, earlier, counts } = &mut *worker;
                    let index = |&(x, y): &(u32, u32)| (y * w + x) as usize;
                    counts.clear();
                    counts.extend(pixels.iter().map(|p| counts_ref[index(p)]));
                    // Adaptive passes weigh what they add, so they keep the sums from before.
                    earlier.clear();
                    earlier.extend(targets.iter().filter(|t| t.weights.is_some()).map(|t| t.sums.samples));
                    // The film's own sums, in place: copying them out and back cost a memmove of
                    // 400 bytes a pixel per pass (1.4% of a render).
                    let (mut sums, mut features) = (Vec::with_capacity(targets.len()), Vec::new());
                    for target in targets.iter_mut() {
                        sums.push(&mut *target.sums);
                        features.extend(target.features.as_deref_mut());
                    }
                    let tile = render_tile_for_cpu(wave, pixels, &mut sums, &mut features, counts);
                    rays.fetch_add(tile.rays, Ordering::Relaxed);
                    non_finite.fetch_add(tile.non_finite, Ordering::Relaxed);
                    progress(Progress::Samples(counts.iter().map(|&c| c as u64).sum()));
                    let weighted = targets.iter_mut().zip(counts.iter()).filter_map(|(Target { sums, weights, .. }, &count)| {
                        let (weights, share) = weights.as_mut()?;
                        Some((weights, *share, &sums.samples, count))
                    });
                    for ((weights, share, now, count), earlier) in weighted.zip(earlier.iter()) {
                        weights.add_pass(share, count, now.sum_since(earlier));
                    }
                })
        });
        let (seconds, pass_rays) = (pass_start.elapsed().as_secs_f64(), rays.into_inner());
        rate = Some(Rate { sample: seconds / pass_samples.max(1) as f64, ray: seconds / pass_rays.max(1) as f64 });
        stats.samples += pass_samples;
        stats.rays += pass_rays;
        stats.non_finite += non_finite.into_inner();
        stats.passes += 1;
        // In parallel: a strided read of the whole film, 57 MB at 512², after every pass.
        let (spp_min, spp_max) = film
            .pixels
            .par_iter()
            .fold(|| (u32::MAX, 0), |(lo, hi), p| (lo.min(p.count()), hi.max(p.count())))
            .reduce(|| (u32::MAX, 0), |a, b| (a.0.min(b.0), a.1.max(b.1)));
        let report = PassReport {
            pass: stats.passes,
            elapsed: start.elapsed().as_secs_f64(),
            spp_min,
            spp_max,
            pixels: film.pixels.len(),
            converged: converged + film.weights.as_ref().map_or(0, |w| (0..w.len()).filter(|&i| counts[i] > 0 && w[i].done()).count()),
            active: counts.iter().filter(|&&c| c > 0).count(),
        };
        progress(Progress::Pass(&report));
        if observe(&report, &film).is_break() {
            break;
        }
    }
    stats.seconds = start.elapsed().as_secs_f64();
    Ok((film, stats))
}

/// A pass's work: the pixels of each tile that take samples, in the tile's coherent order,
/// cut into runs of about `most` samples (but never less than a wavefront), so that no one
/// job holds the pass up when adaptive counts pile up in a few tiles. Each pixel's samples
/// stay in one job, so they are still added in index order.
fn jobs(tiles: &[(u32, u32)], w: u32, h: u32, counts: &[u32], most: u64) -> Vec<Vec<(u32, u32)>> {
    let most = most.max(WAVEFRONT_PATHS as u64);
    let mut jobs = Vec::new();
    for &(x0, y0) in tiles {
        let (mut job, mut samples) = (Vec::new(), 0);
        for p in crate::camera::pixels_in_blocks(x0..(x0 + TILE).min(w), y0..(y0 + TILE).min(h)) {
            let count = counts[(p.1 * w + p.0) as usize] as u64;
            if count == 0 {
                continue;
            }
            if samples > 0 && samples + count > most {
                jobs.push(std::mem::take(&mut job));
                samples = 0;
            }
            job.push(p);
            samples += count;
        }
        if !job.is_empty() {
            jobs.push(job);
        }
    }
    jobs
}

/// What one pixel of a job updates: its sums, its feature sums (feature renders) and, in
/// adaptive renders once weighted, its pass weights with the share this pass carries.
struct Target<'a> {
    sums: &'a mut PixelSums,
    features: Option<&'a mut FeatureSums>,
    weights: Option<(&'a mut PassWeights, Share)>,
}

/// Each job's pixels of `film`, in the job's order, borrowed apart so that workers update
/// them in place: `jobs` puts each pixel in at most one job.
fn job_targets<'a>(jobs: &[Vec<(u32, u32)>], w: u32, film: &'a mut Accumulator, shares: Option<&[Share]>) -> Vec<Vec<Target<'a>>> {
    const NONE: (u32, u32) = (u32::MAX, u32::MAX);
    let mut place = vec![NONE; film.pixels.len()];
    for (j, job) in jobs.iter().enumerate() {
        for (slot, &(x, y)) in job.iter().enumerate() {
            place[(y * w + x) as usize] = (j as u32, slot as u32);
        }
    }
    let mut targets: Vec<Vec<Option<Target>>> = jobs.iter().map(|job| (0..job.len()).map(|_| None).collect()).collect();
    let mut features = film.features.as_mut().map(|f| f.iter_mut());
    let mut weights = film.weights.as_mut().map(|w| w.iter_mut());
    for (i, sums) in film.pixels.iter_mut().enumerate() {
        let features = features.as_mut().and_then(Iterator::next);
        let weights = weights.as_mut().and_then(Iterator::next);
        let (j, slot) = place[i];
        if (j, slot) != NONE {
            let weights = weights.zip(shares.map(|s| s[i]));
            targets[j as usize][slot as usize] = Some(Target { sums, features, weights });
        }
    }
    targets.into_iter().map(|job| job.into_iter().map(|t| t.expect("every pixel of a job is in the film")).collect()).collect()
}

/// A worker thread's wavefront and job buffers, kept from job to job.
struct Worker<'a> {
    wave: Wavefront<'a>,
    /// The sums of an adaptive pass's weighted pixels before it.
    earlier: Vec<Buffer>,
    counts: Vec<u32>,
}

impl<'a> Worker<'a> {
    fn new(scene: &'a Scene, camera: &'a Camera, backend: &'a dyn Backend, settings: &'a RenderSettings) -> Self {
        Worker { wave: Wavefront::new(scene, camera, backend, settings), earlier: Vec::new(), counts: Vec::new() }
    }
}

/// The next pass: the samples each pixel takes (0: none) and, in adaptive renders once their
/// pilot is weighted, the share of each pixel's remaining weight the pass carries (`adaptive`).
struct Pass {
    counts: Vec<u32>,
    shares: Option<Vec<Share>>,
    /// Pixels already done (adaptive renders).
    converged: usize,
}

/// Seconds per sample and per ray, measured on the last pass.
#[derive(Clone, Copy, Debug)]
struct Rate {
    sample: f64,
    ray: f64,
}

/// The next pass, or `None` when the render is done.
/// * Without a target every pixel takes the same number, doubling the samples so far (1, 1,
///   2, 4, …: early images come quickly) up to `--spp`.
/// * With a target, pixels double up to `min_spp` (the pilot); then `adaptive::weigh_pilot`
///   weights it and `adaptive::plan` says what each pixel takes.
/// * A time budget sizes each pass to what the measured rate fits into the time left (and at
///   most `MAX_PASS_FRACTION` of the budget); it ends the render when not one more sample
///   fits. Without a target every pixel's share shrinks alike. With one, `adaptive::plan`
///   shares it out, and once the time left is at most twice a pass, it all goes to one pass,
///   every unfinished pixel's last. The first pass always runs, so every pixel has at least
///   one sample; under a time budget or a checkpoint interval it takes one sample a pixel,
///   to measure the rate.
fn next_pass(settings: &RenderSettings, film: &mut Accumulator, elapsed: f64, rate: Option<Rate>) -> Option<Pass> {
    let left = settings.time.map(|time| (time - elapsed, time * MAX_PASS_FRACTION));
    let budget = match (left, rate) {
        (Some((left, most)), Some(rate)) => Some(left.min(most) / rate.sample),
        _ => None,
    };
    if let Some(adaptive) = &settings.adaptive {
        if film.pixels.iter().all(|p| p.count() >= adaptive.min_spp) {
            // In rays: adaptive passes favour some pixels, whose paths are longer or shorter.
            let budget = match (left, rate) {
                (Some((left, most)), Some(rate)) => {
                    let total = left.max(0.0) / rate.ray;
                    Some(adaptive::Budget { pass: if left <= 2.0 * most { total } else { most / rate.ray }, total })
                }
                _ => None,
            };
            if film.weights.is_none() {
                adaptive::weigh_pilot(film, adaptive, settings.spp, budget);
            }
            let plan = adaptive::plan(film, adaptive, settings.spp, budget)?;
            return Some(Pass { counts: plan.counts, shares: Some(plan.shares), converged: plan.converged });
        }
    }
    // Before the pilot is complete, and without a target, every pixel has the same count.
    let n = film.pixels[0].count();
    let wanted = match &settings.adaptive {
        Some(adaptive) => n.max(1).min(adaptive.min_spp - n),
        None => n.max(1),
    };
    let mut count = wanted.min(settings.spp.saturating_sub(n));
    // Under a time limit, a film that already holds samples (a resumed shard, a `converge`
    // budget after an earlier one) would double them in a pass as long as the render that made
    // them, past the budget or the checkpoint interval: until a pass has measured the rate,
    // one sample a pixel.
    if rate.is_none() && (settings.time.is_some() || settings.pass_seconds.is_some()) {
        count = count.min(1);
    }
    if let (Some(limit), Some(rate), None) = (settings.pass_seconds, rate, &settings.adaptive) {
        // At least one sample per pixel, so the render always gets on.
        count = count.min(((limit / rate.sample / film.pixels.len() as f64) as u32).max(1));
    }
    if let Some(budget) = budget {
        count = count.min((budget / film.pixels.len() as f64) as u32);
    }
    (count > 0).then(|| Pass { counts: vec![count; film.pixels.len()], shares: None, converged: 0 })
}

struct TileResult {
    rays: u64,
    non_finite: u64,
}

/// `render_tile` compiled for the widest vector extensions this CPU has (x86-64-v4, -v3 or the
/// baseline), chosen at run time so one binary runs everywhere. The copies compute the same
/// bits: Rust never contracts a multiply and an add into an FMA, and every other operation is
/// correctly rounded whatever its encoding.
fn render_tile_for_cpu(
    wave: &mut Wavefront,
    pixels: &[(u32, u32)],
    sums: &mut [&mut PixelSums],
    features: &mut [&mut FeatureSums],
    counts: &[u32],
) -> TileResult {
    #[cfg(target_arch = "x86_64")]
    if let Some(copy) = isa::COPIES.iter().find(|copy| (copy.supported)()) {
        // SAFETY: the CPU has every feature this copy was compiled for.
        return unsafe { (copy.render)(wave, pixels, sums, features, counts) };
    }
    render_tile(wave, pixels, sums, features, counts)
}

#[cfg(target_arch = "x86_64")]
mod isa {
    use super::*;

    pub type TileRenderer = unsafe fn(&mut Wavefront, &[(u32, u32)], &mut [&mut PixelSums], &mut [&mut FeatureSums], &[u32]) -> TileResult;

    /// One compiled copy of `render_tile`. `render` may be called only where `supported()`.
    pub struct Copy {
        pub supported: fn() -> bool,
        pub render: TileRenderer,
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
                pub unsafe fn render(
                    wave: &mut Wavefront,
                    pixels: &[(u32, u32)],
                    sums: &mut [&mut PixelSums],
                    features: &mut [&mut FeatureSums],
                    counts: &[u32],
                ) -> TileResult {
                    render_tile(wave, pixels, sums, features, counts)
                }
            }
        };
    }

    copy!(v3, ["avx2", "fma", "bmi1", "bmi2", "lzcnt", "movbe", "f16c"]);
    copy!(v4, ["avx2", "fma", "bmi1", "bmi2", "lzcnt", "movbe", "f16c", "avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"]);

    /// Widest first (x86-64-v4, then -v3): the first supported copy is the one to run.
    pub const COPIES: [Copy; 2] = [Copy { supported: v4::supported, render: v4::render }, Copy { supported: v3::supported, render: v3::render }];
}

/// Adds the next `counts[i]` samples of pixel `pixels[i]` to `sums[i]`, and their features to
/// `features[i]` unless `features` is empty.
#[inline(always)]
fn render_tile(
    wave: &mut Wavefront,
    pixels: &[(u32, u32)],
    sums: &mut [&mut PixelSums],
    features: &mut [&mut FeatureSums],
    counts: &[u32],
) -> TileResult {
    // Sample-major (the first new sample of every pixel, then the second, …), so packets of
    // camera rays stay coherent and each pixel's samples come, and are added, in index order.
    let most = counts.iter().copied().max().unwrap_or(0);
    let paths: Vec<(u32, u32)> = (0..most)
        .flat_map(|s| counts.iter().enumerate().filter(move |(_, &c)| s < c).map(move |(slot, _)| (slot as u32, s)))
        .map(|(slot, s)| (slot, sums[slot as usize].next_index() + s))
        .collect();
    let mut non_finite = 0;
    for wave_paths in paths.chunks(WAVEFRONT_PATHS as usize) {
        for (&(slot, _), (l, rays, f)) in wave_paths.iter().zip(wave.run(pixels, wave_paths)) {
            non_finite += !sums[slot as usize].add(l, rays) as u64;
            if let Some(sums) = features.get_mut(slot as usize) {
                sums.add(&f);
            }
        }
    }
    TileResult { rays: std::mem::take(&mut wave.rays_traced), non_finite }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use crate::accel::{BackendKind, BuildOptions};
    use clap::Parser;
    use std::path::Path;

    /// What `fastpt scenes/<rel> --width 32 --height 32 <flags>` renders, and a bvh backend for it.
    pub(super) fn scene_job(rel: &str, flags: &[&str]) -> (crate::cli::Job, Box<dyn Backend>) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(rel);
        let argv = [&["fastpt", path.to_str().unwrap(), "--width", "32", "--height", "32"], flags].concat();
        let options = crate::cli::Cli::try_parse_from(argv).unwrap().render;
        let job = crate::cli::prepare(&options, &crate::scene::load(&path).unwrap()).unwrap();
        let backend = crate::accel::build(BackendKind::Bvh, &job.scene.mesh(), BuildOptions::default()).unwrap();
        (job, backend)
    }

    /// A tile's per-pixel sums, as bits.
    fn bits(sums: &[PixelSums]) -> Vec<u64> {
        let b = |m: crate::film::Moments| [m.sum.to_array(), m.sum_sq.to_array()].concat().into_iter().map(f64::to_bits);
        sums.iter().flat_map(|s| b(s.samples.moments())).collect()
    }

    #[test]
    fn a_time_limit_makes_the_first_pass_of_a_continued_film_one_sample() {
        let rate = Rate { sample: 1e-6, ray: 1e-7 };
        let pass = |settings: &RenderSettings, held: u32, rate: Option<Rate>| {
            let mut film = Accumulator::new(4, 2);
            film.pixels.iter_mut().for_each(|p| p.samples.count = held);
            next_pass(settings, &mut film, 0.0, rate).map(|p| p.counts)
        };
        let plain = RenderSettings { spp: 1024, ..RenderSettings::default() };
        let timed = RenderSettings { time: Some(10.0), ..plain.clone() };
        let checkpointed = RenderSettings { pass_seconds: Some(10.0), ..plain.clone() };
        // Without a time limit the samples double. With one, they double once the rate is
        // measured: 512 more for each of 8 pixels at 1 µs a sample is 4 ms, well within 10 s.
        assert_eq!(pass(&plain, 512, None), Some(vec![512; 8]));
        for settings in [&timed, &checkpointed] {
            assert_eq!(pass(settings, 512, None), Some(vec![1; 8]), "{settings:?}");
            assert_eq!(pass(settings, 512, Some(rate)), Some(vec![512; 8]), "{settings:?}");
            assert_eq!(pass(settings, 0, None), Some(vec![1; 8]), "a fresh film: {settings:?}");
        }
    }

    #[test]
    fn jobs_hold_each_sampling_pixel_once_in_bounded_runs() {
        let (w, h) = (40, 24);
        let tiles: Vec<(u32, u32)> = (0..3 * 2).map(|t| ((t % 3) * TILE, (t / 3) * TILE)).collect();
        // A few heavy pixels, many light ones and some that take nothing.
        let counts: Vec<u32> = (0..w * h).map(|i| [0, 1, 5, 20_000][(i % 7 % 4) as usize]).collect();
        let most = 30_000;
        let jobs = jobs(&tiles, w, h, &counts, most);
        let mut seen: Vec<u32> = jobs.iter().flatten().map(|&(x, y)| y * w + x).collect();
        for job in &jobs {
            let samples: u64 = job.iter().map(|&(x, y)| counts[(y * w + x) as usize] as u64).sum();
            assert!(samples <= most || job.len() == 1, "a job of {samples} samples");
        }
        seen.sort_unstable();
        let sampling: Vec<u32> = (0..w * h).filter(|&i| counts[i as usize] > 0).collect();
        assert_eq!(seen, sampling);
    }

    #[test]
    fn shading_lanes_give_the_scalar_bits() {
        // Area, point, spot, directional and environment lights; smooth normals, textures,
        // glass and mixed materials (which stay scalar beside Lambertian lanes); every
        // strategy, both samplers and paths cut short of their last BSDF ray.
        let scenes = ["cornell-box/cornell-box.obj", "displaced-sphere/displaced-sphere.obj", "delta-mix/delta-mix.obj", "furnace/furnace.obj"];
        let runs = [vec![], vec!["--strategy", "light", "--sampler", "sobol"], vec!["--strategy", "bsdf", "--max-depth", "2"]];
        for rel in scenes {
            for extra in &runs {
                let (job, backend) = scene_job(rel, extra);
                let mut wave = Wavefront::new(&job.scene, &job.camera, backend.as_ref(), &job.settings);
                let mut render = |lanes: bool, pixels: &[(u32, u32)], spp: u32| {
                    wave.use_lanes = lanes;
                    let mut sums = vec![PixelSums::default(); pixels.len()];
                    let mut targets: Vec<&mut PixelSums> = sums.iter_mut().collect();
                    render_tile(&mut wave, pixels, &mut targets, &mut [], &vec![spp; pixels.len()]);
                    bits(&sums)
                };
                // A full tile, then a few paths after it: a short wavefront must not read what
                // a longer one left in the lanes.
                let (tile, few) = (crate::camera::pixels_in_blocks(8..24, 8..24), [(3, 5), (17, 9), (30, 30)]);
                assert!(render(true, &tile, 8) == render(false, &tile, 8), "{rel} {extra:?}: the lanes change the image");
                assert!(render(false, &tile, 8) == render(true, &tile, 8), "{rel} {extra:?}: the lanes change the image");
                assert!(render(true, &few, 1) == render(false, &few, 1), "{rel} {extra:?}: the lanes change a short wavefront");
            }
        }
    }

    #[test]
    fn every_instruction_set_copy_renders_the_same_bits() {
        // Scenes with every BSDF and light kind, so every code path runs in each copy.
        for rel in ["delta-mix/delta-mix.obj", "cornell-glass/cornell-glass.obj"] {
            let (job, backend) = scene_job(rel, &[]);
            let (scene, camera, settings) = (&job.scene, &job.camera, &job.settings);
            let mut wave = Wavefront::new(scene, camera, backend.as_ref(), settings);
            for (x0, y0) in [(0, 0), (16, 16)] {
                let pixels = crate::camera::pixels_in_blocks(x0..x0 + 16, y0..y0 + 16);
                let render = |wave: &mut Wavefront, copy: Option<&isa::Copy>| {
                    let mut sums = vec![PixelSums::default(); pixels.len()];
                    let mut targets: Vec<&mut PixelSums> = sums.iter_mut().collect();
                    match copy {
                        // SAFETY: only supported copies are passed.
                        Some(copy) => unsafe { (copy.render)(wave, &pixels, &mut targets, &mut [], &[16; 256]) },
                        None => render_tile(wave, &pixels, &mut targets, &mut [], &[16; 256]),
                    };
                    bits(&sums)
                };
                let baseline = render(&mut wave, None);
                let mut compared = Vec::new();
                for (index, copy) in isa::COPIES.iter().enumerate().filter(|(_, copy)| (copy.supported)()) {
                    assert!(render(&mut wave, Some(copy)) == baseline, "{rel}: copy {index} of isa::COPIES differs");
                    compared.push(index);
                }
                eprintln!("{rel} tile ({x0}, {y0}): isa::COPIES {compared:?} agree bit for bit with the baseline");
                // Every x86-64 CPU this runs on in CI has AVX2, so at least the -v3 copy must run.
                assert!(!compared.is_empty() || !is_x86_feature_detected!("avx2"), "no instruction-set copy was compared");
            }
        }
    }
}
