//! What fastpt's plots share (`compare`'s error map, and curves of error against time): an
//! embedded font, a perceptual colour map, and atomic PNG output.

use crate::error::Error;
use crate::film;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// The font family to name in text styles: DejaVu Sans, registered from bytes built into the
/// binary, so a plot looks the same on every machine and needs no system fonts.
pub const FONT: &str = "sans-serif";

/// What a plot draws on: an RGB buffer, white before drawing starts.
pub type Canvas<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// What drawing on a `Canvas` returns.
pub type DrawResult = plotters::prelude::DrawResult<(), BitMapBackend<'static>>;

fn register_font() -> Result<(), Error> {
    // plotters keeps registered fonts in a process-wide table; once is enough.
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok());
    if ok {
        Ok(())
    } else {
        Err(Error::msg("the embedded DejaVu Sans font does not load"))
    }
}

/// Viridis at `t` in [0, 1] (clamped): perceptually uniform, monotonic in lightness (so it
/// survives greyscale printing) and readable with the common colour-vision deficiencies.
pub fn colour(t: f64) -> RGBColor {
    ViridisRGB::get_color(t.clamp(0.0, 1.0))
}

/// Draws a `width`×`height` picture with `draw` and writes it to `path` as an 8-bit RGB PNG,
/// through a temporary file renamed into place as the renderer's outputs are.
pub fn write_png(path: &Path, (width, height): (u32, u32), draw: impl FnOnce(&Canvas) -> DrawResult) -> Result<(), Error> {
    register_font()?;
    let mut buffer = vec![0u8; width as usize * height as usize * 3];
    {
        let canvas = BitMapBackend::with_buffer(&mut buffer, (width, height)).into_drawing_area();
        canvas.fill(&WHITE).and_then(|()| draw(&canvas)).and_then(|()| canvas.present()).map_err(|e| Error::at(path, format!("cannot draw: {e}")))?;
    }
    film::write_atomically(path, |temp| {
        image::save_buffer_with_format(temp, &buffer, width, height, image::ColorType::Rgb8, image::ImageFormat::Png).map_err(|e| e.to_string())
    })
}

/// One named curve of a log-log plot; points with a non-positive coordinate are left out.
pub struct Curve {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// What a log-log plot shows besides its curves.
pub struct LogLog<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    /// A dashed reference line `(x0, y0, slope)`: y = y0·(x/x0)^slope across the plot.
    pub guide: Option<(f64, f64, f64)>,
}

/// The range that `values` span, widened by a fifth of a decade each way so that markers on
/// the edge stay inside; a decade around a single value.
fn log_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (lo, hi) = values.filter(|v| *v > 0.0 && v.is_finite()).fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return 0.1..10.0;
    }
    let pad = if hi / lo < 1.01 { 10f64.sqrt() } else { 10f64.powf(0.2) };
    lo / pad..hi * pad
}

/// Ticks at 1, 2 and 5 times each power of ten in `range` (only the powers where it spans more
/// than five decades): plotters' own log ticks left a range within one decade with a single
/// label, and crowded others.
fn log_ticks(range: &std::ops::Range<f64>) -> Vec<f64> {
    let (lo, hi) = (range.start.log10().floor() as i32, range.end.log10().ceil() as i32);
    let steps: &[f64] = if hi - lo > 5 { &[1.0] } else { &[1.0, 2.0, 5.0] };
    (lo..=hi).flat_map(|e| steps.iter().map(move |m| m * 10f64.powi(e))).filter(|t| range.contains(t)).collect()
}

/// A tick value with just the decimals it needs: `0.002`, `5`, `2000`.
fn tick_label(v: f64) -> String {
    format!("{v:.*}", (-v.log10().floor()).max(0.0) as usize)
}

/// The upper corner of the plot area that fewer of `points` fall in (upper right on a tie), so
/// that the legend covers no data: rising curves leave the upper left free, falling ones the
/// upper right.
fn legend_corner(points: &[(f64, f64)], x: &std::ops::Range<f64>, y: &std::ops::Range<f64>) -> SeriesLabelPosition {
    let fraction = |v: f64, r: &std::ops::Range<f64>| (v / r.start).log10() / (r.end / r.start).log10();
    let upper: Vec<f64> = points.iter().filter(|p| fraction(p.1, y) > 0.6).map(|p| fraction(p.0, x)).collect();
    let (left, right) = (upper.iter().filter(|&&u| u < 0.45).count(), upper.iter().filter(|&&u| u > 0.55).count());
    if left < right {
        SeriesLabelPosition::UpperLeft
    } else {
        SeriesLabelPosition::UpperRight
    }
}

