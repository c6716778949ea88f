//! `fastpt compare` end to end on EXRs written here with the exr crate: the printed metrics,
//! the exit codes (0, 1 over --max-relmse, 2 for bad input) and the error image.

use crate::common::temp_dir;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fastpt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fastpt")).args(args).output().expect("the binary runs")
}

/// A single-part EXR of `w`×`h` with the given channels (full names, e.g. `stderr.R`), rows
/// from the top.
fn write_exr(path: &Path, (w, h): (usize, usize), channels: &[(&str, Vec<f32>)]) {
    use exr::prelude::*;
    let list = channels.iter().map(|(name, values)| AnyChannel::new(*name, FlatSamples::F32(values.clone()))).collect();
    Image::from_channels((w, h), AnyChannels::sort(list)).write().to_file(path).unwrap();
}

fn rgb(r: &[f32], g: &[f32], b: &[f32]) -> Vec<(&'static str, Vec<f32>)> {
    vec![("R", r.to_vec()), ("G", g.to_vec()), ("B", b.to_vec())]
}

/// The 2×2 pair of the unit tests: R agrees, G is off by ±0.5 in two pixels, B is 0 where the
/// reference is 2.
fn write_pair(dir: &Path) -> (PathBuf, PathBuf) {
    let (a, b) = (dir.join("a.exr"), dir.join("b.exr"));
    write_exr(&a, (2, 2), &rgb(&[0.5; 4], &[1.5, 1.0, 0.5, 1.0], &[0.0, 1.0, 1.0, 1.0]));
    write_exr(&b, (2, 2), &rgb(&[0.5; 4], &[1.0; 4], &[2.0, 1.0, 1.0, 1.0]));
    (a, b)
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The five numbers of the table row for `channel`.
fn row(stdout: &str, channel: &str) -> [f64; 5] {
    let line = stdout.lines().find(|l| l.split_whitespace().next() == Some(channel)).unwrap_or_else(|| panic!("no row {channel} in {stdout}"));
    let values: Vec<f64> = line.split_whitespace().skip(1).map(|v| v.parse().unwrap()).collect();
    values.try_into().unwrap_or_else(|v| panic!("{channel}: {v:?}"))
}

/// Within the table's five significant digits.
fn assert_row(got: [f64; 5], want: [f64; 5], what: &str) {
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() <= 1e-4 * w.abs(), "{what}: got {got:?}, want {want:?}");
    }
}

#[test]
fn metrics_are_printed_as_a_table_with_exit_0() {
    let dir = temp_dir("compare-table");
    let (a, b) = write_pair(&dir);
    let out = fastpt(&["compare", path(&a), path(&b)]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.lines().next().unwrap().contains("main layer, 2x2"), "{stdout}");
    let header: Vec<&str> = stdout.lines().nth(1).unwrap().split_whitespace().collect();
    assert_eq!(header, ["channel", "RMSE", "relMSE", "relMSE-trim", "MAE", "max|a-b|"]);
    // The same hand-computed answers as the unit test (src/compare.rs).
    assert_row(row(&stdout, "R"), [0.0; 5], "R");
    assert_row(row(&stdout, "G"), [0.125f64.sqrt(), 0.5 / 1.01 / 4.0, 0.25 / 1.01 / 3.0, 0.25, 0.5], "G");
    assert_row(row(&stdout, "B"), [1.0, 4.0 / 4.01 / 4.0, 0.0, 0.5, 2.0], "B");
    let all = [(4.5f64 / 12.0).sqrt(), (0.5 / 1.01 + 4.0 / 4.01) / 12.0, 0.5 / 1.01 / 11.0, 0.25, 2.0];
    assert_row(row(&stdout, "all"), all, "all");
    // Aligned: every row as long as the header.
    let widths: Vec<usize> = stdout.lines().skip(1).map(str::len).collect();
    assert!(widths.iter().all(|&w| w == widths[0]), "{stdout}");
}

#[test]
fn max_relmse_makes_the_exit_code_1_when_exceeded() {
    let dir = temp_dir("compare-threshold");
    let (a, b) = write_pair(&dir);
    // relMSE over all channels is (0.5/1.01 + 4/4.01)/12 ≈ 0.1244.
    let over = fastpt(&["compare", path(&a), path(&b), "--max-relmse", "0.12"]);
    let err = String::from_utf8_lossy(&over.stderr);
    assert_eq!(over.status.code(), Some(1), "{err}");
    assert!(err.contains("exceeds --max-relmse 0.12") && err.lines().count() == 1, "{err}");
    assert!(String::from_utf8_lossy(&over.stdout).contains("all"), "the table is printed all the same");
    let under = fastpt(&["compare", path(&a), path(&b), "--max-relmse", "0.13"]);
    assert_eq!(under.status.code(), Some(0), "{}", String::from_utf8_lossy(&under.stderr));
    let same = fastpt(&["compare", path(&b), path(&b), "--max-relmse", "0"]);
    assert_eq!(same.status.code(), Some(0), "an image equals itself");
}

