//! The film: per-pixel sample sums while rendering (`Accumulator`), the finished image with
//! its per-pixel standard error and sample count (`Film`), and atomic EXR/PNG output.

use crate::error::Error;
use crate::material::linear_to_srgb;
use glam::{DVec3, Vec3A};
use std::path::{Path, PathBuf};

/// The largest radiance a sample may have in any channel, relative to its render's scale
/// (`sum_exponent`), so that its square, an
/// `ExactSum` term, stays below 2^64. A larger sample is counted and set to zero, as a
/// non-finite one is.
pub const RADIANCE_LIMIT: f32 = 4294967296.0;

/// The largest magnitude of `sum_exponent`: f32 brightness needs less than ±150, and 2e stays a
/// normal f64 exponent (`pow2`).
pub const SUM_EXPONENT_LIMIT: i32 = 400;

/// The power of two a render's exact sums are scaled by, from its lights' `brightness`
/// (`LightCollection::sum_exponent`): radiance then lies within the grid's range
/// (2^−41 to `RADIANCE_LIMIT` kept exactly) relative to it, whatever the scene's units. A
/// scene with walls emitting 10^−30 or 10^30 renders as one emitting 1.
pub fn sum_exponent(brightness: f32) -> i32 {
    if brightness.is_finite() && brightness > 0.0 {
        let limit = SUM_EXPONENT_LIMIT as f64;
        (brightness as f64).log2().floor().clamp(-limit, limit) as i32
    } else {
        0
    }
}

/// 2^e, built from its bits: it is taken twice per sample, where `powi`'s loop of
/// multiplications would cost more. `sum_exponent`'s range keeps 2e a normal f64 exponent.
#[inline]
fn pow2(e: i32) -> f64 {
    debug_assert!((-1022..=1023).contains(&e), "2^{e} is not a normal f64");
    f64::from_bits(((1023 + e) as u64) << 52)
}

/// A sum of reals kept exactly on the grid of multiples of 2^-64, as a 192-bit two's
/// complement integer in units of 2^-64 (three little-endian 64-bit limbs). Exact sums do not
/// depend on the order or grouping of their terms, so a pixel's samples give the same bits
/// whether they were taken in one render or in passes, shards on other machines or a resumed
/// render, and merging parts is plain addition. Each term is rounded to the grid (half away
/// from zero): an f32
/// radiance of at least 2^-41 and a squared radiance of at least 2^-17 are kept exactly, and
/// smaller ones to 2^-64 absolutely. Terms are below 2^64 and a pixel takes fewer than 2^32
/// samples, so sums stay below 2^96 and cannot overflow.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExactSum(pub [u64; 3]);

impl ExactSum {
    /// Adds `t`, whose magnitude must be below 2^64, rounded to the grid.
    #[inline(always)]
    pub fn add(&mut self, t: f64) {
        debug_assert!(t.abs() < 18446744073709551616.0, "{t} is out of an exact sum's range");
        let bits = t.to_bits();
        let exponent = ((bits >> 52) & 0x7ff) as i32;
        // t = mantissa · 2^(exponent − 1075), i.e. mantissa · 2^(exponent − 1011) grid units;
        // subnormals are far below the grid and round to zero.
        let mantissa = (bits & ((1 << 52) - 1)) | (1 << 52);
        let shift = exponent - 1011;
        let units: u128 = if exponent == 0 || shift <= -54 {
            0
        } else if shift >= 0 {
            (mantissa as u128) << shift
        } else {
            (((mantissa >> (-shift - 1)) + 1) >> 1) as u128
        };
        let low = self.0[0] as u128 | (self.0[1] as u128) << 64;
        let (low, carry) = if t < 0.0 { low.overflowing_sub(units) } else { low.overflowing_add(units) };
        let high = if t < 0.0 { self.0[2].wrapping_sub(carry as u64) } else { self.0[2].wrapping_add(carry as u64) };
        self.0 = [low as u64, (low >> 64) as u64, high];
    }

    /// The exact sum of both.
    pub fn merged(&self, other: &ExactSum) -> ExactSum {
        let (a, b) = (self.0[0] as u128 | (self.0[1] as u128) << 64, other.0[0] as u128 | (other.0[1] as u128) << 64);
        let (low, carry) = a.overflowing_add(b);
        ExactSum([low as u64, (low >> 64) as u64, self.0[2].wrapping_add(other.0[2]).wrapping_add(carry as u64)])
    }

    /// The exact difference `self − other`.
    pub fn minus(&self, other: &ExactSum) -> ExactSum {
        self.merged(&ExactSum([!other.0[0], !other.0[1], !other.0[2]]).merged(&ExactSum([1, 0, 0])))
    }

    /// The sum, rounded to f64 (a function of the exact value alone).
    pub fn to_f64(&self) -> f64 {
        let negative = (self.0[2] as i64) < 0;
        let magnitude = if negative { ExactSum([!self.0[0], !self.0[1], !self.0[2]]).merged(&ExactSum([1, 0, 0])) } else { *self };
        let low = magnitude.0[0] as u128 | (magnitude.0[1] as u128) << 64;
        let value = magnitude.0[2] as f64 * 18446744073709551616.0 + low as f64 / 18446744073709551616.0;
        if negative {
            -value
        } else {
            value
        }
    }
}

