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
    if ok { Ok(()) } else { Err(Error::msg("the embedded DejaVu Sans font does not load")) }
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
        canvas
            .fill(&WHITE)
            .and_then(|()| draw(&canvas))
            .and_then(|()| canvas.present())
            .map_err(|e| Error::at(path, format!("cannot draw: {e}")))?;
    }
    film::write_atomically(path, |temp| {
        image::save_buffer_with_format(temp, &buffer, width, height, image::ColorType::Rgb8, image::ImageFormat::Png)
            .map_err(|e| e.to_string())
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
    fn png_is_written_with_text_and_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("fastpt-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.png");
        write_png(&path, (64, 32), |canvas| {
            canvas.draw_text("Ag", &(FONT, 20).into_font().color(&BLACK), (4, 4))
        })
        .unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (64, 32));
        // The embedded font drew something dark on the white canvas.
        assert!(img.pixels().any(|p| p.0.iter().all(|&c| c < 64)));
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "no temporary files left");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
