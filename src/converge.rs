//! `fastpt converge SCENE --reference REF.exr [flags]`: error against a reference as the
//! render goes on, one row per budget and variant, as a CSV, a log-log plot and efficiencies.

use crate::accel::{self, BuildOptions};
use crate::cli::{self, Cli, Options};
use crate::compare;
use crate::error::Error;
use crate::film::{self, Accumulator, Film};
use crate::integrator::{self, RenderSettings};
use crate::plot::{self, Curve, LogLog};
use crate::scene::SceneDesc;
use clap::{CommandFactory, FromArgMatches, Parser};
use glam::Vec3A;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

/// The subcommand as `fastpt` parses it: everything after `converge`, split by `parse` into
/// convergence flags (`Flags`) and render flags, which may come in any order.
#[derive(clap::Args, Debug, Clone)]
#[command(disable_help_flag = true)]
pub struct Args {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, value_name = "SCENE --reference REF.exr [FLAGS]")]
    pub args: Vec<String>,
}

const FLAGS_HELP: &str = "\
Every other flag is a render flag (see `fastpt --help`) and applies to every variant.
The CSV has one row per variant and budget:
  variant,budget,seconds,spp,rmse,relmse,relmse_trimmed,ssim
seconds is the cumulative render time (not loading or building), spp the mean per pixel,
ssim as `fastpt compare --help` defines it (NaN below 11x11);
for a --denoise variant, the image is the denoised one and seconds include its denoising.
Exit status: 0, or 2 on any error.";

/// The convergence flags.
#[derive(Parser, Debug, Clone)]
#[command(name = "fastpt converge", about = "Error against a reference as samples or time grow", after_help = FLAGS_HELP)]
pub struct Flags {
    /// Sample budgets, increasing and comma-separated; each is the spp the image has when its
    /// row is taken (for an adaptive variant, the per-pixel cap) [default: 1,2,4,…,256].
    #[arg(long, value_parser = parse_spp_list, conflicts_with = "times", value_name = "N,N,...")]
    pub spp: Option<List<u32>>,
    /// Time budgets in seconds of render time, increasing and comma-separated, instead of --spp.
    #[arg(long, value_parser = parse_times, value_name = "S,S,...")]
    pub times: Option<List<f64>>,
    /// The reference image (EXR; its main RGB layer), of the render's size.
    #[arg(long, value_name = "REF.exr", conflicts_with = "reference_spp")]
    pub reference: Option<PathBuf>,
    /// Render the reference first, with this spp, the base flags and seed + 1000, and write it
    /// to `<CSV stem>-reference.exr`.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..), value_name = "N")]
    pub reference_spp: Option<u32>,
    /// A variant NAME=FLAGS: render flags added after the base flags (later ones override);
    /// repeatable [default: one variant, `default`, with the base flags].
    #[arg(long, value_parser = parse_variant, value_name = "NAME=FLAGS")]
    pub variant: Vec<(String, String)>,
    /// The CSV file.
    #[arg(short, long, default_value = "converge.csv", value_name = "FILE.csv")]
    pub output: PathBuf,
    /// The plot of relMSE against seconds [default: the CSV path with .png].
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
    /// Report the time each variant takes to reach this relMSE [default: the largest final
    /// relMSE among the variants].
    #[arg(long, value_parser = parse_positive, value_name = "X")]
    pub at_relmse: Option<f64>,
}

fn parse_positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a positive number")),
    }
}

/// A list of budgets: one flag value, not one value per budget, as clap would take a `Vec`.
#[derive(Clone, Debug, PartialEq)]
pub struct List<T>(pub Vec<T>);

/// A comma-separated list, each item parsed by `item`, strictly increasing.
fn parse_increasing<T: PartialOrd + Copy>(s: &str, item: impl Fn(&str) -> Result<T, String>) -> Result<List<T>, String> {
    let list = s.split(',').map(|v| item(v.trim())).collect::<Result<Vec<T>, String>>()?;
    if list.windows(2).any(|w| w[1] <= w[0]) {
        return Err(format!("budgets must increase: `{s}`"));
    }
    Ok(List(list))
}

