//! `fastpt compare A.exr B.exr`: how far an image is from a reference, per channel and over
//! all channels (RMSE, relMSE untrimmed and trimmed, MAE, max |a−b|), with an optional
//! false-colour map of the per-pixel error.

use crate::error::Error;
use crate::film::{self, describe_layer, read_layer, Format, Layer};
use crate::plot::{self, FONT};
use glam::Vec3A;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// What `--help` adds after the flags: the exact definitions.
const METRICS_HELP: &str = "\
Metrics (a: the image, b: the reference), per channel, and over all channels with every
value of every pixel pooled:
  RMSE         sqrt(mean (a-b)^2)
  relMSE       mean (a-b)^2 / (b^2 + 0.01)
  relMSE-trim  relMSE with the top 0.1% trimmed: of its n terms (one per pixel and
               channel), sorted, the largest ceil(n/1000) are dropped (none when n = 1)
  MAE          mean |a-b|
  max          max |a-b|
  SSIM         for R, G, B layers of at least 11x11: mean SSIM (Wang et al. 2004) of the
               sRGB-encoded luminance clamped to [0, 1], 11x11 Gaussian window (sigma 1.5),
               K1 0.01, K2 0.03, over the windows inside the image; 1 for equal images
Exit status: 0; 1 when relMSE (untrimmed, all channels) exceeds --max-relmse or is NaN;
2 on any error.";

#[derive(clap::Args, Debug, Clone)]
#[command(after_help = METRICS_HELP)]
pub struct Args {
    /// The image to measure (EXR).
    pub image: PathBuf,
    /// The reference image (EXR) of the same size.
    pub reference: PathBuf,
    /// The layer of both files to compare: the channel-name prefix before the last dot, e.g.
    /// `stderr` for stderr.R, stderr.G, stderr.B [default: the main layer, R, G, B].
    #[arg(long)]
    pub layer: Option<String>,
    /// Write a false-colour map of the per-pixel error, with a colour bar, to this PNG.
    #[arg(long, value_name = "FILE.png")]
    pub error_image: Option<PathBuf>,
    /// The map's per-pixel error: rel = sqrt(mean over channels of (a-b)^2/(b^2+0.01)),
    /// abs = sqrt(mean over channels of (a-b)^2).
    #[arg(long, value_enum, default_value_t = ErrorMetric::Rel)]
    pub error_metric: ErrorMetric,
    /// The top of the map's colour scale; larger errors get the top colour [default: the
    /// largest per-pixel error once the top 0.1% of pixels are dropped].
    #[arg(long, value_parser = parse_positive, allow_hyphen_values = true)]
    pub error_max: Option<f64>,
    /// Exit 1 when relMSE over all channels (untrimmed) exceeds this.
    #[arg(long, value_parser = parse_non_negative, allow_hyphen_values = true)]
    pub max_relmse: Option<f64>,
}

fn parse_non_negative(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a finite number ≥ 0")),
    }
}

fn parse_positive(s: &str) -> Result<f64, String> {
    match parse_non_negative(s) {
        Ok(v) if v > 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a finite number > 0")),
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorMetric {
    Rel,
    Abs,
}

impl ErrorMetric {
    fn describe(self) -> &'static str {
        match self {
            ErrorMetric::Rel => "relative error √mean((a−b)²/(b²+0.01))",
            ErrorMetric::Abs => "absolute error √mean((a−b)²)",
        }
    }
}

/// The offset in relMSE's denominator, b² + 0.01, that keeps black reference pixels from
/// dividing by zero.
const REL_EPSILON: f64 = 0.01;

fn relative_squared_error(a: f64, b: f64) -> f64 {
    (a - b) * (a - b) / (b * b + REL_EPSILON)
}

/// How many of `n` terms the trimmed relMSE drops: the top 0.1%, ⌈n/1000⌉, but never all.
pub fn trimmed_count(n: usize) -> usize {
    n.div_ceil(1000).min(n.saturating_sub(1))
}

/// Error statistics of an image's values against a reference's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// √mean (a−b)²
    pub rmse: f64,
    /// mean (a−b)²/(b²+0.01)
    pub rel_mse: f64,
    /// `rel_mse` without its largest `trimmed_count(n)` terms.
    pub rel_mse_trimmed: f64,
    /// mean |a−b|
    pub mae: f64,
    /// max |a−b|
    pub max_abs: f64,
}

