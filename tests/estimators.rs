//! Light sampling only, BSDF sampling only and their MIS combination estimate the same
//! image: their means agree within statistical error, over the whole image and over every
//! 16×16 block (Šidák-corrected), so bias that moves energy around the image shows too.

use crate::common::{block_z, icosphere, image_mean, render_bvh, scene_path, temp_dir, write_scene};
use fastpt::film::Film;
use std::path::Path;

/// Renders `scene` with each strategy (different seeds, so the estimates are independent)
/// and checks every pair: whole-image means within |z| < 4 (nine comparisons: a false-alarm
/// rate below 6e-4) and block means within the Šidák bound at 10⁻³ per pair.
fn strategies_agree(scene: &Path, base: &[&str]) {
    let mut renders: Vec<(&str, Film)> = Vec::new();
    for (strategy, seed) in [("mis", "1"), ("light", "2"), ("bsdf", "3")] {
        let (film, stats) = render_bvh(scene, &[base, &["--strategy", strategy, "--seed", seed]].concat());
        assert_eq!(stats.non_finite, 0);
        println!("{strategy}: {:?}", image_mean(&film));
        renders.push((strategy, film));
    }
    for i in 0..renders.len() {
        for j in i + 1..renders.len() {
            let (a, b) = (image_mean(&renders[i].1), image_mean(&renders[j].1));
            let (na, nb) = (renders[i].0, renders[j].0);
            for c in 0..3 {
                let ((a, sa), (b, sb)) = (a[c], b[c]);
                let z = (a - b) / (sa * sa + sb * sb).sqrt();
                println!("{na} vs {nb} channel {c}: z = {z:.2}");
                assert!(z.abs() < 4.0, "{na} vs {nb} channel {c}: {a} vs {b}, z = {z}");
            }
            let (worst, bound) = block_z(&renders[i].1, &renders[j].1, 16, 1e-3);
            println!("{na} vs {nb}: worst 16×16 block |z| {worst:.2} of {bound:.2}");
            assert!(worst <= bound, "{na} vs {nb}: a 16×16 block mean is off by {worst:.2} standard errors (bound {bound:.2})");
        }
    }
}

#[test]
fn light_bsdf_and_mis_agree_on_the_cornell_box() {
    let scene = scene_path("cornell-box/cornell-box.obj");
    strategies_agree(&scene, &["--width", "48", "--height", "48", "--spp", "256", "--max-depth", "4"]);
}

/// Phong surfaces (a glossy floor and sphere) under the constant environment and a small
/// area light: the environment is found by light sampling and by BSDF rays that escape.
#[test]
fn light_bsdf_and_mis_agree_on_phong_under_the_environment() {
    let dir = temp_dir("estimators-phong");
    let mut obj = String::from("mtllib s.mtl\nusemtl floor\nv -3 0 -3\nv 3 0 -3\nv 3 0 3\nv -3 0 3\nf 1 3 2\nf 1 4 3\n");
    obj += "usemtl light\nv -0.3 2 -0.3\nv 0.3 2 -0.3\nv 0.3 2 0.3\nv -0.3 2 0.3\nf 5 6 7\nf 5 7 8\nusemtl ball\n";
    let (positions, indices) = icosphere(2, 0.6, glam::Vec3A::new(0.2, 0.6, 0.0));
    for p in &positions {
        obj += &format!("v {} {} {}\n", p.x, p.y, p.z);
    }
    for t in &indices {
        obj += &format!("f {} {} {}\n", 9 + t[0], 9 + t[1], 9 + t[2]);
    }
    let mtl = "newmtl floor\nKd 0.3 0.3 0.3\nKs 0.4 0.4 0.4\nNs 30\nnewmtl ball\nKd 0.2 0.1 0.05\nKs 0.6 0.6 0.6\nNs 200\nnewmtl light\nKd 0 0 0\nKe 8 8 8\n";
    let scene = write_scene(&dir, &obj, Some(mtl));
    let base = [
        "--width",
        "32",
        "--height",
        "32",
        "--spp",
        "128",
        "--max-depth",
        "4",
        "--environment",
        "0.3,0.4,0.5",
        "--eye",
        "0,1.5,-4",
        "--look-at",
        "0,0.5,0",
    ];
    strategies_agree(&scene, &base);
}

/// An emitter seen from its back is black: a quad emitting towards +z, alone in the scene,
/// seen from its −z side renders exactly zero (and from +z, not).
#[test]
fn an_emitter_seen_from_its_back_is_black() {
    let dir = temp_dir("estimators-back");
    // Counter-clockwise seen from +z: it emits towards +z.
    let obj = "mtllib s.mtl\nusemtl light\nv -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nf 1 2 3\nf 1 3 4\n";
    let scene = write_scene(&dir, obj, Some("newmtl light\nKd 0.5 0.5 0.5\nKe 5 5 5\n"));
    let (front, _) = render_bvh(&scene, &["--width", "8", "--height", "8", "--spp", "4", "--eye", "0,0,3", "--look-at", "0,0,0", "--fov", "30"]);
    assert!(front.mean.iter().all(|m| m.min_element() > 0.0), "the front must be seen emitting");
    let (back, stats) = render_bvh(&scene, &["--width", "8", "--height", "8", "--spp", "4", "--eye", "0,0,-3", "--look-at", "0,0,0", "--fov", "30"]);
    assert_eq!(stats.non_finite, 0);
    assert!(back.mean.iter().all(|m| *m == glam::Vec3A::ZERO), "the back emits: {:?}", back.mean);
}

/// `--rr-depth` 0, 1 and 8 estimate the same Cornell box (roulette changes only the noise):
/// whole-image and block means agree pairwise.
#[test]
fn roulette_depths_agree_on_the_cornell_box() {
    let scene = scene_path("cornell-box/cornell-box.obj");
    let base = ["--width", "32", "--height", "32", "--spp", "128", "--max-depth", "6"];
    let renders: Vec<(&str, Film)> = [("0", "1"), ("1", "2"), ("8", "3")]
        .into_iter()
        .map(|(rr, seed)| {
            let (film, stats) = render_bvh(&scene, &[&base[..], &["--rr-depth", rr, "--seed", seed]].concat());
            assert_eq!(stats.non_finite, 0);
            (rr, film)
        })
        .collect();
    for i in 0..3 {
        for j in i + 1..3 {
            let (worst, bound) = block_z(&renders[i].1, &renders[j].1, 16, 1e-3);
            let (a, b) = (image_mean(&renders[i].1), image_mean(&renders[j].1));
            let z = (0..3).map(|c| ((a[c].0 - b[c].0) / a[c].1.hypot(b[c].1)).abs()).fold(0.0, f64::max);
            println!("rr-depth {} vs {}: image |z| {z:.2}, worst block |z| {worst:.2} of {bound:.2}", renders[i].0, renders[j].0);
            assert!(z < 4.0 && worst <= bound, "rr-depth {} vs {}: image |z| {z:.2}, block {worst:.2}", renders[i].0, renders[j].0);
        }
    }
}
