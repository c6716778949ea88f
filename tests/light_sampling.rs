//! Light-collection sampling against its densities: the chi-square test of the directions it
//! produces against `pdf_triangle`/`pdf_environment` (the seed's luminairePDF), and the
//! selection frequencies against `pmf`.

use crate::common::testing::{chi2_discrete, Pcg32, SphericalChi2};
use fastpt::accel::triangle::WatertightRay;
use fastpt::light::{Light, LightCollection, LightSelect};
use glam::Vec3A;

fn triangle(tri: u32, p: [Vec3A; 3], radiance: f32) -> Light {
    let cross = (p[1] - p[0]).cross(p[2] - p[0]);
    Light::Triangle { tri, p, n: cross.normalize(), area: 0.5 * cross.length(), radiance: Vec3A::splat(radiance) }
}

/// Lights around the origin that do not overlap as seen from it: triangles of different
/// sizes and powers (one facing away, so it can never be sampled from the origin), a point
/// light and an environment.
fn lights() -> Vec<Light> {
    vec![
        // Faces away from every reference point used here: its samples fail.
        triangle(0, [Vec3A::new(-1.0, -1.0, 2.0), Vec3A::new(1.0, -1.0, 2.0), Vec3A::new(0.0, 1.0, 2.0)], 1.0),
        triangle(1, [Vec3A::new(3.0, 0.0, -1.0), Vec3A::new(3.0, 0.5, -1.0), Vec3A::new(3.0, 0.0, 3.0)], 4.0).flip(),
        triangle(2, [Vec3A::new(0.0, -0.5, -0.5), Vec3A::new(0.3, -0.5, -0.5), Vec3A::new(0.0, -0.5, -0.2)], 0.5).flip(),
        triangle(3, [Vec3A::new(-2.0, 2.0, 0.0), Vec3A::new(-2.0, 2.0, 1.0), Vec3A::new(-1.0, 2.0, 0.0)], 2.0).flip(),
        // Off the poles of the test's (cos θ, φ) grid, where a sliver of a cell is hard to integrate.
        triangle(4, [Vec3A::new(1.0, 0.3, -3.0), Vec3A::new(2.0, 0.3, -3.0), Vec3A::new(1.0, 1.3, -3.0)], 3.0),
        Light::Point { position: Vec3A::new(0.5, 0.5, 0.5), intensity: Vec3A::splat(10.0) },
        Light::Spot { position: Vec3A::Z, axis: -Vec3A::Z, intensity: Vec3A::splat(3.0), cos_falloff_start: 0.9, cos_cutoff: 0.5 },
        Light::Directional { direction: Vec3A::new(0.0, -0.6, -0.8), irradiance: Vec3A::splat(0.2) },
        Light::Environment { radiance: Vec3A::splat(0.05) },
    ]
}

trait Flip {
    fn flip(self) -> Self;
}

impl Flip for Light {
    /// Reverses a triangle's winding, so it faces the other way.
    fn flip(self) -> Light {
        match self {
            Light::Triangle { tri, p, n, area, radiance } => Light::Triangle { tri, p: [p[0], p[2], p[1]], n: -n, area, radiance },
            other => other,
        }
    }
}

fn is_delta(light: &Light) -> bool {
    matches!(light, Light::Point { .. } | Light::Spot { .. } | Light::Directional { .. })
}

/// The solid-angle density of light sampling in direction `w` from `x`: every triangle the
/// direction passes through contributes (none overlap here), plus the environment.
fn density(lc: &LightCollection, x: Vec3A, w: Vec3A) -> f64 {
    let ray = WatertightRay::new(x.into(), w.into());
    let mut pdf = lc.pdf_environment() as f64;
    for light in lc.lights() {
        if let Light::Triangle { tri, p, .. } = light {
            if let Some((t, _, _)) = ray.intersect(p[0].into(), p[1].into(), p[2].into(), 0.0, f32::INFINITY) {
                pdf += lc.pdf_triangle(*tri, x, x + t * w, w) as f64;
            }
        }
    }
    pdf
}

#[test]
fn sampled_directions_follow_the_luminaire_pdf() {
    let x = Vec3A::new(0.1, -0.05, 0.2);
    for select in [LightSelect::Power, LightSelect::Uniform] {
        let lc = LightCollection::new(lights(), 5, select, 4.0);
        // Selection numbers from a hash, independent of the test's own generator.
        let mut counter = 0u64;
        let mut select_u = || {
            counter += 1;
            fastpt::sampling::Rng::new(11, counter, 0).get(0)
        };
        // Delta-light samples have no density; they are checked by selection frequency below.
        let report = SphericalChi2 { n_tests: 2, ..Default::default() }
            .run(|u| lc.sample(select_u(), u, x).filter(|s| !s.pdf.is_delta()).map(|s| s.wi), |w| density(&lc, x, w));
        assert!(report.passed, "{select:?}: {report}");
        // The densities integrate to the probability of not choosing the point light, less the
        // back-facing triangle's share: samples of it fail.
        let delta: f64 = (0..lc.len()).filter(|&i| is_delta(&lc.lights()[i])).map(|i| lc.pmf(i) as f64).sum();
        let expected = 1.0 - delta - lc.pmf(0) as f64;
        assert!((report.integral - expected).abs() < 2e-3, "{select:?}: ∫pdf = {} vs {expected}", report.integral);
    }
}

