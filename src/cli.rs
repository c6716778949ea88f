//! The command line. Flags share their names with the scene file's keys and the settings'
//! fields; a flag overrides the scene file, which overrides the built-in default.

use crate::accel::{self, BackendKind, BuildOptions, Quality};
use crate::adaptive::{self, Adaptive};
use crate::camera::{frame_bounds, Camera, CameraDesc};
use crate::error::Error;
use crate::film::{self, Aov, Film};
use crate::integrator::{self, RenderSettings, RenderStats, Strategy};
use crate::light::LightSelect;
use crate::progress;
use crate::sampler::Sampler;
use crate::scene::{self, DirLight, ExtraLights, PointLight, Scene, SceneDesc, SpotLight};
use clap::Parser;
use glam::Vec3A;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser, Debug, Clone)]
#[command(
    name = "fastpt",
    about = "A physically based CPU path tracer for OBJ+MTL scenes",
    disable_version_flag = true,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    // A repeated flag takes its last value, as in most Unix tools and `converge --variant`.
    args_override_self = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    #[command(flatten)]
    pub render: Options,
}

// Parsed once, so the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(clap::Subcommand, Debug, Clone)]
pub enum Command {
    /// Measure ray and sample throughput on a scene (same flags as a render, plus these).
    #[command(args_override_self = true)]
    Bench {
        /// Rays per query kind (at most 2^26, already gigabytes of rays and hits).
        #[arg(long, default_value_t = 1 << 20, value_parser = clap::value_parser!(u32).range(1..=1 << 26))]
        rays: u32,
        /// Timed rounds per measurement; the median is reported.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
        rounds: u32,
        #[command(flatten)]
        render: Options,
    },
    /// Measure an EXR against a reference EXR: RMSE, relMSE, MAE and max error per channel.
    Compare(crate::compare::Args),
    /// Merge render states (`--samples A..B --state FILE` shards) into the image one render
    /// of all their samples gives, bit for bit.
    Merge(crate::merge::Args),
    /// Error against a reference as samples or time grow, per variant: a CSV, a log-log plot
    /// and efficiencies (`fastpt converge --help` lists its flags).
    Converge(crate::converge::Args),
}

