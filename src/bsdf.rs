//! BSDFs: a closed set of lobe combinations, evaluated and sampled in a local shading frame.
//!
//! # Frame
//! +z is the shading normal on the **front** side, the side of the triangle's geometric normal
//! (it is not flipped towards `wo`). `wo` (towards the viewer) may have z < 0: the ray arrived
//! from the back.
//! - The reflecting BSDFs (Lambertian, Phong, mirror, diffuse + mirror) are two-sided: for a
//!   back-side `wo` they behave as if the normal were −z, so they reflect into `wo`'s hemisphere
//!   and never transmit.
//! - The dielectric is one-sided: `wo.z > 0` means the light path is entering
//!   (outside → inside, relative IOR η = `eta`), `wo.z < 0` means it is leaving (1/η).
//!
//! # Contract
//! The estimator weight of a sample is `weight` = `value / pdf.value()`, given in closed form
//! where it simplifies (as Mitsuba's `sample` returns it), so the integrator never divides.
//! - Smooth lobes (diffuse, glossy): `value` = f·|cos θᵢ| and `pdf` = `Pdf::SolidAngle(p)`,
//!   where p is the total density with which `sample` produces `wi` through its smooth lobes,
//!   the probability of having chosen the smooth part included.
//! - Specular (delta) lobes: `value` = the reflectance or transmittance factor (with the
//!   radiance scaling below) and `pdf` = `Pdf::Discrete(P)`, P the probability of having chosen
//!   that lobe. A delta lobe has no density.
//! - `BsdfSample::lobes` names the lobe that was sampled; `Bsdf::lobes` is the union of all of
//!   them and `Lobes::has_smooth` decides whether light sampling (and so MIS) applies.
//! - `eval` and `pdf` cover the smooth part only: delta lobes are excluded, so for the mixed
//!   diffuse + mirror material `pdf` = (1 − P_s)·p_diffuse(ω).
//! - A sample that cannot be used (below the horizon for a reflection lobe, zero density,
//!   `wo` exactly in the tangent plane) is `None`. Nothing is ever resampled.
//!
//! # Models
//! - `Lambertian`: f = ρ/π, cosine-weighted sampling.
//! - `Phong`: Lambertian `kd` plus the energy-conserving modified Phong lobe of Lafortune and
//!   Willems, f = ks·(n+2)/(2π)·cosⁿα with α the angle between `wi` and the mirror direction of
//!   `wo`. Its albedo is exactly `ks` at normal incidence and less elsewhere. The lobe is sampled
//!   exactly (density (n+1)/(2π)·cosⁿα). The lobe is chosen with probability `p_glossy`, the
//!   glossy share of the mean albedo, and the density is the mixture of the two lobes.
//! - `Mirror`: ideal reflection with the constant factor `reflectance` (no Fresnel term), so a
//!   `Ks 1 1 1` mirror reflects all the light, as Mitsuba's `conductor` with `material="none"`.
//! - `DiffuseMirror`: Lambertian `kd` plus an ideal mirror `ks`. The mirror is chosen with
//!   probability `p_specular` (its share of the mean albedo), with weight ks / P_s. Otherwise the
//!   diffuse part is sampled with density (1 − P_s)·cos θ/π.
//! - `Dielectric`: a smooth interface with the exact unpolarized Fresnel reflectance F. It
//!   reflects with probability F (`Discrete(F)`, value F) and refracts with probability 1 − F
//!   (`Discrete(1 − F)`). Total internal reflection gives F = 1. η = 1 passes straight through
//!   (`wi = −wo`, weight 1).
//!
//! Every reflecting constructor clamps negative coefficients to 0. When the diffuse and
//! specular parts sum to more than 1 in some channel, it divides both by the largest such sum,
//! which keeps their colours and their ratio.
//!
//! # Radiance scaling
//! As in Mitsuba (`dielectric.cpp`, radiance transport), a refracted sample's value is
//! (1 − F)·(η_i/η_t)². Its weight is 1/η² when entering and η² when leaving, because radiance is
//! compressed into the smaller solid angle inside. A closed object with the light outside gives
//! the same image with or without the scaling, but radiance measured inside the medium differs.

use crate::sampling::{sin_cos_turn, square_to_cosine_hemisphere, square_to_cosine_hemisphere_x8, Pdf};
use crate::simd::{f32x8, select, Vec3x8};
use glam::Vec3A;
use std::f32::consts::FRAC_1_PI;

/// Which kinds of lobe a BSDF has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Lobes(u8);