impl Metrics {
    fn of(pairs: impl Iterator<Item = (f32, f32)>) -> Metrics {
        let (mut squared, mut abs, mut max_abs) = (0.0, 0.0, 0.0f64);
        let mut relative = Vec::with_capacity(pairs.size_hint().0);
        for (a, b) in pairs {
            let (a, b) = (a as f64, b as f64);
            squared += (a - b) * (a - b);
            abs += (a - b).abs();
            max_abs = max_abs.max((a - b).abs());
            relative.push(relative_squared_error(a, b));
        }
        let n = relative.len() as f64;
        let rel_mse = relative.iter().sum::<f64>() / n;
        let keep = relative.len() - trimmed_count(relative.len());
        if keep < relative.len() {
            // Only which terms are the largest matters, so a selection rather than a sort.
            relative.select_nth_unstable_by(keep, f64::total_cmp);
        }
        let rel_mse_trimmed = relative[..keep].iter().sum::<f64>() / keep as f64;
        Metrics { rmse: (squared / n).sqrt(), rel_mse, rel_mse_trimmed, mae: abs / n, max_abs }
    }
}

/// Metrics per channel and over all channels pooled.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    pub channels: Vec<Metrics>,
    pub overall: Metrics,
}

/// Compares planar channels, `image[c][pixel]` against `reference[c][pixel]`.
///
/// Panics unless both have the same number of channels, at least one, and every channel the
/// same non-zero number of pixels.
pub fn compare_channels(image: &[&[f32]], reference: &[&[f32]]) -> Comparison {
    assert!(!image.is_empty() && image.len() == reference.len(), "the same channels in image and reference");
    let n = reference[0].len();
    assert!(n > 0 && image.iter().chain(reference).all(|c| c.len() == n), "the same number of pixels in every channel");
    let pairs = |c: usize| image[c].iter().copied().zip(reference[c].iter().copied());
    Comparison { channels: (0..image.len()).map(|c| Metrics::of(pairs(c))).collect(), overall: Metrics::of((0..image.len()).flat_map(pairs)) }
}

/// Compares an RGB image with a reference of as many pixels: `compare_channels` on R, G, B.
pub fn compare_rgb(image: &[Vec3A], reference: &[Vec3A]) -> Comparison {
    let planar = |pixels: &[Vec3A]| -> [Vec<f32>; 3] { std::array::from_fn(|c| pixels.iter().map(|p| p[c]).collect()) };
    let (a, b) = (planar(image), planar(reference));
    compare_channels(&a.each_ref().map(Vec::as_slice), &b.each_ref().map(Vec::as_slice))
}

/// The map's per-pixel error: the root of the mean over channels of `metric`'s squared error.
pub fn pixel_errors(image: &[&[f32]], reference: &[&[f32]], metric: ErrorMetric) -> Vec<f64> {
    let squared: fn(f64, f64) -> f64 = match metric {
        ErrorMetric::Rel => relative_squared_error,
        ErrorMetric::Abs => |a: f64, b: f64| (a - b) * (a - b),
    };
    (0..reference[0].len())
        .map(|i| {
            let sum: f64 = image.iter().zip(reference).map(|(a, b)| squared(a[i] as f64, b[i] as f64)).sum();
            (sum / image.len() as f64).sqrt()
        })
        .collect()
}

