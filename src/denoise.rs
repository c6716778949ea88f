//! `--denoise`: Intel Open Image Denoise's `RT` filter on the finished image, guided by the
//! albedo and normal feature layers, on the CPU as Cycles does. The library comes from
//! `scripts/setup-oidn`; a build without the `oidn` feature refuses `--denoise` and says how to
//! get it.

use crate::error::Error;
use crate::film::Film;
use glam::Vec3A;
use serde::Deserialize;

/// OIDN's quality setting. With `high`, albedo and normal are denoised first and the main
/// filter told they are clean (`cleanAux`), OIDN's recipe for final frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DenoiseQuality {
    Fast,
    Balanced,
    #[default]
    High,
}

/// Seconds OIDN is expected to take on `megapixels`, for `--time`: measured on 2 cores
/// (AVX-512) with albedo and normal, prefiltering included for `high`, rounded up.
pub fn estimated_seconds(quality: DenoiseQuality, megapixels: f64) -> f64 {
    let per_megapixel = match quality {
        DenoiseQuality::Fast => FAST_SECONDS_PER_MP,
        DenoiseQuality::Balanced => BALANCED_SECONDS_PER_MP,
        DenoiseQuality::High => HIGH_SECONDS_PER_MP,
    };
    STARTUP_SECONDS + per_megapixel * megapixels
}

/// The denoised radiance of `film`, which must carry features (`Film::features`).
#[cfg(feature = "oidn")]
pub fn denoise(film: &Film, quality: DenoiseQuality) -> Result<Vec<Vec3A>, Error> {
    let fail = |what: &str, e: oidn::Error| Error::msg(format!("OIDN: {what}: {e:?}"));
    let features = film.features.as_ref().ok_or_else(|| Error::msg("--denoise needs the albedo and normal layers"))?;
    let (w, h) = (film.width as usize, film.height as usize);
    let flat = |v: &[Vec3A]| v.iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>();
    let device = oidn::Device::cpu().map_err(|e| fail("no CPU device", e))?;
    let (mut albedo, mut normal) = (flat(&features.albedo), flat(&features.normal));
    let clean_aux = quality == DenoiseQuality::High;
    if clean_aux {
        prefilter(&device, w, h, c"albedo", &mut albedo).map_err(|e| fail("albedo prefilter", e))?;
        prefilter(&device, w, h, c"normal", &mut normal).map_err(|e| fail("normal prefilter", e))?;
    }
    let mut filter = oidn::RayTracing::try_new(&device).map_err(|e| fail("no RT filter", e))?;
    filter
        .image_dimensions(w, h)
        .hdr(true)
        .albedo_normal(&albedo, &normal)
        .clean_aux(clean_aux)
        .filter_quality(match quality {
            DenoiseQuality::Fast => oidn::Quality::Fast,
            DenoiseQuality::Balanced => oidn::Quality::Balanced,
            DenoiseQuality::High => oidn::Quality::High,
        });
    let color = flat(&film.mean);
    let mut out = vec![0.0f32; color.len()];
    filter.filter(&color, &mut out).map_err(|e| fail("filter", e))?;
    Ok(out.chunks_exact(3).map(|c| Vec3A::new(c[0], c[1], c[2])).collect())
}

/// Denoises an auxiliary image in place: the `RT` filter with only that image (`name` is
/// "albedo" or "normal") as input, which the safe wrapper does not offer.
#[cfg(feature = "oidn")]
fn prefilter(device: &oidn::Device, w: usize, h: usize, name: &std::ffi::CStr, image: &mut [f32]) -> Result<(), oidn::Error> {
    use oidn::sys::*;
    let input = image.to_vec();
    // SAFETY: both images are w·h FLOAT3 host arrays that outlive the synchronous execution;
    // the filter is released before returning, and the device's error state is read (and so
    // cleared) before the safe API sees the device again.
    unsafe {
        let filter = oidnNewFilter(device.raw(), c"RT".as_ptr());
        let format = OIDNFormat_OIDN_FORMAT_FLOAT3;
        oidnSetSharedFilterImage(filter, name.as_ptr(), input.as_ptr() as *mut _, format, w, h, 0, 0, 0);
        oidnSetSharedFilterImage(filter, c"output".as_ptr(), image.as_mut_ptr() as *mut _, format, w, h, 0, 0, 0);
        oidnSetFilterInt(filter, c"quality".as_ptr(), OIDNQuality_OIDN_QUALITY_HIGH);
        oidnCommitFilter(filter);
        oidnExecuteFilter(filter);
        oidnReleaseFilter(filter);
    }
    device.get_error()
}

/// Whether this build can denoise; checked before rendering, so a render is not wasted.
pub fn available() -> Result<(), Error> {
    if cfg!(feature = "oidn") {
        Ok(())
    } else {
        Err(Error::msg("--denoise needs the `oidn` feature: run `scripts/setup-oidn` and build with the default features"))
    }
}

#[cfg(not(feature = "oidn"))]
pub fn denoise(_: &Film, _: DenoiseQuality) -> Result<Vec<Vec3A>, Error> {
    available().map(|()| unreachable!("available() refuses builds without oidn"))
}

// Measured with `fastpt --denoise` at 512² on the common scene (2 threads, AVX-512, under
// load): 0.18 s fast, 0.32 s balanced, 1.64–1.71 s high (three filters); rounded up.
const STARTUP_SECONDS: f64 = 0.05;
const FAST_SECONDS_PER_MP: f64 = 0.8;
const BALANCED_SECONDS_PER_MP: f64 = 1.4;
const HIGH_SECONDS_PER_MP: f64 = 7.0;
