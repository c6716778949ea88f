//! Renders in parts, end to end on the binary: shards (`--samples A..B --state`) merged by
//! `fastpt merge` give the EXR of one render byte for byte, for any split and both backends;
//! a resumed render, and one resumed after it was killed, too; and every refusal is one line
//! with exit code 2 and no output.

use crate::common::{assert_rejected, fastpt, scene_path, stderr, temp_dir};
use std::path::{Path, PathBuf};

const SIZE: [&str; 5] = ["--width", "32", "--height", "24", "-q"];
const SPP: u32 = 48;

/// Renders `scene` with `SIZE` and `flags`; panics unless it succeeds.
fn render(scene: &Path, flags: &[&str]) {
    let out = fastpt(&[&[scene.to_str().unwrap()], &SIZE[..], flags].concat());
    assert!(out.status.success(), "{flags:?}: {}", stderr(&out));
}

fn merge(parts: &[PathBuf], flags: &[&str]) -> std::process::Output {
    let parts: Vec<&str> = parts.iter().map(|p| p.to_str().unwrap()).collect();
    fastpt(&[&["merge"], &parts[..], flags].concat())
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn shards_merge_into_one_render(backend: &str) {
    let dir = temp_dir(&format!("farm-splits-{backend}"));
    let scene = scene_path("cornell-box/cornell-box.obj");
    let b = ["--backend", backend];
    let (single, single_state) = (dir.join("single.exr"), dir.join("single.fpst"));
    render(&scene, &[&b[..], &["--spp", &SPP.to_string(), "-o", path(&single), "--state", path(&single_state)]].concat());
    // 1, 2, 3 and 7 parts: at multiples of 16, unevenly, and at boundaries that are not.
    let splits: [&[u32]; 4] = [&[0, SPP], &[0, 16, SPP], &[0, 5, 32, SPP], &[0, 1, 2, 3, 16, 17, 40, SPP]];
    for bounds in splits {
        let parts: Vec<PathBuf> = bounds
            .windows(2)
            .map(|w| {
                let part = dir.join(format!("part-{}-{}.fpst", w[0], w[1]));
                render(&scene, &[&b[..], &["--samples", &format!("{}..{}", w[0], w[1]), "--state", path(&part)]].concat());
                part
            })
            .rev()
            .collect();
        let (merged, merged_state) = (dir.join("merged.exr"), dir.join("merged.fpst"));
        let out = merge(&parts, &["-o", path(&merged), "--state", path(&merged_state)]);
        assert!(out.status.success(), "{}", stderr(&out));
        assert!(
            std::fs::read(&merged).unwrap() == std::fs::read(&single).unwrap(),
            "{backend}: split {bounds:?} merged into other EXR bytes than one render"
        );
        assert!(
            std::fs::read(&merged_state).unwrap() == std::fs::read(&single_state).unwrap(),
            "{backend}: split {bounds:?} merged into another state"
        );
        eprintln!("{backend}: split {bounds:?}: EXR and state byte-identical to one render of {SPP} spp");
    }
}

#[test]
fn shards_merge_into_the_bytes_of_one_render_on_the_bvh() {
    shards_merge_into_one_render("bvh");
}

#[cfg(feature = "embree")]
#[test]
fn shards_merge_into_the_bytes_of_one_render_on_embree() {
    shards_merge_into_one_render("embree");
}

#[test]
fn a_resumed_render_is_one_render() {
    let dir = temp_dir("farm-resume");
    let scene = scene_path("cornell-glass/cornell-glass.obj");
    let (single, resumed, state) = (dir.join("single.exr"), dir.join("resumed.exr"), dir.join("all.fpst"));
    render(&scene, &["--spp", "20", "-o", path(&dir.join("first.exr")), "--state", path(&state)]);
    render(&scene, &["--resume", path(&state), "--spp", "40", "-o", path(&resumed), "--state", path(&state)]);
    render(&scene, &["--spp", "40", "-o", path(&single)]);
    assert!(std::fs::read(&resumed).unwrap() == std::fs::read(&single).unwrap(), "20 spp resumed to 40 differ from 40");
    let header = fastpt::state::read_header(&state).unwrap();
    assert_eq!(header.samples, 0..40, "the resumed state was written back");
}

/// A shard's state (samples A..N) resumes to A..M, and a state that already holds `--spp`
/// samples resumes to itself: both as the README says, and both still one render.
#[test]
fn a_resumed_shard_and_a_complete_state_are_one_render() {
    let dir = temp_dir("farm-resume-shard");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let (head, tail) = (dir.join("head.fpst"), dir.join("tail.fpst"));
    render(&scene, &["--samples", "0..8", "--state", path(&head)]);
    render(&scene, &["--samples", "8..20", "--state", path(&tail)]);
    render(&scene, &["--resume", path(&tail), "--spp", "40", "-o", path(&dir.join("tail.exr")), "--state", path(&tail)]);
    assert_eq!(fastpt::state::read_header(&tail).unwrap().samples, 8..40, "the resumed shard was written back");
    let (merged, single) = (dir.join("merged.exr"), dir.join("single.exr"));
    let out = merge(&[head, tail], &["-o", path(&merged)]);
    assert!(out.status.success(), "{}", stderr(&out));
    render(&scene, &["--spp", "40", "-o", path(&single)]);
    assert!(std::fs::read(&merged).unwrap() == std::fs::read(&single).unwrap(), "samples 0..8 and 8..20 resumed to 40 differ from 40");

    let (full, again) = (dir.join("full.fpst"), dir.join("again.exr"));
    render(&scene, &["--spp", "40", "--state", path(&full), "-o", path(&dir.join("full.exr"))]);
    render(&scene, &["--resume", path(&full), "--spp", "40", "-o", path(&again)]);
    assert!(std::fs::read(&again).unwrap() == std::fs::read(&single).unwrap(), "a state of 40 spp resumed to 40 differs from 40");
}

#[test]
fn a_killed_render_resumes_from_its_last_checkpoint() {
    let dir = temp_dir("farm-killed");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let state = dir.join("all.fpst");
    /// Killed however the test ends.
    struct Killed(std::process::Child);
    impl Drop for Killed {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    // Far more samples than it gets to before it is killed.
    let mut child = Killed(
        std::process::Command::new(env!("CARGO_BIN_EXE_fastpt"))
            .arg(&scene)
            .args([
                "--width",
                "16",
                "--height",
                "16",
                "-q",
                "--spp",
                "1000000",
                "--checkpoint",
                "0.05",
                "--state",
                path(&state),
                "-o",
                path(&dir.join("never.exr")),
            ])
            .spawn()
            .unwrap(),
    );
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while !state.exists() {
        assert!(std::time::Instant::now() < deadline, "no checkpoint within 30 s");
        assert!(child.0.try_wait().unwrap().is_none(), "the render ended before its first checkpoint");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    drop(child);
    let reached = fastpt::state::read_header(&state).unwrap().samples;
    assert!(reached.start == 0 && reached.end < 1_000_000, "{reached:?}");
    let spp = (reached.end + 8).to_string();
    let (resumed, single) = (dir.join("resumed.exr"), dir.join("single.exr"));
    let flags = ["--width", "16", "--height", "16", "-q"];
    let out = fastpt(&[&[path(&scene)], &flags[..], &["--resume", path(&state), "--spp", &spp, "-o", path(&resumed)]].concat());
    assert!(out.status.success(), "{}", stderr(&out));
    let out = fastpt(&[&[path(&scene)], &flags[..], &["--spp", &spp, "-o", path(&single)]].concat());
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(std::fs::read(&resumed).unwrap() == std::fs::read(&single).unwrap(), "killed at {reached:?}, resumed to {spp} spp: not one render");
    eprintln!("killed after its checkpoint of samples {reached:?}; resumed to {spp} spp, byte-identical to one render");
}

#[test]
fn merge_refuses_parts_of_other_renders_overlaps_gaps_and_damaged_states() {
    let dir = temp_dir("farm-refusals");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let part = |name: &str, samples: &str, flags: &[&str]| {
        let p = dir.join(name);
        render(&scene, &[&["--samples", samples, "--state", path(&p)][..], flags].concat());
        p
    };
    let a = part("a.fpst", "0..4", &[]);
    let b = part("b.fpst", "4..8", &[]);
    let seed = part("seed.fpst", "4..8", &["--seed", "7"]);
    let size = part("size.fpst", "4..8", &["--width", "16"]);
    let depth = part("depth.fpst", "4..8", &["--max-depth", "2"]);
    let overlap = part("overlap.fpst", "2..6", &[]);
    let late = part("late.fpst", "12..16", &[]);
    let good = std::fs::read(&b).unwrap();
    let damaged = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    };
    let truncated = damaged("truncated.fpst", &good[..good.len() - 100]);
    let mut flipped = good.clone();
    flipped[1000] ^= 0x10;
    let corrupt = damaged("corrupt.fpst", &flipped);
    let mut v1 = good.clone();
    v1[8] = 1;
    let version = damaged("version.fpst", &v1);
    let out = dir.join("out.exr");
    let o = path(&out);
    let cases: [(&Path, &[&str]); 8] = [
        (&seed, &["seed.fpst", "seed 7 differs from", "a.fpst"]),
        (&size, &["size.fpst", "image size 16x24 differs from", "32x24"]),
        (&depth, &["depth.fpst", "rendered from other scene files or settings than", "image hash"]),
        (&overlap, &["overlap.fpst", "samples 2..6 overlap", "a.fpst's 0..4"]),
        (&late, &["late.fpst", "samples 4..12", "are in no part", "--allow-gaps"]),
        (&truncated, &["truncated.fpst", "truncated render state"]),
        (&corrupt, &["corrupt.fpst", "corrupt render state: checksum mismatch"]),
        (&version, &["version.fpst", "render state format version 1", "reads version 4"]),
    ];
    for (other, needles) in cases {
        assert_rejected(&["merge", path(&a), path(other), "-o", o], &out, needles);
    }
    // A part alone that does not start at 0 leaves a gap too.
    assert_rejected(&["merge", path(&b), "-o", o], &out, &["b.fpst", "samples 0..4", "are in no part"]);
    // With --allow-gaps the gap is reported and the merge goes ahead, but not into a state.
    assert_rejected(
        &["merge", path(&a), path(&late), "-o", o, "--allow-gaps", "--state", path(&dir.join("s.fpst"))],
        &out,
        &["could not be resumed"],
    );
    let merged = merge(&[a.clone(), late.clone()], &["-o", o, "--allow-gaps"]);
    assert!(merged.status.success(), "{}", stderr(&merged));
    assert!(stderr(&merged).contains("warning: ") && stderr(&merged).contains("samples 4..12"), "{}", stderr(&merged));
    let spp = fastpt::film::read_layer(&out, "spp").unwrap();
    assert!(spp.channels[0].iter().all(|&n| n == 8.0), "4 + 4 samples per pixel");
}

#[test]
fn renders_in_parts_refuse_what_they_cannot_keep() {
    let dir = temp_dir("farm-render-refusals");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let s = path(&scene);
    let out = dir.join("out.exr");
    let o = path(&out);
    let state = dir.join("s.fpst");
    let st = path(&state);
    let cases: [(&[&str], &[&str]); 7] = [
        (&["--samples", "0..16", "--state", st, "--time", "1"], &["--samples", "cannot be combined with --time"]),
        (&["--samples", "0..16", "--state", st, "--target-error", "0.1"], &["--samples", "cannot be combined with --target-error"]),
        (&["--samples", "0..16"], &["--samples needs --state FILE"]),
        (&["--spp", "4", "--checkpoint", "1"], &["--checkpoint needs --state FILE"]),
        (&["--samples", "0..16", "--state", st, "--aov", "albedo"], &["keeps radiance only"]),
        (&["--samples", "16..16", "--state", st], &["`16..16` is empty"]),
        (&["--samples", "0..16", "--spp", "16", "--state", st], &["--spp"]),
    ];
    for (flags, needles) in cases {
        assert_rejected(&[&[s, "-o", o, "-q", "--width", "8", "--height", "8"][..], flags].concat(), &out, needles);
        assert!(!state.exists(), "{flags:?} wrote a state");
    }
    // Resuming a state of another render names the state and the mismatch.
    render(&scene, &["--spp", "4", "--state", st, "-o", path(&dir.join("first.exr"))]);
    assert_rejected(
        &[s, "-o", o, "-q", "--width", "32", "--height", "24", "--resume", st, "--spp", "8", "--seed", "3"],
        &out,
        &["s.fpst", "cannot be resumed here: its seed is 0, this render's 3"],
    );
    assert_rejected(
        &[s, "-o", o, "-q", "--width", "32", "--height", "24", "--resume", st, "--spp", "8", "--rr-depth", "1"],
        &out,
        &["s.fpst", "other scene files or settings"],
    );
    assert_rejected(
        &[s, "-o", o, "-q", "--width", "32", "--height", "24", "--resume", st, "--spp", "2"],
        &out,
        &["s.fpst", "holds samples 0..4, past --spp 2"],
    );
}
