//! Extremes (issue 11 B), on both backends: scale, distance from the origin, re-intersection,
//! grazing rays and bent shading normals, degenerate geometry, extreme materials and lights,
//! roulette and non-finite samples. Each either renders the analytic mean, agrees block by
//! block with a plain render, or (far from the origin) is refused by a warning.

use crate::common::testing::Pcg32;
use fastpt::accel::{self, BackendKind, BuildOptions, Coherence, Hit, Mesh, Ray};
use fastpt::geometry::ErrPoint;
use fastpt::sampling::square_to_uniform_sphere;
use glam::Vec3A;

fn backends() -> Vec<BackendKind> {
    if cfg!(feature = "embree") {
        vec![BackendKind::Bvh, BackendKind::Embree]
    } else {
        vec![BackendKind::Bvh]
    }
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
        if rng.next_u32() & 1 == 0 {
            v
        } else {
            -v
        }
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
        let backend =
            accel::build(kind, &Mesh { positions: positions.to_vec().into(), indices: indices.to_vec().into() }, BuildOptions::default()).unwrap();
        // Aim at a random point inside from a random origin, as a path would arrive.
        let [b1, b2] = rng.next_2d();
        let (b1, b2) = if b1 + b2 > 1.0 { (1.0 - b1, 1.0 - b2) } else { (b1, b2) };
        let target = (1.0 - b1 - b2) * p0 + b1 * p1 + b2 * p2;
        let org = point(&mut rng);
        let mut hit = [Hit::MISS];
        backend.intersect(&[Ray { org, tmin: 0.0, dir: target - org, tmax: f32::INFINITY, origin: Ray::NO_ORIGIN }], &mut hit, Coherence::Incoherent);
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
            rays.push(Ray { org: origins.towards(w), tmin: 0.0, dir: w, tmax: f32::INFINITY, origin: 0 });
            let to = point(&mut rng);
            rays.push(Ray { org: origins.towards(to - p.p), tmin: 0.0, dir: to - p.p, tmax: 1.0, origin: 0 });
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

/// Triangles at every scale from 10^-8 to 10^8, and pbrt-v4's triangles, whose vertices each
/// span those exponents, on both backends: 10^6 rays each, none re-hits.
#[test]
fn rays_leaving_a_triangle_never_re_hit_it() {
    accel::set_flush_denormals();
    for kind in backends() {
        for spread in [false, true] {
            let (rays, rehit) = reintersections(kind, spread);
            println!("{kind:?}, spread {spread}: {rehit} of {rays} rays re-hit the triangle they left");
            // Embree's Möller–Trumbore has no conservative t test as Woop's has: on slivers
            // whose vertices lie orders of magnitude apart its t error passes the origin's
            // error bound (0.7% of these rays), so the backends reject the ray's own triangle.
            assert_eq!(rehit, 0, "{kind:?}, spread {spread}: {rehit} of {rays} rays re-hit the triangle they left");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Renders
// ---------------------------------------------------------------------------------------------

use crate::common::{block_means, block_z, furnace_scene, image_mean, render_with, scene_path, temp_dir, z_bound};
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
    let output = crate::common::fastpt(&argv.iter().map(String::as_str).collect::<Vec<_>>());
    let err = crate::common::stderr(&output);
    let lines: Vec<&str> = err.lines().filter(|l| l.contains("f32 precision")).collect();
    assert!(output.status.success(), "{err}");
    assert_eq!(lines.len(), 1, "{err}");
    assert!(lines[0].starts_with("fastpt: warning: ") && lines[0].contains("cornell-box.obj") && lines[0].contains("from 9.6"), "{err}");
}

/// Camera and light rays grazing a large plane (2·10⁴ wide, the camera 10⁻² above it, looking
/// along it): under a constant environment 1 every pixel lies between the plane's exact
/// radiance ρ and the sky's 1; under a directional light 10⁻⁴ from grazing every pixel is at
/// most the plane's exact ρ/π·E·cos θ. No NaN, no negative value, no gain.
#[test]
fn grazing_rays_stay_finite_and_gain_nothing() {
    let dir = temp_dir("grazing");
    let obj = "mtllib s.mtl\nusemtl plane\nv -1e4 0 -1e4\nv 1e4 0 -1e4\nv 1e4 0 1e4\nv -1e4 0 1e4\nf 1 3 2\nf 1 4 3\n";
    let scene = crate::common::write_scene(&dir, obj, Some("newmtl plane\nKd 0.5 0.5 0.5\n"));
    // 10⁻³ above it is 10⁻⁷ of its size: there the bvh backend's conservative t bound (pbrt-v4's)
    // drops the hits, so camera rays pass through it, as they would in pbrt-v4.
    let cam = camera([0.0, 1e-2, 0.0], [0.0, 1e-2, 1.0], 10.0, 32);
    let cos = 1e-4f64 / (1.0f64 + 1e-8).sqrt();
    for kind in backends() {
        for (light, lo, hi) in [(["--environment", "1,1,1"], 0.5, 1.0), (["--dir-light", "1,-1e-4,0:1,1,1"], 0.0, 0.5 / std::f64::consts::PI * cos)] {
            let (film, stats) = render(kind, &scene, &with(cam.clone(), &[&light[..], &["--spp", "32"]].concat()));
            assert_sane("grazing plane", kind, &film, &stats);
            let bound = z_bound(ALPHA, film.mean.len() * 3);
            let mut worst: f64 = 0.0;
            for (m, v) in film.mean.iter().zip(&film.variance_of_mean) {
                for c in 0..3 {
                    let (m, se) = (m[c] as f64, v[c].sqrt());
                    // f32 rounding of an exact per-sample value allows 1e-6 of it.
                    let excess = (m - hi * (1.0 + 1e-6)).max(lo * (1.0 - 1e-6) - m).max(0.0);
                    worst = worst.max(if excess == 0.0 { 0.0 } else { excess / se });
                }
            }
            let (mean, _) = image_mean(&film)[0];
            let result = format!("{}: mean {mean:.4e}, all pixels in [{lo:.3e}, {hi:.3e}] (worst excess {worst:.2} SE of {bound:.2})", light[0]);
            row("grazing plane", kind, &result);
            assert!(worst <= bound, "{kind:?}: {result}");
        }
    }
}

/// The furnace's walls with `vn` normals bent up to ~70° from the geometric ones, at random:
/// the mean stays ≤ Le/(1−ρ) (within error), finite and non-negative.
#[test]
fn bent_shading_normals_gain_no_energy() {
    let dir = temp_dir("bent");
    let scene = furnace_scene(&dir, &walls(0.5, 1.0), "", 1.0, 0.0, 0);
    let text = std::fs::read_to_string(&scene).unwrap();
    let mut rng = Pcg32::new(5);
    let inward = [Vec3A::X, -Vec3A::X, Vec3A::Y, -Vec3A::Y, Vec3A::Z, -Vec3A::Z];
    let (mut obj, mut vertices) = (String::new(), 0);
    for line in text.lines() {
        if line.starts_with("v ") {
            let n = inward[vertices / 5] + 2.5 * square_to_uniform_sphere(rng.next_2d());
            obj += &format!("{line}\nvn {} {} {}\n", n.x, n.y, n.z);
            vertices += 1;
        } else if let Some(face) = line.strip_prefix("f ") {
            let ids: Vec<&str> = face.split_whitespace().collect();
            obj += &format!("f {0}//{0} {1}//{1} {2}//{2}\n", ids[0], ids[1], ids[2]);
        } else {
            obj += &format!("{line}\n");
        }
    }
    std::fs::write(&scene, obj).unwrap();
    let cam = camera([0.1, -0.2, -0.9], [0.0, 0.0, 0.0], 60.0, 32);
    for kind in backends() {
        let (film, stats) = render(kind, &scene, &with(cam.clone(), &["--spp", "64", "--max-depth", "100000"]));
        assert_sane("bent normals", kind, &film, &stats);
        let bound = z_bound(ALPHA, 3);
        let result: Vec<String> = image_mean(&film)
            .iter()
            .map(|(mean, se)| {
                let z = (mean - 2.0) / se;
                assert!(z <= bound, "{kind:?}: bent normals gain energy: {mean} ± {se} over 2 (z = {z:.2})");
                format!("{mean:.4} ± {se:.1e}")
            })
            .collect();
        row("furnace, bent shading normals", kind, &format!("mean {} ≤ 2", result.join(", ")));
    }
}

/// Zero-area triangles, slivers of aspect ratio 10⁷ and a duplicate of every triangle
/// (coplanar, z-fighting): the furnace keeps its analytic mean, and the Cornell box renders
/// as without them.
#[test]
fn degenerate_geometry_changes_nothing() {
    let base = 30; // the furnace's and, below, the Cornell box's vertices come first
    let degenerate = |first: usize, duplicates: &str| {
        let mut extra = String::from("usemtl wall\n");
        // Collinear, and with a repeated vertex.
        extra += "v 0 0 0\nv 0.25 0.25 0.25\nv 0.5 0.5 0.5\nv 0.1 0.2 0.3\n";
        extra += &format!("f {} {} {}\nf {} {} {}\n", first + 1, first + 2, first + 3, first + 4, first + 4, first + 1);
        // Slivers: 1 long, 10⁻⁷ wide, in the middle of the box.
        extra += "v -0.5 0.01 0\nv 0.5 0.01 0\nv 0 0.0100001 0\nv 0 -0.5 0.2\nv 0 0.5 0.2\nv 1e-7 0 0.2\n";
        extra += &format!("f {} {} {}\nf {} {} {}\n", first + 5, first + 6, first + 7, first + 8, first + 9, first + 10);
        extra + duplicates
    };
    for kind in backends() {
        let text = std::fs::read_to_string(furnace_scene(&temp_dir("degenerate-plain"), "", "", 1.0, 0.0, 0)).unwrap();
        let faces: String = text.lines().filter(|l| l.starts_with("f ")).map(|l| format!("{l}\n")).collect();
        let (scene, cam) = furnace(&format!("degenerate-furnace-{kind:?}"), &walls(0.5, 1.0), &degenerate(base, &faces), 1.0, 0.0, 0);
        let (film, stats) = render(kind, &scene, &with(cam, &["--spp", "32", "--max-depth", "100000"]));
        assert_blocks_equal("furnace + zero-area, slivers, duplicates", kind, &film, &stats, 2.0, 0.0);

        let (scene, flags) = cornell(&format!("degenerate-cornell-base-{kind:?}"), "", 1.0, 0.0);
        let (plain, _) = render(kind, &scene, &with(flags, &["--seed", "1"]));
        let text = std::fs::read_to_string(&scene).unwrap();
        let vertices = text.lines().filter(|l| l.starts_with("v ")).count();
        // The Cornell box is 555 across: the same shapes, scaled up around its centre.
        let faces: String = text.lines().filter(|l| l.starts_with("f ") || l.starts_with("usemtl")).map(|l| format!("{l}\n")).collect();
        let extra: String = degenerate(vertices, &faces)
            .lines()
            .map(|l| match l.strip_prefix("v ") {
                Some(p) => {
                    let p: Vec<f64> = p.split_whitespace().map(|w| w.parse().unwrap()).collect();
                    format!("v {} {} {}\n", 278.0 + 500.0 * p[0], 274.0 + 500.0 * p[1], 280.0 + 500.0 * p[2])
                }
                None => format!("{}\n", l.replace("usemtl wall", "usemtl white")),
            })
            .collect();
        let (scene, flags) = cornell(&format!("degenerate-cornell-{kind:?}"), &extra, 1.0, 0.0);
        let (film, stats) = render(kind, &scene, &with(flags, &["--seed", "2"]));
        assert_blocks_agree("Cornell box + zero-area, slivers, duplicates", kind, &plain, &film, &stats);
    }
}

/// Extreme materials and lights in the furnace (Le 1 walls, unlimited depth, roulette from
/// the third vertex): the analytic mean where one exists, else finite and within the bound.
#[test]
fn extreme_materials_and_lights() {
    let glass_sphere = |ior: f64| {
        let (positions, indices) = crate::common::icosphere(2, 0.5, Vec3A::new(0.05, -0.02, 0.1));
        let mut extra = String::from("usemtl glass\n");
        for p in &positions {
            extra += &format!("v {} {} {}\n", p.x, p.y, p.z);
        }
        for t in &indices {
            extra += &format!("f {} {} {}\n", 31 + t[0], 31 + t[1], 31 + t[2]);
        }
        (extra, format!("newmtl wall\nKd 0 0 0\nKe 2 2 2\nnewmtl glass\nillum 7\nNi {ior}\n"))
    };
    let unlimited = ["--spp", "32", "--max-depth", "100000"];
    for kind in backends() {
        let mut cases: Vec<(String, String, String, u32, Option<f64>, f64)> = Vec::new();
        // Phong walls Ks 0.5: Ns 0, 1 and 10⁴ lose some energy where the lobe dips below the
        // horizon, so at most 2; Ns 10⁶ is an ideal mirror, exactly 2.
        for (ns, exact) in [("0", false), ("1", false), ("1e4", false), ("1e6", true)] {
            let mtl = format!("newmtl wall\nKd 0 0 0\nKs 0.5 0.5 0.5\nNs {ns}\nKe 1 1 1\n");
            cases.push((format!("Phong Ns {ns}"), mtl, String::new(), 0, exact.then_some(2.0), 2.0));
        }
        for ior in [1.0, 1.0001, 4.0] {
            let (extra, mtl) = glass_sphere(ior);
            cases.push((format!("glass sphere IOR {ior}"), mtl, extra, 0, Some(2.0), 2.0));
        }
        cases.push(("albedo 0".into(), walls(0.0, 1.0), String::new(), 0, Some(1.0), 1.0));
        for rho in ["1", "0.9999999"] {
            cases.push((format!("albedo {rho}"), walls(rho.parse().unwrap(), 1.0), String::new(), 0, None, f64::INFINITY));
        }
        for le in [1e-30, 1e30] {
            cases.push((format!("emission {le:e}"), walls(0.5, le), String::new(), 0, Some(2.0 * le), 2.0 * le));
        }
        cases.push(("10⁴ emitting triangles".into(), walls(0.5, 1.0), String::new(), 29, Some(2.0), 2.0));
        for (case, mtl, extra, grid, exact, most) in cases {
            let (scene, cam) = furnace(&format!("materials-{case}-{kind:?}"), &mtl, &extra, 1.0, 0.0, grid);
            let (film, stats) = render(kind, &scene, &with(cam, &unlimited));
            match exact {
                // f32 rounding of exact paths (mirrors, albedo 0) allows 1e-6.
                Some(want) => assert_blocks_equal(&case, kind, &film, &stats, want, 1e-6),
                None => {
                    assert_sane(&case, kind, &film, &stats);
                    let (mean, se) = image_mean(&film)[0];
                    row(&case, kind, &format!("finite: mean {mean:.4e} ± {se:.1e}"));
                }
            }
            if exact.is_none() && most.is_finite() {
                for (c, (mean, se)) in image_mean(&film).into_iter().enumerate() {
                    assert!((mean - most) / se <= z_bound(ALPHA, 3), "{case} ({kind:?}) c{c}: {mean} ± {se} over {most}");
                }
            }
        }
    }
}

/// A light of area 10⁻¹² over a diffuse floor renders as one of area 10⁻⁶ with 10⁶ times its
/// radiance (the same power; the two differ by O(10⁻⁶) at distance 1).
#[test]
fn a_light_of_area_1e_12_renders_as_a_larger_one_of_equal_power() {
    for kind in backends() {
        let mut films = Vec::new();
        for (side, le) in [(1e-3, 1.0), (1e-6, 1e6)] {
            let dir = temp_dir(&format!("tiny-light-{side}-{kind:?}"));
            // The floor, and a right triangle of legs √2·side (area side²) facing down, its
            // centroid at (0, 1, 0).
            let (a, b) = (-side * 2f64.sqrt() / 3.0, side * 2f64.sqrt() * 2.0 / 3.0);
            let obj = format!(
                "mtllib s.mtl\nusemtl floor\nv -2 0 -2\nv 2 0 -2\nv 2 0 2\nv -2 0 2\nf 1 3 2\nf 1 4 3\nusemtl light\nv {a} 1 {a}\nv {b} 1 {a}\nv {a} 1 {b}\nf 5 6 7\n"
            );
            let mtl = format!("newmtl floor\nKd 0.5 0.5 0.5\nnewmtl light\nKd 0 0 0\nKe {le} {le} {le}\n");
            let scene = crate::common::write_scene(&dir, &obj, Some(&mtl));
            let flags = with(camera([0.0, 2.0, -3.0], [0.0, 0.0, 0.0], 50.0, 32), &["--spp", "64", "--seed", &films.len().to_string()]);
            let (film, stats) = render(kind, &scene, &flags);
            assert_sane("light of area 1e-12", kind, &film, &stats);
            films.push((film, stats));
        }
        assert_blocks_agree("light of area 1e-12 vs 1e-6", kind, &films[0].0, &films[1].0, &films[1].1);
    }
}

/// Roulette from the first vertex (`--rr-depth 0`) with throughputs near 0 and near 1 keeps
/// the furnace's mean; so do depths 1 and 8.
#[test]
fn roulette_keeps_the_furnace_unbiased() {
    for kind in backends() {
        for (rho, rr) in [(0.01, "0"), (0.9, "0"), (0.9, "1"), (0.9, "8")] {
            let case = format!("roulette: ρ {rho}, rr-depth {rr}");
            let (scene, cam) = furnace(&format!("roulette-{rho}-{rr}-{kind:?}"), &walls(rho, 1.0), "", 1.0, 0.0, 0);
            let (film, stats) = render(kind, &scene, &with(cam, &["--spp", "32", "--max-depth", "100000", "--rr-depth", rr]));
            assert_blocks_equal(&case, kind, &film, &stats, 1.0 / (1.0 - rho), 0.0);
        }
    }
}

/// One input made to produce non-finite samples on purpose: walls emitting 5·10³⁷ and
/// reflecting 0.9, so the sum of a path that survives some bounces passes f32's largest,
/// 3.4·10³⁸. The summary counts those
/// samples, the image holds them as zero, and every pixel stays finite.
#[test]
fn non_finite_samples_are_counted_and_zeroed() {
    for kind in backends() {
        let (scene, cam) = furnace(&format!("overflow-{kind:?}"), &walls(0.9, 5e37), "", 1.0, 0.0, 0);
        let (film, stats) = render(kind, &scene, &with(cam, &["--spp", "8", "--max-depth", "100000", "--light-select", "uniform"]));
        let finite = film.mean.iter().all(|m| m.is_finite());
        row(
            "non-finite samples (walls emit 5e37)",
            kind,
            &format!("{} of {} samples non-finite, every pixel finite: {finite}", stats.non_finite, stats.samples),
        );
        assert!(stats.non_finite > 0, "{kind:?}: the overflow produced no non-finite sample");
        assert!(stats.non_finite < stats.samples, "{kind:?}: every sample non-finite");
        assert!(finite, "{kind:?}: a non-finite pixel");
    }
}
