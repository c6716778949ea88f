//! Adaptive sampling: how many samples each pixel takes in the next pass, and how much of its
//! estimate's weight the pass carries (`film::PassWeights`, which keeps the image unbiased
//! however the counts were chosen), so as to meet a target error or to spend a time budget
//! where the error is highest.
//!
//! Every pixel first takes `min_spp` samples (the pilot, uniform: its count depends on nothing).
//! Then, before every pass:
//! * A pixel's relative per-sample variance is `ρ² = mean over R, G, B of σ_c² / (m_c² +
//!   floor²)`, where `m_c` is the mean of its samples and `σ_c²` their per-sample variance
//!   pooled over its 3×3 neighbourhood (`film::pooled_variance`, for the reason given there).
//!   An estimate weighting passes of `n_k` samples by `w_k` has the relative standard error
//!   `ρ·√(Σ w_k²/n_k)`; squared and averaged over pixels, this is the relMSE that `fastpt
//!   compare` reports (with the floor 0.1 its `+0.01` stands for), so `--target-error E` asks
//!   for relMSE ≈ E².
//! * A pixel needs the `M` more samples that bring that error to E when its remaining weight
//!   `R = 1 − Σ w_k` is spread evenly over them, `ρ²·(Σ w_k²/n_k + R²/M) = E²`, and at least as
//!   many as make its variance estimate trustworthy: the variance of a sample variance is
//!   `σ⁴(κ − 1)/n` for kurtosis κ, so its count must reach `(κ − 1)/δ²` with δ =
//!   `VARIANCE_ACCURACY`, κ from fourth moments pooled over the 3×3 neighbourhood.
//!   Heavy-tailed pixels (caustics through glass, the edges of a small bright light) thus
//!   sample until their rare bright paths have shown up often enough to be counted; before
//!   that their standard errors, and so their stopping, would be far too optimistic. Never
//!   past `--spp`.
//! * A pass gives a pixel at most as many samples as it has (its count at most doubles, so a
//!   poor early estimate cannot send it far past its need) and takes the fraction `n/M` of its
//!   remaining weight, or all of it when it gives the pixel all it needs: its last pass.
//! * A pixel takes its last pass only when no pixel of its 3×3 neighbourhood needs more than
//!   its pass gives, so that an unlucky low estimate (a caustic whose rare paths have not shown
//!   up yet) does not end it while the region around it is still noisy; until then such a pass
//!   takes half of its remaining weight (unless it reaches `--spp`).
//! * The pilot's weight is set after it from the pixel's 8 neighbours alone (their means,
//!   variances and kurtoses give the pixel's planned total N, and the pilot weighs
//!   `min_spp/N`): they see the same light paths with samples independent of the pixel's own.
//! * With `--time`, each pass shares what the measured rate fits in among the pixels to lower
//!   the image's relMSE the most for its time (`relmse_optimal`), the planned totals coming from
//!   the whole budget left; the pass that ends the budget is every unfinished pixel's last.

use crate::film::{neighbourhood, pooled, pooled_variance, Accumulator, Moments, PassWeights, Share};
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
/// The relative standard error a finishing pixel's variance estimate may have: 0.5, i.e. the
/// pixel holds at least 4(κ − 1) samples. Measured on `cornell-glass` (`tests/adaptive.rs`):
/// with 1, 93.3% of normalized errors lay within ±2 and a 32×32 block mean 3.7 standard
/// errors off (its caustic pixels' variances underestimated); with 0.5, 95.0% and 2.8.
pub const VARIANCE_ACCURACY: f64 = 0.5;
pub const DEFAULT_MIN_SPP: u32 = 32;
/// In `relmse_optimal`, the pooled variance counts as this many samples against the pixel's own.
const POOLED_WEIGHT: f64 = 16.0;
/// In `relmse_optimal`, a pixel's `r/√c` stays within this factor of the image's mean.
const ALLOCATION_RANGE: f64 = 2.0;

/// A time budget, in rays at the last pass's rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Budget {
    /// What the next pass may take.
    pub pass: f64,
    /// What is left in all; when `pass` is all of it, the next pass is the last.
    pub total: f64,
}

impl Budget {
    fn is_last(&self) -> bool {
        self.pass >= self.total
    }
}

/// The next pass: each pixel's samples (0: none) and, for those that take some, the share of
/// its remaining weight the pass carries.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    pub counts: Vec<u32>,
    pub shares: Vec<Share>,
    /// Pixels that are done (their weight spent).
    pub converged: usize,
}

/// What a pixel's error and needs are estimated from.
struct Estimates {
    /// `ρ²` (see the module documentation); infinite where nothing is known.
    relative_variance: Vec<f64>,
    /// The count that makes the variance estimate trustworthy, `(κ − 1)/δ²`.
    trusted: Vec<f64>,
    /// `r/√c` for `relmse_optimal`: relative deviation per sample over the root of the cost.
    deviation: Vec<f64>,
}

fn relative_variance(mean: DVec3, variance: DVec3, floor: f32) -> f64 {
    (variance / (mean * mean + (floor as f64).powi(2))).element_sum() / 3.0
}

