//! Shared set-up for end-to-end tests: render a scene through the same path as the CLI.
#![allow(dead_code)]

use clap::Parser;
use fastpt::accel::{self, BackendKind, BuildOptions};
use fastpt::cli::{prepare, Cli};
use fastpt::film::Film;
use fastpt::integrator::{render, RenderStats};
use glam::Vec3A;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The statistical test helpers, compiled from the crate's source into this test binary, so
/// that the crate needs no feature (and no dev-dependency on itself) to lend them. Their own
/// unit tests run here too, against this copy; they take half a second.
#[path = "../../src/testing.rs"]
pub mod testing;

pub fn scene_path(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(rel)
}

/// Renders `scene` with command-line style `args` on `backend`.
pub fn render_with(scene: &Path, args: &[&str], backend: BackendKind) -> (Film, RenderStats) {
    let mut argv = vec!["fastpt".to_string(), scene.display().to_string()];
    argv.extend(args.iter().map(|s| s.to_string()));
    let options = Cli::try_parse_from(&argv).expect("valid test arguments").render;
    let desc = fastpt::scene::load(scene).expect("test scene loads");
    let job = prepare(&options, &desc).expect("test scene compiles");
    let backend = accel::build(backend, &job.scene.mesh(), BuildOptions::default()).expect("backend builds");
    render(&job.scene, &job.camera, backend.as_ref(), &job.settings, &|_| {}).expect("render runs")
}

pub fn render_bvh(scene: &Path, args: &[&str]) -> (Film, RenderStats) {
    render_with(scene, args, BackendKind::Bvh)
}

/// Image mean per channel with its standard error, from the per-pixel variances of the mean
/// (pixels are independent, so the variance of their average is Σ var / N²).
pub fn image_mean(film: &Film) -> [(f64, f64); 3] {
    let n = film.mean.len() as f64;
    let mut out = [(0.0, 0.0); 3];
    for (c, o) in out.iter_mut().enumerate() {
        let mean = film.mean.iter().map(|m| m[c] as f64).sum::<f64>() / n;
        let var = film.variance_of_mean.iter().map(|v| v[c]).sum::<f64>() / (n * n);
        *o = (mean, var.sqrt());
    }
    out
}

/// Runs the binary; without a backtrace, so a panic shows as its one "panicked" line.
/// Runs the binary with `args`. Its default scene cache is under the target directory, not the
/// user's: a test's large OBJ, in a fresh temporary folder each run, left an entry in
/// `~/.cache/fastpt` every time.
pub fn fastpt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fastpt"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .env("XDG_CACHE_HOME", env!("CARGO_TARGET_TMPDIR"))
        .output()
        .expect("the binary runs")
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Exit code 2, one stderr line containing each of `needles` and no panic, and neither the
/// `output` file nor a temporary file beside it.
pub fn assert_rejected(args: &[&str], output: &Path, needles: &[&str]) {
    let out = fastpt(args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.lines().count(), 1, "{args:?}: one line, got {err:?}");
    assert!(err.starts_with("fastpt: error: "), "{err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    for needle in needles {
        assert!(err.contains(needle), "{args:?}: {err:?} should mention {needle:?}");
    }
    assert!(!output.exists(), "{args:?} left {}", output.display());
    let dir = output.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().ends_with(".tmp")).collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

/// A scene `s.obj` in `dir` with the given OBJ and MTL (`s.mtl`) texts.
pub fn write_scene(dir: &Path, obj: &str, mtl: Option<&str>) -> PathBuf {
    std::fs::write(dir.join("s.obj"), obj).unwrap();
    if let Some(mtl) = mtl {
        std::fs::write(dir.join("s.mtl"), mtl).unwrap();
    }
    dir.join("s.obj")
}

pub const TRIANGLE: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";

