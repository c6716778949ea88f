//! The light collection: area (emissive triangle), point, spot, directional and environment
//! lights, sampled by
//! picking a light with probability q and then a point on it (the seed's light-collection
//! sampling), with `pmf` and the solid-angle densities agreeing with `sample`.

use crate::geometry::ErrPoint;
use crate::sampling::{square_to_triangle, square_to_uniform_sphere, Distribution1D, Pdf, UNIFORM_SPHERE_PDF};
use glam::Vec3A;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LightSelect {
    Uniform,
    /// Proportional to emitted power.
    #[default]
    Power,
}

#[derive(Clone, Debug)]
pub enum Light {
    /// One emissive triangle, emitting `radiance` from its front (counter-clockwise) side.
    Triangle { tri: u32, p: [Vec3A; 3], n: Vec3A, area: f32, radiance: Vec3A },
    /// A delta light: `intensity` in W/sr.
    Point { position: Vec3A, intensity: Vec3A },
    /// A point light restricted to a cone about `axis` (unit): full `intensity` inside
    /// `cos_falloff_start`, none outside `cos_cutoff`, smoothstep in cos θ between (pbrt-v4).
    Spot { position: Vec3A, axis: Vec3A, intensity: Vec3A, cos_falloff_start: f32, cos_cutoff: f32 },
    /// Parallel light travelling along unit `direction`, with `irradiance` (W/m²) on a
    /// surface facing it.
    Directional { direction: Vec3A, irradiance: Vec3A },
    /// Constant radiance from every direction at infinity.
    Environment { radiance: Vec3A },
}

#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Radiance for area and environment lights; intensity/r² for point and spot lights;
    /// irradiance for a directional light.
    pub radiance: Vec3A,
    /// Unit direction from the reference point to the light.
    pub wi: Vec3A,
    pub pdf: Pdf,
    /// Where the shadow ray ends: the light's point, moved off an area light's surface by its
    /// error bound towards the reference point; `None` is at infinity.
    pub target: Option<Vec3A>,
    /// Index of the chosen light in `LightCollection::lights`.
    pub light: u32,
}

enum Selection {
    /// One light: no selection cost, q = 1.
    Single,
    Distribution(Distribution1D),
}

pub struct LightCollection {
    lights: Vec<Light>,
    selection: Selection,
    /// Triangle id → light index, present only when the scene has emissive triangles.
    tri_light: Vec<u32>,
    environment: Option<u32>,
    /// Some light is an area or environment light.
    samples_points: bool,
    /// The radiance the lights make, in order of magnitude (`typical_radiance`).
    brightness: f32,
}

const NO_LIGHT: u32 = u32::MAX;

impl LightCollection {
    /// `scene_radius` bounds the scene, for the power of the environment light.
    /// Lights with no power are dropped: they could never be selected.
    pub fn new(lights: Vec<Light>, triangle_count: usize, select: LightSelect, scene_radius: f32) -> LightCollection {
        let lights: Vec<Light> = lights.into_iter().filter(|l| power(l, scene_radius) > 0.0).collect();
        let weights: Vec<f32> = match select {
            LightSelect::Uniform => vec![1.0; lights.len()],
            LightSelect::Power => {
                // Relative to the most powerful light, so that f32 holds them (an area of 10¹²
                // emitting 10³⁰ has a power past f32's range); every light keeps a positive
                // weight, since a light that could never be sampled would bias the image.
                let powers: Vec<f64> = lights.iter().map(|l| power(l, scene_radius)).collect();
                let most = powers.iter().copied().fold(0.0, f64::max);
                powers.iter().map(|&p| ((p / most) as f32).max(f32::MIN_POSITIVE)).collect()
            }
        };
        let selection = match (lights.len(), Distribution1D::new(&weights)) {
            (1, _) | (_, None) => Selection::Single,
            (_, Some(d)) => Selection::Distribution(d),
        };
        let mut tri_light = Vec::new();
        let mut environment = None;
        for (i, light) in lights.iter().enumerate() {
            match light {
                Light::Triangle { tri, .. } => {
                    if tri_light.is_empty() {
                        tri_light = vec![NO_LIGHT; triangle_count];
                    }
                    tri_light[*tri as usize] = i as u32;
                }
                Light::Environment { .. } => environment = Some(i as u32),
                Light::Point { .. } | Light::Spot { .. } | Light::Directional { .. } => {}
            }
        }
        let samples_points = lights.iter().any(|l| matches!(l, Light::Triangle { .. } | Light::Environment { .. }));
        let brightness = lights.iter().map(|l| typical_radiance(l, scene_radius)).fold(0.0, f32::max);
        LightCollection { lights, selection, tri_light, environment, samples_points, brightness }
    }