/// Exit code 2 and one stderr line containing each of `needles`.
fn assert_rejected(args: &[&str], needles: &[&str]) {
    let out = fastpt(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.lines().count(), 1, "{args:?}: one line, got {err:?}");
    assert!(err.starts_with("fastpt: error: "), "{err}");
    for needle in needles {
        assert!(err.contains(needle), "{args:?}: {err:?} should mention {needle:?}");
    }
}

#[test]
fn bad_inputs_are_reported_with_their_file_and_exit_2() {
    let dir = temp_dir("compare-bad");
    let (a, b) = write_pair(&dir);
    let (a, b) = (path(&a), path(&b));
    let wide = dir.join("wide.exr");
    write_exr(&wide, (3, 2), &rgb(&[0.0; 6], &[0.0; 6], &[0.0; 6]));
    assert_rejected(&["compare", path(&wide), b], &["wide.exr", "size 3x2 differs from the reference's 2x2"]);
    assert_rejected(&["compare", a, b, "--layer", "albedo"], &["a.exr", "no layer `albedo`", "layers: main"]);
    let missing = dir.join("missing.exr");
    assert_rejected(&["compare", a, path(&missing)], &["missing.exr", "cannot read EXR"]);
    let text = dir.join("notes.exr");
    std::fs::write(&text, "not an image\n").unwrap();
    assert_rejected(&["compare", path(&text), b], &["notes.exr", "cannot read EXR"]);
    let two = dir.join("two.exr");
    write_exr(&two, (2, 2), &[("U", vec![0.0; 4]), ("V", vec![0.0; 4])]);
    assert_rejected(&["compare", path(&two), b], &["two.exr", "main layer has channels U, V where the reference has R, G, B"]);
    let albedo = dir.join("albedo.exr");
    write_exr(&albedo, (2, 2), &[("albedo.R", vec![0.0; 4]), ("albedo.G", vec![0.0; 4]), ("albedo.B", vec![0.0; 4])]);
    assert_rejected(&["compare", a, path(&albedo)], &["albedo.exr", "has no main layer (its layers: albedo)"]);
    let jpg = dir.join("map.jpg");
    assert_rejected(&["compare", a, b, "--error-image", path(&jpg)], &["map.jpg", "must be a .png"]);
    assert_rejected(&["compare", a, b, "--error-image", path(&dir.join("no-dir").join("map.png"))], &["map.png", "cannot write"]);
    assert_rejected(&["compare", a, b, "--max-relmse", "-1"], &["--max-relmse"]);
    assert!(!jpg.exists());
}

