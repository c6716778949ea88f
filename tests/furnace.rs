//! White furnace: inside a closed box whose walls all emit Le and reflect with albedo ρ, every
//! pixel's expected value is Le·Σ_{k=0..D} ρ^k, and Le/(1-ρ) for unlimited depth.

use crate::common::{furnace_scene, icosphere, image_mean, render_bvh, temp_dir};
use std::fmt::Write as _;
use std::path::PathBuf;

/// A closed cube [-1,1]³ facing inwards, each face split into a fan around an off-centre point
/// so the triangles' areas differ (power and uniform light selection then differ too).
fn furnace(rho: f32, le: f32, name: &str) -> PathBuf {
    furnace_with(&format!("newmtl wall\nKd {rho} {rho} {rho}\nKe {le} {le} {le}\n"), "", name)
}

/// The furnace with walls of MTL material `wall` (from `mtl`) and `extra` OBJ lines after it.
fn furnace_with(mtl: &str, extra: &str, name: &str) -> PathBuf {
    furnace_scene(&temp_dir(name), mtl, extra, 1.0, 0.0, 0)
}

fn expected(rho: f64, le: f64, depth: Option<u32>) -> f64 {
    match depth {
        Some(d) => le * (0..=d).map(|k| rho.powi(k as i32)).sum::<f64>(),
        None => le / (1.0 - rho),
    }
}

#[test]
fn furnace_converges_to_the_geometric_series() {
    let camera = ["--eye", "0.1,-0.2,0.05", "--look-at", "0.5,0.3,1", "--fov", "100", "--width", "32", "--height", "32"];
    let mut report = String::new();
    let mut worst: f64 = 0.0;
    let mut worst_z: f64 = 0.0;
    for (rho, le) in [(0.3, 1.0), (0.5, 2.0), (0.8, 0.5)] {
        let scene = furnace(rho as f32, le as f32, &format!("rho{rho}"));
        for depth in [Some(0), Some(1), Some(3), Some(8), None] {
            for (strategy, select) in [("mis", "power"), ("mis", "uniform"), ("light", "power"), ("bsdf", "uniform")] {
                let max_depth = depth.unwrap_or(100_000).to_string();
                let mut args = vec!["--spp", "64", "--max-depth", &max_depth, "--strategy", strategy, "--light-select", select];
                args.extend(camera);
                let (film, stats) = render_bvh(&scene, &args);
                assert_eq!(stats.non_finite, 0);
                let want = expected(rho, le, depth);
                for (c, (mean, se)) in image_mean(&film).into_iter().enumerate() {
                    // Without roulette, BSDF sampling is exact per path: allow f32 rounding there.
                    let tolerance = (4.0 * se).max(2e-6 * want);
                    let z = (mean - want) / se.max(1e-12);
                    worst = worst.max(((mean - want) / want).abs());
                    // Only where noise, not f32 rounding, sets the tolerance.
                    if 4.0 * se > 2e-6 * want {
                        worst_z = worst_z.max(z.abs());
                    }
                    writeln!(report, "ρ={rho} Le={le} D={depth:?} {strategy}/{select} c{c}: {mean:.6} vs {want:.6}, z={z:.2}").unwrap();
                    assert!((mean - want).abs() <= tolerance, "{report}");
                }
            }
        }
    }
    println!("{report}worst relative error {worst:.2e}, worst |z| {worst_z:.2}");
}

const CAMERA: [&str; 10] = ["--eye", "0.1,-0.2,-0.9", "--look-at", "0,0,0", "--fov", "60", "--width", "32", "--height", "32"];

fn assert_furnace(scene: &std::path::Path, args: &[&str], want: f64, what: &str) {
    let mut all = args.to_vec();
    all.extend(CAMERA);
    let (film, stats) = render_bvh(scene, &all);
    assert_eq!(stats.non_finite, 0);
    for (c, (mean, se)) in image_mean(&film).into_iter().enumerate() {
        let z = (mean - want) / se;
        println!("{what} c{c}: {mean:.6} vs {want:.6} ± {se:.2e}, z = {z:.2}");
        assert!(z.abs() < 4.0, "{what} c{c}: {mean} vs {want}, z = {z}");
    }
}

#[test]
fn furnace_with_diffuse_plus_mirror_walls_still_sums_the_series() {
    // Half the albedo diffuse, half an ideal mirror: total ρ = 0.6, so Le/(1-ρ) unbounded.
    let (rho, le) = (0.6f64, 1.0f64);
    let mtl = format!("newmtl wall\nillum 3\nKd {0} {0} {0}\nKs {0} {0} {0}\nKe {le} {le} {le}\n", rho / 2.0);
    let scene = furnace_with(&mtl, "", "mixed");
    // Different seeds keep the two estimates independent.
    for (select, seed) in [("power", "1"), ("uniform", "2")] {
        let args = ["--spp", "64", "--max-depth", "100000", "--light-select", select, "--seed", seed];
        assert_furnace(&scene, &args, le / (1.0 - rho), &format!("mixed walls, {select}"));
    }
    let args = ["--spp", "64", "--max-depth", "3"];
    assert_furnace(&scene, &args, le * (1.0 + rho + rho * rho + rho.powi(3)), "mixed walls, depth 3");
}

#[test]
fn a_glass_sphere_is_invisible_in_a_furnace() {
    // Walls that only emit: radiance is Le everywhere, and a lossless dielectric changes no
    // expectation (the η² scalings entering and leaving cancel).
    let (positions, indices) = icosphere(3, 0.5, glam::Vec3A::new(0.05, -0.02, 0.1));
    let base = 30; // the furnace writes 6 faces × 5 vertices first
    let mut extra = String::from("usemtl glass\n");
    for p in &positions {
        extra.push_str(&format!("v {} {} {}\n", p.x, p.y, p.z));
    }
    for t in &indices {
        extra.push_str(&format!("f {} {} {}\n", base + t[0] + 1, base + t[1] + 1, base + t[2] + 1));
    }
    let mtl = "newmtl wall\nKd 0 0 0\nKe 2 2 2\nnewmtl glass\nillum 7\nNi 1.5\n";
    let scene = furnace_with(mtl, &extra, "glass");
    assert_furnace(&scene, &["--spp", "128", "--max-depth", "100000"], 2.0, "glass sphere");
}