/// A buffer's sums as f64: what the image, its standard error and adaptive sampling read.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    pub count: u32,
    pub sum: DVec3,
    pub sum_sq: DVec3,
    /// Sums of cubes and fourth powers, for the kurtosis that says how far the variance
    /// estimate itself can be trusted.
    pub sum_cube: DVec3,
    pub sum_fourth: DVec3,
}

impl Moments {
    /// The fourth central moment per channel (the plug-in estimate).
    pub fn fourth_central_moment(&self) -> DVec3 {
        if self.count == 0 {
            return DVec3::ZERO;
        }
        let n = self.count as f64;
        let (m, m2, m3, m4) = (self.sum / n, self.sum_sq / n, self.sum_cube / n, self.sum_fourth / n);
        (m4 - 4.0 * m * m3 + 6.0 * m * m * m2 - 3.0 * m * m * m * m).max(DVec3::ZERO)
    }

    pub fn mean(&self) -> DVec3 {
        if self.count == 0 {
            DVec3::ZERO
        } else {
            self.sum / self.count as f64
        }
    }

    /// The unbiased sample variance per channel (zero below two samples).
    pub fn variance(&self) -> DVec3 {
        if self.count < 2 {
            return DVec3::ZERO;
        }
        let n = self.count as f64;
        ((self.sum_sq - self.sum * self.sum / n) / (n - 1.0)).max(DVec3::ZERO)
    }
}

/// Running sums of one buffer's samples. The sums of radiance and of its square, which the
/// image and its standard error come from, are exact (`ExactSum`), so any grouping of the
/// samples gives the same bits; the sums of cubes and fourth powers, which only adaptive
/// sampling reads (and which render states do not keep), are f64 sums in index order.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Buffer {
    pub count: u32,
    /// The exact sums hold radiance × 2^−exponent (`sum_exponent`), so that a scene of any
    /// brightness sums on the grid's scale.
    pub exponent: i32,
    pub sum: [ExactSum; 3],
    pub sum_sq: [ExactSum; 3],
    pub sum_cube: DVec3,
    pub sum_fourth: DVec3,
}

impl Buffer {
    /// Adds a sample whose every channel is finite and below `RADIANCE_LIMIT`.
    #[inline(always)]
    fn add(&mut self, l: DVec3) {
        let sq = l * l;
        // Powers of two, so scaling rounds nothing.
        let (scale, scale_sq) = (pow2(-self.exponent), pow2(-2 * self.exponent));
        self.count += 1;
        for c in 0..3 {
            self.sum[c].add(l[c] * scale);
            self.sum_sq[c].add(sq[c] * scale_sq);
        }
        self.sum_cube += sq * l;
        self.sum_fourth += sq * sq;
    }

    /// Both buffers' samples together.
    pub fn merged(&self, other: &Buffer) -> Buffer {
        debug_assert_eq!(self.exponent, other.exponent, "buffers of one render share their scale");
        Buffer {
            count: self.count + other.count,
            exponent: self.exponent,
            sum: std::array::from_fn(|c| self.sum[c].merged(&other.sum[c])),
            sum_sq: std::array::from_fn(|c| self.sum_sq[c].merged(&other.sum_sq[c])),
            sum_cube: self.sum_cube + other.sum_cube,
            sum_fourth: self.sum_fourth + other.sum_fourth,
        }
    }

    /// The sum of the samples added since `earlier`, a copy of this buffer: exact, then rounded once.
    pub fn sum_since(&self, earlier: &Buffer) -> DVec3 {
        DVec3::from_array(std::array::from_fn(|c| self.sum[c].minus(&earlier.sum[c]).to_f64())) * pow2(self.exponent)
    }

    pub fn moments(&self) -> Moments {
        let f64s = |sums: &[ExactSum; 3], power: i32| DVec3::new(sums[0].to_f64(), sums[1].to_f64(), sums[2].to_f64()) * pow2(power);
        Moments {
            count: self.count,
            sum: f64s(&self.sum, self.exponent),
            sum_sq: f64s(&self.sum_sq, 2 * self.exponent),
            sum_cube: self.sum_cube,
            sum_fourth: self.sum_fourth,
        }
    }

    pub fn mean(&self) -> DVec3 {
        self.moments().mean()
    }

    pub fn variance(&self) -> DVec3 {
        self.moments().variance()
    }
}

/// One pixel's samples so far. Its samples are `first..first + count()`: a full render starts
/// at 0, a shard of one (`--samples A..B`) at A.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PixelSums {
    pub first: u32,
    pub samples: Buffer,
    /// Rays the pixel's samples traced: what its samples cost, for adaptive sampling.
    pub rays: u64,
}

impl PixelSums {
    /// Samples taken so far.
    #[inline]
    pub fn count(&self) -> u32 {
        self.samples.count
    }