#[test]
fn sample_reports_the_density_pdf_functions_give() {
    let x = Vec3A::new(-0.2, 0.3, 0.1);
    let lc = LightCollection::new(lights(), 5, LightSelect::Power, 4.0);
    let mut rng = Pcg32::new(5);
    let mut checked = 0;
    for _ in 0..100_000 {
        let Some(s) = lc.sample(rng.next_f32(), rng.next_2d(), x) else { continue };
        let expected = match lc.lights()[s.light as usize] {
            Light::Triangle { tri, .. } => {
                // The shadow ray's end is the sampled point, off the surface by its error bound.
                lc.pdf_triangle(tri, x, s.target.unwrap(), s.wi)
            }
            Light::Environment { .. } => lc.pdf_environment(),
            Light::Point { .. } | Light::Spot { .. } | Light::Directional { .. } => {
                assert_eq!(s.pdf, fastpt::sampling::Pdf::Discrete(lc.pmf(s.light as usize)), "a delta light's probability is its pmf");
                continue;
            }
        };
        let got = s.pdf.value();
        assert!((got - expected).abs() <= 1e-5 * expected, "{got} vs {expected}");
        checked += 1;
    }
    assert!(checked > 10_000, "{checked}");
}

#[test]
fn selection_frequency_matches_pmf() {
    let x = Vec3A::new(0.0, 0.0, 0.5);
    for select in [LightSelect::Power, LightSelect::Uniform] {
        let lc = LightCollection::new(lights(), 5, select, 4.0);
        let n = 400_000u64;
        let mut counts = vec![0u64; lc.len()];
        let mut rng = Pcg32::new(3);
        for _ in 0..n {
            // Failed samples (the back-facing triangle) still chose their light: count by index
            // via a reference point that sees every light's front.
            if let Some(s) = lc.sample(rng.next_f32(), rng.next_2d(), x) {
                counts[s.light as usize] += 1;
            }
        }
        // Light 0 faces away from x, so its samples fail: compare the rest, renormalised.
        let pmf: Vec<f64> = (0..lc.len()).map(|i| if i == 0 { 0.0 } else { lc.pmf(i) as f64 / (1.0 - lc.pmf(0) as f64) }).collect();
        let total = counts.iter().sum();
        let outcome = chi2_discrete(&counts, &pmf, total);
        assert!(outcome.passes(0.01), "{select:?}: {outcome:?} counts {counts:?} pmf {pmf:?}");
        if select == LightSelect::Uniform {
            assert!((0..lc.len()).all(|i| lc.pmf(i) == 1.0 / lc.len() as f32));
        }
    }
}

#[test]
fn a_single_light_needs_no_selection() {
    let lc = LightCollection::new(vec![Light::Point { position: Vec3A::Y, intensity: Vec3A::ONE }], 0, LightSelect::Power, 1.0);
    assert_eq!(lc.pmf(0), 1.0);
    let s = lc.sample(0.999, [0.5, 0.5], Vec3A::ZERO).unwrap();
    assert_eq!(s.pdf, fastpt::sampling::Pdf::Discrete(1.0));
    assert!((s.radiance - Vec3A::ONE).length() < 1e-6, "intensity / r² with r = 1");
}

#[test]
fn collections_that_skip_a_sample_dimension_ignore_it() {
    let x = Vec3A::new(-0.2, 0.3, 0.1);
    let delta_only: Vec<Light> = lights().into_iter().filter(is_delta).collect();
    for (lights, name) in [(delta_only.clone(), "delta lights"), (delta_only[..1].to_vec(), "one point light")] {
        let lc = LightCollection::new(lights, 5, LightSelect::Power, 4.0);
        assert!(!lc.uses_point_sample(), "{name}");
        let mut rng = Pcg32::new(11);
        for _ in 0..1000 {
            let u_select = rng.next_f32();
            let key = |s: Option<fastpt::light::LightSample>| s.map(|s| (s.light, s.wi, s.radiance, s.target));
            let reference = key(lc.sample(u_select, [0.0; 2], x));
            assert_eq!(key(lc.sample(u_select, rng.next_2d(), x)), reference, "{name}");
            if !lc.uses_select_sample() {
                assert_eq!(key(lc.sample(0.0, [0.0; 2], x)), reference, "{name}");
            }
        }
    }
}
