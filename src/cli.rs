//! The command line. Flags share their names with the scene file's keys and the settings'
//! fields; a flag overrides the scene file, which overrides the built-in default.

use crate::accel::{self, BackendKind, BuildOptions, Quality};
use crate::camera::{frame_bounds, Camera, CameraDesc};
use crate::error::Error;
use crate::film;
use crate::integrator::{self, RenderSettings, RenderStats, Strategy};
use crate::light::LightSelect;
use crate::sampler::Sampler;
use crate::scene::{self, DirLight, ExtraLights, PointLight, Scene, SceneDesc, SpotLight};
use clap::Parser;
use glam::Vec3A;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser, Debug, Clone)]
#[command(
    name = "fastpt",
    about = "A physically based CPU path tracer for OBJ+MTL scenes",
    disable_version_flag = true,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    #[command(flatten)]
    pub render: Options,
}

#[derive(clap::Subcommand, Debug, Clone)]
pub enum Command {
    /// Measure ray and sample throughput on a scene (same flags as a render, plus these).
    Bench {
        /// Rays per query kind.
        #[arg(long, default_value_t = 1 << 20)]
        rays: usize,
        /// Timed rounds per measurement; the median is reported.
        #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
        rounds: u32,
        #[command(flatten)]
        render: Options,
    },
}

#[derive(clap::Args, Debug, Clone)]
pub struct Options {
    /// The scene: an OBJ (a `<name>.toml` beside it is read too), or a `.toml` naming its OBJ.
    #[arg(required_unless_present = "version")]
    pub scene: Option<PathBuf>,
    /// Output image: `.exr` (linear float RGB) or `.png` (sRGB 8-bit). Default `<scene>.exr`.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Ray-tracing backend.
    #[arg(long, value_enum, default_value_t = BackendKind::DEFAULT)]
    pub backend: BackendKind,
    /// Samples per pixel [default: 16].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub spp: Option<u32>,
    /// Scattering vertices per path, each with a light sample: 0 = emitted only, 1 = direct [default: 8].
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// First vertex at which Russian roulette may end a path [default: 3].
    #[arg(long)]
    pub rr_depth: Option<u32>,
    /// How light sampling picks a light [default: power].
    #[arg(long, value_enum)]
    pub light_select: Option<LightSelect>,
    /// Where the random numbers come from [default: independent].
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
    #[arg(long, value_parser = parse_vec3)]
    pub environment: Option<Vec3A>,
    /// Random seed; the image is a pure function of scene, settings and seed [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads [default: all cores].
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// PNG only: scale radiance by 2^EXPOSURE before encoding.
    #[arg(long, default_value_t = 0.0, value_parser = parse_finite)]
    pub exposure: f32,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Direct-light estimator (for testing that all three agree).
    #[arg(long, value_enum, default_value_t = Strategy::Mis, hide = true)]
    pub strategy: Strategy,
    /// Acceleration-structure build quality.
    #[arg(long, value_enum, default_value_t = Quality::Medium)]
    pub embree_quality: Quality,
    /// Embree's robust (watertight, slower) traversal; the bvh backend is always watertight.
    #[arg(long)]
    pub robust: bool,
    /// Print the version (with --verbose, also the backends').
    #[arg(short = 'V', long)]
    pub version: bool,
    /// More detail in --version.
    #[arg(long)]
    pub verbose: bool,
}

fn parse_numbers<const N: usize>(s: &str) -> Result<[f32; N], String> {
    let values: Vec<f32> = s
        .split(',')
        .map(|v| v.trim().parse::<f32>().map_err(|_| format!("`{v}` is not a number")))
        .collect::<Result<_, _>>()?;
    let array: [f32; N] = values.try_into().map_err(|_| format!("expected {N} comma-separated numbers"))?;
    if array.iter().all(|v| v.is_finite()) { Ok(array) } else { Err("numbers must be finite".into()) }
}

fn parse_vec3(s: &str) -> Result<Vec3A, String> {
    parse_numbers::<3>(s).map(Vec3A::from)
}

fn parse_finite(s: &str) -> Result<f32, String> {
    parse_numbers::<1>(s).map(|[v]| v)
}

fn parse_fov(s: &str) -> Result<f32, String> {
    let fov = parse_finite(s)?;
    if fov > 0.0 && fov < 180.0 { Ok(fov) } else { Err("the field of view must be in (0, 180) degrees".into()) }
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
}