impl Lobes {
    pub const DIFFUSE: Lobes = Lobes(1);
    pub const GLOSSY: Lobes = Lobes(2);
    pub const SPECULAR: Lobes = Lobes(4);
    pub const REFLECTION: Lobes = Lobes(8);
    pub const TRANSMISSION: Lobes = Lobes(16);

    pub const fn union(self, other: Lobes) -> Lobes {
        Lobes(self.0 | other.0)
    }

    pub const fn contains(self, other: Lobes) -> bool {
        self.0 & other.0 == other.0
    }

    /// Light sampling (and so MIS) applies only where a smooth lobe can respond to it.
    pub const fn has_smooth(self) -> bool {
        self.0 & (Lobes::DIFFUSE.0 | Lobes::GLOSSY.0) != 0
    }
}

const DIFFUSE_REFLECTION: Lobes = Lobes::DIFFUSE.union(Lobes::REFLECTION);
const GLOSSY_REFLECTION: Lobes = Lobes::GLOSSY.union(Lobes::REFLECTION);
const SPECULAR_REFLECTION: Lobes = Lobes::SPECULAR.union(Lobes::REFLECTION);
const SPECULAR_TRANSMISSION: Lobes = Lobes::SPECULAR.union(Lobes::TRANSMISSION);

#[derive(Clone, Copy, Debug)]
pub struct BsdfSample {
    /// f·|cos θᵢ| for smooth lobes; the reflectance or (scaled) transmittance factor for a
    /// specular lobe.
    pub value: Vec3A,
    /// `value / pdf.value()`: what the path throughput is multiplied by.
    pub weight: Vec3A,
    pub wi: Vec3A,
    /// `SolidAngle` for smooth lobes, `Discrete` for specular ones.
    pub pdf: Pdf,
    /// The lobe that produced `wi`.
    pub lobes: Lobes,
}

/// A BSDF with its textures already resolved. Build it with the constructors (`lambertian`,
/// `phong`, `mirror`, `diffuse_mirror`, `dielectric`). They enforce energy conservation, keep
/// the lobe-selection probabilities consistent and pick the simplest variant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bsdf {
    Lambertian {
        albedo: Vec3A,
    },
    /// `ks` is non-zero. When `kd` is zero, `p_glossy` is 1 and there is no diffuse lobe.
    Phong {
        kd: Vec3A,
        ks: Vec3A,
        exponent: f32,
        p_glossy: f32,
    },
    Mirror {
        reflectance: Vec3A,
    },
    /// Both `kd` and `ks` are non-zero.
    DiffuseMirror {
        kd: Vec3A,
        ks: Vec3A,
        p_specular: f32,
    },
    /// `eta` = interior IOR / exterior IOR, with the front side (+z) outside.
    Dielectric {
        eta: f32,
    },
}

/// Clamps to non-negative values and, where kd + ks exceeds 1 in some channel, divides both by
/// the largest sum.
fn conserve(kd: Vec3A, ks: Vec3A) -> (Vec3A, Vec3A) {
    let (kd, ks) = (kd.max(Vec3A::ZERO), ks.max(Vec3A::ZERO));
    let total = (kd + ks).max_element();
    if total > 1.0 {
        (kd / total, ks / total)
    } else {
        (kd, ks)
    }
}

/// The probability of choosing the lobe with albedo `b` over the one with `a`: its share of
/// the mean albedo.
fn share(a: Vec3A, b: Vec3A) -> f32 {
    let (a, b) = (a.element_sum(), b.element_sum());
    b / (a + b)
}

/// Whether `wo` and `wi` are strictly on the same side of the surface (false for NaN).
#[inline]
fn same_side(wo: Vec3A, wi: Vec3A) -> bool {
    wo.z * wi.z > 0.0
}

/// The mirror direction of `w` about the normal. It stays in `w`'s hemisphere, so it suits both
/// sides.
#[inline]
fn reflect(w: Vec3A) -> Vec3A {
    Vec3A::new(-w.x, -w.y, w.z)
}

/// cosⁿα for the angle α between `wi` and the mirror direction of `wo`, zero beyond 90°.
/// 1 − cos α is computed as |wi − r|²/2, which stays accurate near the peak, where a sharp lobe
/// puts all its mass (a dot product there loses most of its digits).
#[inline]
fn phong_lobe(wo: Vec3A, wi: Vec3A, exponent: f32) -> f32 {
    let one_minus_cos = 0.5 * (wi - reflect(wo)).length_squared();
    if one_minus_cos >= 1.0 {
        0.0
    } else {
        (exponent * (-one_minus_cos).ln_1p()).exp()
    }
}

