//! Random numbers, warps with their densities, discrete distributions and MIS.

use crate::simd::{f32x8, select, Vec3x8};
use glam::Vec3A;
use std::f32::consts::{FRAC_1_PI, FRAC_PI_2, PI};

/// A counter-based generator: every value is a hash of (seed, pixel, sample, dimension), so a
/// render is a pure function of its inputs whatever the thread count or scheduling.
#[derive(Clone, Copy, Debug)]
pub struct Rng {
    key: u64,
}

/// SplitMix64's finaliser: a bijective 64-bit mix with full avalanche.
#[inline]
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

pub(crate) const GOLDEN: u64 = 0x9e37_79b9_7f4a_7c15;

impl Rng {
    pub fn new(seed: u64, pixel: u64, sample: u64) -> Rng {
        Rng::for_sample(Rng::pixel_key(seed, pixel), sample)
    }

    /// The part of the key that `seed` and `pixel` fix, for callers that draw many samples of
    /// one pixel: `for_sample(pixel_key(seed, pixel), sample)` is `new(seed, pixel, sample)`.
    #[inline]
    pub fn pixel_key(seed: u64, pixel: u64) -> u64 {
        mix64(mix64(seed ^ GOLDEN).wrapping_add(pixel))
    }

    #[inline]
    pub fn for_sample(pixel_key: u64, sample: u64) -> Rng {
        Rng { key: mix64(pixel_key.wrapping_add(sample)) }
    }

    /// A uniform value in [0, 1) for dimension `dim`.
    #[inline]
    pub fn get(&self, dim: u32) -> f32 {
        let bits = mix64(self.key.wrapping_add((dim as u64 + 1).wrapping_mul(GOLDEN)));
        // The top 24 bits give every float in [0,1) on a 2⁻²⁴ grid, never 1.
        (bits >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }

    /// Two uniform values in [0, 1) for dimension `dim`, from disjoint 24-bit fields of one
    /// hash (every output bit of `mix64` depends on every input bit), so a 2-D draw costs one.
    #[inline]
    pub fn get2(&self, dim: u32) -> [f32; 2] {
        let bits = mix64(self.key.wrapping_add((dim as u64 + 1).wrapping_mul(GOLDEN)));
        const SCALE: f32 = 1.0 / (1u64 << 24) as f32;
        [(bits >> 40) as f32 * SCALE, ((bits >> 16) & 0xff_ffff) as f32 * SCALE]
    }
}

/// A density tagged with its measure, so that delta events cannot enter MIS by accident and
/// area densities must be converted before they are compared with directional ones.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pdf {
    SolidAngle(f32),
    Area(f32),
    /// A finite probability of a delta event (a point light, a specular lobe): no density.
    Discrete(f32),
}

impl Pdf {
    /// The number to divide a sample's value by: a density or a discrete probability.
    #[inline]
    pub fn value(self) -> f32 {
        match self {
            Pdf::SolidAngle(p) | Pdf::Area(p) | Pdf::Discrete(p) => p,
        }
    }

    /// The one place where delta-ness is decided.
    #[inline]
    pub fn is_delta(self) -> bool {
        matches!(self, Pdf::Discrete(_))
    }
}

/// Balance-heuristic weight of a sample drawn with `this` when another strategy could have
/// drawn the same direction with solid-angle density `other()`. Delta samples have weight 1,
/// since no other strategy can find them, and skip evaluating `other`; a non-finite weight is
/// zero (Mitsuba).
#[inline]
pub fn balance_weight(this: Pdf, other: impl FnOnce() -> f32) -> f32 {
    match this {
        Pdf::Discrete(_) => 1.0,
        Pdf::SolidAngle(p) => {
            let w = p / (p + other());
            if w.is_finite() {
                w
            } else {
                0.0
            }
        }
        Pdf::Area(_) => unreachable!("area densities are converted to solid angle before MIS"),
    }
}