    /// The index of the next sample.
    #[inline]
    pub fn next_index(&self) -> u32 {
        self.first + self.count()
    }

    /// Adds the next sample (index `next_index()`), whose path traced `rays` rays; a
    /// non-finite value, or one above `RADIANCE_LIMIT`, counts as zero and returns false.
    /// Always inlined (with `Buffer::add` and `ExactSum::add`), so each instruction-set copy of
    /// the tile renderer compiles its own: with BMI2's shifts and no call, 0.7% fewer
    /// instructions on the common scene.
    #[inline(always)]
    pub fn add(&mut self, l: Vec3A, rays: u32) -> bool {
        self.rays += rays as u64;
        let usable = l.is_finite() && (l.abs().max_element() as f64) < RADIANCE_LIMIT as f64 * pow2(self.samples.exponent);
        self.samples.add(if usable { l.as_dvec3() } else { DVec3::ZERO });
        usable
    }

    /// Both pixels' samples together: `other`'s range must follow or precede this one's
    /// without overlap (the caller checks), and the sums are exact, so the order does not matter.
    pub fn merged(&self, other: &PixelSums) -> PixelSums {
        PixelSums { first: self.first.min(other.first), samples: self.samples.merged(&other.samples), rays: self.rays + other.rays }
    }
}

/// An adaptive pixel's estimate (`adaptive`): the means of its passes of samples, each weighted
/// by a weight fixed before the pass was taken (from earlier passes, and its neighbours' samples
/// of the same pass), the weights summing to 1 once the pixel is done. A pixel's own noisy
/// estimate decides how many samples it takes, which biases a plain mean of them (pixels that
/// drew low values stop early); but a weight fixed before its pass cannot depend on that pass's
/// samples, so each term's expectation is its weight's times the pixel's true mean, and so the
/// sum's is the true mean. Unlike keeping a share of the samples apart to decide, every sample
/// counts.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PassWeights {
    /// Σ w_k · (mean of pass k).
    pub sum: DVec3,
    /// Σ w_k: exactly 1 once the pixel is done.
    pub weight: f64,
    /// Σ w_k² / n_k over passes of n_k samples: the estimate's variance is the per-sample
    /// variance times this (1/n for equal weights).
    pub weight_sq: f64,
}

/// How much of a pixel's remaining weight, `1 − PassWeights::weight`, a pass takes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Share {
    /// This fraction (below 1): the pixel takes more passes.
    Part(f64),
    /// All of it: the pixel's last pass.
    Rest,
}

impl PassWeights {
    /// Whether the pixel's weights are spent: it takes no more samples.
    pub fn done(&self) -> bool {
        self.weight == 1.0
    }

    /// Adds a pass of `count` samples summing to `sum`, weighted by `share`.
    pub fn add_pass(&mut self, share: Share, count: u32, sum: DVec3) {
        debug_assert!(count > 0 && !self.done(), "a pass adds samples to a pixel that is not done");
        let w = match share {
            Share::Part(f) => f * (1.0 - self.weight),
            Share::Rest => 1.0 - self.weight,
        };
        self.sum += sum * (w / count as f64);
        self.weight_sq += w * w / count as f64;
        self.weight = if share == Share::Rest { 1.0 } else { self.weight + w };
    }
}

/// One pixel's sums of its paths' features (`--aov albedo,normal,depth`), over all samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FeatureSums {
    pub albedo: DVec3,
    pub normal: DVec3,
    pub depth: f64,
    pub emitted: DVec3,
    /// Samples whose camera ray hit something: `depth` averages over these alone.
    pub hits: u32,
    pub count: u32,
}

impl FeatureSums {
    #[inline]
    pub fn add(&mut self, f: &crate::integrator::PathFeatures) {
        self.count += 1;
        self.albedo += f.albedo.as_dvec3();
        self.normal += f.normal.as_dvec3();
        self.emitted += f.emitted.as_dvec3();
        if f.depth.is_finite() {
            self.depth += f.depth as f64;
            self.hits += 1;
        }
    }
}

/// The feature layers of an image, per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    /// The mean albedo.
    pub albedo: Vec<Vec3A>,
    /// The mean normal, made unit length again (zero where no path found a surface).
    pub normal: Vec<Vec3A>,
    /// The mean camera-ray hit distance over the samples that hit (infinite where none did).
    pub depth: Vec<f32>,
    /// The mean radiance the camera rays found themselves (`PathFeatures::emitted`).
    pub emitted: Vec<Vec3A>,
}

/// The per-pixel sums of a render in progress, row-major.
#[derive(Clone, Debug)]
pub struct Accumulator {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<PixelSums>,
    /// Per-pixel feature sums, for renders that record features (`RenderSettings::features`).
    pub features: Option<Vec<FeatureSums>>,
    /// Per-pixel pass weights, once an adaptive render has weighted its first passes.
    pub weights: Option<Vec<PassWeights>>,
}

