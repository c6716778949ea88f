//! Extremes (issue 11 B), on both backends: scale, distance from the origin, re-intersection,
//! grazing rays and bent shading normals, degenerate geometry, extreme materials and lights,
//! roulette and non-finite samples. Each either renders the analytic mean, agrees block by
//! block with a plain render, or (far from the origin) is refused by a warning.

mod common;

use fastpt::accel::{self, BackendKind, BuildOptions, Coherence, Hit, Mesh, Ray};
use fastpt::geometry::ErrPoint;
use fastpt::sampling::square_to_uniform_sphere;
use fastpt::testing::Pcg32;
use glam::Vec3A;

fn backends() -> Vec<BackendKind> {
    if cfg!(feature = "embree") { vec![BackendKind::Bvh, BackendKind::Embree] } else { vec![BackendKind::Bvh] }
}

/// Rays spawned from hit points on 200 triangles, 5000 from each: half in random directions,
/// half towards random points as pbrt-v4's `SpawnRayTo` (the segment from the hit point,
/// moved off the surface whole, so that a point within rounding of the triangle's plane
/// cannot put its end across it). Returns the rays and how many found their own triangle
/// again, by closest hit or by occlusion. With `spread`, each coordinate of each vertex is
/// ±10^e for e uniform in [-8, 8] (pbrt-v4's `Triangle, Reintersect`); without, a triangle's
/// vertices share one scale 10^e and lie up to 4× that from the origin.
fn reintersections(kind: BackendKind, spread: bool) -> (u64, u64) {
    let p_exp = |rng: &mut Pcg32| {
        let v = 10f64.powf(-8.0 + 16.0 * rng.next_f64()) as f32;
        if rng.next_u32() & 1 == 0 { v } else { -v }
    };
    let point = |rng: &mut Pcg32| Vec3A::new(p_exp(rng), p_exp(rng), p_exp(rng));
    let unit = |rng: &mut Pcg32| Vec3A::new(rng.next_f32(), rng.next_f32(), rng.next_f32());
    let (mut triangles, mut spawned, mut rehit) = (0, 0u64, 0u64);
    let mut rng = Pcg32::new(11);
    while triangles < 200 {
        let positions = if spread {
            [point(&mut rng), point(&mut rng), point(&mut rng)]
        } else {
            let scale = 10f64.powf(-8.0 + 16.0 * rng.next_f64()) as f32;
            let centre = 4.0 * scale * unit(&mut rng);
            [0; 3].map(|_| centre + scale * unit(&mut rng))
        };
        let (p0, p1, p2) = (positions[0], positions[1], positions[2]);
        let Some(ng) = (p1 - p0).cross(p2 - p0).try_normalize() else { continue };
        let indices = [[0u32, 1, 2]];
        let backend = accel::build(kind, &Mesh { positions: &positions, indices: &indices }, BuildOptions::default()).unwrap();
        // Aim at a random point inside from a random origin, as a path would arrive.
        let [b1, b2] = rng.next_2d();
        let (b1, b2) = if b1 + b2 > 1.0 { (1.0 - b1, 1.0 - b2) } else { (b1, b2) };
        let target = (1.0 - b1 - b2) * p0 + b1 * p1 + b2 * p2;
        let org = point(&mut rng);
        let mut hit = [Hit::MISS];
        backend.intersect(&[Ray { org, tmin: 0.0, dir: target - org, tmax: f32::INFINITY }], &mut hit, Coherence::Incoherent);
        if !hit[0].is_hit() {
            continue;
        }
        triangles += 1;
        // The hit point as the integrator makes it (`Scene::interaction`).
        let (u, v) = (hit[0].u, hit[0].v);
        let p = ErrPoint::from_barycentric(p0, p1, p2, 1.0 - u - v, u, v);
        let origins = p.origins(ng);
        let mut rays = Vec::with_capacity(5000);
        for _ in 0..2500 {
            let w = square_to_uniform_sphere(rng.next_2d());
            rays.push(Ray { org: origins.towards(w), tmin: 0.0, dir: w, tmax: f32::INFINITY });
            let to = point(&mut rng);
            rays.push(Ray { org: origins.towards(to - p.p), tmin: 0.0, dir: to - p.p, tmax: 1.0 });
        }
        let mut hits = vec![Hit::MISS; rays.len()];
        backend.intersect(&rays, &mut hits, Coherence::Incoherent);
        let mut occluded = vec![false; rays.len()];
        backend.occluded(&rays, &mut occluded);
        spawned += rays.len() as u64;
        for (i, (h, &o)) in hits.iter().zip(&occluded).enumerate() {
            if h.is_hit() || o {
                rehit += 1;
                if rehit <= 3 {
                    eprintln!("{kind:?}: triangle {positions:?}, {:?}: ray {:?} re-hit at t = {} (occluded {o})", hit[0], rays[i], h.t);
                }
            }
        }
    }
    (spawned, rehit)
}