/// sin 2πu and cos 2πu for u in [0, 1), without a library call: 4u splits into a quarter turn
/// k (exactly) and a remainder of at most an eighth of a turn, where a short polynomial is
/// accurate to f32 precision, then the quarter turns rotate the result exactly.
#[inline]
pub fn sin_cos_turn(u: f32) -> (f32, f32) {
    let quarters = 4.0 * u;
    let k = quarters.round();
    let (s, c) = sin_cos_quarter((quarters - k) * FRAC_PI_2);
    // k ∈ {0, 1, 2, 3, 4}; rotating by k·π/2 maps (c, s) to (c, s), (−s, c), (−c, −s), (s, −c).
    let k = k as u32;
    let (c, s) = if k & 1 == 1 { (-s, c) } else { (c, s) };
    if k & 2 == 2 {
        (-s, -c)
    } else {
        (s, c)
    }
}

/// sin φ and cos φ for |φ| ≤ π/4: Cephes' single-precision minimax polynomials (about 1 ulp).
#[inline]
fn sin_cos_quarter(phi: f32) -> (f32, f32) {
    let z = phi * phi;
    let sin = ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * phi + phi;
    let cos = ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0;
    (sin, cos)
}

/// `sin_cos_turn` lane by lane.
#[inline(always)]
pub fn sin_cos_turn_x8(u: f32x8) -> (f32x8, f32x8) {
    let quarters = f32x8::splat(4.0) * u;
    // Half away from zero, as `f32::round`.
    let k = quarters.round();
    let (s, c) = sin_cos_quarter_x8((quarters - k) * f32x8::splat(FRAC_PI_2));
    let odd = k.simd_eq(f32x8::ONE) | k.simd_eq(f32x8::splat(3.0));
    let half = k.simd_eq(f32x8::splat(2.0)) | k.simd_eq(f32x8::splat(3.0));
    let (c, s) = (select(odd, -s, c), select(odd, c, s));
    (select(half, -s, s), select(half, -c, c))
}

/// `sin_cos_quarter` lane by lane.
#[inline(always)]
fn sin_cos_quarter_x8(phi: f32x8) -> (f32x8, f32x8) {
    let k = f32x8::splat;
    let z = phi * phi;
    let sin = ((k(-1.951_529_6e-4) * z + k(8.332_161e-3)) * z - k(1.666_665_5e-1)) * z * phi + phi;
    let cos = ((k(2.443_315_7e-5) * z - k(1.388_731_6e-3)) * z + k(4.166_664_6e-2)) * z * z - k(0.5) * z + k(1.0);
    (sin, cos)
}

/// Cosine-weighted direction about +z (Malley's method on the polar disk map). The samples
/// are independent, so the concentric map's lower distortion buys nothing; the polar map needs
/// no division, and its height comes straight from u₀, in parallel with the angle.
#[inline]
pub fn square_to_cosine_hemisphere(u: [f32; 2]) -> Vec3A {
    let r = u[0].sqrt();
    let (sin, cos) = sin_cos_turn(u[1]);
    Vec3A::new(r * cos, r * sin, (1.0 - u[0]).sqrt())
}

/// `square_to_cosine_hemisphere` lane by lane.
#[inline(always)]
pub fn square_to_cosine_hemisphere_x8(u: [f32x8; 2]) -> Vec3x8 {
    let r = u[0].sqrt();
    let (sin, cos) = sin_cos_turn_x8(u[1]);
    Vec3x8::new(r * cos, r * sin, (f32x8::ONE - u[0]).sqrt())
}

#[inline]
pub fn cosine_hemisphere_pdf(cos_theta: f32) -> f32 {
    cos_theta.max(0.0) * FRAC_1_PI
}

#[inline]
pub fn square_to_uniform_sphere(u: [f32; 2]) -> Vec3A {
    let z = 1.0 - 2.0 * u[0];
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (sin, cos) = sin_cos_turn(u[1]);
    Vec3A::new(r * cos, r * sin, z)
}

pub const UNIFORM_SPHERE_PDF: f32 = 1.0 / (4.0 * PI);

/// Barycentrics (b0, b1, b2) uniform over a triangle's area.
#[inline]
pub fn square_to_triangle(u: [f32; 2]) -> [f32; 3] {
    let su0 = u[0].sqrt();
    let b1 = u[1] * su0;
    let b0 = 1.0 - su0;
    [b0, b1, (1.0 - b0 - b1).max(0.0)]
}