/// A scratch directory unique to one test, emptied first. It lives in Cargo's scratch folder
/// for tests (`target/tmp`), under a name without the process id, so that each run reuses the
/// last run's folders instead of leaving new ones in the system's temp folder. The name starts
/// with the calling file's, since every file's tests run side by side in one binary.
#[track_caller]
pub fn temp_dir(name: &str) -> PathBuf {
    let file = Path::new(std::panic::Location::caller().file()).file_stem().and_then(|s| s.to_str()).unwrap_or("test");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fastpt-test-{file}-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// An icosphere: the icosahedron with each face split `levels` times, vertices on the sphere.
pub fn icosphere(levels: u32, radius: f32, centre: Vec3A) -> (Vec<Vec3A>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut positions: Vec<Vec3A> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3A::new(x, y, z).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut midpoints: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, positions: &mut Vec<Vec3A>| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                positions.push((positions[a as usize] + positions[b as usize]).normalize());
                positions.len() as u32 - 1
            })
        };
        faces = faces
            .iter()
            .flat_map(|&[a, b, c]| {
                let (ab, bc, ca) = (midpoint(a, b, &mut positions), midpoint(b, c, &mut positions), midpoint(c, a, &mut positions));
                [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
            })
            .collect();
    }
    (positions.iter().map(|p| centre + radius * *p).collect(), faces)
}

/// A Mitsuba reference from tests/data (scripts/mitsuba-reference): mean and standard error.
pub struct Reference {
    pub width: usize,
    pub mean: Vec<Vec3A>,
    pub stderr: Vec<Vec3A>,
}

pub fn reference(name: &str) -> Reference {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name);
    let (width, _, mean) = fastpt::film::read_exr_rgb(&path, "").unwrap();
    let (_, _, stderr) = fastpt::film::read_exr_rgb(&path, "stderr").unwrap();
    Reference { width: width as usize, mean, stderr }
}

impl Reference {
    /// The reference at half the resolution: with a box filter a pixel is the mean of the four
    /// it covers.
    pub fn halved(&self) -> Reference {
        let (w, h) = (self.width / 2, self.mean.len() / self.width / 2);
        let (mut mean, mut stderr) = (Vec::new(), Vec::new());
        for y in 0..h {
            for x in 0..w {
                let quad = [
                    (2 * y) * self.width + 2 * x,
                    (2 * y) * self.width + 2 * x + 1,
                    (2 * y + 1) * self.width + 2 * x,
                    (2 * y + 1) * self.width + 2 * x + 1,
                ];
                mean.push(quad.iter().map(|&i| self.mean[i]).sum::<Vec3A>() / 4.0);
                stderr.push(quad.iter().map(|&i| self.stderr[i] * self.stderr[i]).sum::<Vec3A>().powf(0.5) / 4.0);
            }
        }
        Reference { width: w, mean, stderr }
    }
}

/// Means of `block`×`block` pixel blocks (row-major over the image), each per channel with its
/// standard error from the per-pixel variances of the mean.
pub fn block_means(film: &Film, block: u32) -> Vec<[(f64, f64); 3]> {
    let (w, h) = (film.width, film.height);
    let mut out = Vec::new();
    for by in (0..h).step_by(block as usize) {
        for bx in (0..w).step_by(block as usize) {
            let pixels: Vec<usize> = (by..(by + block).min(h)).flat_map(|y| (bx..(bx + block).min(w)).map(move |x| (y * w + x) as usize)).collect();
            let n = pixels.len() as f64;
            out.push([0, 1, 2].map(|c| {
                let mean = pixels.iter().map(|&i| film.mean[i][c] as f64).sum::<f64>() / n;
                let var = pixels.iter().map(|&i| film.variance_of_mean[i][c]).sum::<f64>() / (n * n);
                (mean, var.sqrt())
            }));
        }
    }
    out
}

