//! Renders in parts: a shard of the samples (`--samples A..B`), a render state written at
//! the end and at checkpoints (`--state`, `--checkpoint`), and a render continued from a
//! state (`--resume`). Sample i of a pixel draws the random numbers it draws in a full
//! render, and the film's sums are exact, so parts add up to the full render bit for bit.

use crate::accel::Backend;
use crate::cli::{Job, Options};
use crate::error::Error;
use crate::film::{Accumulator, Film};
use crate::integrator::{self, Progress, RenderStats};
use crate::state::{self, Header, ImageHash};
use std::ops::{ControlFlow, Range};
use std::path::PathBuf;
use std::time::Instant;

/// `--samples A..B`: sample indices A to B − 1.
pub fn parse_samples(s: &str) -> Result<Range<u32>, String> {
    let (a, b) = s.split_once("..").ok_or_else(|| format!("`{s}` is not a range A..B"))?;
    let number = |v: &str| v.trim().parse::<u32>().map_err(|_| format!("`{v}` in `{s}` is not a sample index"));
    let (a, b) = (number(a)?, number(b)?);
    if a < b {
        Ok(a..b)
    } else {
        Err(format!("`{s}` is empty: A..B needs A < B"))
    }
}

/// How a render in parts runs: where its samples start and end, what it writes and when.
pub struct Plan {
    /// The state the render starts from: empty at the shard's first sample, or resumed.
    film: Accumulator,
    /// The header every state this render writes has, but for its sample range.
    header: Header,
    state: Option<PathBuf>,
    checkpoint: Option<f64>,
}

/// The image hash of `job`: fastpt's build (`FASTPT_BUILD_ID`, from build.rs), the contents
/// of its scene files and everything the options set
/// that changes the image, except the size and seed (which states keep apart, so a mismatch
/// can be named) and the sample counts, threads and outputs (which do not change it).
pub fn image_hash(options: &Options, job: &Job) -> u128 {
    let mut hash = ImageHash::new();
    hash.update(env!("FASTPT_BUILD_ID").as_bytes());
    hash.update_sources(&job.sources);
    let s = &job.settings;
    let settings = format!(
        "{:?}",
        (s.max_depth, s.rr_depth, s.strategy, s.sampler, options.light_select, options.backend, options.embree_quality, options.robust)
    );
    let lights = format!("{:?}", (&options.point_light, &options.spot_light, &options.dir_light, options.environment));
    for part in [format!("{:?}", job.camera), settings, lights] {
        hash.update(part.as_bytes());
    }
    hash.finish()
}

/// The plan for `options`, or `None` for an ordinary render. Sets `job.settings.spp` to the
/// samples this render adds to each pixel's state.
pub fn plan(options: &Options, job: &mut Job) -> Result<Option<Plan>, Error> {
    if options.samples.is_none() && options.state.is_none() && options.resume.is_none() && options.checkpoint.is_none() {
        return Ok(None);
    }
    let flag = if options.samples.is_some() {
        "--samples"
    } else if options.resume.is_some() {
        "--resume"
    } else {
        "--state"
    };
    if options.checkpoint.is_some() && options.state.is_none() {
        return Err(Error::msg("--checkpoint needs --state FILE to write its checkpoints to"));
    }
    if options.samples.is_some() && options.state.is_none() {
        return Err(Error::msg("--samples needs --state FILE: a shard is merged from its state by `fastpt merge`"));
    }
    if job.settings.adaptive.is_some() {
        return Err(Error::msg(format!(
            "{flag} renders every pixel uniformly: it cannot be combined with --target-error (a render state keeps no adaptive statistics)"
        )));
    }
    if job.settings.time.is_some() && (options.samples.is_some() || options.resume.is_some()) {
        return Err(Error::msg(format!("{flag} renders a fixed sample range: it cannot be combined with --time")));
    }
    if job.settings.features {
        return Err(Error::msg(format!("{flag} keeps radiance only: it cannot be combined with the albedo, normal or depth layers or --denoise")));
    }
    if let Some(state) = &options.state {
        crate::film::check_creatable(state)?;
    }
    let (w, h) = (job.camera.width, job.camera.height);
    let exponent = job.scene.lights.sum_exponent();
    let header = Header { width: w, height: h, samples: 0..0, seed: job.settings.seed, hash: image_hash(options, job), exponent };
    let film = match (&options.samples, &options.resume) {
        (Some(samples), _) => {
            job.settings.spp = samples.len() as u32;
            starting_at(w, h, samples.start, exponent)
        }
        (None, Some(path)) => {
            let (found, film) = state::read(path)?;
            let mismatch = |problem: String| Err(Error::at(path, format!("cannot be resumed here: {problem}")));
            if (found.width, found.height) != (w, h) {
                return mismatch(format!("its image is {}x{}, this render's {w}x{h}", found.width, found.height));
            }
            if found.seed != header.seed {
                return mismatch(format!("its seed is {}, this render's {}", found.seed, header.seed));
            }
            if found.hash != header.hash {
                return mismatch(format!(
                    "it was rendered from other scene files or settings, or by another fastpt build (image hash {:032x}, here {:032x})",
                    found.hash, header.hash
                ));
            }
            let end = job.settings.spp;
            if end < found.samples.end {
                return mismatch(format!("it holds samples {}..{}, past --spp {end}", found.samples.start, found.samples.end));
            }
            job.settings.spp = end - found.samples.start;
            film
        }
        (None, None) => starting_at(w, h, 0, exponent),
    };
    job.settings.pass_seconds = options.checkpoint;
    Ok(Some(Plan { film, header, state: options.state.clone(), checkpoint: options.checkpoint }))
}