/// A discrete distribution over `0..n` from non-negative weights, sampled by inverting its CDF.
#[derive(Clone, Debug)]
pub struct Distribution1D {
    cdf: Vec<f64>,
    pmf: Vec<f32>,
}

impl Distribution1D {
    /// `None` when there is no positive finite weight to sample.
    pub fn new(weights: &[f32]) -> Option<Distribution1D> {
        let mut cdf = Vec::with_capacity(weights.len());
        let mut total = 0.0f64;
        for &w in weights {
            if w.is_finite() && w > 0.0 {
                total += w as f64;
            }
            cdf.push(total);
        }
        #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN total is no distribution.
        if !(total > 0.0) {
            return None;
        }
        let mut prev = 0.0;
        let pmf = cdf
            .iter_mut()
            .map(|c| {
                let p = (*c - prev) / total;
                prev = *c;
                *c /= total;
                p as f32
            })
            .collect();
        Some(Distribution1D { cdf, pmf })
    }

    #[inline]
    pub fn pmf(&self, i: usize) -> f32 {
        self.pmf[i]
    }

    /// The chosen index and its probability. Zero-weight entries are never chosen.
    #[inline]
    pub fn sample(&self, u: f32) -> (usize, f32) {
        let u = u as f64;
        // First entry whose CDF exceeds u; zero-weight entries share their predecessor's CDF.
        let i = self.cdf.partition_point(|&c| c <= u).min(self.cdf.len() - 1);
        let i = if self.pmf[i] > 0.0 { i } else { self.last_positive_at_or_before(i) };
        (i, self.pmf[i])
    }