#[derive(clap::Args, Debug, Clone)]
pub struct Options {
    /// The scene: an OBJ (a `<name>.toml` beside it is read too), or a `.toml` naming its OBJ.
    #[arg(required_unless_present = "version")]
    pub scene: Option<PathBuf>,
    /// Output image: `.exr` (linear float RGB) or `.png` (sRGB 8-bit). Default `<scene>.exr`
    /// (with --samples, no image unless given).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Render sample indices A to B−1 of every pixel only: a shard of the render, written to
    /// --state for `fastpt merge`. Any A < B works; the merge is exact.
    #[arg(long, value_name = "A..B", value_parser = crate::shard::parse_samples, conflicts_with_all = ["spp", "resume"])]
    pub samples: Option<std::ops::Range<u32>>,
    /// Write the render state (every pixel's sums; the README gives its format) to FILE, for
    /// `fastpt merge` and --resume.
    #[arg(long, value_name = "FILE")]
    pub state: Option<PathBuf>,
    /// Continue the render state FILE to --spp samples per pixel, after checking it is of this
    /// scene, size, seed and settings.
    #[arg(long, value_name = "FILE")]
    pub resume: Option<PathBuf>,
    /// With --state: also write the state every SECONDS seconds while rendering (passes are
    /// kept shorter than that), so an interrupted render resumes losing at most that much.
    #[arg(long, value_name = "SECONDS", value_parser = parse_positive::<f64>)]
    pub checkpoint: Option<f64>,
    /// Ray-tracing backend.
    #[arg(long, value_enum, default_value_t = BackendKind::DEFAULT)]
    pub backend: BackendKind,
    /// Samples per pixel; with --time or --target-error the most any pixel takes [default: 16,
    /// or the --quality preset's; 4096 with --target-error; unbounded with --time alone].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub spp: Option<u32>,
    /// A preset for the settings that no flag and no scene-file key sets: sampler and spp (the
    /// README's "Presets" table gives each one's measured time and error).
    #[arg(long, value_enum)]
    pub quality: Option<crate::preset::Quality>,
    /// Denoise the image with Intel Open Image Denoise (OIDN), guided by albedo and normal:
    /// the main RGB layer (and a PNG) is then the denoised image, the EXR layer `noisy` the
    /// render before it. With --time, the denoiser's estimated time comes out of the budget.
    #[arg(long)]
    pub denoise: bool,
    /// OIDN's quality; `high` also denoises albedo and normal first (cleanAux) [default: high].
    #[arg(long, value_enum)]
    pub denoise_quality: Option<crate::denoise::DenoiseQuality>,
    /// Render-time budget in seconds. It counts the rendering passes only: loading the scene
    /// and building the acceleration structure come first and are reported separately. Passes
    /// stop when the next would not fit, so every pixel ends with the same spp (or, with
    /// --target-error, its own).
    #[arg(long, value_parser = parse_positive::<f64>)]
    pub time: Option<f64>,
    /// Adaptive sampling: each pixel stops once its estimated relative standard error is at
    /// most this (see the README for the exact rule).
    #[arg(long, value_parser = parse_positive::<f32>)]
    pub target_error: Option<f32>,
    /// With --target-error: radiance below which errors count as absolute [default: 0.1].
    #[arg(long, value_parser = parse_positive::<f32>)]
    pub error_floor: Option<f32>,
    /// With --target-error: samples every pixel takes before its first check [default: 32].
    #[arg(long, value_parser = clap::value_parser!(u32).range(8..))]
    pub min_spp: Option<u32>,
    /// Extra EXR layers, comma-separated: `variance` (standard error per channel, layer
    /// `stderr`), `spp` (samples per pixel), and the denoiser's features at each path's first
    /// non-delta vertex, averaged like radiance: `albedo`, `normal` (world space) and `depth`
    /// (camera-ray distance); `none` for RGB alone [default: variance,spp].
    #[arg(long, value_parser = parse_aovs)]
    pub aov: Option<AovList>,
    /// Scattering vertices per path, each with a light sample: 0 = emitted only, 1 = direct [default: 8].
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// First vertex at which Russian roulette may end a path [default: 3].
    #[arg(long)]
    pub rr_depth: Option<u32>,
    /// How light sampling picks a light [default: power].
    #[arg(long, value_enum)]
    pub light_select: Option<LightSelect>,
    /// Where the random numbers come from [default: independent, or the preset's].
    #[arg(long, value_enum)]
    pub sampler: Option<Sampler>,
    /// Image width in pixels [default: 512].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=65536))]
    pub width: Option<u32>,
    /// Image height in pixels [default: 512].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=65536))]
    pub height: Option<u32>,
    /// Camera position x,y,z [default: frames the scene].
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub eye: Option<Vec3A>,
    /// Point the camera looks at, x,y,z [default: the scene's centre].
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub look_at: Option<Vec3A>,
    /// Camera up direction x,y,z [default: 0,1,0].
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub up: Option<Vec3A>,
    /// Vertical field of view in degrees [default: 40].
    #[arg(long, value_parser = parse_fov)]
    pub fov: Option<f32>,
    /// A point light x,y,z:r,g,b with intensity in W/sr; repeatable.
    #[arg(long, value_parser = parse_point_light, allow_hyphen_values = true)]
    pub point_light: Vec<PointLight>,
    /// A spot light x,y,z:tx,ty,tz:r,g,b:angle[,delta] aimed at tx,ty,tz, intensity in W/sr on
    /// its axis, cone half-angle and smooth-edge width in degrees (default delta 5); repeatable.
    #[arg(long, value_parser = parse_spot_light, allow_hyphen_values = true)]
    pub spot_light: Vec<SpotLight>,
    /// A directional light dx,dy,dz:r,g,b travelling along dx,dy,dz with irradiance in W/m²;
    /// repeatable.
    #[arg(long, value_parser = parse_dir_light, allow_hyphen_values = true)]
    pub dir_light: Vec<DirLight>,
    /// Constant environment radiance r,g,b [default: none, or white if the scene has no light].
    #[arg(long, value_parser = parse_radiance, allow_hyphen_values = true)]
    pub environment: Option<Vec3A>,
    /// Random seed; the image is a pure function of scene, settings and seed [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads [default: all cores].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// PNG only: scale radiance by 2^EXPOSURE before encoding.
    #[arg(long, default_value_t = 0.0, value_parser = parse_finite, allow_hyphen_values = true)]
    pub exposure: f32,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Direct-light estimator: MIS of light and BSDF sampling, or either alone (all three
    /// converge to the same image; compare their noise with `fastpt converge`).
    #[arg(long, value_enum, default_value_t = Strategy::Mis)]
    pub strategy: Strategy,
    /// Acceleration-structure build quality.
    #[arg(long, value_enum, default_value_t = Quality::Medium)]
    pub embree_quality: Quality,
    /// Embree's robust (watertight, slower) traversal; the bvh backend is always watertight.
    #[arg(long)]
    pub robust: bool,
    /// Where the parsed geometry of OBJ files of 4 MiB or more is cached, one entry per OBJ
    /// path, used only while the OBJ and its MTLs are unchanged (a content hash); `none` parses
    /// every time [default: $XDG_CACHE_HOME/fastpt, else ~/.cache/fastpt].
    #[arg(long, value_name = "DIR")]
    pub scene_cache: Option<PathBuf>,
    /// The scene cache's size limit, in MiB: writing an entry removes the least recently used
    /// others until the entries fit, and an entry larger than the limit is not kept.
    #[arg(long, value_name = "MIB", default_value_t = scene::SceneCache::DEFAULT_MAX_BYTES >> 20)]
    pub scene_cache_limit: u64,
    /// Print the version (with --verbose, also the backends').
    #[arg(short = 'V', long)]
    pub version: bool,
    /// More detail in --version.
    #[arg(long)]
    pub verbose: bool,
}

fn parse_numbers<const N: usize>(s: &str) -> Result<[f32; N], String> {
    let values: Vec<f32> = s.split(',').map(|v| v.trim().parse::<f32>().map_err(|_| format!("`{v}` is not a number"))).collect::<Result<_, _>>()?;
    let array: [f32; N] = values.try_into().map_err(|_| format!("expected {N} comma-separated numbers"))?;
    if array.iter().all(|v| v.is_finite()) {
        Ok(array)
    } else {
        Err("numbers must be finite".into())
    }
}

fn parse_vec3(s: &str) -> Result<Vec3A, String> {
    parse_numbers::<3>(s).map(Vec3A::from)
}

fn parse_radiance(s: &str) -> Result<Vec3A, String> {
    let radiance = parse_vec3(s)?;
    if radiance.min_element() < 0.0 {
        Err("radiance must be non-negative".into())
    } else {
        Ok(radiance)
    }
}

fn parse_positive<T: std::str::FromStr + PartialOrd + Default + Copy + Into<f64>>(s: &str) -> Result<T, String> {
    match s.trim().parse::<T>() {
        Ok(v) if v > T::default() && v.into().is_finite() => Ok(v),
        _ => Err(format!("`{s}` is not a positive number")),
    }
}

/// The `--aov` list.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AovList(pub Vec<Aov>);

pub(crate) fn parse_aovs(s: &str) -> Result<AovList, String> {
    if s.trim() == "none" {
        return Ok(AovList(Vec::new()));
    }
    let mut aovs = Vec::new();
    for name in s.split(',') {
        let aov = <Aov as clap::ValueEnum>::from_str(name.trim(), false)
            .map_err(|_| format!("unknown AOV `{name}`: use variance, spp, albedo, normal, depth or none"))?;
        if !aovs.contains(&aov) {
            aovs.push(aov);
        }
    }
    Ok(AovList(aovs))
}

fn parse_finite(s: &str) -> Result<f32, String> {
    parse_numbers::<1>(s).map(|[v]| v)
}

fn parse_fov(s: &str) -> Result<f32, String> {
    let fov = parse_finite(s)?;
    if fov > 0.0 && fov < 180.0 {
        Ok(fov)
    } else {
        Err("the field of view must be in (0, 180) degrees".into())
    }
}

fn parse_point_light(s: &str) -> Result<PointLight, String> {
    let (position, intensity) = s.split_once(':').ok_or("expected x,y,z:r,g,b")?;
    let intensity = parse_numbers::<3>(intensity)?;
    if intensity.iter().any(|&i| i < 0.0) {
        return Err("intensity must be non-negative".into());
    }
    Ok(PointLight { position: parse_numbers::<3>(position)?, intensity })
}

fn parse_spot_light(s: &str) -> Result<SpotLight, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let [position, look_at, intensity, cone] = parts[..] else {
        return Err("expected x,y,z:tx,ty,tz:r,g,b:angle[,delta]".into());
    };
    let (cone_angle, cone_delta) = match cone.split_once(',') {
        Some((a, d)) => (parse_finite(a)?, parse_finite(d)?),
        None => (parse_finite(cone)?, scene::default_cone_delta()),
    };
    let light = SpotLight {
        position: parse_numbers::<3>(position)?,
        look_at: parse_numbers::<3>(look_at)?,
        intensity: parse_numbers::<3>(intensity)?,
        cone_angle,
        cone_delta,
    };
    light.validated().ok_or_else(|| "needs position ≠ target, 0 ≤ delta ≤ angle < 180 and intensity ≥ 0".into())
}