    /// The power of two the film scales this scene's exact sums by: `film::sum_exponent` of
    /// the largest radiance, in order of magnitude, that the lights put into the scene.
    pub fn sum_exponent(&self) -> i32 {
        crate::film::sum_exponent(self.brightness)
    }

    pub fn len(&self) -> usize {
        self.lights.len()
    }

    pub fn is_empty(&self) -> bool {
        self.lights.is_empty()
    }

    pub fn lights(&self) -> &[Light] {
        &self.lights
    }

    /// Probability q with which `sample` selects light `index`.
    #[inline]
    pub fn pmf(&self, index: usize) -> f32 {
        match &self.selection {
            Selection::Single => 1.0,
            Selection::Distribution(d) => d.pmf(index),
        }
    }

    /// Light-collection sampling from `reference`: `None` is a failed sample, which the caller
    /// averages in as zero (no light, the back of an area light, a degenerate density).
    // Always inlined, so the integrator's instruction-set copies each get their own.
    #[inline(always)]
    pub fn sample(&self, u_select: f32, u: [f32; 2], reference: Vec3A) -> Option<LightSample> {
        if self.lights.is_empty() {
            return None;
        }
        let (index, q) = match &self.selection {
            Selection::Single => (0, 1.0),
            Selection::Distribution(d) => d.sample(u_select),
        };
        let light = index as u32;
        match self.lights[index] {
            Light::Triangle { p, n, area, radiance, .. } => {
                let [b0, b1, b2] = square_to_triangle(u);
                let point = ErrPoint::from_barycentric(p[0], p[1], p[2], b0, b1, b2);
                let d = point.p - reference;
                let dist2 = d.length_squared();
                let wi = d * dist2.sqrt().recip();
                let cos_light = -n.dot(wi);
                // Area density 1/A to solid angle: p·q/G with G = cos θ_l / r².
                let pdf = q * dist2 / (cos_light * area);
                #[allow(clippy::neg_cmp_op_on_partial_ord, clippy::nonminimal_bool)] // NaN-aware: NaNs are refused.
                if !(cos_light > 0.0) || !(pdf.is_finite() && pdf > 0.0) {
                    return None;
                }
                Some(LightSample { radiance, wi, pdf: Pdf::SolidAngle(pdf), target: Some(point.offset_towards(n, -wi)), light })
            }
            Light::Point { position, intensity } => point_sample(position, intensity, reference, q, light),
            Light::Spot { position, axis, intensity, cos_falloff_start, cos_cutoff } => {
                let cos_theta = axis.dot((reference - position).normalize_or_zero());
                let falloff = smoothstep(cos_cutoff, cos_falloff_start, cos_theta);
                #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN falloff is no light.
                if !(falloff > 0.0) {
                    return None;
                }
                point_sample(position, intensity * falloff, reference, q, light)
            }
            Light::Directional { direction, irradiance } => {
                Some(LightSample { radiance: irradiance, wi: -direction, pdf: Pdf::Discrete(q), target: None, light })
            }
            Light::Environment { radiance } => {
                let wi = square_to_uniform_sphere(u);
                Some(LightSample { radiance, wi, pdf: Pdf::SolidAngle(q * UNIFORM_SPHERE_PDF), target: None, light })
            }
        }
    }

    /// Emitted radiance of triangle `tri` seen along `-wi`, zero from behind or if it is no light.
    #[inline]
    pub fn emitted(&self, tri: u32, wi: Vec3A) -> Vec3A {
        match self.triangle_light_index(tri).map(|i| &self.lights[i]) {
            Some(Light::Triangle { n, radiance, .. }) if n.dot(wi) < 0.0 => *radiance,
            _ => Vec3A::ZERO,
        }
    }

