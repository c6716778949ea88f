//! The film: per-pixel means and their variances, and atomic EXR/PNG output.

use crate::error::Error;
use crate::material::linear_to_srgb;
use glam::Vec3A;
use std::path::{Path, PathBuf};

/// A rendered image: per-pixel mean radiance and the estimated variance of that mean.
#[derive(Clone, Debug)]
pub struct Film {
    pub width: u32,
    pub height: u32,
    pub mean: Vec<Vec3A>,
    /// Sample variance / sample count, per channel: the squared standard error of `mean`.
    pub variance_of_mean: Vec<Vec3A>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Exr,
    Png,
}

impl Format {
    pub fn from_path(path: &Path) -> Result<Format, Error> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("exr") => Ok(Format::Exr),
            Some("png") => Ok(Format::Png),
            _ => Err(Error::at(path, "unknown output format: use .exr (linear) or .png (sRGB)")),
        }
    }
}

/// A sibling temporary file: writes go there and are renamed into place, so a failed or
/// interrupted write never leaves a partial output.
fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Fails early, before a long render, if `path` cannot be written.
pub fn check_writable(path: &Path) -> Result<Format, Error> {
    let format = Format::from_path(path)?;
    let temp = temp_path(path);
    std::fs::File::create(&temp).map_err(|e| Error::at(path, format!("cannot write output: {e}")))?;
    let _ = std::fs::remove_file(&temp);
    if path.is_dir() {
        return Err(Error::at(path, "cannot write output: is a directory"));
    }
    Ok(format)
}

/// Writes `film` by extension: `.exr` linear float RGB, `.png` sRGB 8-bit scaled by 2^exposure.
pub fn write(film: &Film, path: &Path, exposure: f32) -> Result<(), Error> {
    let format = Format::from_path(path)?;
    write_atomically(path, |temp| match format {
        Format::Exr => write_exr(film, temp),
        Format::Png => write_png(film, temp, exposure),
    })
}

/// Runs `write` on the temporary sibling of `path` and renames it into place; on failure the
/// temporary file is removed and the error names `path`.
pub(crate) fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<(), String>) -> Result<(), Error> {
    let temp = temp_path(path);
    write(&temp).and_then(|()| std::fs::rename(&temp, path).map_err(|e| e.to_string())).map_err(|e| {
        let _ = std::fs::remove_file(&temp);
        Error::at(path, format!("cannot write output: {e}"))
    })
}

fn write_exr(film: &Film, path: &Path) -> Result<(), String> {
    use exr::prelude::*;
    let w = film.width as usize;
    let channels = SpecificChannels::rgb(|Vec2(x, y): Vec2<usize>| {
        let m = film.mean[y * w + x];
        (m.x, m.y, m.z)
    });
    // Increasing, not the default unspecified order: the tiles are compressed in parallel and
    // would otherwise be stored as they finish, so the same image gave different files.
    let encoding = Encoding { line_order: LineOrder::Increasing, ..Encoding::FAST_LOSSLESS };
    Image::from_encoded_channels((w, film.height as usize), encoding, channels).write().to_file(path).map_err(|e| e.to_string())
}

fn write_png(film: &Film, path: &Path, exposure: f32) -> Result<(), String> {
    let scale = exposure.exp2();
    let encode = |v: f32| (linear_to_srgb((v * scale).clamp(0.0, 1.0)) * 255.0 + 0.5) as u8;
    let bytes: Vec<u8> = film.mean.iter().flat_map(|m| [encode(m.x), encode(m.y), encode(m.z)]).collect();
    image::save_buffer_with_format(path, &bytes, film.width, film.height, image::ColorType::Rgb8, image::ImageFormat::Png)
        .map_err(|e| e.to_string())
}

/// Reads an EXR's RGB channels as written by `write` (for tests and comparisons).
pub fn read_exr(path: &Path) -> Result<(u32, u32, Vec<Vec3A>), crate::error::Error> {
    use exr::prelude::*;
    let image = read_first_rgba_layer_from_file(
        path,
        |resolution, _| (resolution.width(), vec![Vec3A::ZERO; resolution.width() * resolution.height()]),
        |(w, pixels), pos, (r, g, b, _a): (f32, f32, f32, f32)| pixels[pos.y() * *w + pos.x()] = Vec3A::new(r, g, b),
    )
    .map_err(|e| crate::error::Error::at(path, format!("cannot read EXR: {e}")))?;
    let size = image.layer_data.size;
    Ok((size.width() as u32, size.height() as u32, image.layer_data.channel_data.pixels.1))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn film() -> Film {
        let mean = vec![Vec3A::new(0.25, 1.5, 0.0), Vec3A::new(0.0, 0.5, 2.0), Vec3A::ONE, Vec3A::ZERO];
        Film { width: 2, height: 2, variance_of_mean: vec![Vec3A::ZERO; 4], mean }
    }

    #[test]
    fn exr_round_trips_linear_values() {
        let dir = std::env::temp_dir().join(format!("fastpt-film-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.exr");
        write(&film(), &path, 0.0).unwrap();
        let (w, h, pixels) = read_exr(&path).unwrap();
        assert_eq!((w, h), (2, 2));
        assert_eq!(pixels, film().mean);
        let png = dir.join("a.png");
        write(&film(), &png, 0.0).unwrap();
        let img = image::open(&png).unwrap().to_rgb8();
        // 0.25 linear is 137 in sRGB; 1.5 clamps to 255.
        assert_eq!(img.get_pixel(0, 0).0, [137, 255, 0]);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 2, "no temporary files left");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_same_image_gives_the_same_exr_bytes() {
        // Many tiles, some flat (quick to compress) and some noisy, so parallel compression
        // finishes them out of order.
        let (width, height) = (512, 320);
        let mean = (0..width * height)
            .map(|i| if (i % width / 64 + i / width / 64) % 2 == 0 { Vec3A::ONE } else { Vec3A::splat((i as f32 * 0.37).sin()) })
            .collect();
        let film = Film { width, height, variance_of_mean: vec![Vec3A::ZERO; (width * height) as usize], mean };
        let dir = std::env::temp_dir().join(format!("fastpt-film-bytes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.exr");
        let bytes = |_: u32| {
            write(&film, &path, 0.0).unwrap();
            std::fs::read(&path).unwrap()
        };
        let first = bytes(0);
        assert!((1..8).all(|i| bytes(i) == first), "EXR bytes differ between writes of one image");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unknown_extension_is_an_error() {
        assert!(Format::from_path(Path::new("x.jpg")).is_err());
        assert_eq!(Format::from_path(Path::new("x.EXR")).unwrap(), Format::Exr);
    }
}