/// The largest |z| of the block means of two independent renders (different seeds), and the
/// Šidák-corrected |z| bound for family-wise level `alpha` over all blocks and channels.
pub fn block_z(a: &Film, b: &Film, block: u32, alpha: f64) -> (f64, f64) {
    let (ma, mb) = (block_means(a, block), block_means(b, block));
    let worst = ma.iter().zip(&mb).flat_map(|(x, y)| (0..3).map(move |c| (x[c].0 - y[c].0) / x[c].1.hypot(y[c].1))).fold(0.0f64, |m, z| {
        if z.is_nan() {
            f64::INFINITY
        } else {
            m.max(z.abs())
        }
    });
    (worst, z_bound(alpha, 3 * ma.len()))
}

/// The |z| a two-sided test at family-wise level `alpha` over `tests` tests needs (Šidák).
pub fn z_bound(alpha: f64, tests: usize) -> f64 {
    let per_test = testing::sidak_alpha(alpha, tests);
    // Bisection on the two-sided p-value, which falls as |z| grows.
    let (mut lo, mut hi) = (0.0, 40.0);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if testing::two_sided_p_value(mid) > per_test {
            lo = mid
        } else {
            hi = mid
        }
    }
    hi
}

/// A closed cube [-1,1]³ facing inwards, placed at `scale`·p + `offset`, with material `wall`
/// (from `mtl`) and `extra` OBJ lines after it. Each face is a fan of 4 triangles around an
/// off-centre point, so the triangles' areas differ (power and uniform light selection then
/// differ too); with `grid` > 0 each face is instead a `grid`×`grid` grid of quads.
pub fn furnace_scene(dir: &Path, mtl: &str, extra: &str, scale: f64, offset: f64, grid: u32) -> PathBuf {
    use std::fmt::Write as _;
    let mut obj = String::from("mtllib f.mtl\nusemtl wall\n");
    let mut v = 0;
    // Each face: origin corner, two edge vectors (wound so the normal points inwards).
    let faces: [([f64; 3], [f64; 3], [f64; 3]); 6] = [
        ([-1.0, -1.0, -1.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]),
        ([1.0, -1.0, -1.0], [0.0, 0.0, 2.0], [0.0, 2.0, 0.0]),
        ([-1.0, -1.0, -1.0], [0.0, 0.0, 2.0], [2.0, 0.0, 0.0]),
        ([-1.0, 1.0, -1.0], [2.0, 0.0, 0.0], [0.0, 0.0, 2.0]),
        ([-1.0, -1.0, -1.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]),
        ([-1.0, -1.0, 1.0], [0.0, 2.0, 0.0], [2.0, 0.0, 0.0]),
    ];
    for (o, a, b) in faces {
        let at = |s: f64, t: f64| [0, 1, 2].map(|i| scale * (o[i] + s * a[i] + t * b[i]) + offset);
        let mut vertex = |p: [f64; 3], obj: &mut String| {
            writeln!(obj, "v {} {} {}", p[0], p[1], p[2]).unwrap();
            v += 1;
            v
        };
        if grid == 0 {
            let corners = [at(0.0, 0.0), at(1.0, 0.0), at(1.0, 1.0), at(0.0, 1.0)].map(|p| vertex(p, &mut obj));
            let centre = vertex(at(0.3, 0.8), &mut obj);
            for k in 0..4 {
                writeln!(obj, "f {} {} {}", centre, corners[k], corners[(k + 1) % 4]).unwrap();
            }
        } else {
            let n = grid as usize + 1;
            let ids: Vec<u32> = (0..n * n).map(|i| vertex(at((i % n) as f64 / grid as f64, (i / n) as f64 / grid as f64), &mut obj)).collect();
            for j in 0..grid as usize {
                for i in 0..grid as usize {
                    let (a, b, c, d) = (ids[j * n + i], ids[j * n + i + 1], ids[(j + 1) * n + i + 1], ids[(j + 1) * n + i]);
                    writeln!(obj, "f {a} {b} {c}\nf {a} {c} {d}").unwrap();
                }
            }
        }
    }
    obj.push_str(extra);
    std::fs::write(dir.join("f.obj"), obj).unwrap();
    std::fs::write(dir.join("f.mtl"), mtl).unwrap();
    dir.join("f.obj")
}
