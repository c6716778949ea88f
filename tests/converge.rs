//! `fastpt converge` end to end: an unbiased estimator's relMSE falls as 1/spp, a truncated
//! one levels off at its bias, and a reference of the wrong size is an error.

use crate::common::{scene_path, temp_dir};
use fastpt::converge::{log_log_slope, CSV_HEADER};
use std::process::{Command, Output};

fn fastpt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fastpt")).args(args).output().expect("the binary runs")
}

/// (variant, spp, relMSE) per CSV row.
fn read_csv(path: &std::path::Path) -> Vec<(String, f64, f64)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(CSV_HEADER));
    lines
        .map(|line| {
            let fields: Vec<&str> = line.split(',').collect();
            assert_eq!(fields.len(), 8, "{line}");
            (fields[0].to_string(), fields[3].parse().unwrap(), fields[5].parse().unwrap())
        })
        .collect()
}

#[test]
fn unbiased_relmse_falls_as_one_over_spp_and_truncated_levels_off() {
    let dir = temp_dir("converge-slope");
    let csv = dir.join("c.csv");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let out = fastpt(&[
        "converge",
        scene.to_str().unwrap(),
        "--width",
        "32",
        "--height",
        "32",
        "--reference-spp",
        "1024",
        "--spp",
        "4,8,16,32,64,128",
        "--variant",
        "mis=--strategy mis",
        "--variant",
        "depth1=--max-depth 1",
        "-o",
        csv.to_str().unwrap(),
        "-q",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(dir.join("c-reference.exr").exists() && dir.join("c.png").exists(), "{stdout}");
    let rows = read_csv(&csv);
    let curve = |name: &str| -> Vec<(f64, f64)> { rows.iter().filter(|r| r.0 == name).map(|r| (r.1, r.2)).collect() };
    let (mis, depth1) = (curve("mis"), curve("depth1"));
    assert_eq!((mis.len(), depth1.len()), (6, 6), "{rows:?}");
    assert_eq!(mis.iter().map(|p| p.0).collect::<Vec<_>>(), [4.0, 8.0, 16.0, 32.0, 64.0, 128.0]);
    let slope = log_log_slope(&mis);
    assert!((slope + 1.0).abs() <= 0.15, "mis slope {slope}: {mis:?}");
    let (last, previous) = (depth1[5].1, depth1[4].1);
    assert!(last > mis[5].1, "depth 1 misses indirect light, so its error must stay above MIS's: {depth1:?} vs {mis:?}");
    assert!(previous / last < 1.5 && last / previous < 1.5, "depth 1 should plateau at its bias: {depth1:?}");
    assert!(stdout.contains("efficiency"), "{stdout}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_reference_of_the_wrong_size_is_an_error() {
    let dir = temp_dir("converge-size");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let reference = dir.join("ref.exr");
    let r = reference.to_str().unwrap();
    let render = fastpt(&[scene.to_str().unwrap(), "--width", "8", "--height", "6", "--spp", "1", "-q", "-o", r]);
    assert_eq!(render.status.code(), Some(0), "{}", String::from_utf8_lossy(&render.stderr));
    let csv = dir.join("c.csv");
    let out = fastpt(&[
        "converge",
        scene.to_str().unwrap(),
        "--width",
        "8",
        "--height",
        "8",
        "--reference",
        r,
        "--spp",
        "1,2",
        "-o",
        csv.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("fastpt: error: ") && err.contains("ref.exr") && err.contains("8x6"), "{err}");
    assert!(!csv.exists(), "no CSV after an error");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_flags_are_one_line_and_exit_2() {
    let dir = temp_dir("converge-flags");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let s = scene.to_str().unwrap();
    let csv = dir.join("c.csv");
    let c = csv.to_str().unwrap();
    let cases: [(&[&str], &str); 7] = [
        (&["converge", s, "--spp", "1,2", "-o", c], "--reference"),
        (&["converge", s, "--reference", "/nonexistent/ref.exr", "--width", "4", "--height", "4", "-o", c], "ref.exr"),
        (&["converge", s, "--reference-spp", "4", "--spp", "4,2", "-o", c], "increase"),
        (&["converge", s, "--reference-spp", "4", "--variant", "x=--no-such-flag", "-o", c], "variant `x`"),
        (&["converge", s, "--reference-spp", "4", "--variant", "x", "-o", c], "NAME=FLAGS"),
        // A render's image and state flags would be ignored by the variants.
        (&["converge", s, "--reference-spp", "4", "--variant", "x=--checkpoint 5", "-o", c], "--checkpoint does not apply"),
        (&["converge", s, "--reference-spp", "4", "--variant", "x=--resume r.fpst", "-o", c], "--resume does not apply"),
    ];
    for (args, needle) in cases {
        let out = fastpt(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("fastpt: error: ") && err.contains(needle), "{args:?}: {err}");
    }
    assert!(!csv.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