/// The default top of the colour scale: the largest finite error once the top 0.1% of pixels
/// (`trimmed_count`) are dropped, so that a few fireflies do not turn the rest of the map
/// dark; 1 when that is 0.
fn colour_scale_max(errors: &[f64]) -> f64 {
    let mut finite: Vec<f64> = errors.iter().copied().filter(|e| e.is_finite()).collect();
    if finite.is_empty() {
        return 1.0;
    }
    let index = finite.len() - 1 - trimmed_count(finite.len());
    let (_, &mut max, _) = finite.select_nth_unstable_by(index, f64::total_cmp);
    if max > 0.0 {
        max
    } else {
        1.0
    }
}

/// The metrics as an aligned table, one row per channel and a last row `all`.
fn table(names: &[String], comparison: &Comparison) -> String {
    let mut out = format!("{:<8}{:>13}{:>13}{:>13}{:>13}{:>13}\n", "channel", "RMSE", "relMSE", "relMSE-trim", "MAE", "max|a-b|");
    let rows = names.iter().map(String::as_str).zip(&comparison.channels).chain([("all", &comparison.overall)]);
    for (name, m) in rows {
        out += &format!("{name:<8}{:>13.4e}{:>13.4e}{:>13.4e}{:>13.4e}{:>13.4e}\n", m.rmse, m.rel_mse, m.rel_mse_trimmed, m.mae, m.max_abs);
    }
    out
}

/// Images smaller than this on their longer side are drawn with each pixel an integer-sized
/// block, so that the map stays visible next to its colour bar.
const MIN_MAP_SIDE: usize = 256;
const TITLE_HEIGHT: u32 = 32;
const BAR_WIDTH: u32 = 150;
/// The least height of the colour bar's strip, so its labels have room under a wide image.
const MIN_BAR_HEIGHT: u32 = 256;

/// The pixel-block size of the map and the whole PNG's size, for an image `width`×`height`.
fn error_image_layout(width: usize, height: usize) -> (usize, (u32, u32)) {
    let block = MIN_MAP_SIDE.div_ceil(width.max(height)).max(1);
    let (map_width, map_height) = ((width * block) as u32, (height * block) as u32);
    (block, (map_width + BAR_WIDTH, TITLE_HEIGHT + map_height.max(MIN_BAR_HEIGHT)))
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// Draws `errors` (row-major, `width` per row) in viridis from 0 to `max` (larger and
/// non-finite errors get the top colour), with a labelled colour bar.
fn write_error_image(path: &Path, title: &str, (width, height): (usize, usize), errors: &[f64], max: f64, metric: ErrorMetric) -> Result<(), Error> {
    let (block, size) = error_image_layout(width, height);
    plot::write_png(path, size, |canvas| {
        let (top, body) = canvas.split_vertically(TITLE_HEIGHT);
        top.draw_text(title, &(FONT, 15).into_font().color(&BLACK), (8, 8))?;
        let (map, bar) = body.split_horizontally((width * block) as u32);
        for y in 0..height * block {
            for x in 0..width * block {
                let e = errors[y / block * width + x / block];
                let t = if e.is_finite() { e / max } else { 1.0 };
                map.draw_pixel((x as i32, y as i32), &plot::colour(t))?;
            }
        }
        let mut chart = ChartBuilder::on(&bar)
            .margin(12)
            .margin_left(44)
            .set_label_area_size(LabelAreaPosition::Right, 70)
            .build_cartesian_2d(0.0..1.0, 0.0..max)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_labels(6)
            .y_desc(metric.describe())
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 13))
            .draw()?;
        const STEPS: usize = 256;
        chart.draw_series((0..STEPS).map(|i| {
            let (low, high) = (max * i as f64 / STEPS as f64, max * (i + 1) as f64 / STEPS as f64);
            Rectangle::new([(0.0, low), (1.0, high)], plot::colour((i as f64 + 0.5) / STEPS as f64).filled())
        }))?;
        Ok(())
    })
}