    fn last_positive_at_or_before(&self, i: usize) -> usize {
        (0..=i).rev().find(|&j| self.pmf[j] > 0.0).unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{chi2_discrete, SphericalChi2};
    use glam::Vec2;

    #[test]
    fn rng_is_uniform_and_keyed() {
        let a = Rng::new(1, 2, 3);
        assert_eq!(a.get(5), Rng::new(1, 2, 3).get(5));
        assert_ne!(a.get(5), Rng::new(1, 2, 4).get(5));
        assert_ne!(a.get(5), Rng::new(2, 2, 3).get(5));
        let n = 1_000_000u64;
        let mut counts = [0u64; 16];
        for s in 0..n {
            let v = Rng::new(7, s / 1000, s % 1000).get((s % 7) as u32);
            assert!((0.0..1.0).contains(&v));
            counts[(v * 16.0) as usize] += 1;
        }
        let outcome = chi2_discrete(&counts, &[1.0 / 16.0; 16], n);
        assert!(outcome.p_value > 1e-3, "{outcome:?}");
    }

    #[test]
    fn per_pixel_keys_give_the_same_generator() {
        for (seed, pixel, sample) in [(0, 0, 0), (7, 12345, 3), (u64::MAX, 1 << 40, 99)] {
            let a = Rng::new(seed, pixel, sample);
            let b = Rng::for_sample(Rng::pixel_key(seed, pixel), sample);
            assert_eq!((a.get(3), a.get2(8)), (b.get(3), b.get2(8)));
        }
    }

    #[test]
    fn rng_pairs_are_jointly_uniform() {
        // The two halves of one hash must be independent: a χ² test on a 16×16 grid.
        let n = 1_000_000u64;
        let mut counts = vec![0u64; 256];
        for s in 0..n {
            let [a, b] = Rng::new(9, s / 1000, s % 1000).get2((s % 5) as u32);
            assert!((0.0..1.0).contains(&a) && (0.0..1.0).contains(&b));
            counts[(a * 16.0) as usize * 16 + (b * 16.0) as usize] += 1;
        }
        let outcome = chi2_discrete(&counts, &[1.0 / 256.0; 256], n);
        assert!(outcome.p_value > 1e-3, "{outcome:?}");
    }

    #[test]
    fn turn_sine_and_cosine_are_accurate_to_an_ulp_or_two() {
        let mut worst = 0.0f64;
        for i in 0..(1 << 16) {
            // Every 2⁻¹⁶ of a turn, and the grid's neighbours of the quadrant boundaries.
            for u in [i as f32 / 65536.0, (i as f32 / 65536.0).next_up()] {
                let (s, c) = sin_cos_turn(u);
                let (rs, rc) = (std::f64::consts::TAU * u as f64).sin_cos();
                worst = worst.max((s as f64 - rs).abs()).max((c as f64 - rc).abs());
            }
        }
        // f32's ulp at 1 is 1.2e-7: within two, plus the rounding of 2πu itself.
        assert!(worst < 3e-7, "{worst}");
    }

    #[test]
    fn lane_cosine_directions_give_the_scalar_bits() {
        // A 2⁻¹⁶ grid, and the quarter-turn ties (where rounding picks the quadrant) with their
        // neighbours on the 2⁻²⁴ grid the samplers draw from.
        let step = 1.0 / (1u32 << 24) as f32;
        let mut us: Vec<f32> = (0..1u32 << 16).map(|i| i as f32 / (1u32 << 16) as f32).collect();
        for tie in [0.125f32, 0.375, 0.625, 0.875] {
            us.extend([tie - step, tie, tie + step]);
        }
        us.push(1.0 - step);
        for group in us.chunks(crate::simd::LANES) {
            let u = |i: usize| group[i.min(group.len() - 1)];
            let u1 = f32x8::from(std::array::from_fn::<f32, 8, _>(u));
            // The height's draw runs the other way, so both coordinates sweep the grid.
            let u0 = f32x8::from(std::array::from_fn::<f32, 8, _>(|i| 1.0 - step - u(i)));
            let lanes = square_to_cosine_hemisphere_x8([u0, u1]).lanes();
            for (i, d) in lanes.iter().enumerate() {
                let scalar = square_to_cosine_hemisphere([1.0 - step - u(i), u(i)]);
                assert_eq!(d.to_array().map(f32::to_bits), scalar.to_array().map(f32::to_bits), "u = {}", u(i));
            }
        }
    }

    #[test]
    fn cosine_hemisphere_matches_its_pdf() {
        let report = SphericalChi2::default().run(|u| Some(square_to_cosine_hemisphere(u)), |w| cosine_hemisphere_pdf(w.z) as f64);
        assert!(report.passed, "{report:?}");
    }

    #[test]
    fn uniform_sphere_matches_its_pdf() {
        let report = SphericalChi2::default().run(|u| Some(square_to_uniform_sphere(u)), |_| UNIFORM_SPHERE_PDF as f64);
        assert!(report.passed, "{report:?}");
    }

    #[test]
    fn triangle_warp_is_uniform() {
        // Uniform on the triangle (0,0),(1,0),(0,1) means density 2 on it and 0 elsewhere.
        let report = crate::testing::PlanarChi2::default().run(
            |u| {
                let b = square_to_triangle(u);
                Some(Vec2::new(b[1], b[2]))
            },
            |p| if p.x + p.y <= 1.0 { 2.0 } else { 0.0 },
        );
        assert!(report.passed, "{report:?}");
    }

    #[test]
    fn distribution_frequencies_match_pmf() {
        let weights = [3.0, 0.0, 1.0, 0.5, 0.0, 5.5];
        let d = Distribution1D::new(&weights).unwrap();
        let n = 200_000u64;
        let mut counts = vec![0u64; weights.len()];
        for i in 0..n {
            let (k, p) = d.sample(Rng::new(3, i, 0).get(0));
            assert_eq!(p, d.pmf(k));
            counts[k] += 1;
        }
        assert_eq!(counts[1] + counts[4], 0, "zero-weight entries are never chosen");
        let pmf: Vec<f64> = (0..weights.len()).map(|i| d.pmf(i) as f64).collect();
        assert!((pmf.iter().sum::<f64>() - 1.0).abs() < 1e-6);
        let outcome = chi2_discrete(&counts, &pmf, n);
        assert!(outcome.p_value > 1e-3, "{outcome:?}");
        assert!(Distribution1D::new(&[0.0, f32::NAN]).is_none());
    }

    #[test]
    fn delta_samples_are_never_weighted() {
        assert_eq!(balance_weight(Pdf::Discrete(0.3), || unreachable!("a delta sample needs no other density")), 1.0);
        assert_eq!(balance_weight(Pdf::SolidAngle(1.0), || 3.0), 0.25);
        assert_eq!(balance_weight(Pdf::SolidAngle(f32::INFINITY), || f32::INFINITY), 0.0);
    }
}