/// Draws `curves` as lines with markers on log-log axes, each in its own colour with a legend
/// entry, and writes the PNG (`write_png`).
pub fn write_log_log(path: &Path, size: (u32, u32), plot: &LogLog, curves: &[Curve]) -> Result<(), Error> {
    let positive = |&&(x, y): &&(f64, f64)| x > 0.0 && y > 0.0 && x.is_finite() && y.is_finite();
    let all = || curves.iter().flat_map(|c| c.points.iter().filter(positive));
    let (x_range, y_range) = (log_range(all().map(|p| p.0)), log_range(all().map(|p| p.1)));
    // Evenly spaced along viridis but short of its light yellow end, which is hard to see on white.
    let colour_of = |i: usize| colour(if curves.len() < 2 { 0.0 } else { 0.85 * i as f64 / (curves.len() - 1) as f64 });
    write_png(path, size, |canvas| {
        let mut chart = ChartBuilder::on(canvas)
            .caption(plot.title, (FONT, 18))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(72)
            .build_cartesian_2d(x_range.clone().log_scale(), y_range.clone().log_scale().with_key_points(log_ticks(&y_range)))?;
        chart
            .configure_mesh()
            .x_desc(plot.x_label)
            .y_desc(plot.y_label)
            // Counts (triangles) get exponents; seconds keep their decimals.
            .x_label_formatter(&|x| if *x >= 1e3 { format!("{x:.0e}") } else { format!("{x:.3}") })
            .y_label_formatter(&|y| tick_label(*y))
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .draw()?;
        if let Some((x0, y0, slope)) = plot.guide {
            let ends = [x_range.start, x_range.end].map(|x| (x, y0 * (x / x0).powf(slope)));
            chart
                .draw_series([plotters::element::DashedPathElement::new(ends, 6, 4, BLACK.mix(0.6).stroke_width(1))])?
                .label(format!("slope {slope}"))
                .legend(|(x, y)| plotters::element::DashedPathElement::new([(x, y), (x + 20, y)], 4, 3, BLACK.mix(0.6)));
        }
        for (i, curve) in curves.iter().enumerate() {
            let style = colour_of(i).stroke_width(2);
            let points: Vec<(f64, f64)> = curve.points.iter().filter(positive).copied().collect();
            chart
                .draw_series([PathElement::new(points.clone(), style)])?
                .label(&curve.name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, style.filled())))?;
        }
        chart
            .configure_series_labels()
            .position(legend_corner(&all().copied().collect::<Vec<_>>(), &x_range, &y_range))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 13))
            .draw()?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_map_runs_dark_to_light_and_clamps() {
        let luma = |c: RGBColor| 0.2126 * c.0 as f64 + 0.7152 * c.1 as f64 + 0.0722 * c.2 as f64;
        let steps: Vec<f64> = (0..=20).map(|i| luma(colour(i as f64 / 20.0))).collect();
        assert!(steps.windows(2).all(|w| w[1] > w[0]), "lightness must increase: {steps:?}");
        assert_eq!(colour(-1.0), colour(0.0));
        assert_eq!(colour(2.0), colour(1.0));
    }

    #[test]
    fn log_ticks_are_one_two_five_per_decade_and_read_plainly() {
        assert_eq!(log_ticks(&(1.3..9.0)), [2.0, 5.0]);
        assert_eq!(log_ticks(&(0.0015..0.03)), [0.002, 0.005, 0.01, 0.02]);
        assert_eq!(log_ticks(&(0.5..2e6)), [1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6], "over five decades, powers only");
        let labels: Vec<String> = [0.002, 0.05, 1.0, 5.0, 2000.0].map(tick_label).into();
        assert_eq!(labels, ["0.002", "0.05", "1", "5", "2000"]);
    }

    #[test]
    fn the_legend_goes_to_the_upper_corner_the_curves_leave_free() {
        let (x, y) = (1.0..1e4, 1.0..1e4);
        let rising = [(2.0, 2.0), (100.0, 100.0), (5e3, 5e3)];
        let falling = [(2.0, 5e3), (100.0, 100.0), (5e3, 2.0)];
        assert!(matches!(legend_corner(&rising, &x, &y), SeriesLabelPosition::UpperLeft));
        assert!(matches!(legend_corner(&falling, &x, &y), SeriesLabelPosition::UpperRight));
    }

    #[test]
    fn png_is_written_with_text_and_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("fastpt-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.png");
        write_png(&path, (64, 32), |canvas| canvas.draw_text("Ag", &(FONT, 20).into_font().color(&BLACK), (4, 4))).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (64, 32));
        // The embedded font drew something dark on the white canvas.
        assert!(img.pixels().any(|p| p.0.iter().all(|&c| c < 64)));
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "no temporary files left");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