fn parse_spp_list(s: &str) -> Result<List<u32>, String> {
    parse_increasing(s, |v| match v.parse::<u32>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!("`{v}` is not a positive whole number of samples")),
    })
}

fn parse_times(s: &str) -> Result<List<f64>, String> {
    parse_increasing(s, parse_positive)
}

fn parse_variant(s: &str) -> Result<(String, String), String> {
    match s.split_once('=') {
        Some((name, flags)) if !name.trim().is_empty() && !name.contains(',') => Ok((name.trim().to_string(), flags.to_string())),
        _ => Err(format!("`{s}` is not NAME=FLAGS (a name without commas)")),
    }
}

/// The budgets: samples per pixel, or seconds of render time.
#[derive(Clone, Debug, PartialEq)]
pub enum Budgets {
    Spp(Vec<u32>),
    Seconds(Vec<f64>),
}

/// One measurement: a variant's image at one budget against the reference.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub variant: String,
    pub budget: f64,
    /// Cumulative render seconds.
    pub seconds: f64,
    /// Mean samples per pixel.
    pub spp: f64,
    pub rmse: f64,
    pub rel_mse: f64,
    pub rel_mse_trimmed: f64,
    /// `ssim::ssim` against the reference (NaN below its window size).
    pub ssim: f64,
}

pub const CSV_HEADER: &str = "variant,budget,seconds,spp,rmse,relmse,relmse_trimmed,ssim";

fn csv(rows: &[Row]) -> String {
    let mut out = format!("{CSV_HEADER}\n");
    for r in rows {
        out +=
            &format!("{},{},{:.6},{:.3},{:e},{:e},{:e},{:.6}\n", r.variant, r.budget, r.seconds, r.spp, r.rmse, r.rel_mse, r.rel_mse_trimmed, r.ssim);
    }
    out
}

