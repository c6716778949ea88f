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

/// Seconds OIDN is expected to take on `megapixels`, for `--time`: measured on 2 cores with
/// albedo and normal, prefiltering included for `high`, rounded up, for the instruction set
/// OIDN's CPU kernels will use (they are 2–3× faster with AVX-512). `megapixels` is the
/// image's; the mirrored border is counted in the rates.
pub fn estimated_seconds(quality: DenoiseQuality, megapixels: f64) -> f64 {
    let rates = if avx512() { &AVX512 } else { &AVX2 };
    let per_megapixel = match quality {
        DenoiseQuality::Fast => rates.per_megapixel[0],
        DenoiseQuality::Balanced => rates.per_megapixel[1],
        DenoiseQuality::High => rates.per_megapixel[2],
    };
    rates.startup + per_megapixel * megapixels
}

/// Whether OIDN's CPU device runs its AVX-512 kernels (it needs these four extensions).
fn avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    return is_x86_feature_detected!("avx512f")
        && is_x86_feature_detected!("avx512bw")
        && is_x86_feature_detected!("avx512dq")
        && is_x86_feature_detected!("avx512vl");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// The denoised radiance of `film`, which must carry features (`Film::features`).
#[cfg(feature = "oidn")]
pub fn denoise(film: &Film, quality: DenoiseQuality) -> Result<Vec<Vec3A>, Error> {
    let fail = |what: &str, e: oidn::Error| Error::msg(format!("OIDN: {what}: {e:?}"));
    let features = film.features.as_ref().ok_or_else(|| Error::msg("--denoise needs the albedo and normal layers"))?;
    let (width, height) = (film.width as usize, film.height as usize);
    let (w, h) = (width + 2 * BORDER, height + 2 * BORDER);
    let flat = |v: &[Vec3A]| mirrored(v, width, height).iter().flat_map(|p| p.to_array()).collect::<Vec<f32>>();
    let device = oidn::Device::cpu().map_err(|e| fail("no CPU device", e))?;
    let (mut albedo, mut normal) = (flat(&features.albedo), flat(&features.normal));
    let clean_aux = quality == DenoiseQuality::High;
    if clean_aux {
        prefilter(&device, w, h, c"albedo", &mut albedo).map_err(|e| fail("albedo prefilter", e))?;
        prefilter(&device, w, h, c"normal", &mut normal).map_err(|e| fail("normal prefilter", e))?;
    }
    let mut filter = oidn::RayTracing::try_new(&device).map_err(|e| fail("no RT filter", e))?;
    filter.image_dimensions(w, h).hdr(true).albedo_normal(&albedo, &normal).clean_aux(clean_aux).filter_quality(match quality {
        DenoiseQuality::Fast => oidn::Quality::Fast,
        DenoiseQuality::Balanced => oidn::Quality::Balanced,
        DenoiseQuality::High => oidn::Quality::High,
    });
    // What the camera rays saw of lights is left out and added back afterwards: it has no
    // noise to remove, and OIDN blurred the light's edges (98% of the denoised Cornell box's
    // squared error was in its 134 light pixels). The difference is non-negative, as every
    // sample's emitted part is part of its radiance, up to rounding.
    let scattered: Vec<Vec3A> = film.mean.iter().zip(&features.emitted).map(|(&l, &e)| (l - e).max(Vec3A::ZERO)).collect();
    let color = flat(&scattered);
    let mut out = vec![0.0f32; color.len()];
    filter.filter(&color, &mut out).map_err(|e| fail("filter", e))?;
    let at = |x: usize, y: usize| Vec3A::from_slice(&out[3 * ((y + BORDER) * w + x + BORDER)..]);
    let denoised: Vec<Vec3A> = (0..height).flat_map(|y| (0..width).map(move |x| (x, y))).map(|(x, y)| at(x, y)).collect();
    Ok(with_means_of(denoised, &scattered).into_iter().zip(&features.emitted).map(|(d, &e)| d + e).collect())
}

/// `denoised` scaled per channel so that its image mean is `render`'s. The render's mean is
/// unbiased and OIDN's is not: on the Cornell box at 4 spp it moved the channel means by
/// +1.1% to +3.1% (`balanced`, `high`) and +5% to +8% (`fast`), always upwards. The scale
/// takes that bias out of the means and from every pixel in proportion; measured on
/// `cornell-box` and `cornell-glass` at 4 to 64 spp, RMSE fell 4–7% and relMSE rose 1–3%.
#[cfg(feature = "oidn")]
fn with_means_of(mut denoised: Vec<Vec3A>, render: &[Vec3A]) -> Vec<Vec3A> {
    let sum = |v: &[Vec3A]| v.iter().fold(glam::DVec3::ZERO, |s, p| s + p.as_dvec3());
    let (want, got) = (sum(render), sum(&denoised));
    let scale = glam::DVec3::select(got.cmpgt(glam::DVec3::ZERO), want / got, glam::DVec3::ONE).as_vec3a();
    denoised.iter_mut().for_each(|p| *p *= scale);
    denoised
}