    /// The seed's `luminairePDF`: the solid-angle density with which `sample` from
    /// `reference` produces the point `hit` on triangle `tri`, reached along unit `wi`.
    #[inline]
    pub fn pdf_triangle(&self, tri: u32, reference: Vec3A, hit: Vec3A, wi: Vec3A) -> f32 {
        let Some(index) = self.triangle_light_index(tri) else { return 0.0 };
        let Light::Triangle { n, area, .. } = self.lights[index] else { return 0.0 };
        let cos_light = -n.dot(wi);
        #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN cosine has no density.
        if !(cos_light > 0.0) {
            return 0.0;
        }
        self.pmf(index) * (hit - reference).length_squared() / (cos_light * area)
    }

    /// Whether `sample` reads its `u_select` argument (more than one light to choose from).
    #[inline]
    pub fn uses_select_sample(&self) -> bool {
        matches!(self.selection, Selection::Distribution(_))
    }

    /// Whether `sample` reads its `u` argument (some light has an area or directions to
    /// choose from), so callers can skip drawing it.
    #[inline]
    pub fn uses_point_sample(&self) -> bool {
        self.samples_points
    }

    /// Whether a ray can find emission by hitting something (an emissive triangle or the
    /// environment); without that, only light sampling sees light.
    #[inline]
    pub fn has_hittable_emitters(&self) -> bool {
        !self.tri_light.is_empty() || self.environment.is_some()
    }

    /// Radiance arriving from the environment along `wi` (zero without one).
    #[inline]
    pub fn environment_radiance(&self) -> Vec3A {
        match self.environment.map(|i| &self.lights[i as usize]) {
            Some(Light::Environment { radiance }) => *radiance,
            _ => Vec3A::ZERO,
        }
    }

    /// The solid-angle density with which `sample` produces an environment direction.
    #[inline]
    pub fn pdf_environment(&self) -> f32 {
        self.environment.map_or(0.0, |i| self.pmf(i as usize) * UNIFORM_SPHERE_PDF)
    }

    #[inline]
    fn triangle_light_index(&self, tri: u32) -> Option<usize> {
        match self.tri_light.get(tri as usize) {
            Some(&i) if i != NO_LIGHT => Some(i as usize),
            _ => None,
        }
    }
}

/// Intensity/r² towards `reference`, with the light's discrete selection probability.
#[inline]
fn point_sample(position: Vec3A, intensity: Vec3A, reference: Vec3A, q: f32, light: u32) -> Option<LightSample> {
    let d = position - reference;
    let dist2 = d.length_squared();
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN distance is no sample.
    if !(dist2 > 0.0) {
        return None;
    }
    let inv_dist = dist2.sqrt().recip();
    // The light's position is exact: no offset.
    Some(LightSample { radiance: intensity * (inv_dist * inv_dist), wi: d * inv_dist, pdf: Pdf::Discrete(q), target: Some(position), light })
}

