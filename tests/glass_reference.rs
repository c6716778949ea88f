//! Glass at the integrator level (issue 11 A.1): `scenes/cornell-glass` and
//! `scenes/embree-cornell-glass` against Mitsuba 3 references (tests/data, README there), per
//! pixel and per 16×16 block, with thresholds from both images' variances. A wrong Fresnel
//! term, refraction direction or η² factor moves the sphere, its reflections and its caustic.

use crate::common::{reference, render_bvh, scene_path, z_bound, Reference};
use fastpt::film::Film;

/// The standard error of the difference at pixel `i`, channel `c`; zero-variance pixels (the
/// light seen directly) get 10⁻⁴ of the value for the two renderers' float rounding.
fn se(film: &Film, r: &Reference, i: usize, c: usize) -> f64 {
    let rounding = 1e-4 * r.mean[i][c] as f64;
    (film.variance_of_mean[i][c] + (r.stderr[i][c] as f64).powi(2) + rounding * rounding).sqrt()
}

/// Renders `scene` at half the reference's size and checks: per pixel, at least 95% of the
/// normalized errors (x − r)/SE within ±3 (99.7% for Gaussian errors; measured 99.6% on
/// embree-cornell-glass, 96.9% on cornell-glass, whose caustic pixels' SE is too small at 256
/// spp, as tests/adaptive.rs found for uniform renders); per 16×16 block and channel,
/// the mean within the Šidák bound at 10⁻³; and the image's channel means within |z| < 4.
fn agrees(scene: &str, data: &str, args: &[&str]) {
    let r = reference(data).halved();
    let size = r.width.to_string();
    let (film, stats) = render_bvh(&scene_path(scene), &[args, &["--width", &size, "--height", &size]].concat());
    assert_eq!(stats.non_finite, 0);
    let (w, n) = (r.width, r.mean.len());
    // Where both are exactly black (the open box's background), the difference must be 0.
    let z: Vec<f64> = (0..n * 3)
        .map(|k| {
            let (d, s) = ((film.mean[k / 3][k % 3] - r.mean[k / 3][k % 3]) as f64, se(&film, &r, k / 3, k % 3));
            if s > 0.0 {
                d / s
            } else if d == 0.0 {
                0.0
            } else {
                f64::INFINITY
            }
        })
        .collect();
    let within = z.iter().filter(|z| z.abs() <= 3.0).count() as f64 / z.len() as f64;
    let mut report = format!("{scene}: {:.2}% of pixels within ±3 SE", 100.0 * within);
    let mut failures = Vec::new();
    if within < 0.95 {
        failures.push("too many pixels off".to_string());
    }
    let mean_z = |pixels: &[usize], c: usize| {
        let m = pixels.len() as f64;
        let d = pixels.iter().map(|&i| (film.mean[i][c] - r.mean[i][c]) as f64).sum::<f64>() / m;
        let v = pixels.iter().map(|&i| se(&film, &r, i, c).powi(2)).sum::<f64>() / (m * m);
        d / v.sqrt()
    };
    let blocks: Vec<Vec<usize>> =
        (0..(w / 16) * (w / 16)).map(|b| (0..256).map(|j| (b / (w / 16) * 16 + j / 16) * w + b % (w / 16) * 16 + j % 16).collect()).collect();
    let bound = z_bound(1e-3, 3 * blocks.len());
    let worst = blocks.iter().flat_map(|b| (0..3).map(|c| mean_z(b, c).abs())).fold(0.0, f64::max);
    report += &format!(", worst of {} block means |z| {worst:.2} (bound {bound:.2})", 3 * blocks.len());
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN z fails.
    if !(worst <= bound) {
        failures.push("a block mean is off".to_string());
    }
    let all: Vec<usize> = (0..n).collect();
    let image: Vec<f64> = (0..3).map(|c| mean_z(&all, c)).collect();
    report += &format!(", image means z {:.2}, {:.2}, {:.2}", image[0], image[1], image[2]);
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN z fails.
    if image.iter().any(|z| !(z.abs() < 4.0)) {
        failures.push("an image mean is off".to_string());
    }
    println!("{report}");
    assert!(failures.is_empty(), "{report}: {}", failures.join(", "));
}

#[test]
fn cornell_glass_agrees_with_mitsuba() {
    agrees("cornell-glass/cornell-glass.obj", "cornell-glass-128.exr", &["--spp", "256", "--max-depth", "8"]);
}

#[test]
fn embree_cornell_glass_agrees_with_mitsuba() {
    agrees("embree-cornell-glass/cornell_box_glass.obj", "embree-cornell-glass-128.exr", &["--spp", "256", "--max-depth", "7"]);
}