/// The least-squares slope of ln y against ln x: −1 for an error ∝ 1/x.
pub fn log_log_slope(points: &[(f64, f64)]) -> f64 {
    let logs: Vec<(f64, f64)> = points.iter().map(|&(x, y)| (x.ln(), y.ln())).collect();
    let n = logs.len() as f64;
    let (mx, my) = (logs.iter().map(|p| p.0).sum::<f64>() / n, logs.iter().map(|p| p.1).sum::<f64>() / n);
    let sxy: f64 = logs.iter().map(|&(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = logs.iter().map(|&(x, _)| (x - mx) * (x - mx)).sum();
    sxy / sxx
}

/// When a curve of (seconds, error) first reaches an error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reach {
    /// Already at the first point, which took this long.
    ByFirst(f64),
    /// Between two points, at this many seconds (interpolated log-log).
    At(f64),
    NotReached,
}

/// The time at which `points` (in increasing time) first reach `target`, interpolating ln
/// seconds linearly in ln error between the two points around it, as a power law would.
pub fn time_to_reach(points: &[(f64, f64)], target: f64) -> Reach {
    match points.first() {
        None => return Reach::NotReached,
        Some(&(t, e)) if e <= target => return Reach::ByFirst(t),
        _ => {}
    }
    for w in points.windows(2) {
        let ((t0, e0), (t1, e1)) = (w[0], w[1]);
        if e1 <= target && e0 > target {
            let f = (target.ln() - e0.ln()) / (e1.ln() - e0.ln());
            return Reach::At((t0.ln() + f * (t1.ln() - t0.ln())).exp());
        }
    }
    Reach::NotReached
}

/// Splits `args` into the convergence flags (each with its value) and the render flags, by
/// the flag names `Flags` declares.
fn split(args: &[String]) -> (Vec<String>, Vec<String>) {
    let command = Flags::command();
    let names: Vec<String> = command
        .get_arguments()
        .flat_map(|a| a.get_long().map(|l| format!("--{l}")).into_iter().chain(a.get_short().map(|s| format!("-{s}"))))
        .collect();
    let (mut own, mut render) = (Vec::new(), Vec::new());
    let mut tokens = args.iter();
    while let Some(token) = tokens.next() {
        let name = token.split_once('=').map_or(token.as_str(), |(n, _)| n);
        if names.iter().any(|n| n == name) {
            own.push(token.clone());
            if name == token {
                own.extend(tokens.next().cloned());
            }
        } else {
            render.push(token.clone());
        }
    }
    (own, render)
}

/// Render flags through `Cli`, with a repeated flag overriding the earlier one.
fn parse_render(argv: &[String]) -> Result<Options, String> {
    let command = Cli::command();
    let matches =
        command.try_get_matches_from(std::iter::once("fastpt".to_string()).chain(argv.iter().cloned())).map_err(|e| cli::clap_message(&e))?;
    let cli = Cli::from_arg_matches(&matches).map_err(|e| cli::clap_message(&e))?;
    match cli.command {
        None if !cli.render.version => Ok(cli.render),
        _ => Err("expected a scene and render flags".into()),
    }
}

/// A variant, parsed and prepared: its name, options and resolved job.
struct Variant {
    name: String,
    options: Options,
    job: cli::Job,
}

fn prepare_variant(name: &str, base: &[String], flags: &str, desc: &SceneDesc) -> Result<Variant, Error> {
    let argv: Vec<String> = base.iter().cloned().chain(flags.split_whitespace().map(String::from)).collect();
    let options = parse_render(&argv).map_err(|e| Error::msg(format!("variant `{name}`: {e}")))?;
    if options.time.is_some() {
        return Err(Error::msg(format!("variant `{name}`: --time is set by the budgets (use --times)")));
    }
    if let Some(flag) = options.render_only_flag() {
        return Err(Error::msg(format!(
            "variant `{name}`: {flag} does not apply to `fastpt converge`, which writes its CSV and plot (use --output)"
        )));
    }
    let job = cli::prepare(&options, desc).map_err(|e| Error::msg(format!("variant `{name}`: {e}")))?;
    Ok(Variant { name: name.to_string(), options, job })
}

fn build_backend(options: &Options, job: &cli::Job) -> Result<Box<dyn accel::Backend>, Error> {
    accel::build(options.backend, &job.scene.mesh(), BuildOptions { robust: options.robust, quality: options.embree_quality })
}

fn mean_spp(film: &Film) -> f64 {
    film.spp.iter().map(|&n| n as f64).sum::<f64>() / film.spp.len().max(1) as f64
}

/// Renders `variant` through every budget on one accumulator and measures each image.
fn measure(variant: &Variant, budgets: &Budgets, reference: &[Vec3A]) -> Result<Vec<Row>, Error> {
    let job = &variant.job;
    let backend = build_backend(&variant.options, job)?;
    let fresh =
        || Accumulator::with_features(job.camera.width, job.camera.height, job.settings.features).with_exponent(job.scene.lights.sum_exponent());
    let mut film = fresh();
    let mut seconds = 0.0;
    let list: Vec<f64> = match budgets {
        Budgets::Spp(list) => list.iter().map(|&n| n as f64).collect(),
        Budgets::Seconds(list) => list.clone(),
    };
    let mut rows = Vec::new();
    for &budget in &list {
        let settings = match budgets {
            Budgets::Spp(_) => RenderSettings { spp: budget as u32, time: None, ..job.settings.clone() },
            Budgets::Seconds(_) => RenderSettings { spp: u32::MAX, time: Some(budget - seconds), ..job.settings.clone() },
        };
        // An adaptive render's pixels are done when it ends (their weights spent), so each
        // budget is rendered afresh; uniform renders go on from the last one.
        if job.settings.adaptive.is_some() {
            film = fresh();
            seconds = 0.0;
        }
        let settings = match (budgets, &job.settings.adaptive) {
            (Budgets::Seconds(_), Some(_)) => RenderSettings { time: Some(budget), ..settings },
            _ => settings,
        };
        // A pass that overshot an earlier budget may already have used this one up.
        if settings.time.is_none_or(|t| t > 0.0) {
            let (next, stats) = integrator::render_observed(&job.scene, &job.camera, backend.as_ref(), &settings, film, &|_| {}, &mut |_, _| {
                ControlFlow::Continue(())
            })?;
            film = next;
            seconds += stats.seconds;
        }
        let image = film.film();
        // A denoised variant's point is the denoised image, at its render time plus this
        // image's denoising time: where its curve meets the plain one, denoising stops paying.
        let (mean, denoise_seconds) = match job.denoise {
            Some(quality) => {
                let start = std::time::Instant::now();
                (crate::denoise::denoise(&image, quality)?, start.elapsed().as_secs_f64())
            }
            None => (image.mean.clone(), 0.0),
        };
        let metrics = compare::compare_rgb(&mean, reference).overall;
        let row = Row {
            variant: variant.name.clone(),
            budget,
            seconds: seconds + denoise_seconds,
            spp: mean_spp(&image),
            rmse: metrics.rmse,
            rel_mse: metrics.rel_mse,
            rel_mse_trimmed: metrics.rel_mse_trimmed,
            ssim: crate::ssim::ssim(&mean, reference, image.width as usize, image.height as usize).unwrap_or(f64::NAN),
        };
        println!(
            "{:<12} budget {:<8} {:>9.3} s {:>10.1} spp  relMSE {:.4e}  RMSE {:.4e}  SSIM {:.4}",
            row.variant, row.budget, row.seconds, row.spp, row.rel_mse, row.rmse, row.ssim
        );
        rows.push(row);
    }
    Ok(rows)
}

/// `<stem>-reference.exr` beside the CSV.
fn reference_path(csv: &Path) -> PathBuf {
    let stem = csv.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "converge".into());
    csv.with_file_name(format!("{stem}-reference.exr"))
}