#[inline]
fn smoothstep(edge0: f32, edge1: f32, x: f32) -> f32 {
    if edge0 == edge1 {
        return if x >= edge1 { 1.0 } else { 0.0 };
    }
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn mean(v: Vec3A) -> f32 {
    (v.x + v.y + v.z) / 3.0
}

/// The radiance `light` makes on a surface at the scene's scale: its own for area and
/// environment lights, intensity over the squared scene radius for point and spot lights,
/// irradiance for a directional light (the largest channel).
fn typical_radiance(light: &Light, scene_radius: f32) -> f32 {
    match light {
        Light::Triangle { radiance, .. } | Light::Environment { radiance } => radiance.max_element(),
        Light::Point { intensity, .. } | Light::Spot { intensity, .. } => intensity.max_element() / (scene_radius * scene_radius),
        Light::Directional { irradiance, .. } => irradiance.max_element(),
    }
}

/// Total emitted power (channel mean), for power-proportional selection; in f64, where
/// products of extreme areas and radiances stay finite.
fn power(light: &Light, scene_radius: f32) -> f64 {
    let pi = std::f64::consts::PI;
    let m = |v: Vec3A| mean(v) as f64;
    let r2 = scene_radius as f64 * scene_radius as f64;
    match light {
        Light::Triangle { area, radiance, .. } => pi * *area as f64 * m(*radiance),
        Light::Point { intensity, .. } => 4.0 * pi * m(*intensity),
        // ∫ smoothstep over [cos_cutoff, cos_falloff_start] in cos θ is half its width.
        Light::Spot { intensity, cos_falloff_start, cos_cutoff, .. } => {
            let (start, cutoff) = (*cos_falloff_start as f64, *cos_cutoff as f64);
            2.0 * pi * ((1.0 - start) + 0.5 * (start - cutoff)) * m(*intensity)
        }
        // Through the scene's bounding disk.
        Light::Directional { irradiance, .. } => pi * r2 * m(*irradiance),
        // pbrt-v4: radiance through the scene's bounding disk from every direction.
        Light::Environment { radiance } => 4.0 * pi * pi * r2 * m(*radiance),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selection_by_power_holds_powers_past_f32_range() {
        // A triangle of area 10¹² emitting 10³⁰ (power π·10⁴², past f32's 3.4·10³⁸) beside
        // a point light of power 4π·10³⁸, also past it: the pmf is 2500 : 1.
        let tri = Light::Triangle { tri: 0, p: [Vec3A::ZERO, Vec3A::X, Vec3A::Y], n: Vec3A::Z, area: 1e12, radiance: Vec3A::splat(1e30) };
        let point = Light::Point { position: Vec3A::ZERO, intensity: Vec3A::splat(1e38) };
        let lights = LightCollection::new(vec![tri, point], 1, LightSelect::Power, 1.0);
        assert_eq!(lights.len(), 2);
        let (a, b) = (lights.pmf(0), lights.pmf(1));
        assert!((a / b / 2500.0 - 1.0).abs() < 1e-4, "pmf {a} and {b}");
        assert!((a + b - 1.0).abs() < 1e-6);
        // A light 10⁻⁴⁰ as powerful as another keeps a positive probability.
        let faint = Light::Point { position: Vec3A::ZERO, intensity: Vec3A::splat(1e-10) };
        let bright = Light::Point { position: Vec3A::ZERO, intensity: Vec3A::splat(1e30) };
        let lights = LightCollection::new(vec![faint, bright], 0, LightSelect::Power, 1.0);
        assert!(lights.pmf(0) > 0.0, "a light that could never be sampled biases the image");
    }

    #[test]
    fn selection_by_power_follows_each_kind_of_light() {
        // Each kind beside a point light of intensity 1 (power 4π), in a scene of radius 2:
        // q_other / q_point is the ratio of their powers (channel means; (1, 2, 3) has mean 2).
        let (radius, rgb) = (2.0f64, Vec3A::new(1.0, 2.0, 3.0));
        let pi = std::f64::consts::PI;
        // The spot's power, ∫ intensity · falloff dω = 2π ∫ falloff(cos θ) d(cos θ), by the
        // midpoint rule.
        let steps = 100_000;
        let falloff: f64 =
            (0..steps).map(|i| smoothstep(0.5, 0.9, (-1.0 + 2.0 * (i as f64 + 0.5) / steps as f64) as f32) as f64).sum::<f64>() * 2.0 / steps as f64;
        let cases = [
            ("triangle", Light::Triangle { tri: 0, p: [Vec3A::ZERO, Vec3A::X, Vec3A::Y], n: Vec3A::Z, area: 0.5, radiance: rgb }, pi * 0.5 * 2.0),
            (
                "spot",
                Light::Spot { position: Vec3A::ZERO, axis: Vec3A::Z, intensity: rgb, cos_falloff_start: 0.9, cos_cutoff: 0.5 },
                2.0 * pi * falloff * 2.0,
            ),
            // pbrt-v4: a directional light's power through the scene's bounding disk, an
            // environment's through that disk from every direction.
            ("directional", Light::Directional { direction: Vec3A::NEG_Z, irradiance: rgb }, pi * radius * radius * 2.0),
            ("environment", Light::Environment { radiance: rgb }, 4.0 * pi * pi * radius * radius * 2.0),
        ];
        for (name, light, power) in cases {
            let point = Light::Point { position: Vec3A::ONE, intensity: Vec3A::ONE };
            let lights = LightCollection::new(vec![point, light], 1, LightSelect::Power, radius as f32);
            let ratio = lights.pmf(1) as f64 / lights.pmf(0) as f64;
            let want = power / (4.0 * pi);
            assert!((ratio / want - 1.0).abs() < 1e-4, "{name}: q ratio {ratio}, want {want}");
        }
    }
}