fn parse_dir_light(s: &str) -> Result<DirLight, String> {
    let (direction, irradiance) = s.split_once(':').ok_or("expected dx,dy,dz:r,g,b")?;
    let light = DirLight { direction: parse_numbers::<3>(direction)?, irradiance: parse_numbers::<3>(irradiance)? };
    light.validated().ok_or_else(|| "needs a non-zero direction and irradiance ≥ 0".into())
}

/// Everything a render needs, resolved from flags, the scene file and defaults.
pub struct Job {
    pub scene: Scene,
    pub camera: Camera,
    pub settings: RenderSettings,
    pub aovs: Vec<Aov>,
    /// `--denoise`, with its quality.
    pub denoise: Option<crate::denoise::DenoiseQuality>,
    /// Every file the scene was read from, with its hash (`SceneDesc::sources`).
    pub sources: Vec<crate::scene::Source>,
}

/// Resolves the settings and compiles the scene; warnings go to stderr.
pub fn prepare(options: &Options, desc: &SceneDesc) -> Result<Job, Error> {
    let file = &desc.file;
    let render = &file.render;
    let time = options.time.or(render.time);
    let adaptive = options.target_error.or(render.target_error).map(|target_error| Adaptive {
        target_error,
        error_floor: options.error_floor.or(render.error_floor).unwrap_or(adaptive::DEFAULT_ERROR_FLOOR),
        min_spp: options.min_spp.or(render.min_spp).unwrap_or(adaptive::DEFAULT_MIN_SPP),
    });
    let preset = options.quality.or(render.quality).map(crate::preset::Quality::preset);
    let default_spp = match (&adaptive, time) {
        (Some(_), _) => 4096,
        (None, Some(_)) => u32::MAX,
        (None, None) => preset.map_or(16, |p| p.spp),
    };
    let mut settings = RenderSettings {
        spp: options.spp.or(render.spp).unwrap_or(default_spp),
        max_depth: options.max_depth.or(render.max_depth).unwrap_or(8),
        rr_depth: options.rr_depth.or(render.rr_depth).unwrap_or(3),
        seed: options.seed.or(render.seed).unwrap_or(0),
        strategy: options.strategy,
        sampler: options.sampler.or(render.sampler).or(preset.map(|p| p.sampler)).unwrap_or_default(),
        threads: options.threads.map(|t| t as usize),
        time,
        adaptive,
        features: false,
        pass_seconds: None,
    };
    if settings.spp == 0 {
        return Err(Error::msg("spp must be at least 1"));
    }
    if let Some(a) = &settings.adaptive {
        let valid = |v: f32| v.is_finite() && v > 0.0;
        if !valid(a.target_error) || !valid(a.error_floor) || a.min_spp < 8 {
            return Err(Error::msg("target-error and error-floor must be positive and min-spp at least 8"));
        }
        if a.min_spp > settings.spp {
            return Err(Error::msg(format!("min-spp ({}) is more than spp ({})", a.min_spp, settings.spp)));
        }
    }
    if settings.time.is_some_and(|t| !(t.is_finite() && t > 0.0)) {
        return Err(Error::msg("time must be a positive number of seconds"));
    }
    let aovs = options.aov.clone().map_or_else(|| vec![Aov::Variance, Aov::Spp], |list| list.0);
    let denoise =
        (options.denoise || render.denoise.unwrap_or(false)).then(|| options.denoise_quality.or(render.denoise_quality).unwrap_or_default());
    if denoise.is_some() {
        crate::denoise::available()?;
    }
    settings.features = aovs.iter().any(|a| a.is_feature()) || denoise.is_some();
    let light_select = options.light_select.or(render.light_select).unwrap_or_default();
    let extra = ExtraLights {
        point_lights: [&file.point_light[..], &options.point_light[..]].concat(),
        spot_lights: [&file.spot_light[..], &options.spot_light[..]].concat(),
        dir_lights: [&file.dir_light[..], &options.dir_light[..]].concat(),
        environment: options.environment.or(file.environment.map(Vec3A::from)),
    };
    let (width, height) = (options.width.or(render.width).unwrap_or(512), options.height.or(render.height).unwrap_or(512));
    // Checked before anything is allocated per pixel.
    if width as u64 * height as u64 > MAX_PIXELS {
        let source = source_of(options.width.is_some() || options.height.is_some(), "--width, --height", desc);
        return Err(Error::msg(format!("{source}: {width}x{height} is more than the limit of {MAX_PIXELS} (2^25) pixels")));
    }
    if let (Some(quality), Some(time)) = (denoise, settings.time.as_mut()) {
        let left = *time - crate::denoise::estimated_seconds(quality, width as f64 * height as f64 / 1e6);
        if left <= 0.0 {
            return Err(Error::msg(format!("time ({time} s) does not cover denoising ({:.2} s estimated)", *time - left)));
        }
        *time = left;
    }
    let scene = Scene::compile(desc, &extra, light_select);
    if scene.triangles.is_empty() {
        return Err(Error::at(&desc.obj_path, "every triangle has zero area"));
    }
    let cam = &file.camera;
    let fov = options.fov.or(cam.fov).unwrap_or(40.0);
    let framed = frame_bounds(scene.bounds.0, scene.bounds.1, fov, width as f32 / height as f32);
    let desc_camera = CameraDesc {
        eye: options.eye.or(cam.eye.map(Vec3A::from)).unwrap_or(framed.eye),
        look_at: options.look_at.or(cam.look_at.map(Vec3A::from)).unwrap_or(framed.look_at),
        up: options.up.or(cam.up.map(Vec3A::from)).unwrap_or(Vec3A::Y),
        fov,
    };
    let camera = Camera::new(&desc_camera, width, height).ok_or_else(|| {
        let source = source_of(options.eye.is_some() || options.look_at.is_some() || options.up.is_some(), "--eye, --look-at, --up", desc);
        Error::msg(format!("{source}: degenerate camera: the eye is on the look-at point or up is parallel to the view"))
    })?;
    // Only now, so that an error is the only line bad input prints.
    let obj = desc.obj_path.display();
    if scene.skipped_triangles > 0 {
        eprintln!("fastpt: warning: {obj}: skipped {} zero-area triangles", scene.skipped_triangles);
    }
    if scene.duplicate_triangles > 0 {
        eprintln!("fastpt: warning: {obj}: skipped {} duplicate triangles (the same corners as an earlier one)", scene.duplicate_triangles);
    }
    if let Some(warning) = scene.precision_warning(desc_camera.eye) {
        eprintln!("fastpt: warning: {obj}: {warning}");
    }
    for m in &desc.materials {
        let unread = crate::material::unread_textures(&m.mtl);
        if !unread.is_empty() {
            eprintln!("fastpt: warning: {obj}: material `{}`: {} not read (fastpt reads only map_Kd)", m.mtl.name, unread.join(", "));
        }
    }
    if scene.default_environment {
        eprintln!("fastpt: note: {obj}: the scene has no light; using a uniform white environment");
    }
    Ok(Job { scene, camera, settings, aovs, denoise, sources: desc.sources.clone() })
}

