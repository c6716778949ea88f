//! BSDF tests. The statistical ones use fixed seeds, so each always passes or always fails.
//! χ² families use Šidák's correction over the runs in the family (`n_tests`).

use super::*;
use crate::testing::{Chi2Report, MeanEstimate, Pcg32, SphericalChi2};
use glam::DVec3;
use std::cell::Cell;

/// Polar angles of `wo` in degrees: normal, oblique, steep and grazing.
const ANGLES: [f32; 4] = [0.0, 45.0, 80.0, 89.5];

/// `wo` at polar angle `theta_deg` on the front or back side. The azimuth is off the axes, so
/// no frame construction is tested only in a special case.
fn wo_at(theta_deg: f32, back: bool) -> Vec3A {
    let (s, c) = theta_deg.to_radians().sin_cos();
    let (sp, cp) = 0.7f32.sin_cos();
    Vec3A::new(s * cp, s * sp, if back { -c } else { c })
}

/// Every incident direction of the statistical tests: each angle from the front and the back.
fn incident() -> impl Iterator<Item = (f32, bool)> {
    ANGLES.into_iter().flat_map(|t| [(t, false), (t, true)])
}

fn flip_z(w: Vec3A) -> Vec3A {
    Vec3A::new(w.x, w.y, -w.z)
}

/// The largest f32 below 1: a lobe-selection number that picks the last lobe.
const U_LAST: f32 = 1.0 - f32::EPSILON / 2.0;

// ---------------------------------------------------------------------------
// χ² goodness of fit of the smooth part
// ---------------------------------------------------------------------------

/// A χ² test in coordinates (φ', z') centred on `axis`, with z' = 1 − 2h and
/// h = ln(1 + s·(1 − cos α)) / ln(1 + 2s), where α is the angle to `axis`. The map is a
/// bijection of the sphere, so the test stays valid. It spreads a lobe of width ~1/√s, which
/// would fall in one or two cells of the plain grid, over many rows and every column, yet it
/// keeps the density bounded away from the axis, where the diffuse part of a mixture lives.
fn zoomed_chi2(
    test: &SphericalChi2,
    axis: Vec3A,
    s: f64,
    mut sample: impl FnMut([f32; 2]) -> Option<Vec3A>,
    pdf: impl Fn(Vec3A) -> f64,
) -> Chi2Report {
    let axis = axis.as_dvec3().normalize();
    let (t, b) = axis.any_orthonormal_pair();
    let log_range = (2.0 * s).ln_1p();
    // dω = dφ' dw with w = 1 − cos α, and dz' = −2 dh = −2s / ((1 + s·w)·ln(1 + 2s)) dw.
    let jacobian = |w: f64| 0.5 * (1.0 + s * w) * log_range / s;
    let to_zoom = |d: DVec3| {
        // Both are unit vectors, so this is 1 − cos α, accurate near the axis.
        let w = 0.5 * (d - axis).length_squared();
        let z = 1.0 - 2.0 * (s * w).ln_1p() / log_range;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = d.dot(b).atan2(d.dot(t));
        (DVec3::new(r * phi.cos(), r * phi.sin(), z).as_vec3a(), w)
    };
    // The harness evaluates the pdf at each sample right after drawing it. At that point the
    // exact direction is used, because the round trip through (φ', z') in f32 could move a
    // direction just above the horizon below it.
    let last: Cell<Option<(Vec3A, Vec3A, f64)>> = Cell::new(None);
    test.run(
        |u| {
            let wi = sample(u)?;
            let (zoomed, w) = to_zoom(wi.as_dvec3());
            last.set(Some((zoomed, wi, w)));
            Some(zoomed)
        },
        |v| {
            let (wi, w) = match last.get() {
                Some((zoomed, wi, w)) if zoomed == v => (wi, w),
                _ => {
                    let v = v.as_dvec3();
                    let w = (0.5 * (1.0 - v.z) * log_range).exp_m1() / s;
                    let sin_alpha = (w * (2.0 - w)).max(0.0).sqrt();
                    let phi = v.y.atan2(v.x);
                    let d = (t * phi.cos() + b * phi.sin()) * sin_alpha + axis * (1.0 - w);
                    (d.as_vec3a(), w)
                }
            };
            pdf(wi) * jacobian(w)
        },
    )
}

/// The χ² test of the smooth part of `bsdf` at `wo`. Lobes are chosen with a seeded generator,
/// and specular samples count as failed, so the tested density is `pdf()`. It integrates to the
/// probability of the smooth part, so the specular selection probability is tested too.
/// `zoom`: the axis and stretch of `zoomed_chi2`, or the plain (φ, cos θ) grid.
fn smooth_chi2(bsdf: Bsdf, wo: Vec3A, test: &SphericalChi2, zoom: Option<(Vec3A, f64)>) -> Chi2Report {
    let mut lobe_rng = Pcg32::new(test.seed ^ 0x9e37_79b9);
    let sample = move |u| {
        let s = bsdf.sample(wo, lobe_rng.next_f32(), u)?;
        (!s.pdf.is_delta()).then_some(s.wi)
    };
    let pdf = |wi| bsdf.pdf(wo, wi) as f64;
    match zoom {
        Some((axis, s)) => zoomed_chi2(test, axis, s, sample, pdf),
        None => test.run(sample, pdf),
    }
}

