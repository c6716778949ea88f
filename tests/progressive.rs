//! Progressive rendering: a time budget gives the image `--spp` gives at the count it reached,
//! and the standard-error layer tells the real spread of a pixel's mean.

use crate::common::{render_bvh, scene_path, temp_dir};
use fastpt::film::read_layer;
use std::process::Command;

fn fastpt(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_fastpt")).args(args).output().expect("the binary runs");
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn a_time_budget_gives_the_bits_of_that_spp() {
    let dir = temp_dir("time-budget");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let (timed, fixed) = (dir.join("timed.exr"), dir.join("fixed.exr"));
    let size = ["--width", "48", "--height", "32", "--quiet"];
    let line = fastpt(&[&[scene.to_str().unwrap(), "--time", "0.5", "-o", timed.to_str().unwrap()], &size[..]].concat());
    // The count reached is read from the image, whatever the machine's speed.
    let spp = &read_layer(&timed, "spp").expect("an spp layer").channels[0];
    let reached = spp[0];
    assert!(spp.iter().all(|&n| n == reached), "every pixel has the same spp under --time alone");
    assert!(reached >= 2.0, "0.5 s reaches more than one sample here: {line}");
    fastpt(&[&[scene.to_str().unwrap(), "--spp", &reached.to_string(), "-o", fixed.to_str().unwrap()], &size[..]].concat());
    assert!(std::fs::read(&timed).unwrap() == std::fs::read(&fixed).unwrap(), "--time reaching {reached} spp and --spp {reached} differ");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_standard_error_layer_matches_the_spread_of_means_over_seeds() {
    // 16 independent renders of the furnace: per pixel, the variance of the 16 means (15
    // degrees of freedom) against the mean of the 16 reported squared standard errors.
    let scene = scene_path("furnace/furnace.obj");
    let films: Vec<_> =
        (0..16).map(|seed| render_bvh(&scene, &["--width", "32", "--height", "32", "--spp", "16", "--seed", &seed.to_string()]).0).collect();
    let pixels = films[0].mean.len();
    let (mut empirical, mut reported) = (Vec::new(), Vec::new());
    for i in 0..pixels {
        for c in 0..3 {
            let means: Vec<f64> = films.iter().map(|f| f.mean[i][c] as f64).collect();
            let m = means.iter().sum::<f64>() / 16.0;
            empirical.push(means.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / 15.0);
            reported.push(films.iter().map(|f| f.variance_of_mean[i][c]).sum::<f64>() / 16.0);
        }
    }
    let n = empirical.len() as f64;
    let ratio = empirical.iter().sum::<f64>() / reported.iter().sum::<f64>();
    // The ratio's standard error, from the pixels' own scatter around it (channels of one
    // pixel are correlated, so count pixels, not values).
    let residual: Vec<f64> = empirical.iter().zip(&reported).map(|(e, r)| e - ratio * r).collect();
    let per_pixel: Vec<f64> = residual.chunks(3).map(|c| c.iter().sum()).collect();
    let spread = (per_pixel.iter().map(|r| r * r).sum::<f64>() / (pixels as f64 - 1.0)).sqrt();
    let se = spread * (pixels as f64).sqrt() / reported.iter().sum::<f64>();
    eprintln!("empirical / reported variance of the mean: {ratio:.4} ± {se:.4} over {n} values");
    assert!((ratio - 1.0).abs() <= 4.0 * se, "the standard-error layer is off: ratio {ratio:.4} ± {se:.4}");
    assert!(se < 0.02, "the test must resolve a 10% error: ±{se:.4}");
}