impl Accumulator {
    pub fn new(width: u32, height: u32) -> Accumulator {
        use rayon::prelude::*;
        // Filled in parallel: the first touch of its pages is most of the cost, about 4 µs a
        // page on the VMs measured (45 ms at 512² on one thread).
        let pixels = (0..width as usize * height as usize).into_par_iter().map(|_| PixelSums::default()).collect();
        Accumulator { width, height, pixels, features: None, weights: None }
    }

    /// The film with its exact sums scaled by 2^−`exponent` (`sum_exponent`).
    pub fn with_exponent(mut self, exponent: i32) -> Accumulator {
        use rayon::prelude::*;
        self.pixels.par_iter_mut().for_each(|p| p.samples.exponent = exponent);
        self
    }

    /// An empty film that also sums features if `features` (`RenderSettings::features`).
    pub fn with_features(width: u32, height: u32, features: bool) -> Accumulator {
        let sums = features.then(|| vec![FeatureSums::default(); width as usize * height as usize]);
        Accumulator { features: sums, ..Accumulator::new(width, height) }
    }

    /// The image so far: per pixel the mean of its samples, its squared standard error and the
    /// number of samples taken. The squared standard error is the per-sample variance pooled
    /// over the pixel's 3×3 neighbourhood (`pooled_variance`), divided by the pixel's count.
    /// An adaptive render's pixels are their pass-weighted means (`PassWeights`), whose squared
    /// standard error is that variance times `weight_sq`; a pixel whose weights are not all
    /// spent (a render stopped early) is normalized by them.
    pub fn film(&self) -> Film {
        use rayon::prelude::*;
        // In parallel, and without an array of every pixel's moments: converting the exact sums
        // takes about 0.2 µs a pixel, and each fresh page of the arrays about 4 µs.
        let (mean, own): (Vec<Vec3A>, Vec<DVec3>) = self
            .pixels
            .par_iter()
            .map(|p| {
                let m = p.samples.moments();
                (Vec3A::from(m.mean().as_vec3()), m.variance())
            })
            .unzip();
        let mut variance = pooled(self.width, self.height, &own);
        drop(own);
        let mean = match &self.weights {
            None => {
                variance.par_iter_mut().zip(&self.pixels).for_each(|(v, p)| *v /= p.count().max(1) as f64);
                mean
            }
            Some(weights) => {
                let weight = |w: &PassWeights| if w.weight > 0.0 { w.weight } else { 1.0 };
                variance.par_iter_mut().zip(weights).for_each(|(v, w)| *v *= w.weight_sq / (weight(w) * weight(w)));
                weights.par_iter().map(|w| Vec3A::from((w.sum / weight(w)).as_vec3())).collect()
            }
        };
        let variance_of_mean = variance;
        Film {
            width: self.width,
            height: self.height,
            mean,
            variance_of_mean,
            spp: self.pixels.iter().map(PixelSums::count).collect(),
            features: self.features.as_ref().map(|sums| Features {
                albedo: sums.iter().map(|f| (f.albedo / f.count.max(1) as f64).as_vec3().into()).collect(),
                normal: sums.iter().map(|f| f.normal.as_vec3().normalize_or_zero().into()).collect(),
                depth: sums.iter().map(|f| if f.hits == 0 { f32::INFINITY } else { (f.depth / f.hits as f64) as f32 }).collect(),
                emitted: sums.iter().map(|f| (f.emitted / f.count.max(1) as f64).as_vec3().into()).collect(),
            }),
            noisy: None,
        }
    }
}

/// Each pixel's per-sample variance averaged over its 3×3 neighbourhood (those of its
/// neighbours inside the image). A pixel's own variance estimate is unreliable at low counts
/// where radiance is heavy-tailed: a pixel whose rare bright paths have not shown up yet has
/// both a low mean and a low variance, so its own standard error would be far too small just
/// when its error is large. Neighbours see the same light paths with independent samples;
/// pooling measured 95% of normalized errors within ±2 (2 pixels per 1000 beyond 5) where the
/// pixel's own variance gave 90% (see docs/TRADEOFF.md).
pub fn pooled_variance(width: u32, height: u32, moments: &[Moments]) -> Vec<DVec3> {
    pooled(width, height, &moments.iter().map(Moments::variance).collect::<Vec<_>>())
}

/// The row-major indices of pixel `i`'s 3×3 neighbourhood inside a `w`×`h` image, itself
/// included.
pub fn neighbourhood(i: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    let (x, y) = (i % w, i / w);
    let xs = x.saturating_sub(1)..(x + 2).min(w);
    (y.saturating_sub(1)..(y + 2).min(h)).flat_map(move |ny| xs.clone().map(move |nx| ny * w + nx))
}

/// Each pixel's `values` averaged over its 3×3 neighbourhood inside the image.
pub fn pooled(width: u32, height: u32, own: &[DVec3]) -> Vec<DVec3> {
    use rayon::prelude::*;
    let (w, h) = (width as usize, height as usize);
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (sum, count) = neighbourhood(i, w, h).fold((DVec3::ZERO, 0.0), |(s, n), j| (s + own[j], n + 1.0));
            sum / count
        })
        .collect()
}

