//! `--denoise` (OIDN): the denoised image is closer to the Mitsuba reference than the render
//! it came from, finite, with the reference's mean; the render is kept bit for bit as the
//! EXR's `noisy` layer; an image without features still denoises to a finite one; the
//! image's rim denoises as well as its inside; and `--time` leaves the denoiser its
//! estimated time.
#![cfg(feature = "oidn")]

use crate::common::{fastpt, reference, scene_path, stderr, temp_dir};
use clap::Parser;
use fastpt::film::read_exr_rgb;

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
        let args =
            [&[scene.to_str().unwrap(), "-o", path.to_str().unwrap(), "--width", "128", "--height", "128", "--spp", "4", "-q"][..], extra].concat();
        let out = fastpt(&args);
        assert!(out.status.success(), "fastpt {args:?}: {}", stderr(&out));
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
    // The light (radiance 39 against 0.3 beside it): OIDN blurred its edges, 6.1× the
    // render's squared error there, until what the camera rays see of it was left out of
    // denoising (`PathFeatures::emitted`). Measured 1.006× with it left out.
    let light_error = |image: &[glam::Vec3A]| {
        image.iter().zip(&r).filter(|(_, b)| b.min_element() > 3.0).map(|(a, b)| (*a - *b).length_squared() as f64).sum::<f64>()
    };
    let (rough, smooth) = (light_error(&noisy), light_error(&clean));
    assert!(smooth < 1.5 * rough, "squared error on the light: {rough:.3e} rendered, {smooth:.3e} denoised");
    // Measured at 4 spp: 14× (8.67e-2 to 6.22e-3); the 5× leaves room for OIDN
    // versions and seeds.
    assert!(after < before / 5.0, "denoising took relMSE from {before:.3e} to {after:.3e}");
    assert!(clean.iter().all(|p| p.is_finite()), "the denoised image has non-finite pixels");
    let mean = |image: &[glam::Vec3A]| image.iter().map(|p| p.as_dvec3()).sum::<glam::DVec3>() / image.len() as f64;
    let (got, want) = (mean(&clean), mean(&r));
    assert!(((got - want) / want).abs().max_element() < 0.02, "denoised mean {got} against the reference's {want}");
    // The render's mean is unbiased; OIDN's is not (it moved these means by +1.5%, +1.1%,
    // +1.9%, less than the 2% but always upwards), so the denoised image keeps the render's
    // channel means (`denoise::with_means_of`), up to f32 rounding.
    let shift = (got - mean(&noisy)) / mean(&noisy);
    assert!(shift.abs().max_element() < 1e-5, "denoising moved the image mean by {shift}");
}

#[test]
fn an_image_without_features_denoises_to_a_finite_one() {
    // The camera sees only the environment: albedo, normal and depth are zero everywhere.
    let dir = temp_dir("denoise-featureless");
    let scene = crate::common::write_scene(&dir, crate::common::TRIANGLE, None);
    let out = dir.join("env.exr");
    let args = [
        scene.to_str().unwrap(),
        "--eye",
        "0,0,1",
        "--look-at",
        "0,0,5",
        "--environment",
        "0.5,0.25,1",
        "--width",
        "32",
        "--height",
        "32",
        "--spp",
        "4",
        "--denoise",
        "--aov",
        "albedo",
        "-o",
        out.to_str().unwrap(),
        "-q",
    ];
    let run = fastpt(&args);
    assert!(run.status.success(), "fastpt {args:?}: {}", stderr(&run));
    let (_, _, image) = read_exr_rgb(&out, "").unwrap();
    let (_, _, albedo) = read_exr_rgb(&out, "albedo").unwrap();
    assert!(albedo.iter().all(|&a| a == glam::Vec3A::ZERO), "the scene was meant to have no features");
    for p in &image {
        assert!(p.is_finite(), "non-finite denoised pixel {p}");
        // A constant image stays constant: what the camera rays see of the environment is
        // left out of the denoiser's input and added back after it (`denoise::denoise`).
        assert!(((*p - glam::Vec3A::new(0.5, 0.25, 1.0)) / glam::Vec3A::new(0.5, 0.25, 1.0)).abs().max_element() < 0.02, "denoised {p}");
    }
}