fn trusted_count(variance: DVec3, fourth: DVec3) -> f64 {
    // Channels without variance have nothing to estimate.
    let kurtosis = (fourth / (variance * variance)).to_array().into_iter().filter(|k| k.is_finite()).fold(1.0, f64::max);
    (kurtosis - 1.0) / (VARIANCE_ACCURACY * VARIANCE_ACCURACY)
}

/// The pixels' estimates from their own samples and their neighbourhoods'.
fn own_estimates(film: &Accumulator, floor: f32) -> Estimates {
    use rayon::prelude::*;
    let moments: Vec<Moments> = film.pixels.par_iter().map(|p| p.samples.moments()).collect();
    let variance = pooled_variance(film.width, film.height, &moments);
    let fourth = pooled(film.width, film.height, &moments.par_iter().map(Moments::fourth_central_moment).collect::<Vec<_>>());
    let relative: Vec<f64> = moments.par_iter().zip(&variance).map(|(m, &v)| relative_variance(m.mean(), v, floor)).collect();
    let deviation = film
        .pixels
        .par_iter()
        .zip(moments.par_iter().zip(&variance))
        .map(|(p, (m, &pooled))| {
            let n = m.count as f64;
            let shrunk = (m.variance() * n + pooled * POOLED_WEIGHT) / (n + POOLED_WEIGHT);
            (relative_variance(m.mean(), shrunk, floor) / (p.rays as f64 / n)).sqrt()
        })
        .collect();
    Estimates { relative_variance: relative, trusted: variance.par_iter().zip(&fourth).map(|(&v, &f)| trusted_count(v, f)).collect(), deviation }
}

/// The pixels' estimates from their 8 neighbours alone (none for a one-pixel image).
fn neighbours_estimates(film: &Accumulator, floor: f32) -> Estimates {
    let (w, h) = (film.width as usize, film.height as usize);
    let moments: Vec<Moments> = film.pixels.iter().map(|p| p.samples.moments()).collect();
    let mut estimates = Estimates { relative_variance: vec![], trusted: vec![], deviation: vec![] };
    for i in 0..w * h {
        let others: Vec<usize> = neighbourhood(i, w, h).filter(|&j| j != i).collect();
        let k = others.len() as f64;
        let average = |f: &dyn Fn(usize) -> DVec3| others.iter().map(|&j| f(j)).sum::<DVec3>() / k;
        let (mean, variance) = (average(&|j| moments[j].mean()), average(&|j| moments[j].variance()));
        let cost = others.iter().map(|&j| film.pixels[j].rays as f64 / moments[j].count as f64).sum::<f64>() / k;
        let relative = if others.is_empty() { f64::INFINITY } else { relative_variance(mean, variance, floor) };
        estimates.relative_variance.push(relative);
        estimates.trusted.push(trusted_count(variance, average(&|j| moments[j].fourth_central_moment())));
        estimates.deviation.push((relative / cost).sqrt());
    }
    estimates
}

/// The samples beyond its `n` that a pixel needs to meet `target` (see the module
/// documentation), given its `weights` so far, at most `room`.
fn need(weights: &PassWeights, n: u32, relative_variance: f64, trusted: f64, target: f32, room: u32) -> u32 {
    let rest = 1.0 - weights.weight;
    let slack = (target as f64).powi(2) / relative_variance - weights.weight_sq;
    let for_error = if relative_variance == 0.0 {
        0.0
    } else if slack > 0.0 {
        rest * rest / slack
    } else {
        f64::INFINITY
    };
    for_error.max(trusted - n as f64).max(1.0).min(room as f64).ceil() as u32
}

/// Sets the weight of every pixel's pilot samples, which must all be `settings.min_spp`: the
/// share of its planned total (from its neighbours alone; with `budget`, at most what the
/// budget gives it) that they are.
pub fn weigh_pilot(film: &mut Accumulator, settings: &Adaptive, spp: u32, budget: Option<Budget>) {
    let estimates = neighbours_estimates(film, settings.error_floor);
    let n = settings.min_spp;
    debug_assert!(film.pixels.iter().all(|p| p.count() == n), "the pilot is uniform");
    // The total that meets the target with equal weights, ρ²/E², and that can be trusted.
    let totals: Vec<f64> = (0..film.pixels.len())
        .map(|i| {
            let for_error = estimates.relative_variance[i] / (settings.target_error as f64).powi(2);
            for_error.max(estimates.trusted[i]).clamp(n as f64, spp as f64)
        })
        .collect();
    let totals = match budget {
        None => totals,
        Some(budget) => {
            let extra = relmse_optimal(film, &estimates.deviation, &vec![true; totals.len()], spp, budget.total, false, None);
            totals.iter().zip(extra).map(|(&t, e)| t.min((n + e) as f64)).collect()
        }
    };
    let weights = film
        .pixels
        .iter()
        .zip(totals)
        .map(|(p, total)| {
            let mut w = PassWeights::default();
            let share = if total <= n as f64 { Share::Rest } else { Share::Part(n as f64 / total) };
            w.add_pass(share, n, p.samples.moments().sum);
            w
        })
        .collect();
    film.weights = Some(weights);
}