/// A rendered image: per-pixel mean radiance, the estimated variance of that mean, and the
/// number of samples the pixel took.
#[derive(Clone, Debug)]
pub struct Film {
    pub width: u32,
    pub height: u32,
    pub mean: Vec<Vec3A>,
    /// Sample variance / sample count, per channel: the squared standard error of `mean`. In
    /// f64, since squares of f32 radiance leave f32's range (10⁻³⁰ squared is 0 in f32, 10³⁰
    /// squared infinite).
    pub variance_of_mean: Vec<DVec3>,
    /// Samples taken per pixel.
    pub spp: Vec<u32>,
    pub features: Option<Features>,
    /// With `--denoise`, the render before denoising (and `mean` the denoised image).
    pub noisy: Option<Vec<Vec3A>>,
}

/// Extra EXR layers beside the RGB radiance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Aov {
    /// The standard error of each pixel's mean, per channel: layer `stderr` (`stderr.R`, `.G`, `.B`).
    Variance,
    /// Samples taken per pixel: layer `spp` (channel `spp.Y`).
    Spp,
    /// The reflectance at each path's first non-delta vertex: layer `albedo` (`albedo.R`, `.G`, `.B`).
    Albedo,
    /// Its world-space shading normal: layer `normal` (`normal.X`, `.Y`, `.Z`).
    Normal,
    /// The camera ray's hit distance: layer `depth` (channel `depth.Z`, infinite for a miss).
    Depth,
}

impl Aov {
    /// Whether the render must record path features for this layer.
    pub fn is_feature(self) -> bool {
        matches!(self, Aov::Albedo | Aov::Normal | Aov::Depth)
    }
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

/// Writes through `write` to a temporary sibling of `path`, then renames it into place; on any
/// failure the temporary file is removed and the error names `path`.
pub fn write_atomically(path: &Path, write: impl FnOnce(&Path) -> Result<(), String>) -> Result<(), Error> {
    let temp = temp_path(path);
    write(&temp).and_then(|()| std::fs::rename(&temp, path).map_err(|e| e.to_string())).map_err(|e| {
        let _ = std::fs::remove_file(&temp);
        Error::at(path, format!("cannot write output: {e}"))
    })
}

/// Fails early, before a long render, if `path` cannot be written.
pub fn check_writable(path: &Path) -> Result<Format, Error> {
    let format = Format::from_path(path)?;
    check_creatable(path)?;
    Ok(format)
}

/// Fails if a file cannot be written atomically at `path` (whatever its format).
pub fn check_creatable(path: &Path) -> Result<(), Error> {
    let temp = temp_path(path);
    std::fs::File::create(&temp).map_err(|e| Error::at(path, format!("cannot write output: {e}")))?;
    let _ = std::fs::remove_file(&temp);
    if path.is_dir() {
        return Err(Error::at(path, "cannot write output: is a directory"));
    }
    Ok(())
}

/// Writes `film` by extension: `.exr` linear float RGB plus the `aovs` layers, `.png` sRGB
/// 8-bit scaled by 2^exposure.
pub fn write(film: &Film, path: &Path, exposure: f32, aovs: &[Aov]) -> Result<(), Error> {
    let format = Format::from_path(path)?;
    write_atomically(path, |temp| match format {
        Format::Exr => write_exr(film, temp, aovs),
        Format::Png => write_png(film, temp, exposure),
    })
}

fn write_exr(film: &Film, path: &Path, aovs: &[Aov]) -> Result<(), String> {
    use exr::prelude::*;
    let plane = |name: &str, values: Vec<f32>| AnyChannel::new(name, FlatSamples::F32(values));
    let rgb = |prefix: &str, pixels: &[Vec3A], f: fn(f32) -> f32| -> Vec<AnyChannel<FlatSamples>> {
        ["R", "G", "B"]
            .iter()
            .enumerate()
            .map(|(c, channel)| plane(&format!("{prefix}{channel}"), pixels.iter().map(|p| f(p[c])).collect()))
            .collect()
    };
    let mut channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = rgb("", &film.mean, |v| v).into();
    if let Some(noisy) = &film.noisy {
        channels.extend(rgb("noisy.", noisy, |v| v));
    }
    for aov in aovs {
        match aov {
            Aov::Variance => {
                let stderr: Vec<Vec3A> = film.variance_of_mean.iter().map(|v| v.map(f64::sqrt).as_vec3().into()).collect();
                channels.extend(rgb("stderr.", &stderr, |v| v));
            }
            // Exact in f32 up to 2^24 samples.
            Aov::Spp => channels.push(plane("spp.Y", film.spp.iter().map(|&n| n as f32).collect())),
            Aov::Albedo | Aov::Normal | Aov::Depth => {
                let features = film.features.as_ref().ok_or("the render recorded no features")?;
                match aov {
                    Aov::Albedo => channels.extend(rgb("albedo.", &features.albedo, |v| v)),
                    Aov::Normal => channels.extend(
                        ["X", "Y", "Z"]
                            .iter()
                            .enumerate()
                            .map(|(c, n)| plane(&format!("normal.{n}"), features.normal.iter().map(|v| v[c]).collect())),
                    ),
                    _ => channels.push(plane("depth.Z", features.depth.clone())),
                }
            }
        }
    }
    // Increasing, not the default unspecified order: the tiles are compressed in parallel and
    // would otherwise be stored as they finish, so the same image gave different files.
    let encoding = Encoding { line_order: LineOrder::Increasing, ..Encoding::FAST_LOSSLESS };
    let size = (film.width as usize, film.height as usize);
    let layer = Layer::new(size, LayerAttributes::default(), encoding, AnyChannels::sort(channels));
    Image::from_layer(layer).write().to_file(path).map_err(|e| e.to_string())
}

fn write_png(film: &Film, path: &Path, exposure: f32) -> Result<(), String> {
    let scale = exposure.exp2();
    let encode = |v: f32| (linear_to_srgb((v * scale).clamp(0.0, 1.0)) * 255.0 + 0.5) as u8;
    let bytes: Vec<u8> = film.mean.iter().flat_map(|m| [encode(m.x), encode(m.y), encode(m.z)]).collect();
    image::save_buffer_with_format(path, &bytes, film.width, film.height, image::ColorType::Rgb8, image::ImageFormat::Png).map_err(|e| e.to_string())
}

/// One layer of an EXR: the channels `compare` measures and tests read, each row-major with
/// row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Layer {
    pub width: usize,
    pub height: usize,
    /// Channel names without the layer prefix: R, G, B; X, Y, Z; or what the layer has.
    pub names: Vec<String>,
    pub channels: Vec<Vec<f32>>,
}