/// Resolves the settings and compiles the scene; warnings go to stderr.
pub fn prepare(options: &Options, desc: &SceneDesc) -> Result<Job, Error> {
    let file = &desc.file;
    let render = &file.render;
    let settings = RenderSettings {
        spp: options.spp.or(render.spp).unwrap_or(16),
        max_depth: options.max_depth.or(render.max_depth).unwrap_or(8),
        rr_depth: options.rr_depth.or(render.rr_depth).unwrap_or(3),
        seed: options.seed.or(render.seed).unwrap_or(0),
        strategy: options.strategy,
        sampler: options.sampler.or(render.sampler).unwrap_or_default(),
        threads: options.threads.map(|t| t as usize),
    };
    if settings.spp == 0 {
        return Err(Error::msg("spp must be at least 1"));
    }
    let light_select = options.light_select.or(render.light_select).unwrap_or_default();
    let extra = ExtraLights {
        point_lights: [&file.point_light[..], &options.point_light[..]].concat(),
        spot_lights: [&file.spot_light[..], &options.spot_light[..]].concat(),
        dir_lights: [&file.dir_light[..], &options.dir_light[..]].concat(),
        environment: options.environment.or(file.environment.map(Vec3A::from)),
    };
    let scene = Scene::compile(desc, &extra, light_select);
    let obj = desc.obj_path.display();
    if scene.triangles.is_empty() {
        return Err(Error::at(&desc.obj_path, "every triangle has zero area"));
    }
    if scene.skipped_triangles > 0 {
        eprintln!("fastpt: warning: {obj}: skipped {} zero-area triangles", scene.skipped_triangles);
    }
    if scene.default_environment {
        eprintln!("fastpt: note: {obj}: the scene has no light; using a uniform white environment");
    }
    let (width, height) = (options.width.or(render.width).unwrap_or(512), options.height.or(render.height).unwrap_or(512));
    let cam = &file.camera;
    let fov = options.fov.or(cam.fov).unwrap_or(40.0);
    let framed = frame_bounds(scene.bounds.0, scene.bounds.1, fov, width as f32 / height as f32);
    let desc_camera = CameraDesc {
        eye: options.eye.or(cam.eye.map(Vec3A::from)).unwrap_or(framed.eye),
        look_at: options.look_at.or(cam.look_at.map(Vec3A::from)).unwrap_or(framed.look_at),
        up: options.up.or(cam.up.map(Vec3A::from)).unwrap_or(Vec3A::Y),
        fov,
    };
    let camera = Camera::new(&desc_camera, width, height)
        .ok_or_else(|| Error::msg("degenerate camera: the eye is on the look-at point or up is parallel to the view"))?;
    Ok(Job { scene, camera, settings })
}

pub fn summary(camera: &Camera, spp: u32, stats: &RenderStats) -> String {
    format!(
        "{}x{}, {} spp, {:.3} s, {:.2} Msamples/s, {:.2} Mrays/s, {} non-finite",
        camera.width,
        camera.height,
        spp,
        stats.seconds,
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

fn load_job(options: &Options) -> Result<(Job, Box<dyn accel::Backend>, f64), Error> {
    let scene_path = options.scene.as_ref().ok_or_else(|| Error::msg("no scene given"))?;
    let desc = scene::load(scene_path)?;
    let job = prepare(options, &desc)?;
    let build_options = BuildOptions { robust: options.robust, quality: options.embree_quality };
    let build_start = Instant::now();
    let backend = accel::build(options.backend, &job.scene.mesh(), build_options)?;
    Ok((job, backend, build_start.elapsed().as_secs_f64()))
}

fn bench(options: &Options, rays: usize, rounds: u32) -> Result<(), Error> {
    use crate::bench::*;
    use crate::accel::Coherence;
    let (job, backend, build_seconds) = load_job(options)?;
    let pool = integrator::thread_pool(options.threads.map(|t| t as usize))?;
    println!("fastpt {} bench: {}", env!("CARGO_PKG_VERSION"), backend.describe());
    println!("scene {}: {} triangles, build {build_seconds:.3} s, {} threads", options.scene.as_ref().map_or(String::new(), |p| p.display().to_string()), job.scene.triangles.len(), pool.current_num_threads());
    let rounds = rounds as usize;
    let b = backend.as_ref();
    let (incoherent, camera) = (incoherent_rays(&job.scene, rays, 1), camera_rays(&job.camera));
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
    let (_, stats) = last.expect("at least one round")?;
    println!("render: {} (median of {rounds}: {t:.3} s)", summary(&job.camera, job.settings.spp, &stats));
    Ok(())
}

fn run(options: &Options) -> Result<(), Error> {
    if options.version {
        println!("fastpt {}", env!("CARGO_PKG_VERSION"));
        if options.verbose {
            for line in backend_versions() {
                println!("{line}");
            }
        }
        return Ok(());
    }
    let scene_path = options.scene.as_ref().ok_or_else(|| Error::msg("no scene given"))?;
    let output = options.output.clone().unwrap_or_else(|| {
        PathBuf::from(scene_path.file_stem().unwrap_or_default()).with_extension("exr")
    });
    film::check_writable(&output)?;
    let (job, backend, build_seconds) = load_job(options)?;
    let total = job.camera.width as u64 * job.camera.height as u64 * job.settings.spp as u64;
    let bar = if options.quiet || !std::io::stderr().is_terminal() {
        indicatif::ProgressBar::hidden()
    } else {
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {percent:>3}% {human_pos}/{human_len} samples, {per_sec}, ETA {eta}")
                .expect("a valid progress template"),
        );
        bar
    };
    let (film, stats) = integrator::render(&job.scene, &job.camera, backend.as_ref(), &job.settings, &|n| bar.inc(n))?;
    bar.finish_and_clear();
    film::write(&film, &output, options.exposure)?;
    println!("{} (build {:.3} s, {})", summary(&job.camera, job.settings.spp, &stats), build_seconds, backend.describe());
    Ok(())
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
            // clap's message is several lines; the first says what is wrong.
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("bad arguments").trim_start_matches("error: ");
            eprintln!("fastpt: error: {first}");
            return 2;
        }
    };
    let result = match &cli.command {
        Some(Command::Bench { rays, rounds, render }) => bench(render, *rays, *rounds),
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