/// The next pass of a render whose pilot is weighted (`weigh_pilot`), or `None` when every pixel
/// is done.
pub fn plan(film: &Accumulator, settings: &Adaptive, spp: u32, budget: Option<Budget>) -> Option<Plan> {
    let weights = film.weights.as_ref().expect("the pilot is weighted first");
    let (w, h) = (film.width as usize, film.height as usize);
    let estimates = own_estimates(film, settings.error_floor);
    let open: Vec<bool> = weights.iter().map(|w| !w.done()).collect();
    let needs: Vec<u32> = (0..w * h)
        .map(|i| {
            let n = film.pixels[i].count();
            if open[i] {
                need(&weights[i], n, estimates.relative_variance[i], estimates.trusted[i], settings.target_error, spp - n)
            } else {
                0
            }
        })
        .collect();
    let (counts, planned) = match budget {
        None => (needs.iter().zip(&film.pixels).map(|(&m, p)| m.min(p.count())).collect::<Vec<u32>>(), needs.clone()),
        Some(budget) => {
            if budget.is_last() {
                // Every open pixel's last pass: what the budget gives it, but at least one
                // sample, so that no weight is left unspent, and as many as keep its samples'
                // weights even (`R·n/W`) where the budget pays for that.
                let least: Vec<u32> = (0..w * h)
                    .map(|i| {
                        let (n, wt) = (film.pixels[i].count(), &weights[i]);
                        let even = ((1.0 - wt.weight) * n as f64 / wt.weight).ceil().min(n as f64) as u32;
                        if open[i] {
                            even.clamp(1, spp - n)
                        } else {
                            0
                        }
                    })
                    .collect();
                let counts = relmse_optimal(film, &estimates.deviation, &open, spp, budget.total, false, Some(&least));
                let counts: Vec<u32> = counts.iter().zip(&needs).map(|(&c, &m)| c.min(m)).collect();
                if counts.iter().all(|&c| c == 0) {
                    return None;
                }
                let shares = counts.iter().map(|_| Share::Rest).collect();
                return Some(Plan { converged: open.iter().filter(|&&o| !o).count(), counts, shares });
            }
            // What the whole budget left gives each pixel, and this pass's part of it.
            let extra = relmse_optimal(film, &estimates.deviation, &open, spp, budget.total, false, None);
            let planned: Vec<u32> = needs.iter().zip(&extra).map(|(&m, &e)| m.min(e.max(1))).collect();
            let pass = relmse_optimal(film, &estimates.deviation, &open, spp, budget.pass, true, None);
            (pass.iter().zip(&planned).map(|(&c, &m)| c.min(m)).collect(), planned)
        }
    };
    if counts.iter().all(|&c| c == 0) {
        return None;
    }
    // A pixel whose pass would be its last waits for its neighbourhood's to be theirs.
    let last: Vec<bool> = (0..w * h).map(|i| !open[i] || (counts[i] > 0 && counts[i] == planned[i])).collect();
    let shares = (0..w * h)
        .map(|i| {
            if counts[i] == planned[i] {
                // A pass that reaches --spp is the pixel's last whatever its neighbours need.
                if neighbourhood(i, w, h).all(|j| last[j]) || film.pixels[i].count() + counts[i] == spp {
                    Share::Rest
                } else {
                    Share::Part(0.5)
                }
            } else {
                Share::Part(counts[i] as f64 / planned[i] as f64)
            }
        })
        .collect();
    Some(Plan { counts, shares, converged: open.iter().filter(|&&o| !o).count() })
}