impl Layer {
    /// The channels as `compare::compare_channels` and `compare::pixel_errors` take them.
    pub fn slices(&self) -> Vec<&[f32]> {
        self.channels.iter().map(Vec::as_slice).collect()
    }

    /// The pixels of an R, G, B layer; `None` for a layer with other channels.
    pub fn rgb(&self) -> Option<Vec<Vec3A>> {
        let [r, g, b] = self.channels.as_slice() else { return None };
        (self.names == ["R", "G", "B"]).then(|| (0..r.len()).map(|i| Vec3A::new(r[i], g[i], b[i])).collect())
    }
}

pub(crate) fn describe_layer(name: &str) -> String {
    if name.is_empty() {
        "main layer".into()
    } else {
        format!("layer `{name}`")
    }
}

/// Reads layer `name` of the EXR at `path`; "" is the main layer. A channel's layer is its
/// full name (the part's layer name, if any, a dot, and the channel's name) up to the last
/// dot; a name without a dot is in the main layer. Of a layer's channels, R, G, B are read if
/// it has them, else X, Y, Z, else all of them in name order (so `spp.Y` or `depth.Z` are one
/// channel, and alpha is left out).
pub fn read_layer(path: &Path, name: &str) -> Result<Layer, Error> {
    use exr::prelude::{read, FlatSamples, ReadChannels as _, ReadLayers as _, Vec2};
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .from_file(path)
        .map_err(|e| Error::at(path, format!("cannot read EXR: {e}")))?;
    let mut layers: Vec<String> = Vec::new();
    let mut found: Vec<(String, Vec2<usize>, &FlatSamples)> = Vec::new();
    for part in &image.layer_data {
        for channel in &part.channel_data.list {
            let full = match &part.attributes.layer_name {
                Some(layer) => format!("{layer}.{}", channel.name),
                None => channel.name.to_string(),
            };
            let (layer, short) = full.rsplit_once('.').unwrap_or(("", &full));
            if layer == name && !found.iter().any(|(n, ..)| n == short) {
                found.push((short.to_string(), part.size, &channel.sample_data));
            }
            if !layers.iter().any(|l| l == layer) {
                layers.push(layer.to_string());
            }
        }
    }
    if found.is_empty() {
        let mut layers: Vec<&str> = layers.iter().map(|l| if l.is_empty() { "main" } else { l }).collect();
        layers.sort_unstable();
        return Err(Error::at(path, format!("has no {} (its layers: {})", describe_layer(name), layers.join(", "))));
    }
    let has_all = |set: [&str; 3]| set.iter().all(|c| found.iter().any(|(n, ..)| n == c));
    let names: Vec<String> = match [["R", "G", "B"], ["X", "Y", "Z"]].into_iter().find(|&set| has_all(set)) {
        Some(set) => set.map(String::from).to_vec(),
        None => {
            let mut all: Vec<String> = found.iter().map(|(n, ..)| n.clone()).collect();
            all.sort_unstable();
            all
        }
    };
    let mut size = None;
    let mut channels = Vec::with_capacity(names.len());
    for channel in &names {
        let (_, channel_size, samples) = found.iter().find(|(n, ..)| n == channel).expect("a found channel");
        let size = *size.get_or_insert(*channel_size);
        if *channel_size != size || samples.len() != size.area() {
            return Err(Error::at(path, format!("{}: channel {channel} is not one sample per pixel of the layer", describe_layer(name))));
        }
        channels.push(samples.values_as_f32().collect());
    }
    let size = size.expect("at least one channel");
    Ok(Layer { width: size.width(), height: size.height(), names, channels })
}