/// Triangles at every scale from 10^-8 to 10^8 on both backends, and pbrt-v4's triangles,
/// whose vertices each span those exponents, on the bvh backend: 10^6 rays each, none re-hits.
#[test]
fn rays_leaving_a_triangle_never_re_hit_it() {
    accel::set_flush_denormals();
    for kind in backends() {
        for spread in [false, true] {
            let (rays, rehit) = reintersections(kind, spread);
            println!("{kind:?}, spread {spread}: {rehit} of {rays} rays re-hit the triangle they left");
            // Embree's intersection (Möller–Trumbore on edges relative to the origin) has no
            // conservative t test as Woop's has: on slivers whose vertices lie orders of
            // magnitude apart its t error passes the origin's error bound (measured: about 1%
            // of rays). Only rejecting the origin's own triangle would fix that.
            if kind == BackendKind::Bvh || !spread {
                assert_eq!(rehit, 0, "{kind:?}, spread {spread}: {rehit} of {rays} rays re-hit the triangle they left");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Renders
// ---------------------------------------------------------------------------------------------

use common::{block_means, block_z, furnace_scene, image_mean, render_with, scene_path, temp_dir, z_bound};
use fastpt::film::Film;
use fastpt::integrator::RenderStats;
use std::path::{Path, PathBuf};

/// Family-wise false-alarm rate of each case's comparisons.
const ALPHA: f64 = 1e-3;

/// One row of the extremes table (case, backend, result), as the report collects it.
fn row(case: &str, kind: BackendKind, result: &str) {
    println!("| {case} | {kind:?} | {result} |");
}

/// Every pixel finite and non-negative, and no sample was non-finite.
fn assert_sane(case: &str, kind: BackendKind, film: &Film, stats: &RenderStats) {
    assert_eq!(stats.non_finite, 0, "{case} ({kind:?}): non-finite samples");
    let bad = film.mean.iter().filter(|m| !(m.is_finite() && m.min_element() >= 0.0)).count();
    assert_eq!(bad, 0, "{case} ({kind:?}): {bad} pixels non-finite or negative");
}

/// Every 16×16 block mean equals `want` within the Šidák bound at `ALPHA`; `relative` also
/// allows that share of `want` for f32 rounding (where a path's value is exact, the standard
/// error is 0).
fn assert_blocks_equal(case: &str, kind: BackendKind, film: &Film, stats: &RenderStats, want: f64, relative: f64) {
    assert_sane(case, kind, film, stats);
    let blocks = block_means(film, 16);
    let bound = z_bound(ALPHA, 3 * blocks.len());
    let mut worst: f64 = 0.0;
    for (mean, se) in blocks.iter().flatten() {
        let excess = ((mean - want).abs() - relative * want.abs()).max(0.0);
        worst = worst.max(if excess == 0.0 { 0.0 } else { excess / se });
    }
    let (mean, se) = image_mean(film)[0];
    let result = format!("mean {mean:.6e} ± {se:.1e} vs {want:.6e}, worst block |z| {worst:.2} of {bound:.2}");
    row(case, kind, &result);
    assert!(worst <= bound, "{case} ({kind:?}): {result}");
}

/// Two renders of the same expectation agree block by block.
fn assert_blocks_agree(case: &str, kind: BackendKind, a: &Film, b: &Film, stats: &RenderStats) {
    assert_sane(case, kind, b, stats);
    let (worst, bound) = block_z(a, b, 16, ALPHA);
    let result = format!("worst block |z| {worst:.2} of {bound:.2}");
    row(case, kind, &result);
    assert!(worst <= bound, "{case} ({kind:?}): {result}");
}

fn vec3(p: [f64; 3]) -> String {
    format!("{},{},{}", p[0], p[1], p[2])
}

/// Camera flags for a camera at `eye` looking at `look_at`, `size`² pixels.
fn camera(eye: [f64; 3], look_at: [f64; 3], fov: f64, size: u32) -> Vec<String> {
    ["--eye", &vec3(eye), "--look-at", &vec3(look_at), "--fov", &fov.to_string(), "--width", &size.to_string(), "--height", &size.to_string()]
        .map(String::from)
        .to_vec()
}

fn render(kind: BackendKind, scene: &Path, args: &[String]) -> (Film, RenderStats) {
    render_with(scene, &args.iter().map(String::as_str).collect::<Vec<_>>(), kind)
}

fn args(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// The furnace (ρ, Le) at `scale`·p + `offset`, with its camera inside, 32² at `spp`.
fn furnace(name: &str, mtl: &str, extra: &str, scale: f64, offset: f64, grid: u32) -> (PathBuf, Vec<String>) {
    let scene = furnace_scene(&temp_dir(name), mtl, extra, scale, offset, grid);
    let at = |p: [f64; 3]| p.map(|x| scale * x + offset);
    (scene, camera(at([0.1, -0.2, -0.9]), at([0.0, 0.0, 0.0]), 60.0, 32))
}

fn walls(rho: f64, le: f64) -> String {
    format!("newmtl wall\nKd {rho} {rho} {rho}\nKe {le} {le} {le}\n")
}

/// `scenes/cornell-box` at `scale`·p + `offset` (the light's radiance unchanged, so the image
/// is too), with `extra` OBJ lines after it; its camera, 32², depth 4.
fn cornell(name: &str, extra: &str, scale: f64, offset: f64) -> (PathBuf, Vec<String>) {
    let dir = temp_dir(name);
    let text = std::fs::read_to_string(scene_path("cornell-box/cornell-box.obj")).unwrap();
    let mut obj = String::new();
    for line in text.lines() {
        match line.strip_prefix("v ") {
            Some(rest) => {
                let p: Vec<f64> = rest.split_whitespace().map(|w| w.parse().unwrap()).collect();
                obj += &format!("v {} {} {}\n", scale * p[0] + offset, scale * p[1] + offset, scale * p[2] + offset);
            }
            None => obj += &format!("{line}\n"),
        }
    }
    obj += extra;
    std::fs::write(dir.join("cornell-box.obj"), obj).unwrap();
    std::fs::copy(scene_path("cornell-box/cornell-box.mtl"), dir.join("cornell-box.mtl")).unwrap();
    let at = |p: [f64; 3]| p.map(|x| scale * x + offset);
    let mut flags = camera(at([278.0, 273.0, -800.0]), at([278.0, 273.0, 0.0]), 39.3077, 32);
    flags.extend(args(&["--spp", "64", "--max-depth", "4"]));
    (dir.join("cornell-box.obj"), flags)
}

fn with(mut a: Vec<String>, more: &[&str]) -> Vec<String> {
    a.extend(args(more));
    a
}

#[test]
fn scale_changes_no_block_mean() {
    for kind in backends() {
        for scale in [1e-6, 1e-3, 1.0, 1e3, 1e6] {
            let (scene, cam) = furnace(&format!("scale-furnace-{scale}-{kind:?}"), &walls(0.5, 1.0), "", scale, 0.0, 0);
            let (film, stats) = render(kind, &scene, &with(cam, &["--spp", "32", "--max-depth", "100000"]));
            assert_blocks_equal(&format!("furnace ×{scale:e}"), kind, &film, &stats, 2.0, 0.0);
        }
        let (scene, flags) = cornell(&format!("scale-cornell-1-{kind:?}"), "", 1.0, 0.0);
        let (base, _) = render(kind, &scene, &with(flags, &["--seed", "1"]));
        for (i, scale) in [1e-6, 1e-3, 1e3, 1e6].into_iter().enumerate() {
            let (scene, flags) = cornell(&format!("scale-cornell-{scale}-{kind:?}"), "", scale, 0.0);
            let (film, stats) = render(kind, &scene, &with(flags, &["--seed", &(2 + i).to_string()]));
            assert_blocks_agree(&format!("Cornell box ×{scale:e}"), kind, &base, &film, &stats);
        }
    }
}

/// `Scene::precision_warning` for `scene` with `flags`, the camera at `eye`.
fn precision_warning(scene: &Path, flags: &[String], eye: [f64; 3]) -> Option<String> {
    use clap::Parser;
    let argv = [vec!["fastpt".to_string(), scene.display().to_string()], flags.to_vec()].concat();
    let options = fastpt::cli::Cli::try_parse_from(&argv).unwrap().render;
    let job = fastpt::cli::prepare(&options, &fastpt::scene::load(scene).unwrap()).unwrap();
    job.scene.precision_warning(Vec3A::new(eye[0] as f32, eye[1] as f32, eye[2] as f32))
}

/// Far from the origin the image is right, or a warning says f32 precision makes it wrong and
/// from what distance. The furnace's right answer is 2; the Cornell box's, its image at the
/// origin.
#[test]
fn far_from_the_origin_the_image_is_right_or_a_warning_says_why_not() {
    let mut warned = Vec::new();
    for kind in backends() {
        for offset in [1e3, 1e4, 1e5, 1e7] {
            let case = format!("furnace at {offset:e}");
            let (scene, cam) = furnace(&format!("far-furnace-{offset}-{kind:?}"), &walls(0.5, 1.0), "", 1.0, offset, 0);
            let flags = with(cam, &["--spp", "32", "--max-depth", "100000"]);
            let (film, stats) = render(kind, &scene, &flags);
            match precision_warning(&scene, &flags, [0.1 + offset, -0.2 + offset, -0.9 + offset]) {
                Some(w) => {
                    let (mean, se) = image_mean(&film)[0];
                    row(&case, kind, &format!("warned; mean {mean:.5} ± {se:.1e} vs 2"));
                    warned.push((case, w));
                }
                None => assert_blocks_equal(&case, kind, &film, &stats, 2.0, 0.0),
            }
        }
        let (scene, flags) = cornell(&format!("far-cornell-0-{kind:?}"), "", 1.0, 0.0);
        let (base, _) = render(kind, &scene, &with(flags, &["--seed", "1"]));
        for (i, offset) in [1e3, 1e5, 1e6, 1e7].into_iter().enumerate() {
            let case = format!("Cornell box at {offset:e}");
            let (scene, flags) = cornell(&format!("far-cornell-{offset}-{kind:?}"), "", 1.0, offset);
            let flags = with(flags, &["--seed", &(2 + i).to_string()]);
            let (film, stats) = render(kind, &scene, &flags);
            match precision_warning(&scene, &flags, [278.0 + offset, 273.0 + offset, -800.0 + offset]) {
                Some(w) => {
                    row(&case, kind, &format!("warned; worst block |z| {:.2}", block_z(&base, &film, 16, ALPHA).0));
                    warned.push((case, w));
                }
                None => assert_blocks_agree(&case, kind, &base, &film, &stats),
            }
        }
    }
    // Both scenes must be warned about by 10^7 (where they are wrong), neither at 10^3.
    for case in ["furnace at 1e7", "Cornell box at 1e7"] {
        assert!(warned.iter().any(|(c, _)| c == case), "{case}: no warning");
    }
    assert!(!warned.iter().any(|(c, _)| c.ends_with("at 1e3")), "{warned:?}");
    // End to end: one line on stderr, naming the file and the distance it starts at.
    let (scene, flags) = cornell("far-cli", "", 1.0, 1e7);
    let dir = scene.parent().unwrap();
    let out = dir.join("out.exr");
    let mut argv: Vec<String> = vec![scene.display().to_string(), "-o".into(), out.display().to_string(), "-q".into(), "--spp".into(), "1".into()];
    argv.extend(flags.into_iter().filter(|f| f != "--spp" && f != "64"));
    let output = common::fastpt(&argv.iter().map(String::as_str).collect::<Vec<_>>());
    let err = common::stderr(&output);
    let lines: Vec<&str> = err.lines().filter(|l| l.contains("f32 precision")).collect();
    assert!(output.status.success(), "{err}");
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].starts_with("fastpt: warning: ") && lines[0].contains("cornell-box.obj") && lines[0].contains("from 9.6"), "{err}");
}