/// Shares `budget` rays' worth of samples among the `open` pixels so as to lower the image's relMSE the most
/// for the time they take. A pixel whose samples have relative standard deviation `r` and cost
/// `c` each (its rays per sample) adds `r²/n` to the relMSE and `c·n` to the time; for a fixed
/// time the sum is least with `n ∝ r/√c` (Lagrange; Neyman allocation with costs), against `n
/// ∝ r²` for an equal error everywhere, which is only as good as uniform sampling. So each
/// pixel is filled up towards `α·r/√c`, with `α` the largest that `budget` (in rays, at each
/// pixel's rays per sample so far) pays for: pixels already past their share take nothing,
/// or their `least`. Never past `--spp`, and with `doubling` at most a pixel's `n` samples so
/// far.
///
/// `deviation` (`r/√c`) is an estimate, and heavy-tailed pixels make it a poor one (a
/// caustic's samples either have not met its rare bright paths yet, or are dominated by one),
/// so it comes from the pixel's own variance shrunk towards its 3×3-pooled one (the pooled
/// estimate counting as `POOLED_WEIGHT` samples: pooled alone smears an edge's variance onto
/// its flat neighbours; own alone starves caustics), and is clamped to within
/// `ALLOCATION_RANGE` times its mean over the open pixels, so a wrong estimate costs a pixel at
/// most that factor of the error uniform sampling would give it.
fn relmse_optimal(film: &Accumulator, deviation: &[f64], open: &[bool], spp: u32, budget: f64, doubling: bool, least: Option<&[u32]>) -> Vec<u32> {
    use rayon::prelude::*;
    let finite: Vec<f64> = deviation.iter().zip(open).filter(|&(r, &o)| o && r.is_finite()).map(|(&r, _)| r).collect();
    let mean = finite.iter().sum::<f64>() / finite.len().max(1) as f64;
    struct Candidate {
        index: usize,
        /// `r/√c`, clamped.
        deviation: f64,
        count: f64,
        most: f64,
        least: f64,
        /// Rays per sample.
        cost: f64,
    }
    let mut pixels: Vec<Candidate> = (0..film.pixels.len())
        .filter(|&i| open[i])
        .map(|i| {
            let (p, r) = (&film.pixels[i], deviation[i]);
            let n = p.count();
            Candidate {
                index: i,
                deviation: if r.is_finite() { r.clamp(mean / ALLOCATION_RANGE, mean * ALLOCATION_RANGE) } else { mean * ALLOCATION_RANGE },
                count: n as f64,
                most: if doubling { n.min(spp - n) } else { spp - n } as f64,
                least: least.map_or(0, |l| l[i]) as f64,
                cost: p.rays as f64 / n.max(1) as f64,
            }
        })
        .collect();
    // Least counts the budget cannot pay for shrink alike, to one sample at least.
    let forced = pixels.iter().map(|p| p.least * p.cost).sum::<f64>();
    if forced > budget {
        pixels.iter_mut().for_each(|p| p.least = (p.least * budget / forced).floor().max(p.least.min(1.0)));
    }
    let share = |alpha: f64, p: &Candidate| (alpha * p.deviation - p.count).clamp(0.0, p.most).floor().max(p.least);
    // Runs once per bisection step over every pixel: in parallel, allocating nothing.
    let cost = |alpha: f64| pixels.par_iter().map(|p| share(alpha, p) * p.cost).sum::<f64>();
    // Bracket α from the guess that every pixel takes α·r/√c in all, then halve the bracket
    // until it is within 10^-4 of α: finer changes a share by less than a sample.
    let (spent, weighed) = pixels.iter().fold((0.0, 0.0), |(s, w), p| (s + p.count * p.cost, w + p.deviation * p.cost));
    let guess = if weighed > 0.0 { (spent + budget) / weighed } else { 1.0 };
    let (mut lo, mut hi) = (0.0, guess.max(f64::MIN_POSITIVE));
    if cost(0.0) >= budget {
        hi = 0.0;
    }
    while cost(hi) < budget && hi < 1e30 {
        lo = hi;
        hi *= 2.0;
    }
    while hi - lo > 1e-4 * hi {
        let mid = 0.5 * (lo + hi);
        if cost(mid) <= budget {
            lo = mid
        } else {
            hi = mid
        }
    }
    let mut shares = vec![0; film.pixels.len()];
    for p in &pixels {
        shares[p.index] = share(lo, p) as u32;
    }
    shares
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::film::PixelSums;
    use crate::testing::Pcg32;
    use glam::Vec3A;

    fn pixel(values: &[f32], rays: u32) -> PixelSums {
        let mut p = PixelSums::default();
        for &v in values {
            p.add(Vec3A::splat(v), rays);
        }
        p
    }

    /// Takes `plan`'s pass on `film`, each sample drawn by `draw(pixel index, rng)`.
    fn take(film: &mut Accumulator, plan: &Plan, rng: &mut Pcg32, draw: &dyn Fn(usize, &mut Pcg32) -> f32) {
        for i in 0..film.pixels.len() {
            if plan.counts[i] > 0 {
                let before = film.pixels[i].samples;
                for _ in 0..plan.counts[i] {
                    film.pixels[i].add(Vec3A::splat(draw(i, rng)), 1);
                }
                let sum = film.pixels[i].samples.sum_since(&before);
                film.weights.as_mut().unwrap()[i].add_pass(plan.shares[i], plan.counts[i], sum);
            }
        }
    }

    /// A whole adaptive render of a synthetic `w`×`h` image, as `render_observed` drives it:
    /// the pilot, its weights, then passes until every pixel is done.
    fn render(w: u32, h: u32, settings: &Adaptive, spp: u32, seed: u64, draw: &dyn Fn(usize, &mut Pcg32) -> f32) -> Accumulator {
        let mut rng = Pcg32::new(seed);
        let mut film = Accumulator::new(w, h);
        for p in &mut film.pixels {
            for _ in 0..settings.min_spp {
                p.add(Vec3A::splat(0.0), 1);
            }
        }
        // The pilot's values, drawn now so that every pixel's stream is used alike.
        for (i, p) in film.pixels.iter_mut().enumerate() {
            *p = pixel(&(0..settings.min_spp).map(|_| draw(i, &mut rng)).collect::<Vec<_>>(), 1);
        }
        weigh_pilot(&mut film, settings, spp, None);
        while let Some(plan) = plan(&film, settings, spp, None) {
            take(&mut film, &plan, &mut rng, draw);
        }
        film
    }

    #[test]
    fn weighted_passes_keep_the_image_unbiased_where_a_plain_mean_is_not() {
        // Heavy-tailed pixels: 20 with probability 2–10%, else uniform in [0, 0.5]. A pixel
        // that drew bright values early has a high mean, so a low relative error, and stops
        // early: the plain mean of what each pixel took is biased high (measured z = 24.8
        // over these 400 renders); the pass-weighted mean is not.
        let bright = |i: usize| 0.02 + 0.08 * (i % 4) as f64 / 3.0;
        let draw = |i: usize, rng: &mut Pcg32| if rng.next_f64() < bright(i) { 20.0 } else { 0.5 * rng.next_f32() };
        let settings = Adaptive { target_error: 0.3, error_floor: 0.1, min_spp: 8 };
        let (w, h, trials) = (8u32, 8u32, 400);
        let truth = (0..64).map(|i| bright(i) * 20.0 + (1.0 - bright(i)) * 0.25).sum::<f64>() / 64.0;
        let (mut weighted, mut plain) = (Vec::new(), Vec::new());
        for trial in 0..trials {
            let film = render(w, h, &settings, 4096, trial, &draw);
            assert!(film.weights.as_ref().unwrap().iter().all(PassWeights::done), "every weight is spent");
            let image = film.film();
            weighted.push(image.mean.iter().map(|m| m.x as f64).sum::<f64>() / 64.0);
            plain.push(film.pixels.iter().map(|p| p.samples.moments().mean().x).sum::<f64>() / 64.0);
        }
        let z = |values: &[f64]| {
            let n = values.len() as f64;
            let mean = values.iter().sum::<f64>() / n;
            let variance = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0);
            (mean - truth) / (variance / n).sqrt()
        };
        let (weighted, plain) = (z(&weighted), z(&plain));
        eprintln!("image mean over {trials} renders against the truth: pass-weighted z = {weighted:.2}, plain z = {plain:.2}");
        assert!(weighted.abs() < 4.0, "the pass-weighted image is off by {weighted:.2} standard errors");
        assert!(plain > 4.0, "the test must see the plain mean's bias: z = {plain:.2}");
    }

    #[test]
    fn the_pilot_is_weighted_from_the_neighbours_alone() {
        let settings = Adaptive { target_error: 0.05, error_floor: 0.1, min_spp: 8 };
        let mut rng = Pcg32::new(3);
        let noisy = |rng: &mut Pcg32| pixel(&(0..8).map(|_| 4.0 * rng.next_f32()).collect::<Vec<_>>(), 1);
        let mut film = Accumulator::new(3, 3);
        film.pixels = (0..9).map(|_| noisy(&mut rng)).collect();
        let weight = |film: &Accumulator| {
            let mut film = film.clone();
            weigh_pilot(&mut film, &settings, 4096, None);
            film.weights.unwrap().iter().map(|w| w.weight).collect::<Vec<f64>>()
        };
        let before = weight(&film);
        // The centre's own samples calm down: its weight stays, its neighbours' change.
        film.pixels[4] = pixel(&[2.0; 8], 1);
        let after = weight(&film);
        assert_eq!(before[4], after[4], "a pixel's own pilot samples must not set their weight");
        assert!((0..9).filter(|&i| i != 4).all(|i| before[i] != after[i]), "{before:?} → {after:?}");
        // A calm image needs no more than the pilot: done at once.
        film.pixels = vec![pixel(&[2.0; 8], 1); 9];
        assert!(weight(&film).iter().all(|&w| w == 1.0));
    }

    #[test]
    fn a_noisy_pixel_keeps_its_neighbourhood_open() {
        // A 7×5 image of calm pixels around one noisy one at (1, 1): the pixels whose 3×3
        // neighbourhood holds a pixel that the pooled variance leaves needing more (x, y ≤ 2)
        // take passes of half their weight instead of their last; the rest finish.
        let settings = Adaptive { target_error: 0.01, error_floor: 0.1, min_spp: 32 };
        let mut film = Accumulator::new(7, 5);
        film.pixels.fill(pixel(&[0.5; 32], 1));
        film.pixels[7 + 1] = pixel(&(0..32).map(|i| (i % 3) as f32).collect::<Vec<_>>(), 1);
        weigh_pilot(&mut film, &settings, 4096, None);
        film.weights.as_mut().unwrap().fill(PassWeights { sum: DVec3::splat(0.25), weight: 0.5, weight_sq: 0.25 / 32.0 });
        let plan = plan(&film, &settings, 4096, None).unwrap();
        for y in 0..5 {
            for x in 0..7 {
                let (i, near) = (y * 7 + x, x <= 3 && y <= 3);
                let needs_more = x <= 2 && y <= 2;
                match plan.shares[i] {
                    _ if needs_more => assert!(plan.counts[i] == 32, "({x}, {y}) doubles: {plan:?}"),
                    Share::Part(f) if near => assert_eq!(f, 0.5, "({x}, {y}) waits for its neighbours"),
                    Share::Rest if !near => assert!(plan.counts[i] >= 1),
                    share => panic!("({x}, {y}): {share:?}, {} samples", plan.counts[i]),
                }
            }
        }
        assert!(plan.counts.iter().zip(&film.pixels).all(|(&c, p)| c <= p.count()), "a pass at most doubles a pixel");
        let capped = super::plan(&film, &settings, 40, None).unwrap();
        assert!(capped.counts.iter().all(|&c| c <= 8), "never past --spp: {:?}", capped.counts);
    }

    #[test]
    fn a_pixel_finishes_only_once_its_variance_estimate_can_be_trusted() {
        // A 3×3 image of constant pixels around one whose every 32nd sample is bright. The
        // loose target is met everywhere; what decides is whether a pixel holds 4(κ − 1)
        // samples, κ from fourth moments pooled over 3×3 neighbourhoods.
        let settings = Adaptive { target_error: 10.0, error_floor: 0.1, min_spp: 8 };
        let film = |n: usize| {
            let mut film = Accumulator::new(3, 3);
            film.pixels.fill(pixel(&vec![1.0; n], 1));
            film.pixels[4] = pixel(&(0..n).map(|i| if i % 32 == 4 { 100.0 } else { 1.0 }).collect::<Vec<f32>>(), 1);
            film.weights = Some(vec![PassWeights { sum: DVec3::splat(0.5), weight: 0.5, weight_sq: 0.25 / n as f64 }; 9]);
            film
        };
        // 32 samples, one bright: own κ ≈ 31, pooled ≈ 9× that at the centre, 6× on the
        // edges, 4× in the corners (so 4(κ − 1) well above 32): nobody may finish.
        let early = plan(&film(32), &settings, 100_000, None).unwrap();
        assert!(early.shares.iter().all(|s| matches!(s, Share::Part(_))), "{early:?}");
        // 4000 samples: κ ≈ 31 own, ≈ 280 pooled at most (4(κ − 1) ≈ 1100): all finish.
        let late = plan(&film(4000), &settings, 100_000, None).unwrap();
        assert!(late.shares.iter().all(|&s| s == Share::Rest), "{late:?}");
    }

    #[test]
    fn a_time_budget_goes_to_pixels_in_proportion_to_deviation_over_root_cost() {
        // r/√c of 1 : 2 : 1 and one 10×, clamped to twice the mean (3.5): 1.75, 2, 1.75, 7.
        let mut film = Accumulator::new(4, 1);
        film.pixels = vec![pixel(&[1.0; 64], 1); 4];
        let d = [1.0, 2.0, 1.0, 10.0];
        let open = [true; 4];
        let shares = relmse_optimal(&film, &d, &open, 1 << 20, 100.0, true, None);
        let total: u32 = shares.iter().sum();
        assert!((97..=100).contains(&total), "{total} of 100 samples shared: {shares:?}");
        // The fourth pixel would take far more than its 64 and is held there by doubling;
        // the rest fill up towards α·r/√c.
        assert_eq!(shares[3], 64, "{shares:?}");
        assert!(shares[0].abs_diff(shares[2]) <= 1, "equal r/√c, equal shares: {shares:?}");
        let ratio = (64 + shares[1]) as f64 / (64 + shares[0]) as f64;
        assert!((ratio - 2.0 / 1.75).abs() < 0.02, "totals {ratio:.3} apart: {shares:?}");
        assert_eq!(relmse_optimal(&film, &d, &open, 1 << 20, 1e9, true, None), vec![64; 4], "at most doubling");
        assert_eq!(relmse_optimal(&film, &d, &open, 80, 1e9, true, None), vec![16; 4], "never past --spp");
        assert_eq!(relmse_optimal(&film, &d, &[true, false, true, true], 1 << 20, 1e9, true, None)[1], 0, "done pixels wait");
        // The deviation is r/√c: a pixel whose samples cost 4 rays has half the deviation.
        let mut costly = Accumulator::new(2, 1);
        costly.pixels = vec![pixel(&[0.0, 2.0, 0.0, 2.0], 1), pixel(&[0.0, 2.0, 0.0, 2.0], 4)];
        let e = own_estimates(&costly, 0.1);
        assert!((e.deviation[0] / e.deviation[1] - 2.0).abs() < 1e-9, "{:?}", e.deviation);
        // The variance in it is the pixel's own, shrunk towards its neighbourhood's, which
        // counts as POOLED_WEIGHT samples. 16 samples of variance 16/15 beside a flat pixel
        // (both pooled to 8/15): (16·16/15 + 16·8/15)/32 = 0.8 and (16·0 + 16·8/15)/32 = 4/15,
        // over a mean of 1 with the floor 0.1.
        assert_eq!(POOLED_WEIGHT, 16.0, "the figures below take it to be 16");
        let mut edge = Accumulator::new(2, 1);
        edge.pixels = vec![pixel(&[0.0, 2.0].repeat(8), 1), pixel(&[1.0; 16], 1)];
        let e = own_estimates(&edge, 0.1);
        for (got, variance) in e.deviation.iter().zip([0.8, 4.0 / 15.0]) {
            let want = f64::sqrt(variance / 1.01);
            assert!((got / want - 1.0).abs() < 1e-9, "deviations {:?}, want {want} for variance {variance}", e.deviation);
        }
    }

    #[test]
    fn a_pixels_neighbours_estimate_averages_their_moments_and_costs() {
        // A 3×1 image: the middle pixel's neighbours are the two outer ones, of mean 1, equal
        // variance and 1 and 3 rays a sample (cost 2 on average); the outer pixels' only
        // neighbour is the middle one, at 7 rays a sample. No pixel's own samples count.
        let mut film = Accumulator::new(3, 1);
        film.pixels = vec![pixel(&[0.0, 2.0, 0.0, 2.0], 1), pixel(&[5.0; 4], 7), pixel(&[0.0, 2.0, 0.0, 2.0], 3)];
        let e = neighbours_estimates(&film, 0.1);
        let variance = film.pixels[0].samples.moments().variance();
        let want = relative_variance(DVec3::ONE, variance, 0.1);
        assert!((e.relative_variance[1] / want - 1.0).abs() < 1e-12, "{:?}, want {want}", e.relative_variance);
        assert!((e.deviation[1] / (want / 2.0).sqrt() - 1.0).abs() < 1e-12, "{:?}", e.deviation);
        // The middle pixel has no variance: a relative variance of 0 wherever it is the only neighbour.
        assert_eq!((e.relative_variance[0], e.relative_variance[2]), (0.0, 0.0));
    }

    #[test]
    fn a_pixel_needs_the_fewest_samples_that_bring_its_error_to_the_target() {
        // The relative error after M more samples carrying the remaining weight R evenly,
        // ρ·√(Σ w_k²/n_k + R²/M) (module docs): `need` is checked by the error it predicts.
        let error = |w: &PassWeights, rho2: f64, m: u32| (rho2 * (w.weight_sq + (1.0 - w.weight).powi(2) / m as f64)).sqrt();
        for (share, n, rho2, target) in [(Share::Part(0.25), 32, 1.0, 0.05f32), (Share::Part(0.5), 32, 0.4, 0.1), (Share::Part(0.1), 64, 0.3, 0.02)] {
            let mut w = PassWeights::default();
            w.add_pass(share, n, DVec3::ZERO);
            let m = need(&w, n, rho2, 0.0, target, u32::MAX);
            let (at, short) = (error(&w, rho2, m), error(&w, rho2, m - 1));
            assert!(at <= target as f64 * (1.0 + 1e-12) && short > target as f64, "{m} samples: error {at}, one fewer {short}, target {target}");
            assert_eq!(need(&w, n, rho2, 0.0, target, m / 2), m / 2, "never past the room");
            assert_eq!(need(&w, n, rho2, (n + 2 * m) as f64, target, u32::MAX), 2 * m, "until the variance can be trusted");
        }
        // A pixel whose past passes alone are above the target can never meet it: it takes all the room.
        let mut w = PassWeights::default();
        w.add_pass(Share::Part(0.9), 4, DVec3::ZERO);
        assert_eq!(need(&w, 4, 1.0, 0.0, 0.1, 500), 500);
    }

    /// The budget tests' first budget: 2000 rays, 400 of them in the next pass.
    const FIRST_BUDGET: Budget = Budget { pass: 400.0, total: 2000.0 };

    /// The settings of the budget tests, and a 4×4 film of 8 pilot samples a pixel (drawn by
    /// `draw`, one ray each) weighed for `FIRST_BUDGET`.
    fn budgeted_pilot(draw: &dyn Fn(usize, &mut Pcg32) -> f32) -> (Adaptive, Accumulator, Pcg32) {
        let settings = Adaptive { target_error: 1e-6, error_floor: 0.1, min_spp: 8 };
        let mut rng = Pcg32::new(5);
        let mut film = Accumulator::new(4, 4);
        for (i, p) in film.pixels.iter_mut().enumerate() {
            *p = pixel(&(0..8).map(|_| draw(i, &mut rng)).collect::<Vec<_>>(), 1);
        }
        weigh_pilot(&mut film, &settings, 1 << 20, Some(FIRST_BUDGET));
        (settings, film, rng)
    }

    /// A last pass gives each open pixel at least the samples that keep its samples' weights
    /// even, `R·n/W` (at most `n`, at least 1); when the budget pays for only half of those, each pixel's
    /// least count halves, not only the cheapest ones'.
    #[test]
    fn a_last_budget_too_small_for_the_least_counts_halves_each() {
        // Alternate pixels 100× noisier: the allocation by r/√c alone favours them.
        let draw = |i: usize, rng: &mut Pcg32| 1.0 + (if i.is_multiple_of(2) { 0.01 } else { 1.0 }) * rng.next_f32();
        let (settings, mut film, mut rng) = budgeted_pilot(&draw);
        let first = plan(&film, &settings, 1 << 20, Some(FIRST_BUDGET)).unwrap();
        take(&mut film, &first, &mut rng, &draw);
        let weights = film.weights.as_ref().unwrap();
        let least: Vec<f64> = film
            .pixels
            .iter()
            .zip(weights)
            .map(|(p, w)| ((1.0 - w.weight) * p.count() as f64 / w.weight).ceil().min(p.count() as f64).max(1.0))
            .collect();
        // One ray a sample, so the least counts cost their sum in rays.
        let budget = least.iter().sum::<f64>() / 2.0;
        let last = plan(&film, &settings, 1 << 20, Some(Budget { pass: budget, total: budget })).unwrap();
        for (i, (&count, &least)) in last.counts.iter().zip(&least).enumerate() {
            assert!(count as f64 >= (least / 2.0).floor().max(1.0), "pixel {i}: {count} samples of its least {least}: {last:?}");
        }
    }

    /// A pixel that is done takes nothing more, in the last pass of a budget or before it, and
    /// the progress line's "converged" counts it.
    #[test]
    fn a_pixel_done_early_takes_no_more_and_counts_as_converged() {
        let draw = |i: usize, rng: &mut Pcg32| (i as f32 + 1.0) * rng.next_f32();
        let (settings, mut film, mut rng) = budgeted_pilot(&draw);
        // Pixel 5 spends the rest of its weight in a pass of its own.
        let mut own = Plan { counts: vec![0; 16], shares: vec![Share::Rest; 16], converged: 0 };
        own.counts[5] = 8;
        take(&mut film, &own, &mut rng, &draw);
        for budget in [Budget { pass: 400.0, total: 1600.0 }, Budget { pass: 1600.0, total: 1600.0 }] {
            let next = plan(&film, &settings, 1 << 20, Some(budget)).unwrap();
            assert_eq!(next.converged, 1, "{budget:?}: {next:?}");
            assert!(next.counts.iter().enumerate().all(|(i, &c)| (c == 0) == (i == 5)), "{budget:?}: {next:?}");
        }
    }

    /// Shares follow `r/√c` clamped to within `ALLOCATION_RANGE` of the open pixels' mean: a
    /// closed pixel's deviation does not move that mean, and an unknown (infinite) one takes the
    /// top of the range.
    #[test]
    fn shares_follow_the_deviation_clamped_about_the_open_pixels_mean() {
        let mut film = Accumulator::new(6, 1);
        for p in &mut film.pixels {
            *p = pixel(&[1.0; 8], 1);
        }
        // The open pixels' mean is (1 + 1 + 1 + 10) / 4 = 3.25, so the range is [1.625, 6.5].
        let deviation = [1.0, 1.0, 1.0, 10.0, f64::INFINITY, 1000.0];
        let open = [true, true, true, true, true, false];
        let budget = 10_000;
        let shares = relmse_optimal(&film, &deviation, &open, 1 << 20, budget as f64, false, None);
        assert_eq!(shares[5], 0, "a closed pixel takes nothing: {shares:?}");
        // Each open pixel's total is α times its clamped deviation, less than a sample lost to
        // the floor (about 900 and 3650 samples here).
        let totals: Vec<f64> = shares.iter().map(|&s| s as f64 + 8.0).collect();
        assert!((totals[3] - totals[4]).abs() <= 1.0, "{shares:?}");
        for low in &totals[..3] {
            assert!((totals[3] / low - 4.0).abs() < 0.01, "{shares:?}");
        }
        // Spent to within the five floors' samples and the bisection's 10⁻⁴ of α (one ray here).
        let spent: u32 = shares.iter().sum();
        assert!(spent <= budget && spent >= budget - 6, "{spent} of {budget}: {shares:?}");
    }

    #[test]
    fn the_last_pass_of_a_budget_spends_every_weight() {
        let draw = |i: usize, rng: &mut Pcg32| (i as f32 + 1.0) * rng.next_f32();
        let (settings, mut film, mut rng) = budgeted_pilot(&draw);
        assert!(film.weights.as_ref().unwrap().iter().all(|w| !w.done() && w.weight > 0.0));
        let first = plan(&film, &settings, 1 << 20, Some(FIRST_BUDGET)).unwrap();
        assert!(first.counts.iter().sum::<u32>() <= 400 && first.shares.iter().all(|s| matches!(s, Share::Part(_))), "{first:?}");
        take(&mut film, &first, &mut rng, &draw);
        let last = plan(&film, &settings, 1 << 20, Some(Budget { pass: 1600.0, total: 1600.0 })).unwrap();
        assert!(last.counts.iter().all(|&c| c > 0) && last.shares.iter().all(|&s| s == Share::Rest), "{last:?}");
        take(&mut film, &last, &mut rng, &draw);
        assert!(film.weights.as_ref().unwrap().iter().all(PassWeights::done));
        assert_eq!(plan(&film, &settings, 1 << 20, Some(Budget { pass: 1e6, total: 1e6 })), None, "nothing is left to do");
    }
}
