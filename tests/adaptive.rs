//! `--target-error` against Mitsuba references (tests/data, made by scripts/mitsuba-reference:
//! 16 seeds × 2048 spp, with per-pixel standard errors from the spread of the seeds):
//! * calibration: the normalized errors (x − r)/SE have a spread within 10% of 1, and at least
//!   94% of them lie within ±2;
//! * no bias from stopping: the image's channel means agree with the reference's within 3
//!   standard errors, and so do the means of every 32×32 block (Šidák-corrected for the
//!   number of blocks, so that the whole test has a 1% false-alarm rate).

use crate::common::testing::{sidak_alpha, two_sided_p_value};
use crate::common::{reference, render_with, scene_path, Reference};
use fastpt::accel::BackendKind;
use fastpt::film::Film;
use glam::Vec3A;

/// The standard error of `film` and the reference together at pixel `i`, channel `c`. Both
/// renderers hold a directly seen light's Ke exactly only to float rounding (Mitsuba's RGB
/// path differs from Ke by up to 3·10⁻⁵ relative), so zero-variance pixels get that much.
fn combined_se(film: &Film, r: &Reference, i: usize, c: usize) -> f64 {
    let rounding = 1e-4 * r.mean[i][c] as f64;
    (film.variance_of_mean[i][c] + (r.stderr[i][c] as f64).powi(2) + rounding * rounding).sqrt()
}

/// Checks calibration (if `calibration`) and the bias of the image and block means.
fn check(film: &Film, r: &Reference, calibration: bool) -> Result<String, String> {
    let (w, n) = (film.width as usize, film.mean.len());
    assert_eq!((w, n), (r.width, r.mean.len()), "reference size");
    let z: Vec<f64> = (0..n * 3)
        .filter_map(|k| {
            let (i, c) = (k / 3, k % 3);
            let se = combined_se(film, r, i, c);
            (se > 0.0).then(|| (film.mean[i][c] - r.mean[i][c]) as f64 / se)
        })
        .collect();
    let spread = (z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64).sqrt();
    let within = z.iter().filter(|z| z.abs() <= 2.0).count() as f64 / z.len() as f64;
    let mut report = format!("spread of (x − r)/SE {spread:.3}, {:.2}% within ±2", 100.0 * within);
    let mut failures = Vec::new();
    if calibration && (spread - 1.0).abs() > 0.1 {
        failures.push(format!("spread {spread:.3} not within 10% of 1"));
    }
    if calibration && within < 0.94 {
        failures.push(format!("only {:.2}% within ±2", 100.0 * within));
    }
    // Means over pixel sets: the image, then 32×32 blocks.
    let block_z = |pixels: &[usize], c: usize| {
        let k = pixels.len() as f64;
        let diff: f64 = pixels.iter().map(|&i| (film.mean[i][c] - r.mean[i][c]) as f64).sum::<f64>() / k;
        let var: f64 = pixels.iter().map(|&i| combined_se(film, r, i, c).powi(2)).sum::<f64>() / (k * k);
        diff / var.sqrt()
    };
    let all: Vec<usize> = (0..n).collect();
    let image: Vec<f64> = (0..3).map(|c| block_z(&all, c)).collect();
    report += &format!(", image mean z {:.2} {:.2} {:.2}", image[0], image[1], image[2]);
    if image.iter().any(|z| z.abs() > 3.0) {
        failures.push(format!("image means off by {image:.2?} standard errors"));
    }
    let h = n / w;
    let blocks: Vec<Vec<usize>> = (0..h.div_ceil(32) * w.div_ceil(32))
        .map(|b| {
            let (bx, by) = (b % w.div_ceil(32) * 32, b / w.div_ceil(32) * 32);
            (by..(by + 32).min(h)).flat_map(|y| (bx..(bx + 32).min(w)).map(move |x| y * w + x)).collect()
        })
        .collect();
    let tests = blocks.len() * 3;
    let worst = blocks.iter().flat_map(|b| (0..3).map(|c| block_z(b, c))).fold(0.0f64, |m, z| m.max(z.abs()));
    report += &format!(", worst of {tests} block means |z| {worst:.2}");
    if two_sided_p_value(worst) < sidak_alpha(0.01, tests) {
        failures.push(format!("a 32×32 block mean is off by {worst:.2} standard errors"));
    }
    if failures.is_empty() {
        Ok(report)
    } else {
        Err(format!("{}: {report}", failures.join("; ")))
    }
}

fn adaptive(scene: &str, size: u32, target: &str, args: &[&str]) -> Film {
    let size = size.to_string();
    let argv = [&["--width", &size, "--height", &size, "--target-error", target], args].concat();
    render_with(&scene_path(scene), &argv, BackendKind::DEFAULT).0
}

#[test]
fn target_error_is_calibrated_and_unbiased_on_the_cornell_box() {
    let film = adaptive("cornell-box/cornell-box.obj", 128, "0.1", &[]);
    let result = check(&film, &reference("cornell-box-128.exr"), true);
    eprintln!("cornell-box: {result:?}");
    result.unwrap();
}

#[test]
fn target_error_is_calibrated_and_unbiased_with_caustics() {
    // Half resolution against the binned reference keeps the test short: glass pixels sample
    // long, until their rare caustic paths have shown up often enough.
    let film = adaptive("cornell-glass/cornell-glass.obj", 64, "0.1", &[]);
    let result = check(&film, &reference("cornell-glass-128.exr").halved(), true);
    eprintln!("cornell-glass: {result:?}");
    result.unwrap();
}

#[test]
fn stopping_early_does_not_bias_the_image() {
    // A loose target and few samples before the first check make the stopping decisions
    // noisy, which is where a pixel's own samples deciding its count would bias it most.
    // Four seeds averaged double the test's power: the plain mean of the same samples in
    // place of the pass-weighted one measured red, green and blue means 4.5, 4.3 and 4.4
    // standard errors high (at target 0.3, where fewer pixels take more than the pilot,
    // only 2.0, 2.1 and 2.3). Calibration is not asked of so few samples.
    let seeds: Vec<Film> =
        (0..4).map(|seed| adaptive("cornell-box/cornell-box.obj", 128, "0.2", &["--min-spp", "8", "--seed", &seed.to_string()])).collect();
    let mut film = seeds[0].clone();
    for i in 0..film.mean.len() {
        film.mean[i] = seeds.iter().map(|f| f.mean[i]).sum::<Vec3A>() / 4.0;
        film.variance_of_mean[i] = seeds.iter().map(|f| f.variance_of_mean[i]).sum::<glam::DVec3>() / 16.0;
    }
    let result = check(&film, &reference("cornell-box-128.exr"), false);
    eprintln!("cornell-box, target 0.2, 4 seeds: {result:?}");
    result.unwrap();
}