fn run(args: &Args) -> Result<bool, Error> {
    if let Some(path) = &args.error_image {
        if Format::from_path(path).ok() != Some(Format::Png) {
            return Err(Error::at(path, "the error image must be a .png"));
        }
        film::check_writable(path)?;
    }
    let layer = args.layer.as_deref().unwrap_or("");
    let image = read_layer(&args.image, layer)?;
    let reference = read_layer(&args.reference, layer)?;
    let reference_name = args.reference.display();
    if (image.width, image.height) != (reference.width, reference.height) {
        let problem =
            format!("size {}x{} differs from the reference's {}x{} ({reference_name})", image.width, image.height, reference.width, reference.height);
        return Err(Error::at(&args.image, problem));
    }
    if image.names != reference.names {
        let problem = format!(
            "{} has channels {} where the reference has {} ({reference_name})",
            describe_layer(layer),
            image.names.join(", "),
            reference.names.join(", ")
        );
        return Err(Error::at(&args.image, problem));
    }
    let (a, b) = (image.slices(), reference.slices());
    let comparison = compare_channels(&a, &b);
    println!("{} against reference {reference_name}: {}, {}x{}", args.image.display(), describe_layer(layer), image.width, image.height);
    print!("{}", table(&reference.names, &comparison));
    if let Some(ssim) = rgb_ssim(&image, &reference) {
        println!("SSIM {ssim:.6} (sRGB luminance, 11×11 Gaussian window)");
    }
    if let Some(path) = &args.error_image {
        let errors = pixel_errors(&a, &b, args.error_metric);
        let max = args.error_max.unwrap_or_else(|| colour_scale_max(&errors));
        let mut title = format!("{} against {}", file_name(&args.image), file_name(&args.reference));
        if !layer.is_empty() {
            title += &format!(", {}", describe_layer(layer));
        }
        write_error_image(path, &title, (image.width, image.height), &errors, max, args.error_metric)?;
        let above = errors.iter().filter(|&&e| e.is_nan() || e > max).count();
        println!("error image: {} (0 to {max:.4e}; {above} pixels above, in the top colour)", path.display());
    }
    let rel_mse = comparison.overall.rel_mse;
    match args.max_relmse {
        Some(limit) if rel_mse.is_nan() || rel_mse > limit => {
            eprintln!("fastpt: relMSE {rel_mse:.4e} exceeds --max-relmse {limit}");
            Ok(false)
        }
        _ => Ok(true),
    }
}

/// SSIM of an R, G, B layer against its reference (`ssim::ssim`); `None` for other layers
/// and for images smaller than its window.
fn rgb_ssim(image: &Layer, reference: &Layer) -> Option<f64> {
    crate::ssim::ssim(&image.rgb()?, &reference.rgb()?, image.width, image.height)
}