#[test]
fn the_image_edges_denoise_as_well_as_its_inside() {
    // A white plane of albedo 0.5 under a white sky fills the view: every pixel's expected
    // radiance is exactly 0.5, and only OIDN's edge handling can tell the rim from the inside.
    let dir = temp_dir("denoise-edges");
    let obj = "mtllib s.mtl\nusemtl w\nv -100 -100 0\nv 100 -100 0\nv 100 100 0\nv -100 100 0\nf 1 2 3 4\n";
    let scene = crate::common::write_scene(&dir, obj, Some("newmtl w\nKd 0.5 0.5 0.5\n"));
    let out = dir.join("plane.exr");
    let args = [
        scene.to_str().unwrap(),
        "--eye",
        "0,0,5",
        "--look-at",
        "0,0,0",
        "--environment",
        "1,1,1",
        "--max-depth",
        "1",
        "--width",
        "128",
        "--height",
        "128",
        "--spp",
        "8",
        "--denoise",
        "--denoise-quality",
        "balanced",
        "-o",
        out.to_str().unwrap(),
        "-q",
    ];
    let run = fastpt(&args);
    assert!(run.status.success(), "fastpt {args:?}: {}", stderr(&run));
    let (w, h, image) = read_exr_rgb(&out, "").unwrap();
    let (w, h) = (w as usize, h as usize);
    let rms = |pixels: &mut dyn Iterator<Item = (usize, usize)>| {
        let (sum, n) = pixels.fold((0.0, 0), |(s, n), (x, y)| (s + ((image[y * w + x] / 0.5 - 1.0).length_squared() / 3.0) as f64, n + 1));
        (sum / n as f64).sqrt()
    };
    let rim = rms(&mut (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).filter(|&(x, y)| x.min(y).min(w - 1 - x).min(h - 1 - y) < 3));
    let inside = rms(&mut (8..h - 8).flat_map(|y| (8..w - 8).map(move |x| (x, y))));
    eprintln!("denoised plane: RMS relative error {rim:.4} in the outer 3 pixels, {inside:.4} inside");
    // Measured 0.0083 against 0.0042 (2.0×) with the 8-pixel mirrored border
    // (`denoise::BORDER`), 0.0205 against 0.0047 (4.4×) without it, where OIDN pads the image
    // itself; 3× is about their geometric mean, a factor 1.5 from each.
    assert!(rim < 3.0 * inside, "the rim's RMS error {rim:.4} against {inside:.4} inside");
}

#[test]
fn a_time_budget_leaves_the_denoiser_its_estimated_time() {
    let scene = scene_path("cornell-box/cornell-box.obj");
    let desc = fastpt::scene::load(&scene).unwrap();
    let time = |flags: &[&str]| {
        let argv = [&["fastpt", scene.to_str().unwrap(), "--width", "1000", "--height", "1000", "--time", "60"][..], flags].concat();
        let options = fastpt::cli::Cli::try_parse_from(argv).unwrap().render;
        fastpt::cli::prepare(&options, &desc).map(|job| job.settings.time.unwrap())
    };
    assert_eq!(time(&[]).unwrap(), 60.0);
    let fast = 60.0 - time(&["--denoise", "--denoise-quality", "fast"]).unwrap();
    let high = 60.0 - time(&["--denoise"]).unwrap();
    assert!(fast > 0.0 && high > fast, "reserved {fast} s (fast) and {high} s (high)");
    let estimate = fastpt::denoise::estimated_seconds(fastpt::denoise::DenoiseQuality::High, 1.0);
    assert!((high - estimate).abs() < 1e-12, "reserved {high} s, estimated {estimate} s");
    let argv = ["fastpt", scene.to_str().unwrap(), "--time", "0.01", "--denoise"];
    let options = fastpt::cli::Cli::try_parse_from(argv).unwrap().render;
    let err = fastpt::cli::prepare(&options, &desc).err().expect("a budget too small for denoising is refused").to_string();
    assert!(err.contains("does not cover denoising"), "{err}");
}
