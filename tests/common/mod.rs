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
        let var = film.variance_of_mean.iter().map(|v| v[c] as f64).sum::<f64>() / (n * n);
        *o = (mean, var.sqrt());
    }
    out
}

/// Runs the binary; without a backtrace, so a panic shows as its one "panicked" line.
pub fn fastpt(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fastpt")).args(args).env("RUST_BACKTRACE", "0").output().expect("the binary runs")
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

/// A scratch directory unique to one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fastpt-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// An icosphere: the icosahedron with each face split `levels` times, vertices on the sphere.
pub fn icosphere(levels: u32, radius: f32, centre: Vec3A) -> (Vec<Vec3A>, Vec<[u32; 3]>) {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut positions: Vec<Vec3A> = [
        (-1.0, t, 0.0), (1.0, t, 0.0), (-1.0, -t, 0.0), (1.0, -t, 0.0),
        (0.0, -1.0, t), (0.0, 1.0, t), (0.0, -1.0, -t), (0.0, 1.0, -t),
        (t, 0.0, -1.0), (t, 0.0, 1.0), (-t, 0.0, -1.0), (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| Vec3A::new(x, y, z).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
        [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
        [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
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
                let quad = [(2 * y) * self.width + 2 * x, (2 * y) * self.width + 2 * x + 1, (2 * y + 1) * self.width + 2 * x, (2 * y + 1) * self.width + 2 * x + 1];
                mean.push(quad.iter().map(|&i| self.mean[i]).sum::<Vec3A>() / 4.0);
                stderr.push(quad.iter().map(|&i| self.stderr[i] * self.stderr[i]).sum::<Vec3A>().powf(0.5) / 4.0);
            }
        }
        Reference { width: w, mean, stderr }
    }
}