/// A cosine-weighted direction in `wo`'s hemisphere.
#[inline(always)]
fn diffuse_direction(wo: Vec3A, u: [f32; 2]) -> Vec3A {
    let d = square_to_cosine_hemisphere(u);
    if wo.z < 0.0 {
        Vec3A::new(d.x, d.y, -d.z)
    } else {
        d
    }
}

/// A direction about the mirror direction of `wo` with density (n+1)/(2π)·cosⁿα over the whole
/// sphere. The caller rejects directions below the horizon.
#[inline]
fn phong_direction(wo: Vec3A, exponent: f32, u: [f32; 2]) -> Vec3A {
    let r = reflect(wo);
    let (t, b) = r.any_orthonormal_pair();
    // cos α = u₀^(1/(n+1)). expm1 gives 1 − cos α to full precision, so a sharp lobe keeps its
    // width in f32.
    let one_minus_cos = -(u[0].ln() / (exponent + 1.0)).exp_m1();
    let sin_alpha = (one_minus_cos * (2.0 - one_minus_cos)).max(0.0).sqrt();
    let (sin_phi, cos_phi) = sin_cos_turn(u[1]);
    (t * cos_phi + b * sin_phi) * sin_alpha + r * (1.0 - one_minus_cos)
}

/// The unpolarized Fresnel reflectance of a smooth dielectric interface, as in Mitsuba's
/// `fresnel`. `cos_i` is the signed cosine of `wo`, and `eta` is inside over outside. Returns F,
/// the signed cosine of the refracted direction (opposite to `cos_i`, 0 under total internal
/// reflection) and η_i/η_t, the factor for the refracted direction's tangential part.
fn fresnel_dielectric(cos_i: f32, eta: f32) -> (f32, f32, f32) {
    let (eta_it, eta_ti) = if cos_i >= 0.0 { (eta, 1.0 / eta) } else { (1.0 / eta, eta) };
    let sin2_t = (1.0 - cos_i * cos_i) * eta_ti * eta_ti;
    if sin2_t >= 1.0 {
        return (1.0, 0.0, eta_ti);
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let ci = cos_i.abs();
    let r_s = (ci - eta_it * cos_t) / (ci + eta_it * cos_t);
    let r_p = (eta_it * ci - cos_t) / (eta_it * ci + cos_t);
    (0.5 * (r_s * r_s + r_p * r_p), if cos_i >= 0.0 { -cos_t } else { cos_t }, eta_ti)
}

impl Bsdf {
    /// Diffuse reflection with albedo `albedo`.
    pub fn lambertian(albedo: Vec3A) -> Bsdf {
        Bsdf::Lambertian { albedo: conserve(albedo, Vec3A::ZERO).0 }
    }

    /// Diffuse `kd` plus a normalized Phong lobe `ks` with exponent `exponent` (MTL `Ns`).
    pub fn phong(kd: Vec3A, ks: Vec3A, exponent: f32) -> Bsdf {
        let (kd, ks) = conserve(kd, ks);
        if ks == Vec3A::ZERO {
            return Bsdf::Lambertian { albedo: kd };
        }
        Bsdf::Phong { kd, ks, exponent: exponent.max(0.0), p_glossy: share(kd, ks) }
    }

    /// An ideal mirror that reflects `reflectance` at every angle.
    pub fn mirror(reflectance: Vec3A) -> Bsdf {
        Bsdf::Mirror { reflectance: conserve(Vec3A::ZERO, reflectance).1 }
    }

    /// Diffuse `kd` plus an ideal mirror `ks`.
    pub fn diffuse_mirror(kd: Vec3A, ks: Vec3A) -> Bsdf {
        let (kd, ks) = conserve(kd, ks);
        if kd == Vec3A::ZERO {
            Bsdf::Mirror { reflectance: ks }
        } else if ks == Vec3A::ZERO {
            Bsdf::Lambertian { albedo: kd }
        } else {
            Bsdf::DiffuseMirror { kd, ks, p_specular: share(kd, ks) }
        }
    }

    /// A smooth dielectric with relative IOR `eta` > 0 (interior over exterior).
    pub fn dielectric(eta: f32) -> Bsdf {
        debug_assert!(eta > 0.0 && eta.is_finite(), "IOR {eta}");
        Bsdf::Dielectric { eta }
    }

    /// The reflectance a denoiser divides by: the sum of the lobes' albedos (black for glass,
    /// whose feature vertex lies behind it).
    pub fn albedo(&self) -> Vec3A {
        match *self {
            Bsdf::Lambertian { albedo } => albedo,
            Bsdf::Phong { kd, ks, .. } | Bsdf::DiffuseMirror { kd, ks, .. } => kd + ks,
            Bsdf::Mirror { reflectance } => reflectance,
            Bsdf::Dielectric { .. } => Vec3A::ZERO,
        }
    }

    pub fn lobes(&self) -> Lobes {
        match *self {
            Bsdf::Lambertian { .. } => DIFFUSE_REFLECTION,
            Bsdf::Phong { kd, .. } if kd == Vec3A::ZERO => GLOSSY_REFLECTION,
            Bsdf::Phong { .. } => GLOSSY_REFLECTION.union(Lobes::DIFFUSE),
            Bsdf::Mirror { .. } => SPECULAR_REFLECTION,
            Bsdf::DiffuseMirror { .. } => SPECULAR_REFLECTION.union(Lobes::DIFFUSE),
            Bsdf::Dielectric { .. } => SPECULAR_REFLECTION.union(Lobes::TRANSMISSION),
        }
    }

    /// Whether `sample` reads its `u_lobe` argument (it has more than one lobe to choose
    /// from), so callers can skip drawing it.
    #[inline]
    pub fn uses_lobe_sample(&self) -> bool {
        !matches!(self, Bsdf::Lambertian { .. } | Bsdf::Mirror { .. } | Bsdf::Phong { p_glossy: 1.0, .. } | Bsdf::Dielectric { eta: 1.0 })
    }

    /// f·|cos θᵢ| of the smooth lobes. It is zero unless `wi` is in `wo`'s hemisphere, because
    /// no smooth lobe transmits.
    #[inline]
    pub fn eval(&self, wo: Vec3A, wi: Vec3A) -> Vec3A {
        if !same_side(wo, wi) {
            return Vec3A::ZERO;
        }
        let cos_i = wi.z.abs();
        match *self {
            Bsdf::Lambertian { albedo: kd } | Bsdf::DiffuseMirror { kd, .. } => kd * (FRAC_1_PI * cos_i),
            Bsdf::Phong { kd, ks, exponent, .. } => {
                let glossy = (exponent + 2.0) * (0.5 * FRAC_1_PI) * phong_lobe(wo, wi, exponent);
                (kd * FRAC_1_PI + ks * glossy) * cos_i
            }
            Bsdf::Mirror { .. } | Bsdf::Dielectric { .. } => Vec3A::ZERO,
        }
    }

    /// The solid-angle density with which `sample` produces `wi` through its smooth lobes. The
    /// probability of choosing them is included and delta lobes are excluded.
    #[inline]
    pub fn pdf(&self, wo: Vec3A, wi: Vec3A) -> f32 {
        if !same_side(wo, wi) {
            return 0.0;
        }
        let diffuse = wi.z.abs() * FRAC_1_PI;
        match *self {
            Bsdf::Lambertian { .. } => diffuse,
            Bsdf::DiffuseMirror { p_specular, .. } => (1.0 - p_specular) * diffuse,
            Bsdf::Phong { exponent, p_glossy, .. } => {
                let glossy = (exponent + 1.0) * (0.5 * FRAC_1_PI) * phong_lobe(wo, wi, exponent);
                (1.0 - p_glossy) * diffuse + p_glossy * glossy
            }
            Bsdf::Mirror { .. } | Bsdf::Dielectric { .. } => 0.0,
        }
    }

    /// Chooses a lobe with `u_lobe` and, for a smooth lobe, a direction with `u`. Always
    /// inlined, so the integrator's instruction-set copies each get their own.
    #[inline(always)]
    pub fn sample(&self, wo: Vec3A, u_lobe: f32, u: [f32; 2]) -> Option<BsdfSample> {
        // A grazing wo has no hemisphere to reflect into, and its radiance has zero weight.
        if wo.z == 0.0 {
            return None;
        }
        match *self {
            // f·cos θᵢ over the cosine density is the albedo exactly.
            Bsdf::Lambertian { albedo } => {
                self.smooth_sample(wo, diffuse_direction(wo, u), DIFFUSE_REFLECTION).map(|s| BsdfSample { weight: albedo, ..s })
            }
            Bsdf::Phong { exponent, p_glossy, .. } => {
                if u_lobe < p_glossy {
                    self.smooth_sample(wo, phong_direction(wo, exponent, u), GLOSSY_REFLECTION)
                } else {
                    self.smooth_sample(wo, diffuse_direction(wo, u), DIFFUSE_REFLECTION)
                }
            }
            Bsdf::Mirror { reflectance } => {
                Some(BsdfSample { value: reflectance, weight: reflectance, wi: reflect(wo), pdf: Pdf::Discrete(1.0), lobes: SPECULAR_REFLECTION })
            }
            Bsdf::DiffuseMirror { ks, p_specular, .. } => {
                if u_lobe < p_specular {
                    Some(BsdfSample {
                        value: ks,
                        weight: ks / p_specular,
                        wi: reflect(wo),
                        pdf: Pdf::Discrete(p_specular),
                        lobes: SPECULAR_REFLECTION,
                    })
                } else {
                    self.smooth_sample(wo, diffuse_direction(wo, u), DIFFUSE_REFLECTION)
                }
            }
            Bsdf::Dielectric { eta } => Some(sample_dielectric(wo, eta, u_lobe)),
        }
    }

    /// The value and mixture density of a direction chosen by one of the smooth lobes. They come
    /// from `eval` and `pdf`, so a sample always agrees with them.
    #[inline(always)]
    fn smooth_sample(&self, wo: Vec3A, wi: Vec3A, lobes: Lobes) -> Option<BsdfSample> {
        let pdf = self.pdf(wo, wi);
        (pdf > 0.0).then(|| {
            let value = self.eval(wo, wi);
            BsdfSample { value, weight: value / pdf, wi, pdf: Pdf::SolidAngle(pdf), lobes }
        })
    }
}

/// The Lambertian BSDF in eight lanes, each with its own albedo: `Bsdf::Lambertian`'s `eval`,
/// `pdf` and `sample`, lane by lane, with the same bits.
#[derive(Clone, Copy, Debug)]
pub struct LambertianX8 {
    pub albedo: Vec3x8,
}

impl LambertianX8 {
    /// `eval` and `pdf` of `wi`: f·|cos θᵢ| and its density, zero unless `wi` is in `wo`'s
    /// hemisphere.
    #[inline(always)]
    pub fn eval_pdf(&self, wo: Vec3x8, wi: Vec3x8) -> (Vec3x8, f32x8) {
        let same_side = (wo.z * wi.z).simd_gt(f32x8::ZERO);
        let cos_i = wi.z.abs();
        let f = self.albedo.scale(f32x8::splat(FRAC_1_PI) * cos_i);
        let zero = f32x8::ZERO;
        (Vec3x8::select(same_side, f, Vec3x8::splat(Vec3A::ZERO)), select(same_side, cos_i * f32x8::splat(FRAC_1_PI), zero))
    }

    /// `sample`'s direction and density where it gives one (`valid`); its weight is the albedo.
    #[inline(always)]
    pub fn sample(&self, wo: Vec3x8, u: [f32x8; 2]) -> LambertianSampleX8 {
        let d = square_to_cosine_hemisphere_x8(u);
        let wi = Vec3x8::new(d.x, d.y, select(wo.z.simd_lt(f32x8::ZERO), -d.z, d.z));
        let (_, pdf) = self.eval_pdf(wo, wi);
        LambertianSampleX8 { wi, pdf, valid: !wo.z.simd_eq(f32x8::ZERO) & pdf.simd_gt(f32x8::ZERO) }
    }
}

/// `LambertianX8::sample`'s result: `BsdfSample::wi` and the `Pdf::SolidAngle` value, in the
/// lanes of `valid` (a mask); the other lanes are `None`.
#[derive(Clone, Copy, Debug)]
pub struct LambertianSampleX8 {
    pub wi: Vec3x8,
    pub pdf: f32x8,
    pub valid: f32x8,
}

fn sample_dielectric(wo: Vec3A, eta: f32, u_lobe: f32) -> BsdfSample {
    // Index matched: there is no interface. Computing the refraction would bend wi by rounding.
    if eta == 1.0 {
        return BsdfSample { value: Vec3A::ONE, weight: Vec3A::ONE, wi: -wo, pdf: Pdf::Discrete(1.0), lobes: SPECULAR_TRANSMISSION };
    }
    let (f, cos_t, eta_ti) = fresnel_dielectric(wo.z, eta);
    if u_lobe < f {
        return BsdfSample { value: Vec3A::splat(f), weight: Vec3A::ONE, wi: reflect(wo), pdf: Pdf::Discrete(f), lobes: SPECULAR_REFLECTION };
    }
    // u_lobe ≥ F here, so 1 − F > 0. Snell keeps wi unit: its tangential part is η_ti·sin θᵢ.
    let t = 1.0 - f;
    BsdfSample {
        value: Vec3A::splat(t * eta_ti * eta_ti),
        weight: Vec3A::splat(eta_ti * eta_ti),
        wi: Vec3A::new(-eta_ti * wo.x, -eta_ti * wo.y, cos_t),
        pdf: Pdf::Discrete(t),
        lobes: SPECULAR_TRANSMISSION,
    }
}

#[cfg(test)]
mod tests;
