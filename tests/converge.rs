//! `fastpt converge` end to end: an unbiased estimator's relMSE falls as 1/spp, a truncated
//! one levels off at its bias, and a reference of the wrong size is an error.

use crate::common::{scene_path, temp_dir};
use fastpt::converge::{log_log_slope, CSV_HEADER};
use std::path::Path;
use std::process::{Command, Output};

fn fastpt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fastpt")).args(args).output().expect("the binary runs")
}

/// A CSV row's fields that the tests read.
#[derive(Debug)]
struct Row {
    variant: String,
    budget: f64,
    seconds: f64,
    spp: f64,
    rel_mse: f64,
}

fn read_csv(path: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(CSV_HEADER));
    lines
        .map(|line| {
            let fields: Vec<&str> = line.split(',').collect();
            assert_eq!(fields.len(), 8, "{line}");
            let number = |i: usize| fields[i].parse().unwrap();
            Row { variant: fields[0].to_string(), budget: number(1), seconds: number(2), spp: number(3), rel_mse: number(5) }
        })
        .collect()
}

/// `fastpt converge` on the Cornell box with `flags`, writing `dir/c.csv`: its stdout and CSV
/// rows, once it has exited 0.
fn converge(dir: &Path, flags: &[&str]) -> (String, Vec<Row>) {
    let scene = scene_path("cornell-box/cornell-box.obj");
    let csv = dir.join("c.csv");
    let out = fastpt(&[&["converge", scene.to_str().unwrap()][..], flags, &["-o", csv.to_str().unwrap()]].concat());
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(out.status.code(), Some(0), "{flags:?}: {stdout}{}", String::from_utf8_lossy(&out.stderr));
    let rows = read_csv(&csv);
    (stdout, rows)
}

#[test]
fn unbiased_relmse_falls_as_one_over_spp_and_truncated_levels_off() {
    let dir = temp_dir("converge-slope");
    let flags = ["--width", "32", "--height", "32", "--reference-spp", "1024", "--spp", "4,8,16,32,64,128"];
    let variants = ["--variant", "mis=--strategy mis", "--variant", "depth1=--max-depth 1", "-q"];
    let (stdout, rows) = converge(&dir, &[&flags[..], &variants].concat());
    assert!(dir.join("c-reference.exr").exists() && dir.join("c.png").exists(), "{stdout}");
    let curve = |name: &str| -> Vec<(f64, f64)> { rows.iter().filter(|r| r.variant == name).map(|r| (r.spp, r.rel_mse)).collect() };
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

/// `--times`: a uniform variant goes on from budget to budget, so its render time is
/// cumulative; an adaptive one renders each budget afresh. Either way a row's seconds are its
/// budget, less at most the pass that did not fit or more by an overshot pass: the bounds
/// below are a factor of 2, wide for a loaded machine, and budgets 1.5× apart, so that time
/// left over from the previous budget (b − s) falls outside them.
#[test]
fn time_budgets_give_rows_of_that_render_time() {
    let dir = temp_dir("converge-times");
    let budgets = [0.2, 0.3, 0.45];
    let times = budgets.map(|b: f64| b.to_string()).join(",");
    let flags = ["--width", "16", "--height", "16", "--reference-spp", "64", "--times", &times];
    let variants = ["--variant", "uniform=--strategy mis", "--variant", "adaptive=--target-error 1e-6", "-q"];
    let (_, rows) = converge(&dir, &[&flags[..], &variants].concat());
    for variant in ["uniform", "adaptive"] {
        let rows: Vec<&Row> = rows.iter().filter(|r| r.variant == variant).collect();
        assert_eq!(rows.iter().map(|r| r.budget).collect::<Vec<_>>(), budgets, "{variant}: {rows:?}");
        for r in &rows {
            assert!(r.seconds >= 0.5 * r.budget && r.seconds <= 2.0 * r.budget, "{variant}: {r:?}");
            assert!(r.spp >= 1.0 && r.rel_mse.is_finite(), "{variant}: {r:?}");
        }
    }
    // A 16×16 image takes 16 spp (the render default) in a few milliseconds: a budget must
    // not stop there.
    let uniform: Vec<&Row> = rows.iter().filter(|r| r.variant == "uniform").collect();
    assert!(uniform.windows(2).all(|w| w[1].spp > w[0].spp) && uniform[0].spp > 16.0, "{uniform:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The rendered reference takes seed + 1000: with the variants' own seed, a variant at the
/// reference's spp would be the reference itself, at relMSE 0, and lower budgets would share
/// its first samples, an error estimate too low.
#[test]
fn the_rendered_reference_has_a_seed_of_its_own() {
    let dir = temp_dir("converge-seed");
    let (stdout, rows) = converge(&dir, &["--width", "8", "--height", "8", "--reference-spp", "4", "--spp", "4", "--seed", "7"]);
    assert!(stdout.contains("at 4 spp, seed 1007"), "{stdout}");
    assert!(rows.len() == 1 && rows[0].rel_mse > 0.0, "{rows:?}");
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
