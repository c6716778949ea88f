//! A render is a pure function of scene, settings and seed: neither the thread count nor the
//! backend's parallel build changes a bit, and the written file is the same bytes every time.

use crate::common::{render_with, scene_path, temp_dir};
use fastpt::accel::BackendKind;
use std::process::Command;

const ARGS: [&str; 6] = ["--width", "80", "--height", "60", "--spp", "8"];

fn bits(f: &fastpt::film::Film) -> Vec<u32> {
    f.mean.iter().flat_map(|m| m.to_array().map(f32::to_bits)).collect()
}

fn thread_counts_change_nothing(backend: BackendKind) {
    let scene = scene_path("cornell-box/cornell-box.obj");
    let render = |extra: &[&str]| render_with(&scene, &[&ARGS[..], extra].concat(), backend).0;
    let one = render(&["--threads", "1"]);
    for threads in ["2", "4"] {
        assert!(bits(&one) == bits(&render(&["--threads", threads])), "{backend:?}: 1 and {threads} threads differ");
    }
    let other_seed = render(&["--threads", "2", "--seed", "1"]);
    let differing = one.mean.iter().zip(&other_seed.mean).filter(|(a, b)| a != b).count();
    assert!(differing > one.mean.len() / 2, "--seed changes the noise: {differing} pixels differ");
}

#[test]
fn one_two_and_four_threads_give_bit_identical_images_on_the_bvh() {
    thread_counts_change_nothing(BackendKind::Bvh);
}

#[cfg(feature = "embree")]
#[test]
fn one_two_and_four_threads_give_bit_identical_images_on_embree() {
    thread_counts_change_nothing(BackendKind::Embree);
}

/// The file, not just the image: EXR blocks are compressed in parallel, so their order in the
/// file must not depend on which finished first. At 256×192 the unordered writer still gave
/// equal files; at 512×384 it differs run to run.
#[test]
fn the_cli_writes_byte_identical_exrs_for_the_same_render() {
    let dir = temp_dir("determinism-exr");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let write = |name: &str| {
        let path = dir.join(name);
        let out = Command::new(env!("CARGO_BIN_EXE_fastpt"))
            .arg(&scene)
            .args(["--width", "512", "--height", "384", "--spp", "1", "--quiet", "-o"])
            .arg(&path)
            .output()
            .expect("the binary runs");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        std::fs::read(&path).unwrap()
    };
    let (a, b) = (write("a.exr"), write("b.exr"));
    assert!(a == b, "two runs wrote different files ({} and {} bytes)", a.len(), b.len());
}
