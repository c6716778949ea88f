//! Adaptive sampling: which pixels still need samples to meet a target error.
//!
//! The rule, checked after every pass once pixels have `min_spp` samples:
//! * A pixel's error is the relative standard error that its estimate buffer's mean is
//!   expected to have, taken as the root mean square over R, G and B of
//!   `σ_c / √n_estimate / √(m_c² + floor²)`, where `m_c` is the mean of the pixel's decision
//!   buffer (`film::DECISION_EVERY`) and `σ_c²` the per-sample variance of the decision
//!   buffers of its 3×3 neighbourhood (`film::pooled_variance`, for the reason given there). Squared
//!   and averaged over pixels, this is the relMSE that `fastpt compare` reports (with the
//!   floor 0.1 its `+0.01` stands for), so `--target-error E` asks for relMSE ≈ E².
//! * A pixel has converged when that error is at most the target and the variance estimate
//!   behind it can be trusted: the variance of a sample variance is `σ⁴(κ − 1)/n` for
//!   kurtosis κ, so the estimate buffer's count must reach `(κ − 1)/δ²` with δ =
//!   `VARIANCE_ACCURACY`, κ from the decision buffers' fourth moments pooled over the 3×3
//!   neighbourhood. Heavy-tailed pixels (caustics through glass, the edges of a small bright
//!   light) thus sample until their rare bright paths have shown up often enough to be
//!   counted; before that their standard errors, and so their stopping, would be far too
//!   optimistic.
//! * A pixel keeps sampling while it or any of its eight neighbours has not converged, so an
//!   unlucky low estimate (a caustic whose rare paths have not shown up yet) does not stop it
//!   while the region around it is still noisy; and never beyond `--spp`.
//!
//! Only the decision buffer decides, and adaptive images average only the estimate buffer, so
//! a pixel's count is independent of the samples it averages: its mean stays unbiased.

use crate::film::{neighbourhood, pooled, pooled_variance, Accumulator, Moments, PixelSums};
use glam::DVec3;

/// The adaptive-sampling settings; the names are those of the flags and scene-file keys.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adaptive {
    /// Stop a pixel once its estimated relative standard error is at most this.
    pub target_error: f32,
    /// Radiance below which errors count as absolute: the denominator is √(m² + floor²).
    pub error_floor: f32,
    /// Samples every pixel takes before the first check.
    pub min_spp: u32,
}

pub const DEFAULT_ERROR_FLOOR: f32 = 0.1;
/// The relative standard error a stopping pixel's variance estimate may have: 1, i.e. the
/// estimate buffer holds at least κ − 1 samples. Measured: 0.25 and 0.5 calibrate no better
/// (95.5% within ±2 on the Cornell box either way) but take 8× and 4× the samples.
pub const VARIANCE_ACCURACY: f64 = 1.0;
pub const DEFAULT_MIN_SPP: u32 = 32;

/// The estimated relative standard error of `p`'s estimate-buffer mean (see the module
/// documentation), given the per-sample `variance` of its decision buffer; infinite until the
/// decision buffer holds two samples.
pub fn pixel_error(p: &PixelSums, variance: DVec3, floor: f32) -> f64 {
    let d = &p.decision;
    if d.count < 2 || p.estimate.count == 0 {
        return f64::INFINITY;
    }
    let mean = d.mean();
    let relative = variance / p.estimate.count as f64 / (mean * mean + (floor as f64).powi(2));
    (relative.element_sum() / 3.0).sqrt()
}

/// Which pixels take the next pass, and how many have converged.
pub struct Check {
    /// Each pixel's estimated error (`pixel_error`).
    pub errors: Vec<f64>,
    pub variances: Vec<DVec3>,
    pub active: Vec<bool>,
    pub converged: usize,
}