/// Runs `fastpt compare`; the exit code is 0, 1 when relMSE exceeds `--max-relmse`, 2 on error.
pub fn main(args: &Args) -> i32 {
    match run(args) {
        Ok(true) => 0,
        Ok(false) => 1,
        Err(e) => {
            eprintln!("fastpt: error: {e}");
            2
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Equal to a few ulps: the answers below are computed by hand, not by the code.
    fn close(got: f64, want: f64) -> bool {
        (got - want).abs() <= 1e-12 * want.abs().max(1e-300)
    }

    fn assert_metrics(got: Metrics, want: [f64; 5], what: &str) {
        let got_array = [got.rmse, got.rel_mse, got.rel_mse_trimmed, got.mae, got.max_abs];
        let names = ["rmse", "rel_mse", "rel_mse_trimmed", "mae", "max_abs"];
        for ((g, w), name) in got_array.iter().zip(want).zip(names) {
            assert!(close(*g, w), "{what} {name}: got {g}, want {w}");
        }
    }

    #[test]
    fn trimming_drops_the_top_tenth_of_a_percent_rounded_up() {
        for (n, dropped) in [(1, 0), (2, 1), (9, 1), (999, 1), (1000, 1), (1001, 2), (2000, 2), (512 * 512 * 3, 787)] {
            assert_eq!(trimmed_count(n), dropped, "n = {n}");
        }
    }

    #[test]
    fn rgb_2x2_per_channel_metrics() {
        // R agrees everywhere; G is off by +0.5 and -0.5 in two pixels; B is 0 where the
        // reference is 2, so the largest difference is negative.
        let reference = [Vec3A::new(0.5, 1.0, 2.0), Vec3A::new(0.5, 1.0, 1.0), Vec3A::new(0.5, 1.0, 1.0), Vec3A::new(0.5, 1.0, 1.0)];
        let image = [Vec3A::new(0.5, 1.5, 0.0), Vec3A::new(0.5, 1.0, 1.0), Vec3A::new(0.5, 0.5, 1.0), Vec3A::new(0.5, 1.0, 1.0)];
        let c = compare_rgb(&image, &reference);
        assert_eq!(c.channels.len(), 3);
        assert_metrics(c.channels[0], [0.0; 5], "R");
        // G: squared differences 0.25, 0, 0.25, 0 over b² + 0.01 = 1.01; 4 terms, 1 trimmed.
        assert_metrics(c.channels[1], [0.125f64.sqrt(), 0.5 / 1.01 / 4.0, 0.25 / 1.01 / 3.0, 1.0 / 4.0, 0.5], "G");
        // B: one squared difference 4 over 2² + 0.01; trimming drops it.
        assert_metrics(c.channels[2], [1.0, 4.0 / 4.01 / 4.0, 0.0, 2.0 / 4.0, 2.0], "B");
        // All 12 values: the one B term is the largest, so it is the one trimmed.
        let all = [(4.5f64 / 12.0).sqrt(), (0.5 / 1.01 + 4.0 / 4.01) / 12.0, 0.5 / 1.01 / 11.0, 3.0 / 12.0, 2.0];
        assert_metrics(c.overall, all, "all");
    }

    #[test]
    fn single_channel_3x3_with_an_outlier_and_a_black_reference_pixel() {
        let reference = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        let image = [0.125, 1.25, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 9.0];
        let c = compare_channels(&[&image], &[&reference]);
        // Terms: 0.125²/0.01 = 1.5625 (b = 0: only the 0.01 keeps it finite), 0.25²/1.01,
        // 8²/1.01; ⌈9/1000⌉ = 1 trimmed, the outlier.
        let want = [
            ((0.015625 + 0.0625 + 64.0) / 9.0f64).sqrt(),
            (1.5625 + 0.0625 / 1.01 + 64.0 / 1.01) / 9.0,
            (1.5625 + 0.0625 / 1.01) / 8.0,
            (0.125 + 0.25 + 8.0) / 9.0,
            8.0,
        ];
        assert_metrics(c.channels[0], want, "Y");
        assert_metrics(c.overall, want, "all");
    }

    #[test]
    fn pixel_errors_are_root_mean_over_channels() {
        let (a0, a1) = ([1.5f32, 0.0], [1.0f32, 0.5]);
        let (b0, b1) = ([1.0f32, 0.0], [1.0f32, 0.0]);
        let rel = pixel_errors(&[&a0, &a1], &[&b0, &b1], ErrorMetric::Rel);
        // Pixel 0: 0.5²/1.01 and 0; pixel 1: 0 and 0.5²/0.01.
        assert!(close(rel[0], (0.25 / 1.01 / 2.0f64).sqrt()) && close(rel[1], (25.0 / 2.0f64).sqrt()), "{rel:?}");
        let abs = pixel_errors(&[&a0, &a1], &[&b0, &b1], ErrorMetric::Abs);
        assert!(close(abs[0], 0.125f64.sqrt()) && close(abs[1], 0.125f64.sqrt()), "{abs:?}");
    }

    #[test]
    fn colour_scale_tops_out_below_the_brightest_tenth_of_a_percent() {
        // 2000 finite errors 0..1999 and a NaN: the top ⌈2000/1000⌉ = 2 are left above the scale.
        let mut errors: Vec<f64> = (0..2000).rev().map(f64::from).collect();
        errors.push(f64::NAN);
        assert_eq!(colour_scale_max(&errors), 1997.0);
        assert_eq!(colour_scale_max(&[0.0; 5]), 1.0, "a zero scale would be empty");
    }

    fn write_parts(path: &Path, (w, h): (usize, usize), parts: &[(Option<&str>, &[&str])]) {
        use exr::prelude::*;
        // Channel k of part p holds 10p + k + pixel/100, so every channel is recognisable.
        let layers: Vec<_> = parts
            .iter()
            .enumerate()
            .map(|(p, (name, channels))| {
                let list = channels
                    .iter()
                    .enumerate()
                    .map(|(k, c)| {
                        let values = (0..w * h).map(|i| (10 * p + k) as f32 + i as f32 / 100.0).collect();
                        AnyChannel::new(*c, FlatSamples::F32(values))
                    })
                    .collect();
                let attributes = name.map_or_else(LayerAttributes::default, LayerAttributes::named);
                Layer::new((w, h), attributes, Encoding::FAST_LOSSLESS, AnyChannels::sort(list))
            })
            .collect();
        Image::from_layers(ImageAttributes::with_size((w, h)), layers).write().to_file(path).unwrap();
    }

    #[test]
    fn layers_are_channel_prefixes_before_the_last_dot() {
        let dir = std::env::temp_dir().join(format!("fastpt-compare-layers-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("layers.exr");
        let main = [
            "R",
            "G",
            "B",
            "A",
            "stderr.R",
            "stderr.G",
            "stderr.B",
            "spp.Y",
            "light.key.R",
            "light.key.G",
            "light.key.B",
            "normal.X",
            "normal.Y",
            "normal.Z",
            "uv.U",
            "uv.V",
        ];
        write_parts(&path, (3, 2), &[(None, &main)]);
        let names = |layer: &str| read_layer(&path, layer).unwrap().names;
        assert_eq!(names(""), ["R", "G", "B"], "alpha is not compared");
        assert_eq!(names("stderr"), ["R", "G", "B"]);
        assert_eq!(names("spp"), ["Y"]);
        assert_eq!(names("light.key"), ["R", "G", "B"]);
        assert_eq!(names("normal"), ["X", "Y", "Z"]);
        assert_eq!(names("uv"), ["U", "V"]);
        // R, G, B come out in that order, not in the file's (by name: B, G, R).
        let stderr = read_layer(&path, "stderr").unwrap();
        assert_eq!((stderr.width, stderr.height), (3, 2));
        let index = |c: &str| main.iter().position(|&n| n == c).unwrap() as f32;
        assert_eq!(stderr.channels[0], (0..6).map(|i| index("stderr.R") + i as f32 / 100.0).collect::<Vec<_>>());
        assert_eq!(stderr.channels[2][5], index("stderr.B") + 0.05);
        let missing = read_layer(&path, "light").unwrap_err().to_string();
        assert!(missing.contains("layers.exr") && missing.contains("no layer `light`"), "{missing}");
        assert!(missing.contains("light.key, main, normal, spp, stderr, uv"), "{missing}");

        // In a multi-part file every part is named, and the name prefixes its channels.
        let parts = dir.join("parts.exr");
        write_parts(&parts, (3, 2), &[(Some("beauty"), &["R", "G", "B"]), (Some("albedo"), &["R", "G", "B"]), (Some("depth"), &["Z"])]);
        let albedo = read_layer(&parts, "albedo").unwrap();
        assert_eq!((albedo.names.as_slice(), albedo.channels[1][0]), (&["R", "G", "B"].map(String::from)[..], 11.0), "part 1, channel G");
        assert_eq!(read_layer(&parts, "depth").unwrap().channels, [vec![20.0, 20.01, 20.02, 20.03, 20.04, 20.05]]);
        let no_main = read_layer(&parts, "").unwrap_err().to_string();
        assert!(no_main.contains("has no main layer (its layers: albedo, beauty, depth)"), "{no_main}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