#[test]
fn layer_picks_the_channels_of_both_files() {
    let dir = temp_dir("compare-layers");
    let (a, b) = (dir.join("a.exr"), dir.join("b.exr"));
    // Equal main layers; the stderr and spp layers differ.
    let with_layers = |stderr: f32, spp: f32| {
        let mut channels = rgb(&[1.0; 4], &[1.0; 4], &[1.0; 4]);
        channels.extend([("stderr.R", vec![stderr; 4]), ("stderr.G", vec![0.0; 4]), ("stderr.B", vec![0.0; 4]), ("spp.Y", vec![spp; 4])]);
        channels
    };
    write_exr(&a, (2, 2), &with_layers(0.5, 16.0));
    write_exr(&b, (2, 2), &with_layers(0.0, 12.0));
    let stdout = |extra: &[&str]| {
        let out = fastpt(&[&["compare", path(&a), path(&b)], extra].concat());
        assert_eq!(out.status.code(), Some(0), "{extra:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    assert_row(row(&stdout(&[]), "all"), [0.0; 5], "main");
    let stderr = stdout(&["--layer", "stderr"]);
    assert!(stderr.contains("layer `stderr`"), "{stderr}");
    assert_row(row(&stderr, "R"), [0.5, 25.0, 25.0, 0.5, 0.5], "stderr.R");
    assert_row(row(&stderr, "G"), [0.0; 5], "stderr.G");
    let spp = stdout(&["--layer", "spp"]);
    // One channel, Y: 4²/(12² + 0.01).
    assert_row(row(&spp, "Y"), [4.0, 16.0 / 144.01, 16.0 / 144.01, 4.0, 4.0], "spp.Y");
    assert!(!spp.lines().any(|l| l.starts_with("R ")), "{spp}");
}

#[test]
fn error_image_has_the_documented_size_a_colour_bar_and_row_0_at_the_top() {
    let dir = temp_dir("compare-image");
    let (a, b, png) = (dir.join("a.exr"), dir.join("b.exr"), dir.join("map.png"));
    let (w, h) = (16, 8);
    // Errors only in the top row, growing to the right: pixel (x, 0) is off by (x+1)/16.
    let values: Vec<f32> = (0..w * h).map(|i| if i < w { 1.0 + (i + 1) as f32 / 16.0 } else { 1.0 }).collect();
    write_exr(&a, (w, h), &rgb(&values, &values, &values));
    write_exr(&b, (w, h), &rgb(&[1.0; 128], &[1.0; 128], &[1.0; 128]));
    let out = fastpt(&["compare", path(&a), path(&b), "--error-image", path(&png), "--error-max", "1"]);
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("error image: "), "the map is reported");
    let img = image::open(&png).unwrap().to_rgb8();
    // 16x8 is drawn in 16-pixel blocks to reach 256 on its longer side: a 256x128 map, with
    // a 32-pixel title above and a 150-pixel colour bar to the right, 256 tall at least.
    assert_eq!(img.dimensions(), (256 + 150, 32 + 256));
    let block = |x: u32, y: u32| img.get_pixel(16 * x + 8, 32 + 16 * y + 8).0;
    // Viridis: dark purple (68, 1, 84) at 0, yellow at the top. Pixel (15, 0) is off by
    // 1/√1.01 of the scale, pixel (0, 0) by 1/16, the bottom row not at all.
    let [r, g, b] = block(15, 0);
    assert!(r > 200 && g > 200 && b < 100, "top right is yellow: {:?}", [r, g, b]);
    assert!(block(0, 0)[1] < 60, "top left is dark: {:?}", block(0, 0));
    assert_eq!(block(15, 7), [68, 1, 84], "bottom row has no error");
    let colours: std::collections::HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    assert!(colours.len() > 100, "a gradient, a map and text: {} colours", colours.len());
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().ends_with(".tmp")).collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

/// The SSIM line: `ssim::ssim` (checked against scikit-image in its unit tests) of the R, G, B
/// layer, when the image holds an 11×11 window; no line for a smaller image or another layer.
#[test]
fn ssim_is_printed_for_an_rgb_layer_a_window_wide() {
    let dir = temp_dir("compare-ssim");
    let (a, b) = (dir.join("a.exr"), dir.join("b.exr"));
    let (w, h) = (17, 13);
    let ramp: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 / w as f32).collect();
    let stripes: Vec<f32> = ramp.iter().enumerate().map(|(i, v)| v * if i / w % 3 == 0 { 0.5 } else { 1.0 }).collect();
    let with_spp = |r: &[f32], g: &[f32], b: &[f32]| [rgb(r, g, b), vec![("spp.Y", vec![4.0; w * h])]].concat();
    write_exr(&a, (w, h), &with_spp(&ramp, &stripes, &ramp));
    write_exr(&b, (w, h), &with_spp(&ramp, &ramp, &stripes));
    let pixels = |r: &[f32], g: &[f32], b: &[f32]| -> Vec<glam::Vec3A> { (0..w * h).map(|i| glam::Vec3A::new(r[i], g[i], b[i])).collect() };
    let want = fastpt::ssim::ssim(&pixels(&ramp, &stripes, &ramp), &pixels(&ramp, &ramp, &stripes), w, h).unwrap();
    assert!(want < 0.99, "the pair differs: {want}");
    let stdout = |args: &[&str]| {
        let out = fastpt(args);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let main = stdout(&["compare", path(&a), path(&b)]);
    assert!(main.contains(&format!("SSIM {want:.6} (sRGB luminance, 11×11 Gaussian window)")), "want SSIM {want:.6}: {main}");
    assert!(!stdout(&["compare", path(&a), path(&b), "--layer", "spp"]).contains("SSIM"), "one channel: no SSIM");
    let (a, b) = write_pair(&dir);
    assert!(!stdout(&["compare", path(&a), path(&b)]).contains("SSIM"), "2×2: no SSIM");
}