fn starting_at(width: u32, height: u32, first: u32, exponent: i32) -> Accumulator {
    let mut film = Accumulator::new(width, height).with_exponent(exponent);
    film.pixels.iter_mut().for_each(|p| p.first = first);
    film
}

/// Writes `film`, whose pixels all hold the same samples, as a state.
fn write_state(path: &std::path::Path, header: &Header, film: &Accumulator) -> Result<(), Error> {
    let p = &film.pixels[0];
    let header = Header { samples: p.first..p.next_index(), ..header.clone() };
    state::write(path, &header, film)
}

/// Whether a checkpoint is due at `now`: `interval` seconds or more after the `last` one
/// was written (or the render started).
fn checkpoint_due(interval: f64, last: Instant, now: Instant) -> bool {
    now.saturating_duration_since(last).as_secs_f64() >= interval
}

/// Runs `plan`: renders its samples and writes its state at the end, and at every checkpoint.
pub fn render(plan: Plan, job: &Job, backend: &dyn Backend, progress: &(dyn Fn(Progress) + Sync)) -> Result<(Film, RenderStats), Error> {
    let Plan { film, header, state, checkpoint } = plan;
    let mut last = Instant::now();
    let mut failed = None;
    let mut observe = |_: &integrator::PassReport, film: &Accumulator| {
        if let (Some(path), Some(interval)) = (&state, checkpoint) {
            if checkpoint_due(interval, last, Instant::now()) {
                if let Err(e) = write_state(path, &header, film) {
                    failed = Some(e);
                    return ControlFlow::Break(());
                }
                last = Instant::now();
            }
        }
        ControlFlow::Continue(())
    };
    let (film, stats) = integrator::render_observed(&job.scene, &job.camera, backend, &job.settings, film, progress, &mut observe)?;
    if let Some(e) = failed {
        return Err(e);
    }
    if let Some(path) = &state {
        write_state(path, &header, &film)?;
    }
    Ok((film.film(), stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_ranges_parse_strictly() {
        assert_eq!(parse_samples("16..48"), Ok(16..48));
        assert_eq!(parse_samples(" 0 .. 5 "), Ok(0..5));
        for bad in ["16", "5..5", "6..5", "a..4", "-1..4", "0..4294967296"] {
            assert!(parse_samples(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_checkpoint_is_due_once_its_interval_has_passed() {
        let (start, second) = (Instant::now(), std::time::Duration::from_secs(1));
        assert!(!checkpoint_due(2.0, start, start), "at once");
        assert!(!checkpoint_due(2.0, start, start + second), "half way");
        assert!(checkpoint_due(2.0, start, start + 2 * second), "at the interval");
        assert!(checkpoint_due(2.0, start, start + 3 * second), "past it");
    }

    #[test]
    fn the_image_hash_is_of_the_bytes_loaded_not_of_the_files_later() {
        use clap::Parser;
        let dir = std::env::temp_dir().join(format!("fastpt-shard-hash-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (obj, mtl, toml) = (dir.join("s.obj"), dir.join("s.mtl"), dir.join("s.toml"));
        std::fs::write(&obj, "mtllib s.mtl\nusemtl w\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        std::fs::write(&mtl, "newmtl w\nKd 0.5 0.5 0.5\n").unwrap();
        std::fs::write(&toml, "[camera]\neye = [0.2, 0.2, 2]\nlook-at = [0.2, 0.2, 0]\n").unwrap();
        let options = crate::cli::Cli::try_parse_from(["fastpt", obj.to_str().unwrap(), "--width", "8", "--height", "8"]).unwrap().render;
        let hash = |desc: &crate::scene::SceneDesc| image_hash(&options, &crate::cli::prepare(&options, desc).unwrap());
        let loaded = crate::scene::load(&obj).unwrap();
        let before = hash(&loaded);
        for (file, appended) in [(&obj, "# edited\n"), (&mtl, "# edited\n"), (&toml, "# edited\n")] {
            let text = std::fs::read_to_string(file).unwrap();
            std::fs::write(file, text.clone() + appended).unwrap();
            assert_eq!(hash(&loaded), before, "{}: the loaded scene's hash changed with the file", file.display());
            assert_ne!(hash(&crate::scene::load(&obj).unwrap()), before, "{}: a load of the edited file has the old hash", file.display());
            std::fs::write(file, text).unwrap();
        }
        assert_eq!(hash(&crate::scene::load(&obj).unwrap()), before, "the files restored");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
