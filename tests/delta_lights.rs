//! Delta lights over a diffuse plane: every pixel matches the analytic direct lighting
//! ρ/π · I cos θ / r² (point), with the smooth cone falloff (spot), and ρ/π · E cos θ
//! (directional), within the estimator's error.

use crate::common::testing::{pixel_p_value, sidak_alpha};
use crate::common::{render_bvh, temp_dir};
use fastpt::camera::{Camera, CameraDesc};
use glam::Vec3A;
use std::f64::consts::PI;

const RHO: f64 = 0.5;
const SIZE: u32 = 32;

/// A 20×20 plane at z = 0 facing +z, seen from above, in the calling test's own directory
/// (tests run in parallel, and each rewrites its scene).
fn plane_scene(test: &str) -> std::path::PathBuf {
    let dir = temp_dir(test);
    let obj = "mtllib p.mtl\nusemtl p\nv -10 -10 0\nv 10 -10 0\nv 10 10 0\nv -10 10 0\nf 1 2 3\nf 1 3 4\n";
    std::fs::write(dir.join("p.obj"), obj).unwrap();
    std::fs::write(dir.join("p.mtl"), format!("newmtl p\nKd {RHO} {RHO} {RHO}\n")).unwrap();
    dir.join("p.obj")
}

const CAMERA: [&str; 10] = ["--eye", "0.2,0.1,3", "--look-at", "0,0,0", "--up", "0,1,0", "--fov", "70", "--width", "32"];

fn camera() -> Camera {
    let desc = CameraDesc { eye: Vec3A::new(0.2, 0.1, 3.0), look_at: Vec3A::ZERO, up: Vec3A::Y, fov: 70.0 };
    Camera::new(&desc, SIZE, SIZE).unwrap()
}

/// The pixel's expected value: the radiance `at(point)` averaged over the pixel's box
/// filter footprint, by 16×16 midpoint quadrature (far below the render's noise).
fn expected_image(radiance: impl Fn(Vec3A) -> f64) -> Vec<f64> {
    let cam = camera();
    let n = 16;
    (0..SIZE * SIZE)
        .map(|i| {
            let (x, y) = (i % SIZE, i / SIZE);
            let mut sum = 0.0;
            for j in 0..n * n {
                let jitter = [((j % n) as f32 + 0.5) / n as f32, ((j / n) as f32 + 0.5) / n as f32];
                let ray = cam.ray(x, y, jitter);
                let t = -ray.org.z / ray.dir.z;
                sum += radiance(ray.org + t * ray.dir);
            }
            sum / (n * n) as f64
        })
        .collect()
}

/// Relative spread of a deterministic estimate: each sample is the same product of a few dozen
/// f32 operations, each rounding by at most ε/2, so samples agree with each other and with the
/// f64 expectation to well within 2⁶ ε ≈ 7.6e-6. (The f64 variance of equal samples is not
/// reliably 0: Σl² of 1024 f32 squares rounds in f64.)
const F32_SPREAD: f64 = 64.0 * f32::EPSILON as f64;

/// Each pixel and channel agrees with its expectation at α = 0.01 over the image (Šidák);
/// pixels whose samples agree to f32 rounding (a deterministic estimate) must be exact to it.
fn assert_matches(test: &str, args: &[&str], expected: &[f64]) {
    let scene = plane_scene(test);
    // Enough samples that pixels straddling the spot's cone edge, where most samples are 0,
    // have a trustworthy variance estimate.
    let mut all = vec!["--max-depth", "1", "--spp", "1024", "--height", "32"];
    all.extend(CAMERA);
    all.extend(args);
    let (film, stats) = render_bvh(&scene, &all);
    assert_eq!(stats.non_finite, 0);
    let alpha = sidak_alpha(0.01, 3 * expected.len());
    let (mut worst, mut exact, mut worst_exact): (f64, usize, f64) = (1.0, 0, 0.0);
    for (i, want) in expected.iter().enumerate() {
        for c in 0..3 {
            let got = film.mean[i][c] as f64;
            // Per-sample variance (pooled over the 3×3 neighbourhood) from the variance of the mean.
            let sample_var = film.variance_of_mean[i][c] * film.spp[i] as f64;
            let tolerance = F32_SPREAD * want.abs().max(1e-6);
            if sample_var <= tolerance * tolerance {
                exact += 1;
                worst_exact = worst_exact.max((got - want).abs() / want.abs().max(1e-6));
                assert!((got - want).abs() <= tolerance, "pixel {i} channel {c}: {got} vs {want} (exact)");
                continue;
            }
            let p = pixel_p_value(got, film.variance_of_mean[i][c], *want, 0.0);
            worst = worst.min(p);
            assert!(p > alpha, "pixel {i} channel {c}: {got} vs {want}, p = {p:.2e} < {alpha:.2e}");
        }
    }
    println!("{args:?}: {exact} exact pixel channels (worst relative error {worst_exact:.1e}), smallest p-value {worst:.3e}");
}

#[test]
fn point_light_over_a_plane() {
    let (light, intensity) = (Vec3A::new(0.3, -0.2, 1.0), 5.0);
    let expected = expected_image(|p| {
        let d = light - p;
        let r2 = d.length_squared() as f64;
        RHO / PI * intensity * (d.z as f64 / r2.sqrt()) / r2
    });
    assert_matches("point-light", &["--point-light", "0.3,-0.2,1:5,5,5"], &expected);
}

#[test]
fn spot_light_over_a_plane() {
    let (light, intensity) = (Vec3A::new(0.1, 0.2, 1.5), 8.0);
    let axis = (Vec3A::new(0.3, 0.0, 0.0) - light).normalize();
    let (cos_cutoff, cos_start) = (30f64.to_radians().cos(), 20f64.to_radians().cos());
    let expected = expected_image(|p| {
        let d = light - p;
        let r2 = d.length_squared() as f64;
        let cos_axis = axis.dot(-d.normalize()) as f64;
        let t = ((cos_axis - cos_cutoff) / (cos_start - cos_cutoff)).clamp(0.0, 1.0);
        RHO / PI * intensity * t * t * (3.0 - 2.0 * t) * (d.z as f64 / r2.sqrt()) / r2
    });
    assert_matches("spot-light", &["--spot-light", "0.1,0.2,1.5:0.3,0,0:8,8,8:30,10"], &expected);
}

#[test]
fn directional_light_over_a_plane() {
    let direction = Vec3A::new(0.3, 0.2, -1.0).normalize();
    let irradiance = 2.0;
    let expected = expected_image(|_| RHO / PI * irradiance * (-direction.z) as f64);
    assert_matches("dir-light", &["--dir-light", "0.3,0.2,-1:2,2,2"], &expected);
}