/// Reads layer `layer` of an EXR ("" for the main one) as RGB pixels, as written by `write`.
pub fn read_exr_rgb(path: &Path, layer: &str) -> Result<(u32, u32, Vec<Vec3A>), Error> {
    let l = read_layer(path, layer)?;
    let pixels = l.rgb().ok_or_else(|| Error::at(path, format!("{} is not RGB (its channels: {})", describe_layer(layer), l.names.join(", "))))?;
    Ok((l.width as u32, l.height as u32, pixels))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn film() -> Film {
        let mean = vec![Vec3A::new(0.25, 1.5, 0.0), Vec3A::new(0.0, 0.5, 2.0), Vec3A::ONE, Vec3A::ZERO];
        let variance_of_mean = vec![DVec3::new(0.01, 0.04, 0.0), DVec3::ZERO, DVec3::splat(0.25), DVec3::ONE];
        Film { width: 2, height: 2, variance_of_mean, mean, spp: vec![1, 2, 3, 4000], features: None, noisy: None }
    }

    #[test]
    fn exr_round_trips_linear_values_and_layers() {
        let dir = std::env::temp_dir().join(format!("fastpt-film-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.exr");
        write(&film(), &path, 0.0, &[Aov::Variance, Aov::Spp]).unwrap();
        let (w, h, pixels) = read_exr_rgb(&path, "").unwrap();
        assert_eq!((w, h), (2, 2));
        assert_eq!(pixels, film().mean);
        let (_, _, stderr) = read_exr_rgb(&path, "stderr").unwrap();
        assert_eq!(stderr[0], Vec3A::new(0.1, 0.2, 0.0));
        assert_eq!(stderr[3], Vec3A::ONE);
        let spp = read_layer(&path, "spp").unwrap();
        assert_eq!((spp.names, spp.channels), (vec!["Y".to_string()], vec![vec![1.0, 2.0, 3.0, 4000.0]]));
        // Every channel in the file, by name: exactly these.
        let names = |path: &Path| -> Vec<String> {
            use exr::prelude::*;
            let image = read().no_deep_data().largest_resolution_level().all_channels().first_valid_layer().all_attributes().from_file(path).unwrap();
            image.layer_data.channel_data.list.iter().map(|c| c.name.to_string()).collect()
        };
        assert_eq!(names(&path), ["B", "G", "R", "spp.Y", "stderr.B", "stderr.G", "stderr.R"]);
        write(&film(), &path, 0.0, &[]).unwrap();
        assert_eq!(names(&path), ["B", "G", "R"], "no layers asked, none written");
        let png = dir.join("a.png");
        write(&film(), &png, 0.0, &[]).unwrap();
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
        let n = (width * height) as usize;
        let mean = (0..n)
            .map(|i| {
                if (i % width as usize / 64 + i / width as usize / 64).is_multiple_of(2) {
                    Vec3A::ONE
                } else {
                    Vec3A::splat((i as f32 * 0.37).sin())
                }
            })
            .collect();
        let film = Film { width, height, variance_of_mean: vec![DVec3::ZERO; n], mean, spp: vec![16; n], features: None, noisy: None };
        let dir = std::env::temp_dir().join(format!("fastpt-film-bytes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.exr");
        let bytes = |_: u32| {
            write(&film, &path, 0.0, &[Aov::Variance, Aov::Spp]).unwrap();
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

    #[test]
    fn powers_of_two_from_bits_are_exact() {
        for e in [-800, -400, -64, -1, 0, 1, 41, 400, 800] {
            assert_eq!(pow2(e), 2f64.powi(e), "2^{e}");
        }
    }

    #[test]
    fn exact_sums_do_not_depend_on_order_or_grouping() {
        // Terms of every magnitude the grid holds and below it, both signs.
        let terms: Vec<f64> = (0..4000)
            .map(|i| {
                let x = ((i as f64 * 0.618_033_988_7).fract() - 0.3) * 2f64.powi(i % 97 - 70);
                if i % 11 == 0 {
                    -x
                } else {
                    x
                }
            })
            .collect();
        let sum = |ts: &[f64]| {
            ts.iter().fold(ExactSum::default(), |mut s, &t| {
                s.add(t);
                s
            })
        };
        let forward = sum(&terms);
        let mut reversed = terms.clone();
        reversed.reverse();
        assert_eq!(sum(&reversed), forward);
        let (a, b) = terms.split_at(1234);
        assert_eq!(sum(a).merged(&sum(b)), forward, "two parts merge into the whole");
        assert_eq!(sum(b).merged(&sum(a)), forward);
        // Against an f64 sum, which differs from the exact one only by rounding.
        let naive: f64 = terms.iter().sum();
        assert!((forward.to_f64() - naive).abs() <= 1e-12 * terms.iter().map(|t| t.abs()).sum::<f64>(), "{} vs {naive}", forward.to_f64());
        // Exact on the grid: one unit, a negative total and rounding half away from zero.
        let mut s = ExactSum::default();
        s.add(2f64.powi(-64));
        assert_eq!(s.0, [1, 0, 0]);
        s.add(-3.0 * 2f64.powi(-65));
        assert_eq!(s.0, [u64::MAX, u64::MAX, u64::MAX], "1 - 2 units is -1");
        assert_eq!(s.to_f64(), -(2f64.powi(-64)));
        let mut big = ExactSum::default();
        big.add(1.5 * 2f64.powi(63));
        big.add(1.5 * 2f64.powi(63));
        assert_eq!(big.to_f64(), 3.0 * 2f64.powi(63), "carries into the top limb");
    }

    #[test]
    fn a_pixel_averages_its_samples_and_zeroes_non_finite_ones() {
        let mut p = PixelSums::default();
        for i in 0..10 {
            assert!(p.add(Vec3A::splat(i as f32), 1));
        }
        assert!(!p.add(Vec3A::splat(f32::NAN), 1), "non-finite samples are reported");
        let acc = Accumulator { width: 1, height: 1, pixels: vec![p], features: None, weights: None };
        let film = acc.film();
        assert_eq!(film.mean[0], Vec3A::splat(45.0 / 11.0), "the NaN counts as a zero");
        assert_eq!(film.spp, [11]);
        let values: Vec<f64> = (0..10).map(f64::from).chain([0.0]).collect();
        let m = values.iter().sum::<f64>() / 11.0;
        let var = values.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / 10.0;
        assert!((film.variance_of_mean[0].x - var / 11.0).abs() < 1e-12);
    }

    #[test]
    fn pass_weights_weight_each_pass_mean_and_end_at_exactly_one() {
        // Passes of 4, 2 and 6 samples with means 1, 4 and 2: a half of the weight, then a
        // fifth of the remaining half, then the rest (0.4).
        let mut w = PassWeights::default();
        w.add_pass(Share::Part(0.5), 4, DVec3::splat(4.0));
        w.add_pass(Share::Part(0.2), 2, DVec3::splat(8.0));
        assert!(!w.done());
        w.add_pass(Share::Rest, 6, DVec3::splat(12.0));
        assert!(w.done(), "the last pass spends the weight exactly: {}", w.weight);
        assert!((w.sum.x - (0.5 * 1.0 + 0.1 * 4.0 + 0.4 * 2.0)).abs() < 1e-12);
        assert!((w.weight_sq - (0.25 / 4.0 + 0.01 / 2.0 + 0.16 / 6.0)).abs() < 1e-12);
        // The image reads the weighted mean, with the per-sample variance times Σ w²/n.
        let mut p = PixelSums::default();
        for v in [0.0, 2.0, 0.0, 2.0] {
            p.add(Vec3A::splat(v), 1);
        }
        let acc = Accumulator { width: 1, height: 1, pixels: vec![p], features: None, weights: Some(vec![w]) };
        let film = acc.film();
        assert!((film.mean[0].x as f64 - 1.7).abs() < 1e-6);
        assert!((film.variance_of_mean[0].x - (4.0 / 3.0) * w.weight_sq).abs() < 1e-12);
    }

    #[test]
    fn standard_errors_pool_the_variance_of_the_neighbourhood_inside_the_image() {
        // A 3×2 image whose pixels have per-sample variances 0, 2, 4 / 6, 8, 10 (two samples
        // m ± √(v/2)) and counts 2.
        let buffers: Vec<Buffer> = (0..6)
            .map(|i| {
                let d = (i as f64).sqrt();
                let mut m = Buffer::default();
                m.add(DVec3::splat(5.0 + d));
                m.add(DVec3::splat(5.0 - d));
                m
            })
            .collect();
        let moments: Vec<Moments> = buffers.iter().map(Buffer::moments).collect();
        let pooled = pooled_variance(3, 2, &moments);
        let own: Vec<f64> = moments.iter().map(|m| m.variance().x).collect();
        for (o, i) in own.iter().zip(0..6) {
            assert!((o - 2.0 * i as f64).abs() < 1e-9);
        }
        // Corner (0, 0) averages (0,0), (1,0), (0,1), (1,1); the middle (1, 0) all six.
        assert!((pooled[0].x - (0.0 + 2.0 + 6.0 + 8.0) / 4.0).abs() < 1e-9);
        assert!((pooled[1].x - 30.0 / 6.0).abs() < 1e-9);
        assert!((pooled[5].x - (2.0 + 4.0 + 8.0 + 10.0) / 4.0).abs() < 1e-9);
        let acc = Accumulator {
            width: 3,
            height: 2,
            pixels: buffers.iter().map(|&m| PixelSums { samples: m, ..PixelSums::default() }).collect(),
            features: None,
            weights: None,
        };
        let film = acc.film();
        assert!((film.variance_of_mean[0].x - pooled[0].x / 2.0).abs() < 1e-6, "pooled variance over the pixel's own count");
    }
}