/// Pixels of mirrored image the denoiser sees around each side. OIDN's network pads its
/// input itself, and on a flat sky it then makes bands at the image's edges: a constant
/// 0.5, 0.25, 1 came out 15–33% off in the outer 2–3 pixels (0.4% inside). 8 mirrored
/// pixels leave 0.6% there. 16 gave 0.5%, but a diffuse plane under a white sky (128², 8 spp)
/// showed the outer 3 pixels at an RMS error of 0.82% with 8 and 0.71% with 16 (0.42%
/// inside), while 16 cost 6% more pixels: `balanced` at 512² took 0.86 s against 0.94 s
/// (medians of 6), and on the common scene at 24 spp relMSE was 1% lower with 8 for each of
/// three seeds.
#[cfg(feature = "oidn")]
const BORDER: usize = 8;

/// `image` (`width`×`height`) with `BORDER` pixels mirrored around it (edge pixels repeated,
/// as in `abc|cba`), row-major, `width + 2·BORDER` wide.
#[cfg(feature = "oidn")]
fn mirrored(image: &[Vec3A], width: usize, height: usize) -> Vec<Vec3A> {
    // Index into 0..n of position i on the padded axis, reflected at both ends (repeatedly,
    // for images narrower than the border).
    let reflect = |i: usize, n: usize| {
        let period = 2 * n;
        let j = (i + period - BORDER % period) % period;
        if j < n {
            j
        } else {
            period - 1 - j
        }
    };
    let (w, h) = (width + 2 * BORDER, height + 2 * BORDER);
    (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).map(|(x, y)| image[reflect(y, height) * width + reflect(x, width)]).collect()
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

/// OIDN's time on one instruction set: seconds to start, and per megapixel for `fast`,
/// `balanced` and `high`.
struct Rates {
    startup: f64,
    per_megapixel: [f64; 3],
}

// Measured with `fastpt --denoise` on the Cornell box at 512² and 1920×1080, 2 cores, mirrored
// border included; rounded up, since an underestimate overruns the budget.
// AVX-512 (Intel Xeon, 2026-12-15): 1.83, 2.96 and 13.7 s at 1080p (`high` runs three
// filters), i.e. 0.88, 1.43 and 6.6 s per megapixel.
const AVX512: Rates = Rates { startup: 0.05, per_megapixel: [1.0, 1.7, 7.5] };
// AVX2 (AMD EPYC, 2026-12-20): 3.65, 6.1 and 31.9 s at 1080p, 0.51, 1.05 and 4.58 s at 512²:
// 1.7, 2.8 and 15 s per megapixel after a start of 0.06, 0.32 and 0.63 s.
const AVX2: Rates = Rates { startup: 0.3, per_megapixel: [2.0, 3.4, 17.5] };

#[cfg(all(test, feature = "oidn"))]
mod tests {
    use super::*;

    #[test]
    fn the_border_mirrors_the_image_about_its_edges() {
        let (width, height) = (3, 2);
        let image: Vec<Vec3A> = (0..6).map(|i| Vec3A::splat(i as f32)).collect();
        let padded = mirrored(&image, width, height);
        let w = width + 2 * BORDER;
        assert_eq!(padded.len(), w * (height + 2 * BORDER));
        let at = |x: isize, y: isize| padded[((y + BORDER as isize) as usize) * w + (x + BORDER as isize) as usize].x;
        // The image itself, then its mirror images: x = -1 is x = 0, x = 3 is x = 2, x = 5 is x = 0.
        assert_eq!((0..3).map(|x| at(x, 1)).collect::<Vec<_>>(), [3.0, 4.0, 5.0]);
        assert_eq!([at(-1, 0), at(-2, 0), at(3, 0), at(4, 0), at(5, 0), at(6, 0)], [0.0, 1.0, 2.0, 1.0, 0.0, 0.0]);
        assert_eq!([at(0, -1), at(0, 2), at(0, 3), at(0, 4)], [0.0, 3.0, 0.0, 0.0]);
        // The border is wider than the image, so the reflection keeps going with period 6 out
        // to the padded image's first and last columns: x = -8 is x = -2, x = 9 is x = 3.
        assert_eq!([at(-8, 0), at(-7, 0), at(9, 0), at(10, 0)], [1.0, 0.0, 2.0, 1.0]);
    }

    #[test]
    fn the_denoised_image_gets_the_renders_channel_means() {
        let render = [Vec3A::new(1.0, 0.0, 2.0), Vec3A::new(3.0, 0.0, 2.0)];
        let denoised = vec![Vec3A::new(1.5, 0.0, 1.0), Vec3A::new(2.5, 0.0, 3.0)];
        // Red already has the mean 2; blue's 2 is 1.0× its own; green has nothing to scale.
        assert_eq!(with_means_of(denoised.clone(), &render), denoised);
        let brighter: Vec<Vec3A> = denoised.iter().map(|&p| p * Vec3A::new(2.0, 1.0, 4.0)).collect();
        assert_eq!(with_means_of(brighter, &render), denoised);
    }
}
