//! `--denoise` (OIDN): the denoised image is closer to the Mitsuba reference than the render
//! it came from, the render is kept bit for bit as the EXR's `noisy` layer, and `--time`
//! leaves the denoiser its estimated time.
#![cfg(feature = "oidn")]

mod common;

use clap::Parser;
use common::{reference, scene_path, temp_dir};
use fastpt::film::read_exr_rgb;
use std::process::Command;

fn relmse(image: &[glam::Vec3A], reference: &[glam::Vec3A]) -> f64 {
    let per_pixel = image.iter().zip(reference).map(|(a, b)| ((*a - *b) * (*a - *b) / (*b * *b + 0.01)).element_sum() as f64 / 3.0);
    per_pixel.sum::<f64>() / image.len() as f64
}

#[test]
fn denoising_lowers_the_error_and_keeps_the_render_as_the_noisy_layer() {
    let dir = temp_dir("denoise");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let run = |out: &str, extra: &[&str]| {
        let path = dir.join(out);
        let args = [&[scene.to_str().unwrap(), "-o", path.to_str().unwrap(), "--width", "128", "--height", "128", "--spp", "16", "-q"][..], extra].concat();
        let status = Command::new(env!("CARGO_BIN_EXE_fastpt")).args(&args).status().unwrap();
        assert!(status.success(), "fastpt {args:?}");
        path
    };
    let plain = run("plain.exr", &[]);
    let denoised = run("denoised.exr", &["--denoise", "--denoise-quality", "balanced"]);
    let (_, _, noisy) = read_exr_rgb(&plain, "").unwrap();
    let (_, _, kept) = read_exr_rgb(&denoised, "noisy").unwrap();
    let (_, _, clean) = read_exr_rgb(&denoised, "").unwrap();
    assert!(noisy == kept, "the noisy layer is not the render");
    let r = reference("cornell-box-128.exr").mean;
    let (before, after) = (relmse(&noisy, &r), relmse(&clean, &r));
    eprintln!("relMSE against Mitsuba: {before:.3e} rendered, {after:.3e} denoised");
    // Measured 15× (2.18e-2 to 1.47e-3); a 4× bound leaves room for OIDN versions and seeds.
    assert!(after < before / 4.0, "denoising took relMSE from {before:.3e} to {after:.3e}");
}

#[test]
fn a_time_budget_leaves_the_denoiser_its_estimated_time() {
    let scene = scene_path("cornell-box/cornell-box.obj");
    let desc = fastpt::scene::load(&scene).unwrap();
    let time = |flags: &[&str]| {
        let argv = [&["fastpt", scene.to_str().unwrap(), "--width", "1000", "--height", "1000", "--time", "10"][..], flags].concat();
        let options = fastpt::cli::Cli::try_parse_from(argv).unwrap().render;
        fastpt::cli::prepare(&options, &desc).map(|job| job.settings.time.unwrap())
    };
    assert_eq!(time(&[]).unwrap(), 10.0);
    let fast = 10.0 - time(&["--denoise", "--denoise-quality", "fast"]).unwrap();
    let high = 10.0 - time(&["--denoise"]).unwrap();
    assert!(fast > 0.0 && high > fast, "reserved {fast} s (fast) and {high} s (high)");
    assert_eq!(high, fastpt::denoise::estimated_seconds(fastpt::denoise::DenoiseQuality::High, 1.0));
    let argv = ["fastpt", scene.to_str().unwrap(), "--time", "0.01", "--denoise"];
    let options = fastpt::cli::Cli::try_parse_from(argv).unwrap().render;
    let err = fastpt::cli::prepare(&options, &desc).err().expect("a budget too small for denoising is refused").to_string();
    assert!(err.contains("does not cover denoising"), "{err}");
}