/// The most pixels an image may have (8K UHD fits): a render takes about 950 bytes per pixel.
pub const MAX_PIXELS: u64 = 1 << 25;

/// What to blame for a bad setting: the flags if any was given, else the scene file.
fn source_of(from_flags: bool, flags: &str, desc: &SceneDesc) -> String {
    match &desc.file_path {
        Some(path) if !from_flags => path.display().to_string(),
        _ => flags.to_string(),
    }
}

/// The end-of-render line: size, samples, passes and rates.
pub fn summary(film: &Film, stats: &RenderStats) -> String {
    let (lo, hi) = film.spp.iter().fold((u32::MAX, 0), |(lo, hi), &n| (lo.min(n), hi.max(n)));
    let spp = if lo == hi { format!("{hi} spp") } else { format!("{lo}-{hi} spp (mean {:.1})", stats.samples as f64 / film.spp.len() as f64) };
    format!(
        "{}x{}, {spp}, {} passes, {:.2} Msamples/s, {:.2} Mrays/s, {} non-finite",
        film.width,
        film.height,
        stats.passes,
        stats.samples as f64 / stats.seconds / 1e6,
        stats.rays as f64 / stats.seconds / 1e6,
        stats.non_finite
    )
}

/// Every backend this build has, one line each.
fn backend_versions() -> Vec<String> {
    vec![
        "bvh: obvhs CWBVH with watertight triangle tests".to_string(),
        #[cfg(feature = "embree")]
        accel::embree::version_info().map_or_else(|e| format!("embree: unavailable ({e})"), |info| format!("embree: {info}")),
    ]
}

