//! Delta lights over a diffuse plane: every pixel matches the analytic direct lighting
//! ρ/π · I cos θ / r² (point), with the smooth cone falloff (spot), and ρ/π · E cos θ
//! (directional), within the estimator's error.

mod common;

use common::{render_bvh, temp_dir};
use fastpt::camera::{Camera, CameraDesc};
use fastpt::testing::{pixel_p_value, sidak_alpha};
use glam::Vec3A;
use std::f64::consts::PI;

const RHO: f64 = 0.5;
const SIZE: u32 = 32;

/// A 20×20 plane at z = 0 facing +z, seen from above.
fn plane_scene() -> std::path::PathBuf {
    let dir = temp_dir("delta-plane");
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

/// Each pixel agrees with its expectation at α = 0.01 over the image (Šidák); pixels whose
/// estimate is exact (zero variance) must agree to f32 rounding.
fn assert_matches(args: &[&str], expected: &[f64]) {
    let scene = plane_scene();
    // Enough samples that pixels straddling the spot's cone edge, where most samples are 0,
    // have a trustworthy variance estimate.
    let mut all = vec!["--max-depth", "1", "--spp", "1024", "--height", "32"];
    all.extend(CAMERA);
    all.extend(args);
    let (film, stats) = render_bvh(&scene, &all);
    assert_eq!(stats.non_finite, 0);
    let alpha = sidak_alpha(0.01, expected.len());
    let mut worst: f64 = 1.0;
    for (i, want) in expected.iter().enumerate() {
        let got = film.mean[i].x as f64;
        let var = film.variance_of_mean[i].x as f64;
        if var == 0.0 {
            assert!((got - want).abs() <= 1e-5 * want.abs().max(1e-6), "pixel {i}: {got} vs {want} (exact)");
            continue;
        }
        let p = pixel_p_value(got, var, *want, 0.0);
        worst = worst.min(p);
        assert!(p > alpha, "pixel {i}: {got} vs {want}, p = {p:.2e} < {alpha:.2e}");
    }
    println!("{args:?}: smallest p-value {worst:.3e}");
}

#[test]
fn point_light_over_a_plane() {
    let (light, intensity) = (Vec3A::new(0.3, -0.2, 1.0), 5.0);
    let expected = expected_image(|p| {
        let d = light - p;
        let r2 = d.length_squared() as f64;
        RHO / PI * intensity * (d.z as f64 / r2.sqrt()) / r2
    });
    assert_matches(&["--point-light", "0.3,-0.2,1:5,5,5"], &expected);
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
    assert_matches(&["--spot-light", "0.1,0.2,1.5:0.3,0,0:8,8,8:30,10"], &expected);
}

#[test]
fn directional_light_over_a_plane() {
    let direction = Vec3A::new(0.3, 0.2, -1.0).normalize();
    let irradiance = 2.0;
    let expected = expected_image(|_| RHO / PI * irradiance * (-direction.z) as f64);
    assert_matches(&["--dir-light", "0.3,0.2,-1:2,2,2"], &expected);
}