/// Runs the χ² test of every BSDF at every incident direction as one Šidák family, prints the
/// statistics and fails with every failing report.
fn chi2_family(bsdfs: &[Bsdf], zoomed: bool) {
    let n_tests = bsdfs.len() * ANGLES.len() * 2;
    let mut failures = Vec::new();
    for (k, bsdf) in bsdfs.iter().enumerate() {
        for (j, (theta, back)) in incident().enumerate() {
            // A seed per run: in the lobe's frame the same seed would draw the same samples at
            // every angle, and the runs would not be independent.
            let test = SphericalChi2 { n_tests, seed: (k * 2 * ANGLES.len() + j) as u64, ..Default::default() };
            let wo = wo_at(theta, back);
            let zoom = match *bsdf {
                Bsdf::Phong { exponent, .. } if zoomed => Some((reflect(wo), exponent as f64 + 1.0)),
                _ => None,
            };
            let report = smooth_chi2(*bsdf, wo, &test, zoom);
            let side = if back { "back" } else { "front" };
            println!(
                "{bsdf:?} θo={theta} {side}: p={:.3e} stat={:.1} dof={} accepted={:.4} ∫pdf={:.4}",
                report.outcome.p_value, report.outcome.statistic, report.outcome.dof, report.accepted_fraction, report.integral
            );
            if !report.passed {
                failures.push(format!("{bsdf:?} at θo = {theta}° ({side}):\n{report}"));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn diffuse_lobes_fit_their_pdf() {
    chi2_family(
        &[
            Bsdf::lambertian(Vec3A::splat(0.7)),
            Bsdf::diffuse_mirror(Vec3A::splat(0.5), Vec3A::splat(0.3)),
            Bsdf::diffuse_mirror(Vec3A::new(0.6, 0.2, 0.1), Vec3A::new(0.1, 0.1, 0.3)),
        ],
        false,
    );
}

#[test]
fn glossy_lobes_fit_their_pdf() {
    let lobes: Vec<Bsdf> = [1.0, 10.0, 100.0, 1e4].map(|n| Bsdf::phong(Vec3A::ZERO, Vec3A::splat(0.8), n)).into();
    chi2_family(&lobes, true);
}

#[test]
fn diffuse_glossy_mixtures_fit_their_pdf() {
    chi2_family(
        &[
            Bsdf::phong(Vec3A::splat(0.5), Vec3A::splat(0.3), 1.0),
            Bsdf::phong(Vec3A::new(0.7, 0.1, 0.1), Vec3A::splat(0.2), 10.0),
            Bsdf::phong(Vec3A::splat(0.5), Vec3A::splat(0.3), 100.0),
            Bsdf::phong(Vec3A::splat(0.2), Vec3A::splat(0.6), 1e4),
        ],
        true,
    );
}

/// The zoomed grid would hide a wrong horizon or a wrong diffuse part in a few squeezed rows.
/// The plain grid resolves them.
#[test]
fn broad_glossy_mixtures_fit_their_pdf_on_the_plain_grid() {
    chi2_family(&[Bsdf::phong(Vec3A::ZERO, Vec3A::splat(0.8), 1.0), Bsdf::phong(Vec3A::splat(0.5), Vec3A::splat(0.3), 10.0)], false);
}

/// Every configuration of the reflecting BSDFs that the deterministic tests cover.
fn reflecting_bsdfs() -> Vec<Bsdf> {
    vec![
        Bsdf::lambertian(Vec3A::new(0.8, 0.5, 0.2)),
        Bsdf::phong(Vec3A::ZERO, Vec3A::splat(0.9), 0.0),
        Bsdf::phong(Vec3A::ZERO, Vec3A::new(0.9, 0.6, 0.3), 10.0),
        Bsdf::phong(Vec3A::splat(0.4), Vec3A::splat(0.5), 1e4),
        Bsdf::phong(Vec3A::new(0.7, 0.1, 0.1), Vec3A::splat(0.2), 100.0),
        Bsdf::mirror(Vec3A::new(0.9, 0.8, 0.7)),
        Bsdf::diffuse_mirror(Vec3A::new(0.6, 0.2, 0.1), Vec3A::splat(0.3)),
    ]
}

/// f·|cos θᵢ| and the sampling density of the smooth lobes, from the textbook formulas in f64
/// (independent of `eval` and `pdf`): Lambertian kd/π; normalized Phong ks·(n+2)/(2π)·cosⁿα
/// sampled with density (n+1)/(2π)·cosⁿα about the mirror direction; each lobe chosen in
/// proportion to its albedo's channel sum. Two-sided: the mirror direction and |cos| serve
/// both sides.
fn textbook_value_and_pdf(bsdf: &Bsdf, wo: Vec3A, wi: Vec3A) -> (DVec3, f64) {
    use std::f64::consts::PI;
    let (wo, wi) = (wo.as_dvec3(), wi.as_dvec3());
    if wo.z * wi.z <= 0.0 {
        return (DVec3::ZERO, 0.0);
    }
    let cos = wi.z.abs();
    let lobe = |n: f64| wi.dot(DVec3::new(-wo.x, -wo.y, wo.z)).max(0.0).powf(n);
    let share = |a: Vec3A, b: Vec3A| b.element_sum() as f64 / (a.element_sum() + b.element_sum()) as f64;
    match *bsdf {
        Bsdf::Lambertian { albedo } => (albedo.as_dvec3() / PI * cos, cos / PI),
        Bsdf::DiffuseMirror { kd, ks, .. } => (kd.as_dvec3() / PI * cos, (1.0 - share(kd, ks)) * cos / PI),
        Bsdf::Phong { kd, ks, exponent, .. } => {
            let n = exponent as f64;
            let value = (kd.as_dvec3() / PI + ks.as_dvec3() * ((n + 2.0) / (2.0 * PI) * lobe(n))) * cos;
            let p = share(kd, ks);
            (value, (1.0 - p) * cos / PI + p * (n + 1.0) / (2.0 * PI) * lobe(n))
        }
        Bsdf::Mirror { .. } | Bsdf::Dielectric { .. } => (DVec3::ZERO, 0.0),
    }
}

#[test]
fn samples_agree_with_eval_and_pdf() {
    let mut rng = Pcg32::new(11);
    let mut checked = 0;
    for bsdf in reflecting_bsdfs() {
        for _ in 0..20_000 {
            let wo = crate::sampling::square_to_uniform_sphere(rng.next_2d());
            let Some(s) = bsdf.sample(wo, rng.next_f32(), rng.next_2d()) else { continue };
            // The textbook's answer, and eval's and pdf's, must all be the sample's.
            let (value, pdf) = (bsdf.eval(wo, s.wi), bsdf.pdf(wo, s.wi));
            let (textbook_value, textbook_pdf) = textbook_value_and_pdf(&bsdf, wo, s.wi);
            if s.pdf.is_delta() {
                assert!(s.lobes.contains(Lobes::SPECULAR), "{bsdf:?}: {s:?}");
                continue;
            }
            assert!(!s.lobes.contains(Lobes::SPECULAR) && s.lobes.has_smooth(), "{bsdf:?}: {s:?}");
            assert!(wo.z * s.wi.z > 0.0, "{bsdf:?}: smooth lobes reflect into wo's side, {wo} → {s:?}");
            assert!((s.value - value).abs().max_element() <= 1e-6 * value.max_element(), "{bsdf:?} at {wo}: {s:?} vs eval {value}");
            assert!((s.pdf.value() - pdf).abs() <= 1e-6 * pdf, "{bsdf:?} at {wo}: {s:?} vs pdf {pdf}");
            // f32 against f64: a cosine raised to the n-th power carries n times its rounding.
            let n = if let Bsdf::Phong { exponent, .. } = bsdf { exponent as f64 } else { 0.0 };
            let tolerance = 1e-5 + n * 1e-6;
            let close = |a: f64, b: f64| (a - b).abs() <= tolerance * b.abs() + 1e-9;
            assert!((0..3).all(|c| close(s.value[c] as f64, textbook_value[c])), "{bsdf:?} at {wo}: {s:?} vs the textbook's {textbook_value}");
            assert!(close(s.pdf.value() as f64, textbook_pdf), "{bsdf:?} at {wo}: {s:?} vs the textbook's pdf {textbook_pdf}");
            checked += 1;
        }
    }
    assert!(checked > 50_000, "only {checked} smooth samples");
}

/// The closed-form weights (Lambertian albedo, delta factor over probability) are value/pdf.
#[test]
fn weights_are_value_over_pdf() {
    let mut bsdfs = reflecting_bsdfs();
    bsdfs.extend([Bsdf::dielectric(1.5), Bsdf::dielectric(0.8), Bsdf::dielectric(1.0)]);
    let mut rng = Pcg32::new(15);
    let mut checked = 0;
    for bsdf in bsdfs {
        for _ in 0..5_000 {
            let wo = crate::sampling::square_to_uniform_sphere(rng.next_2d());
            let Some(s) = bsdf.sample(wo, rng.next_f32(), rng.next_2d()) else { continue };
            let quotient = s.value / s.pdf.value();
            // A few roundings apart: the quotient's own division and the weight's.
            assert!((s.weight - quotient).abs().max_element() <= 4e-7 * quotient.max_element(), "{bsdf:?} at {wo}: {s:?}");
            checked += 1;
        }
    }
    assert!(checked > 40_000, "only {checked} samples");
}

/// Two-sided shading: a back-side wo sees the BSDF mirrored in the tangent plane, and no smooth
/// lobe transmits.
#[test]
fn reflecting_bsdfs_are_two_sided() {
    let mut rng = Pcg32::new(12);
    for bsdf in reflecting_bsdfs() {
        for _ in 0..2_000 {
            let wo = crate::sampling::square_to_uniform_sphere(rng.next_2d());
            let wi = crate::sampling::square_to_uniform_sphere(rng.next_2d());
            assert_eq!(bsdf.eval(wo, wi), bsdf.eval(flip_z(wo), flip_z(wi)), "{bsdf:?}");
            assert_eq!(bsdf.pdf(wo, wi), bsdf.pdf(flip_z(wo), flip_z(wi)), "{bsdf:?}");
            assert_eq!(bsdf.eval(wo, flip_z(wi)) * bsdf.eval(wo, wi), Vec3A::ZERO, "{bsdf:?} transmits");
        }
    }
}

// ---------------------------------------------------------------------------
// Energy
// ---------------------------------------------------------------------------

/// Per-channel mean and standard error of the weight value/pdf over `n` samples at `wo`. Failed
/// samples count as 0, so this estimates the directional albedo.
fn albedo(bsdf: Bsdf, wo: Vec3A, n: usize, seed: u64) -> [MeanEstimate; 3] {
    let mut rng = Pcg32::new(seed);
    let weights: Vec<Vec3A> = (0..n)
        .map(|_| {
            let (u_lobe, u) = (rng.next_f32(), rng.next_2d());
            bsdf.sample(wo, u_lobe, u).map_or(Vec3A::ZERO, |s| s.value / s.pdf.value())
        })
        .collect();
    [0, 1, 2].map(|c| MeanEstimate::from_samples(weights.iter().map(|w| w[c] as f64)))
}

/// Hemispherical albedo of every reflecting lobe at every incident direction: never above 1
/// (mean − 4·SE ≤ 1 per channel), and equal to kd + ks where that is exact. Lambertian and mirror
/// parts give it at every angle, and the normalized Phong lobe gives it at normal incidence. The
/// tolerance adds 1e-5 for f32 rounding in the weights.
#[test]
fn albedo_never_exceeds_one() {
    let bsdfs = [
        Bsdf::lambertian(Vec3A::ONE),
        Bsdf::phong(Vec3A::ZERO, Vec3A::ONE, 0.0),
        Bsdf::phong(Vec3A::ZERO, Vec3A::ONE, 1.0),
        Bsdf::phong(Vec3A::ZERO, Vec3A::ONE, 10.0),
        Bsdf::phong(Vec3A::ZERO, Vec3A::ONE, 100.0),
        Bsdf::phong(Vec3A::ZERO, Vec3A::ONE, 1e4),
        Bsdf::phong(Vec3A::splat(0.5), Vec3A::splat(0.5), 10.0),
        Bsdf::phong(Vec3A::new(0.9, 0.2, 0.1), Vec3A::new(0.1, 0.8, 0.2), 100.0),
        // kd + ks = 1.4: the constructor scales it down to 1.
        Bsdf::phong(Vec3A::splat(0.8), Vec3A::splat(0.6), 20.0),
        Bsdf::diffuse_mirror(Vec3A::splat(0.5), Vec3A::splat(0.5)),
        Bsdf::diffuse_mirror(Vec3A::new(0.7, 0.2, 0.1), Vec3A::splat(0.3)),
        Bsdf::mirror(Vec3A::ONE),
    ];
    let mut failures = Vec::new();
    for (k, bsdf) in bsdfs.into_iter().enumerate() {
        let (kd, ks, exact_at_every_angle) = match bsdf {
            Bsdf::Lambertian { albedo } => (albedo, Vec3A::ZERO, true),
            Bsdf::Phong { kd, ks, .. } => (kd, ks, false),
            Bsdf::Mirror { reflectance } => (Vec3A::ZERO, reflectance, true),
            Bsdf::DiffuseMirror { kd, ks, .. } => (kd, ks, true),
            Bsdf::Dielectric { .. } => unreachable!(),
        };
        for (theta, back) in incident() {
            let estimate = albedo(bsdf, wo_at(theta, back), 1_000_000, k as u64);
            let exact = exact_at_every_angle || theta == 0.0;
            let worst = estimate.iter().map(|e| e.mean).fold(0.0, f64::max);
            let se = estimate.iter().map(|e| e.std_err).fold(0.0, f64::max);
            println!("{bsdf:?} θo={theta} back={back}: albedo max channel {worst:.6} ± {se:.2e}");
            for (c, e) in estimate.iter().enumerate() {
                if e.mean - 4.0 * e.std_err > 1.0 + 1e-5 {
                    failures.push(format!("{bsdf:?} θo={theta} back={back} channel {c}: albedo {e:?} > 1"));
                }
                let expected = (kd[c] + ks[c]) as f64;
                if exact && (e.mean - expected).abs() > 4.0 * e.std_err + 1e-5 {
                    failures.push(format!("{bsdf:?} θo={theta} back={back} channel {c}: albedo {e:?}, expected {expected}"));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn constructors_conserve_energy() {
    let Bsdf::Phong { kd, ks, p_glossy, .. } = Bsdf::phong(Vec3A::new(0.9, 0.1, 0.1), Vec3A::new(0.3, 0.2, 0.2), 10.0) else { panic!("not Phong") };
    assert!(((kd + ks).max_element() - 1.0).abs() < 1e-6, "{kd} + {ks}");
    assert!((kd - Vec3A::new(0.75, 1.0 / 12.0, 1.0 / 12.0)).abs().max_element() < 1e-6, "ratio kept: {kd}");
    assert!((p_glossy - 0.7 / 1.8).abs() < 1e-6, "{p_glossy}");
    assert_eq!(Bsdf::mirror(Vec3A::new(1.25, 0.5, -1.0)), Bsdf::Mirror { reflectance: Vec3A::new(1.0, 0.4, 0.0) });
    assert_eq!(Bsdf::lambertian(Vec3A::splat(2.0)), Bsdf::Lambertian { albedo: Vec3A::ONE });
    let Bsdf::DiffuseMirror { kd, ks, p_specular } = Bsdf::diffuse_mirror(Vec3A::splat(0.6), Vec3A::splat(0.2)) else { panic!("not DiffuseMirror") };
    assert_eq!((kd, ks), (Vec3A::splat(0.6), Vec3A::splat(0.2)), "within budget: unchanged");
    assert!((p_specular - 0.25).abs() < 1e-6);
    // The simplest variant is chosen, so the flags (and the integrator's light sampling) match.
    assert_eq!(Bsdf::phong(Vec3A::splat(0.5), Vec3A::ZERO, 10.0), Bsdf::Lambertian { albedo: Vec3A::splat(0.5) });
    assert_eq!(Bsdf::diffuse_mirror(Vec3A::ZERO, Vec3A::ONE), Bsdf::Mirror { reflectance: Vec3A::ONE });
    assert_eq!(Bsdf::diffuse_mirror(Vec3A::splat(0.5), Vec3A::ZERO), Bsdf::Lambertian { albedo: Vec3A::splat(0.5) });
}

#[test]
fn lobe_flags() {
    let cases = [
        (Bsdf::lambertian(Vec3A::ONE), DIFFUSE_REFLECTION, true),
        (Bsdf::phong(Vec3A::ZERO, Vec3A::ONE, 10.0), GLOSSY_REFLECTION, true),
        (Bsdf::phong(Vec3A::splat(0.5), Vec3A::splat(0.5), 10.0), GLOSSY_REFLECTION.union(Lobes::DIFFUSE), true),
        (Bsdf::mirror(Vec3A::ONE), SPECULAR_REFLECTION, false),
        (Bsdf::diffuse_mirror(Vec3A::splat(0.5), Vec3A::splat(0.5)), SPECULAR_REFLECTION.union(Lobes::DIFFUSE), true),
        (Bsdf::dielectric(1.5), SPECULAR_REFLECTION.union(Lobes::TRANSMISSION), false),
    ];
    for (bsdf, lobes, smooth) in cases {
        assert_eq!(bsdf.lobes(), lobes, "{bsdf:?}");
        assert_eq!(bsdf.lobes().has_smooth(), smooth, "{bsdf:?}");
    }
}

// ---------------------------------------------------------------------------
// Specular lobes
// ---------------------------------------------------------------------------

#[test]
fn mirror_reflects_exactly_ks() {
    for ks in [Vec3A::ONE, Vec3A::new(0.9, 0.5, 0.1)] {
        let bsdf = Bsdf::mirror(ks);
        for theta in [0.0, 30.0, 60.0, 89.0, 89.999] {
            for back in [false, true] {
                let wo = wo_at(theta, back);
                for u_lobe in [0.0, 0.5, U_LAST] {
                    let s = bsdf.sample(wo, u_lobe, [0.3, 0.6]).unwrap();
                    assert_eq!(s.value / s.pdf.value(), ks);
                    assert_eq!(s.pdf, Pdf::Discrete(1.0));
                    assert_eq!(s.wi, Vec3A::new(-wo.x, -wo.y, wo.z));
                    assert_eq!(s.lobes, SPECULAR_REFLECTION);
                }
            }
        }
    }
}

/// The seed's second example: the mirror lobe is chosen with probability P_s and weighted
/// ks / P_s, with no density; the diffuse part carries (1 − P_s).
#[test]
fn diffuse_mirror_weights_each_part_by_its_selection_probability() {
    let (kd, ks) = (Vec3A::new(0.6, 0.2, 0.1), Vec3A::splat(0.3));
    let bsdf = Bsdf::diffuse_mirror(kd, ks);
    let p_s = share(kd, ks);
    let wo = wo_at(30.0, false);
    let n = 100_000;
    let mut specular = 0;
    for k in 0..n {
        let u_lobe = (k as f32 + 0.5) / n as f32;
        let s = bsdf.sample(wo, u_lobe, [0.25, 0.75]).unwrap();
        if s.pdf.is_delta() {
            specular += 1;
            assert_eq!(s.pdf, Pdf::Discrete(p_s));
            assert!((s.value / s.pdf.value() - ks / p_s).abs().max_element() < 1e-6);
            assert_eq!(s.wi, reflect(wo));
        } else {
            let expected = kd / (1.0 - p_s);
            assert!((s.value / s.pdf.value() - expected).abs().max_element() < 1e-5, "{s:?}");
        }
    }
    assert!((specular as f32 / n as f32 - p_s).abs() <= 1.0 / n as f32, "{specular} of {n}, P_s = {p_s}");
    // eval and pdf see only the smooth part, even in the mirror direction.
    let r = reflect(wo);
    assert!((bsdf.eval(wo, r) - kd * r.z * FRAC_1_PI).abs().max_element() < 1e-7);
    assert!((bsdf.pdf(wo, r) - (1.0 - p_s) * r.z * FRAC_1_PI).abs() < 1e-7);
}

#[test]
fn delta_only_bsdfs_have_no_smooth_part() {
    let mut rng = Pcg32::new(13);
    for bsdf in [Bsdf::mirror(Vec3A::ONE), Bsdf::dielectric(1.5), Bsdf::dielectric(1.0)] {
        for _ in 0..1_000 {
            let wo = crate::sampling::square_to_uniform_sphere(rng.next_2d());
            let s = bsdf.sample(wo, rng.next_f32(), rng.next_2d()).unwrap();
            assert!(s.pdf.is_delta(), "{bsdf:?}: {s:?}");
            for wi in [s.wi, reflect(wo), -wo, crate::sampling::square_to_uniform_sphere(rng.next_2d())] {
                assert_eq!(bsdf.eval(wo, wi), Vec3A::ZERO, "{bsdf:?}");
                assert_eq!(bsdf.pdf(wo, wi), 0.0, "{bsdf:?}");
            }
        }
    }
}

/// R and T of light crossing from index `n1` into `n2` at cos θ₁, from the Fresnel amplitude
/// coefficients in f64. They are independent of the implementation: T comes from the
/// transmitted amplitudes and the beam-area factor n₂cos θ₂ / n₁cos θ₁. Returns None under total
/// internal reflection.
fn fresnel_reference(cos1: f64, n1: f64, n2: f64) -> Option<(f64, f64, f64)> {
    let sin2_t = (n1 / n2).powi(2) * (1.0 - cos1 * cos1);
    if sin2_t >= 1.0 {
        return None;
    }
    let cos2 = (1.0 - sin2_t).sqrt();
    let r_s = (n1 * cos1 - n2 * cos2) / (n1 * cos1 + n2 * cos2);
    let r_p = (n2 * cos1 - n1 * cos2) / (n2 * cos1 + n1 * cos2);
    let t_s = 2.0 * n1 * cos1 / (n1 * cos1 + n2 * cos2);
    let t_p = 2.0 * n1 * cos1 / (n2 * cos1 + n1 * cos2);
    let beam = (n2 * cos2) / (n1 * cos1);
    Some((0.5 * (r_s * r_s + r_p * r_p), 0.5 * beam * (t_s * t_s + t_p * t_p), cos2))
}

/// Polar angles for the dielectric sweeps: every half degree, and nearly grazing.
fn sweep_angles() -> impl Iterator<Item = f32> {
    (0..180).map(|k| k as f32 * 0.5).chain([89.9, 89.999])
}

/// Glass R + T = 1 at every angle, from both sides and for several IORs (η < 1 is a bubble).
/// F matches the amplitude formulas. The reflected sample has value F and pdf Discrete(F). The
/// refracted one has pdf Discrete(1 − F) and value (1 − F)·(η_i/η_t), so the unscaled factors
/// sum to 1. It obeys Snell's law, and its weight is 1/η² entering and η² leaving.
#[test]
fn glass_reflectance_plus_transmittance_is_one() {
    for eta in [1.5f32, 1.33, 2.4, 0.8] {
        for theta in sweep_angles() {
            for back in [false, true] {
                let wo = wo_at(theta, back);
                let (n1, n2) = if back { (eta as f64, 1.0) } else { (1.0, eta as f64) };
                let bsdf = Bsdf::dielectric(eta);
                let reflected = bsdf.sample(wo, 0.0, [0.5; 2]).unwrap();
                let refracted = bsdf.sample(wo, U_LAST, [0.5; 2]).unwrap();
                let at = format!("η={eta} θ={theta} back={back}");
                let Some((r, t, cos2)) = fresnel_reference(wo.z.abs() as f64, n1, n2) else {
                    // Total internal reflection: whatever u_lobe, all is reflected.
                    assert_eq!(refracted.pdf, Pdf::Discrete(1.0), "{at}");
                    assert_eq!(refracted.value, Vec3A::ONE, "{at}");
                    assert_eq!(refracted.wi, reflect(wo), "{at}");
                    continue;
                };
                assert!((r + t - 1.0).abs() < 1e-12, "{at}: reference R {r} + T {t}");
                let f = reflected.pdf.value();
                assert!((f as f64 - r).abs() < 1e-5, "{at}: F {f} vs reference {r}");
                assert_eq!(reflected.lobes, SPECULAR_REFLECTION, "{at}");
                assert_eq!(reflected.value, Vec3A::splat(f), "{at}");
                assert_eq!(reflected.wi, reflect(wo), "{at}");

                assert_eq!(refracted.lobes, SPECULAR_TRANSMISSION, "{at}");
                assert_eq!(refracted.pdf, Pdf::Discrete(1.0 - f), "{at}");
                let scale = (n1 / n2).powi(2) as f32;
                let unscaled = refracted.value.x / scale;
                assert!((f + unscaled - 1.0).abs() < 1e-6, "{at}: R {f} + T {unscaled}");
                assert!((refracted.value / refracted.pdf.value() - Vec3A::splat(scale)).abs().max_element() < 1e-6 * scale, "{at}");
                let wi = refracted.wi;
                assert!((wi.length() - 1.0).abs() < 1e-6, "{at}: |wi| = {}", wi.length());
                assert!(wi.z * wo.z < 0.0, "{at}: {wi} does not cross");
                assert!((wi.z.abs() as f64 - cos2).abs() < 1e-5, "{at}: cos θt {} vs {cos2}", wi.z);
                let (sin1, sin2) = (wo.truncate().length() as f64, wi.truncate().length() as f64);
                assert!((n1 * sin1 - n2 * sin2).abs() < 1e-5, "{at}: Snell {sin1} {sin2}");
                assert!(wi.truncate().dot(wo.truncate()) <= 0.0, "{at}: refraction keeps the plane of incidence");
            }
        }
    }
}

/// Reflection is chosen with frequency F, whatever the angle, checked over a fine uniform grid
/// of `u_lobe`.
#[test]
fn glass_chooses_reflection_with_probability_fresnel() {
    let n = 100_000;
    for (eta, theta, back) in [(1.5, 0.0, false), (1.5, 60.0, false), (1.5, 89.0, false), (1.5, 30.0, true), (1.33, 48.0, true)] {
        let bsdf = Bsdf::dielectric(eta);
        let wo = wo_at(theta, back);
        let f = fresnel_dielectric(wo.z, eta).0;
        let reflected = (0..n).filter(|&k| bsdf.sample(wo, (k as f32 + 0.5) / n as f32, [0.5; 2]).unwrap().lobes == SPECULAR_REFLECTION).count();
        assert!((reflected as f32 / n as f32 - f).abs() <= 1.0 / n as f32, "η={eta} θ={theta}: {reflected} of {n}, F = {f}");
    }
}

/// Entering, then looking back out along the refracted direction from inside: the direction
/// comes back to `wo`, F is the same on both sides (Stokes) and the radiance scalings cancel.
#[test]
fn glass_round_trip_is_reciprocal() {
    let bsdf = Bsdf::dielectric(1.5);
    for theta in [0.0, 20.0, 45.0, 70.0, 85.0] {
        let wo = wo_at(theta, false);
        let enter = bsdf.sample(wo, U_LAST, [0.5; 2]).unwrap();
        let leave = bsdf.sample(enter.wi, U_LAST, [0.5; 2]).unwrap();
        // Two square roots near grazing cost a few f32 digits, and F is steep there.
        assert!((leave.wi - wo).length() < 1e-5, "θ={theta}: {} vs {wo}", leave.wi);
        assert!((enter.pdf.value() - leave.pdf.value()).abs() < 1e-5, "θ={theta}: {enter:?} {leave:?}");
        let weights = (enter.value / enter.pdf.value()) * (leave.value / leave.pdf.value());
        assert!((weights - Vec3A::ONE).abs().max_element() < 1e-5, "θ={theta}: {weights}");
    }
}

#[test]
fn glass_total_internal_reflection_reflects_everything() {
    let eta = 1.5f32;
    let critical = (1.0 / eta).asin().to_degrees();
    for theta in [critical + 0.1, 45.0, 60.0, 80.0, 89.5] {
        let wo = wo_at(theta, true);
        for k in 0..1000 {
            let s = Bsdf::dielectric(eta).sample(wo, k as f32 / 1000.0, [0.5; 2]).unwrap();
            assert_eq!((s.value, s.pdf, s.wi, s.lobes), (Vec3A::ONE, Pdf::Discrete(1.0), reflect(wo), SPECULAR_REFLECTION), "θ={theta}");
        }
    }
    // Just inside the critical angle, some light still gets out.
    let s = Bsdf::dielectric(eta).sample(wo_at(critical - 0.5, true), U_LAST, [0.5; 2]).unwrap();
    assert_eq!(s.lobes, SPECULAR_TRANSMISSION);
}

#[test]
fn index_matched_glass_is_a_pass_through() {
    let bsdf = Bsdf::dielectric(1.0);
    for theta in [0.0, 45.0, 89.5, 89.999] {
        for back in [false, true] {
            let wo = wo_at(theta, back);
            for u_lobe in [0.0, 0.5, U_LAST] {
                let s = bsdf.sample(wo, u_lobe, [0.5; 2]).unwrap();
                assert_eq!((s.wi, s.value, s.pdf, s.lobes), (-wo, Vec3A::ONE, Pdf::Discrete(1.0), SPECULAR_TRANSMISSION));
            }
        }
    }
}

/// Grazing and tangent-plane directions give finite values and positive pdfs, or None. They
/// never give a NaN.
#[test]
fn grazing_directions_are_finite() {
    let mut bsdfs = reflecting_bsdfs();
    bsdfs.extend([Bsdf::dielectric(1.5), Bsdf::dielectric(0.8), Bsdf::dielectric(1.0)]);
    let mut rng = Pcg32::new(14);
    for bsdf in bsdfs {
        for z in [0.0f32, 1e-30, 1e-12, 1e-7, -1e-30, -1e-12, -1e-7] {
            let wo = Vec3A::new((1.0 - z * z).sqrt(), 0.0, z);
            for _ in 0..2_000 {
                let Some(s) = bsdf.sample(wo, rng.next_f32(), rng.next_2d()) else { continue };
                assert!(z != 0.0, "{bsdf:?}: a sample in the tangent plane");
                assert!(s.weight.is_finite() && s.pdf.value() > 0.0 && s.wi.is_finite(), "{bsdf:?} at z={z}: {s:?}");
                assert!(bsdf.eval(wo, s.wi).is_finite() && bsdf.pdf(wo, s.wi).is_finite());
            }
        }
    }
}

#[test]
fn bsdfs_that_skip_the_lobe_sample_ignore_it() {
    let mut all = reflecting_bsdfs();
    all.extend([Bsdf::dielectric(1.0), Bsdf::dielectric(1.5), Bsdf::phong(Vec3A::ZERO, Vec3A::splat(0.7), 30.0)]);
    let mut skipping = 0;
    for bsdf in all {
        if bsdf.uses_lobe_sample() {
            continue;
        }
        skipping += 1;
        for (theta, back) in incident() {
            let wo = wo_at(theta, back);
            for u in [[0.1, 0.2], [0.7, 0.9]] {
                let reference = bsdf.sample(wo, 0.0, u);
                for u_lobe in [0.3, 0.999] {
                    assert_eq!(
                        bsdf.sample(wo, u_lobe, u).map(|s| (s.wi, s.value, s.weight)),
                        reference.map(|s| (s.wi, s.value, s.weight)),
                        "{bsdf:?}"
                    );
                }
            }
        }
    }
    assert!(skipping >= 3, "the set covers Lambertian, mirror and single-lobe Phong");
}

/// Phong's `eval` against the textbook formula evaluated independently in f64, at every angle
/// of `ANGLES` (not only at normal incidence), for rough to sharp lobes:
/// f·cos θᵢ = (kd/π + ks·(n+2)/(2π)·max(0, wi·r)ⁿ)·cos θᵢ with r = (−wo.x, −wo.y, wo.z).
/// The tolerance is f32 rounding: eval works in f32 and raises a cosine to the n-th power, which
/// multiplies its relative error by n, so it is 1e-5 relative plus n·1e-6 for the lobe.
#[test]
fn phong_eval_matches_an_independent_formula_at_oblique_angles() {
    let mut rng = Pcg32::new(21);
    let (kd, ks) = (Vec3A::new(0.3, 0.2, 0.1), Vec3A::new(0.5, 0.6, 0.7));
    let mut checked = 0;
    for exponent in [1.0f32, 10.0, 100.0, 1000.0] {
        let bsdf = Bsdf::phong(kd, ks, exponent);
        for &theta in &ANGLES {
            let (s, c) = theta.to_radians().sin_cos();
            let wo = Vec3A::new(s, 0.0, c);
            let r = DVec3::new(-(s as f64), 0.0, c as f64);
            for k in 0..2_000 {
                // Half the directions near the mirror direction, where a sharp lobe lives.
                let wi = if k % 2 == 0 {
                    crate::sampling::square_to_uniform_sphere([rng.next_f32(), rng.next_f32()])
                } else {
                    let jitter = Vec3A::new(rng.next_f32() - 0.5, rng.next_f32() - 0.5, rng.next_f32() - 0.5) * (2.0 / exponent.sqrt());
                    (Vec3A::new(-s, 0.0, c) + jitter).normalize()
                };
                if wi.z <= 1e-3 {
                    continue;
                }
                let wi64 = wi.as_dvec3();
                let lobe = wi64.dot(r).max(0.0).powf(exponent as f64);
                let n = exponent as f64;
                let expected = (kd.as_dvec3() / std::f64::consts::PI + ks.as_dvec3() * ((n + 2.0) / (2.0 * std::f64::consts::PI) * lobe)) * wi64.z;
                let got = bsdf.eval(wo, wi).as_dvec3();
                let tolerance = expected * (1e-5 + n * 1e-6) + DVec3::splat(1e-7);
                assert!((got - expected).abs().cmple(tolerance).all(), "n {exponent}, θo {theta}°, wi {wi}: eval {got}, expected {expected}");
                checked += 1;
            }
        }
    }
    assert!(checked > 20_000, "only {checked} directions checked");
}

#[test]
fn lambertian_lanes_give_the_scalar_bits() {
    let bits = |v: Vec3A| v.to_array().map(f32::to_bits);
    let mut rng = Pcg32::new(11);
    let mut dir = || crate::sampling::square_to_uniform_sphere([rng.next_f32(), rng.next_f32()]);
    // Random pairs, then tangent and ±0 heights, where hemisphere tests decide.
    let mut cases: Vec<(Vec3A, Vec3A)> = (0..250).map(|_| (dir(), dir())).collect();
    for z in [0.0, -0.0] {
        cases.push((Vec3A::new(0.6, 0.8, z), dir()));
        cases.push((dir(), Vec3A::new(0.8, -0.6, z)));
    }
    let mut rng = Pcg32::new(12);
    for group in cases.chunks(crate::simd::LANES) {
        let lane = |i: usize| group[i.min(group.len() - 1)];
        let albedo: [Vec3A; 8] = std::array::from_fn(|i| Vec3A::new(0.1 * i as f32, 0.5, 1.0 - 0.05 * i as f32));
        let u: [[f32; 2]; 8] = std::array::from_fn(|_| [rng.next_f32(), rng.next_f32()]);
        let (wo, wi) = (Vec3x8::from_lanes(&std::array::from_fn(|i| lane(i).0)), Vec3x8::from_lanes(&std::array::from_fn(|i| lane(i).1)));
        let lanes = LambertianX8 { albedo: Vec3x8::from_lanes(&albedo) };
        let (f, pdf) = lanes.eval_pdf(wo, wi);
        let sample = lanes.sample(wo, [f32x8::from(u.map(|u| u[0])), f32x8::from(u.map(|u| u[1]))]);
        let (f, pdf, valid) = (f.lanes(), pdf.to_array(), sample.valid.to_bitmask());
        let (sampled, sample_pdf) = (sample.wi.lanes(), sample.pdf.to_array());
        for i in 0..8 {
            let (wo, wi) = lane(i);
            let bsdf = Bsdf::lambertian(albedo[i]);
            assert_eq!((bits(f[i]), pdf[i].to_bits()), (bits(bsdf.eval(wo, wi)), bsdf.pdf(wo, wi).to_bits()), "eval of {wi} from {wo}");
            match bsdf.sample(wo, 0.0, u[i]) {
                Some(s) => {
                    assert!(valid & (1 << i) != 0, "lane {i} lost the sample from {wo}");
                    assert_eq!((bits(sampled[i]), sample_pdf[i].to_bits()), (bits(s.wi), s.pdf.value().to_bits()), "sample from {wo}");
                    assert_eq!(s.weight, albedo[i]);
                }
                None => assert!(valid & (1 << i) == 0, "lane {i} has a sample from {wo} that the scalar BSDF refuses"),
            }
        }
    }
}