/// Applies the rule to every pixel of `film`.
pub fn check(film: &Accumulator, settings: &Adaptive, max_spp: u32) -> Check {
    let (w, h) = (film.width as usize, film.height as usize);
    let decisions: Vec<Moments> = film.pixels.iter().map(|p| p.decision.moments()).collect();
    let variance = pooled_variance(film.width, film.height, &decisions);
    let fourth = pooled(film.width, film.height, &decisions.iter().map(Moments::fourth_central_moment).collect::<Vec<_>>());
    let errors: Vec<f64> = film.pixels.iter().zip(&variance).map(|(p, &v)| pixel_error(p, v, settings.error_floor)).collect();
    let unconverged: Vec<bool> = (0..film.pixels.len())
        .map(|i| {
            let p = &film.pixels[i];
            // Channels without variance have nothing to estimate.
            let kurtosis = (fourth[i] / (variance[i] * variance[i])).to_array().into_iter().filter(|k| k.is_finite()).fold(1.0, f64::max);
            let trusted = p.estimate.count as f64 >= (kurtosis - 1.0) / (VARIANCE_ACCURACY * VARIANCE_ACCURACY);
            p.count() < settings.min_spp || !(errors[i] <= settings.target_error as f64 && trusted)
        })
        .collect();
    let converged = unconverged.iter().filter(|&&u| !u).count();
    let active = (0..w * h).map(|i| neighbourhood(i, w, h).any(|j| unconverged[j]) && film.pixels[i].count() < max_spp).collect();
    Check { errors, variances: variance, active, converged }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3A;

    fn pixel(values: &[f32]) -> PixelSums {
        let mut p = PixelSums::default();
        for &v in values {
            p.add(Vec3A::splat(v), 1);
        }
        p
    }

    #[test]
    fn error_is_the_decision_buffers_relative_standard_error_for_the_estimate_buffer() {
        // Decision samples are indices 0, 4, 8, 12: values 1, 3, 1, 3 (mean 2, variance 4/3);
        // the estimate buffer holds the other 12 samples.
        let values: Vec<f32> = (0..16).map(|i| if i % 4 == 0 { [1.0, 3.0][(i / 4) % 2] } else { 100.0 }).collect();
        let p = pixel(&values);
        let (variance, expected) = (DVec3::splat(4.0 / 3.0), ((4.0 / 3.0) / 12.0 / (4.0 + 0.01f64)).sqrt());
        assert!((p.decision.variance().x / variance.x - 1.0).abs() < 1e-9);
        let error = pixel_error(&p, variance, 0.1);
        assert!((error / expected - 1.0).abs() < 1e-9, "{error} vs {expected}");
        assert_eq!(pixel_error(&pixel(&[1.0; 4]), variance, 0.1), f64::INFINITY, "one decision sample cannot estimate a variance");
    }

    #[test]
    fn a_noisy_pixel_keeps_its_neighbourhood_sampling() {
        let settings = Adaptive { target_error: 0.01, error_floor: 0.1, min_spp: 8 };
        let flat = pixel(&[0.5; 32]);
        let noisy = pixel(&(0..32).map(|i| (i % 3) as f32).collect::<Vec<_>>());
        let mut film = Accumulator::new(7, 5);
        film.pixels.fill(flat);
        film.pixels[7 + 1] = noisy; // (1, 1)
        let first = check(&film, &settings, 1000);
        // The pooled variance leaves the 3×3 block around (1, 1) unconverged, and the
        // neighbours of those keep sampling too: x and y in 0..=3.
        assert_eq!(first.converged, 35 - 9);
        let active: Vec<usize> = (0..35).filter(|&i| first.active[i]).collect();
        let expected: Vec<usize> = (0..4).flat_map(|y| (0..4).map(move |x| y * 7 + x)).collect();
        assert_eq!(active, expected);
        assert!(check(&film, &settings, 32).active.iter().all(|&a| !a), "no pixel goes past --spp");
        let young = Adaptive { min_spp: 64, ..settings };
        assert_eq!(check(&film, &young, 1000).converged, 0, "nothing converges before min-spp");
    }

    #[test]
    fn a_pixel_stops_only_once_its_variance_estimate_can_be_trusted() {
        // A 3×3 image of constant pixels around one whose every eighth decision sample is
        // bright. The loose target is met everywhere; what decides is whether the estimate
        // buffer holds κ − 1 samples, κ from fourth moments pooled over 3×3 neighbourhoods.
        let settings = Adaptive { target_error: 10.0, error_floor: 0.1, min_spp: 8 };
        let film = |n: usize| {
            let bright = pixel(&(0..n).map(|i| if i % 32 == 4 { 100.0 } else { 1.0 }).collect::<Vec<f32>>());
            let mut film = Accumulator::new(3, 3);
            film.pixels.fill(pixel(&vec![1.0; n]));
            film.pixels[4] = bright;
            film
        };
        // 32 samples: one bright one among 8 decision samples (own κ 4.7, pooled 9× that at
        // the centre, 6× on the edges, 4× in the corners) against 24 estimate samples.
        let early = check(&film(32), &settings, 100_000);
        assert!(early.errors.iter().all(|&e| e <= 10.0), "{:?}", early.errors);
        assert_eq!(early.converged, 4, "only the corners (pooled κ ≈ 19 ≤ 24 + 1) may stop");
        // 4000 samples: κ ≈ 6.1 for a one-in-eight bright sample, 55 pooled, against 3000.
        assert_eq!(check(&film(4000), &settings, 100_000).converged, 9);
    }
}