/// The reference's main RGB layer, checked against the render's size.
fn read_reference(path: &Path, (width, height): (u32, u32)) -> Result<Vec<Vec3A>, Error> {
    let layer = crate::film::read_layer(path, "")?;
    let pixels = layer.rgb().ok_or_else(|| Error::at(path, format!("the main layer has channels {}, not R, G, B", layer.names.join(", "))))?;
    if (layer.width, layer.height) != (width as usize, height as usize) {
        return Err(Error::at(path, format!("size {}x{} differs from the render's {width}x{height}", layer.width, layer.height)));
    }
    Ok(pixels)
}

fn render_reference(base: &Variant, spp: u32, path: &Path) -> Result<Vec<Vec3A>, Error> {
    let job = &base.job;
    let settings = RenderSettings { spp, time: None, seed: job.settings.seed.wrapping_add(1000), ..job.settings.clone() };
    let backend = build_backend(&base.options, job)?;
    let (image, stats) = integrator::render(&job.scene, &job.camera, backend.as_ref(), &settings, &|_| {})?;
    film::write(&image, path, 0.0, &[])?;
    println!("reference: {} at {spp} spp, seed {}, rendered in {:.3} s", path.display(), settings.seed, stats.seconds);
    Ok(image.mean)
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// The per-variant summary at the largest budget: efficiency and the time to reach `target`.
fn summary(variants: &[Variant], rows: &[Row], target: Option<f64>) -> String {
    let curve = |name: &str| rows.iter().filter(|r| r.variant == name).map(|r| (r.seconds, r.rel_mse)).collect::<Vec<_>>();
    let finals: Vec<(f64, f64)> = variants.iter().filter_map(|v| curve(&v.name).last().copied()).collect();
    let target = target.unwrap_or_else(|| finals.iter().map(|f| f.1).fold(0.0, f64::max));
    let mut out = format!("at the largest budget (efficiency = 1/(relMSE·seconds)); time to relMSE {target:.4e}:\n");
    for (v, &(seconds, rel_mse)) in variants.iter().zip(&finals) {
        let reach = match time_to_reach(&curve(&v.name), target) {
            Reach::ByFirst(t) => format!("by the first budget ({t:.3} s)"),
            Reach::At(t) => format!("{t:.3} s"),
            Reach::NotReached => "not reached".into(),
        };
        out += &format!(
            "{:<12} relMSE {rel_mse:.4e} in {seconds:.3} s: efficiency {:.4e}; reaches {target:.4e}: {reach}\n",
            v.name,
            1.0 / (rel_mse * seconds)
        );
    }
    out
}

/// Fails early, before the renders, if the CSV's directory cannot be written.
fn check_writable_csv(path: &Path) -> Result<(), Error> {
    if path.is_dir() {
        return Err(Error::at(path, "cannot write output: is a directory"));
    }
    let probe = path.with_file_name(format!(".{}.{}.check", file_name(path), std::process::id()));
    std::fs::File::create(&probe).map_err(|e| Error::at(path, format!("cannot write output: {e}")))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

fn run(args: &[String]) -> Result<(), Error> {
    let (own, render) = split(args);
    let flags = Flags::try_parse_from(std::iter::once("fastpt converge".to_string()).chain(own)).map_err(|e| Error::msg(cli::clap_message(&e)))?;
    let budgets = match (&flags.spp, &flags.times) {
        (_, Some(times)) => Budgets::Seconds(times.0.clone()),
        (Some(spp), None) => Budgets::Spp(spp.0.clone()),
        (None, None) => Budgets::Spp((0..=8).map(|k| 1 << k).collect()),
    };
    let plot_path = flags.plot.clone().unwrap_or_else(|| flags.output.with_extension("png"));
    if film::Format::from_path(&plot_path).ok() != Some(film::Format::Png) {
        return Err(Error::at(&plot_path, "the plot must be a .png"));
    }
    film::check_writable(&plot_path)?;
    check_writable_csv(&flags.output)?;
    let base_options = parse_render(&render).map_err(Error::msg)?;
    let scene_path = base_options.scene.clone().ok_or_else(|| Error::msg("no scene given"))?;
    let (desc, _) = cli::load_scene(&base_options, &scene_path)?;
    let base = prepare_variant("base", &render, "", &desc)?;
    let size = (base.job.camera.width, base.job.camera.height);
    let specs: Vec<(String, String)> = if flags.variant.is_empty() { vec![("default".into(), String::new())] } else { flags.variant.clone() };
    let variants = specs.iter().map(|(name, f)| prepare_variant(name, &render, f, &desc)).collect::<Result<Vec<_>, _>>()?;
    if let Some(v) = variants.iter().find(|v| (v.job.camera.width, v.job.camera.height) != size) {
        return Err(Error::msg(format!("variant `{}`: its size differs from the base flags'", v.name)));
    }
    let reference = match (&flags.reference, flags.reference_spp) {
        (Some(path), _) => read_reference(path, size)?,
        (None, Some(spp)) => render_reference(&base, spp, &reference_path(&flags.output))?,
        (None, None) => return Err(Error::msg("give --reference REF.exr or --reference-spp N")),
    };
    let mut rows = Vec::new();
    for v in &variants {
        rows.extend(measure(v, &budgets, &reference)?);
    }
    film::write_atomically(&flags.output, |temp| std::fs::write(temp, csv(&rows)).map_err(|e| e.to_string()))?;
    let curves: Vec<Curve> = variants
        .iter()
        .map(|v| Curve { name: v.name.clone(), points: rows.iter().filter(|r| r.variant == v.name).map(|r| (r.seconds, r.rel_mse)).collect() })
        .collect();
    let title = file_name(&scene_path);
    let guide = curves.first().and_then(|c| c.points.first()).map(|&(x, y)| (x, y, -1.0));
    let plot = LogLog { title: &title, x_label: "render time (s)", y_label: "relMSE", guide };
    plot::write_log_log(&plot_path, (800, 600), &plot, &curves)?;
    println!("wrote {} and {}", flags.output.display(), plot_path.display());
    print!("{}", summary(&variants, &rows, flags.at_relmse));
    Ok(())
}

/// Runs `fastpt converge`; the exit code is 0, or 2 on any error.
pub fn main(args: &Args) -> i32 {
    if args.args.iter().any(|a| a == "--help" || a == "-h") || args.args.is_empty() {
        let _ = Flags::command().print_long_help();
        return if args.args.is_empty() { 2 } else { 0 };
    }
    match run(&args.args) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("fastpt: error: {e}");
            2
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slope_of_exact_power_laws() {
        let line = |k: f64, c: f64| -> Vec<(f64, f64)> { [1.0f64, 2.0, 4.0, 8.0, 100.0].iter().map(|&x| (x, c * x.powf(k))).collect() };
        for (k, c) in [(-1.0, 3.0), (-0.5, 0.01), (2.0, 1.0)] {
            assert!((log_log_slope(&line(k, c)) - k).abs() < 1e-12, "slope {k}");
        }
        // Least squares: ln y = 0, 0, 3 at ln x = 0, 1, 2 has slope 1.5.
        let e = std::f64::consts::E;
        assert!((log_log_slope(&[(1.0, 1.0), (e, 1.0), (e * e, e.powi(3))]) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn reach_interpolates_log_log() {
        let points = [(1.0, 1.0), (4.0, 0.25), (16.0, 0.0625)];
        // Error ∝ 1/t, so 0.5 is reached at t = 2 and 0.1 at t = 10.
        let at = |target| match time_to_reach(&points, target) {
            Reach::At(t) => t,
            other => panic!("{other:?}"),
        };
        assert!((at(0.5) - 2.0).abs() < 1e-12 && (at(0.1) - 10.0).abs() < 1e-12);
        // Between (1, 1) and (4, 0.0625), a slope of -2: 0.25 at t = 2, not at 4.
        let steep = [(1.0, 1.0), (4.0, 0.0625)];
        assert!(matches!(time_to_reach(&steep, 0.25), Reach::At(t) if (t - 2.0).abs() < 1e-12));
        assert!(matches!(time_to_reach(&points, 0.0625), Reach::At(t) if (t - 16.0).abs() < 1e-12));
        assert_eq!(time_to_reach(&points, 2.0), Reach::ByFirst(1.0));
        assert_eq!(time_to_reach(&points, 0.01), Reach::NotReached);
        // A curve that rises again reaches the target where it first crosses it.
        assert!(matches!(time_to_reach(&[(1.0, 1.0), (2.0, 0.5), (4.0, 2.0), (8.0, 0.1)], 0.5), Reach::At(t) if (t - 2.0).abs() < 1e-12));
    }

    #[test]
    fn flags_and_render_flags_are_split_by_name() {
        let args = ["s.obj", "--width", "8", "--spp", "1,2", "--variant=a=--max-depth 1", "-o", "x.csv", "--variant", "b=--strategy light", "-q"];
        let (own, render) = split(&args.map(String::from));
        assert_eq!(own, ["--spp", "1,2", "--variant=a=--max-depth 1", "-o", "x.csv", "--variant", "b=--strategy light"]);
        assert_eq!(render, ["s.obj", "--width", "8", "-q"]);
    }

    #[test]
    fn budgets_must_increase() {
        assert_eq!(parse_spp_list("1, 2,4"), Ok(List(vec![1, 2, 4])));
        assert!(parse_spp_list("1,4,4").is_err() && parse_spp_list("2,1").is_err() && parse_spp_list("0,1").is_err());
        assert!(parse_times("0.5,1").is_ok() && parse_times("1,0.5").is_err() && parse_times("-1,2").is_err());
    }
}