impl Options {
    /// The first flag set of those that only a render uses (its image and its state), which
    /// `fastpt bench` and `fastpt converge` would otherwise silently ignore.
    pub fn render_only_flag(&self) -> Option<&'static str> {
        [
            ("-o/--output", self.output.is_some()),
            ("--samples", self.samples.is_some()),
            ("--state", self.state.is_some()),
            ("--resume", self.resume.is_some()),
            ("--checkpoint", self.checkpoint.is_some()),
        ]
        .into_iter()
        .find_map(|(flag, set)| set.then_some(flag))
    }
}

/// Seconds spent loading (parsing and compiling) the scene and building its backend.
struct Setup {
    load: f64,
    /// Whether the load took its meshes from the scene cache.
    cache_hit: bool,
    build: f64,
}

/// The scene cache `--scene-cache` names: `None` for `none`, or when no cache directory is known.
pub fn scene_cache(options: &Options) -> Option<scene::SceneCache> {
    let dir = match &options.scene_cache {
        Some(dir) if dir.as_os_str() == "none" => None,
        Some(dir) => Some(dir.clone()),
        None => scene::SceneCache::default_dir(),
    };
    let max_bytes = options.scene_cache_limit.saturating_mul(1 << 20);
    dir.map(|dir| scene::SceneCache { dir, min_bytes: scene::SceneCache::DEFAULT_MIN_BYTES, max_bytes })
}

/// `scene::load_cached` with `options`' cache; a cache that cannot be written is a warning.
pub fn load_scene(options: &Options, path: &Path) -> Result<(scene::SceneDesc, bool), Error> {
    let (desc, cache_use) = scene::load_cached(path, scene_cache(options).as_ref())?;
    if let scene::CacheUse::WriteFailed(problem) = &cache_use {
        eprintln!("fastpt: warning: cannot write the scene cache: {problem}");
    }
    Ok((desc, cache_use == scene::CacheUse::Hit))
}

fn load_job(options: &Options) -> Result<(Job, Box<dyn accel::Backend>, Setup), Error> {
    let scene_path = options.scene.as_ref().ok_or_else(|| Error::msg("no scene given"))?;
    options.backend.check()?;
    let load_start = Instant::now();
    let (desc, cache_hit) = load_scene(options, scene_path)?;
    let job = prepare(options, &desc)?;
    // The compiled scene has what rendering needs; the backend's build is the peak of memory.
    drop(desc);
    let load = load_start.elapsed().as_secs_f64();
    let build_options = BuildOptions { robust: options.robust, quality: options.embree_quality };
    let build_start = Instant::now();
    let backend = accel::build(options.backend, &job.scene.mesh(), build_options)?;
    Ok((job, backend, Setup { load, cache_hit, build: build_start.elapsed().as_secs_f64() }))
}

fn bench(options: &Options, rays: u32, rounds: u32) -> Result<(), Error> {
    use crate::accel::Coherence;
    use crate::bench::*;
    if let Some(flag) = options.render_only_flag() {
        return Err(Error::msg(format!("{flag} does not apply to `fastpt bench`, which writes no image or state")));
    }
    let (job, backend, setup) = load_job(options)?;
    let build_seconds = setup.build;
    let pool = integrator::thread_pool(options.threads.map(|t| t as usize))?;
    println!("fastpt {} bench: {}", env!("CARGO_PKG_VERSION"), backend.describe());
    println!(
        "scene {}: {} triangles, build {build_seconds:.3} s, {} threads",
        options.scene.as_ref().map_or(String::new(), |p| p.display().to_string()),
        job.scene.triangles.len(),
        pool.current_num_threads()
    );
    let rounds = rounds as usize;
    let b = backend.as_ref();
    let (incoherent, camera) = (incoherent_rays(&job.scene, rays as usize, 1), camera_rays(&job.camera));
    let hits = pool.install(|| intersect_all(b, &incoherent, Coherence::Incoherent));
    let shadows = shadow_segments(&incoherent, &hits);
    let rate = |n: usize, s: f64| n as f64 / s / 1e6;
    let t = pool.install(|| median_seconds(rounds, || drop(intersect_all(b, &incoherent, Coherence::Incoherent))));
    println!("closest hit, incoherent: {:8.2} Mrays/s", rate(incoherent.len(), t));
    let t = pool.install(|| median_seconds(rounds, || drop(occluded_all(b, &shadows))));
    println!("occlusion, incoherent:   {:8.2} Mrays/s", rate(shadows.len(), t));
    let t = pool.install(|| median_seconds(rounds, || drop(intersect_all(b, &camera, Coherence::Coherent))));
    println!("closest hit, camera:     {:8.2} Mrays/s", rate(camera.len(), t));
    let mut last = None;
    let t = median_seconds(rounds, || last = Some(integrator::render(&job.scene, &job.camera, b, &job.settings, &|_| {})));
    let (film, stats) = last.expect("at least one round")?;
    println!("render: {} (median of {rounds}: {t:.3} s)", summary(&film, &stats));
    Ok(())
}

fn run(options: &Options) -> Result<(), Error> {
    if options.version {
        println!("fastpt {}", env!("CARGO_PKG_VERSION"));
        if options.verbose {
            // Render states carry it: parts from builds whose ids differ never merge.
            println!("build {}", env!("FASTPT_BUILD_ID"));
            for line in backend_versions() {
                println!("{line}");
            }
        }
        return Ok(());
    }
    let scene_path = options.scene.as_ref().ok_or_else(|| Error::msg("no scene given"))?;
    // A shard's product is its state; it writes an image only when asked to.
    let output = match (&options.output, &options.samples) {
        (Some(output), _) => Some(output.clone()),
        (None, None) => Some(PathBuf::from(scene_path.file_stem().unwrap_or_default()).with_extension("exr")),
        (None, Some(_)) => None,
    };
    if let Some(output) = &output {
        film::check_writable(output)?;
    }
    let (mut job, backend, setup) = load_job(options)?;
    crate::heap::keep_freed_memory();
    let plan = crate::shard::plan(options, &mut job)?;
    let pixels = job.camera.width as u64 * job.camera.height as u64;
    let bar = progress::Bar::new(&job.settings, pixels, !options.quiet && std::io::stderr().is_terminal());
    let (mut film, stats) = match plan {
        Some(plan) => crate::shard::render(plan, &job, backend.as_ref(), &|event| bar.update(event))?,
        None => integrator::render(&job.scene, &job.camera, backend.as_ref(), &job.settings, &|event| bar.update(event))?,
    };
    bar.finish();
    let denoise = match job.denoise {
        Some(quality) => {
            let start = Instant::now();
            let denoised = crate::denoise::denoise(&film, quality)?;
            film.noisy = Some(std::mem::replace(&mut film.mean, denoised));
            format!(", denoise {:.3} s", start.elapsed().as_secs_f64())
        }
        None => String::new(),
    };
    if let Some(output) = &output {
        film::write(&film, output, options.exposure, &job.aovs)?;
    }
    println!(
        "{} (load {:.3} s{}, build {:.3} s, render {:.3} s{denoise}, {})",
        summary(&film, &stats),
        setup.load,
        if setup.cache_hit { " from the scene cache" } else { "" },
        setup.build,
        stats.seconds,
        backend.describe()
    );
    Ok(())
}

/// clap's message on one line: its first paragraph says what is wrong (a missing argument's
/// name is on the paragraph's second line); usage and tips follow.
pub fn clap_message(e: &clap::Error) -> String {
    let text = e.to_string();
    let paragraph: Vec<&str> = text.lines().take_while(|l| !l.trim().is_empty()).map(str::trim).collect();
    let message = paragraph.join(" ");
    let message = message.trim_start_matches("error: ");
    if message.is_empty() {
        "bad arguments".to_string()
    } else {
        message.to_string()
    }
}

/// Runs the command line; returns the process exit code (2 for any error).
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(o) => o,
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return 0;
        }
        Err(e) => {
            eprintln!("fastpt: error: {}", clap_message(&e));
            return 2;
        }
    };
    let result = match &cli.command {
        Some(Command::Bench { rays, rounds, render }) => bench(render, *rays, *rounds),
        Some(Command::Compare(args)) => return crate::compare::main(args),
        Some(Command::Converge(args)) => return crate::converge::main(args),
        Some(Command::Merge(args)) => crate::merge::run(args),
        None => run(&cli.render),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("fastpt: error: {e}");
            2
        }
    }
}
