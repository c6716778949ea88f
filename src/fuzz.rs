//! The fuzzing entry points, shared by the cargo-fuzz targets (`fuzz/`) and the replay of the
//! committed corpus (`tests/fuzz_corpus/`, below), so that what the fuzzer found is replayed
//! through the same code.
//! Each takes the fuzzer's bytes and writes them as files into `dir`. Scene files go through
//! the CLI's own path: load, prepare (check and compile), build the BVH and render a 4×4 image
//! at one sample per pixel; render states through `fastpt merge`'s. Any error is a pass; only
//! a panic, an abort or a hang is a find.

use crate::accel::{self, BackendKind, BuildOptions};
use crate::cli::{prepare, Cli, Options};
use crate::error::Error;
use crate::{merge, scene, state};
use clap::Parser;
use std::path::Path;

/// Separates the files within one fuzz input (OBJ, MTL, texture): OBJ and MTL are text, and
/// the texture, which may hold any byte, comes last.
pub const SEPARATOR: u8 = 0;

/// The texture file names an MTL may use: one per decoder this build has, all with the same
/// bytes, so that the fuzzer reaches each decoder by the name alone.
pub const TEXTURES: [&str; 4] = ["t.png", "t.jpg", "t.tga", "t.bmp"];

/// The OBJ that a fuzzed scene file names (`obj = "s.obj"`): one emissive-free triangle.
pub const SCENE_FILE_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nvt 0 0\nf 1//1 2//1 3//1\n";

/// `data` is `<s.obj> SEPARATOR <s.mtl> SEPARATOR <texture>` (later parts may be missing);
/// loads `s.obj`, which may name `s.mtl` and the texture files.
pub fn obj_mtl(dir: &Path, data: &[u8]) -> Result<(), Error> {
    let mut parts = data.splitn(3, |&b| b == SEPARATOR);
    let (obj, mtl, texture) = (parts.next().unwrap_or_default(), parts.next().unwrap_or_default(), parts.next().unwrap_or_default());
    write(&dir.join("s.obj"), obj);
    write(&dir.join("s.mtl"), mtl);
    for name in TEXTURES {
        write(&dir.join(name), texture);
    }
    // No sidecar scene file: that is the other target's.
    let _ = std::fs::remove_file(dir.join("s.toml"));
    run(&dir.join("s.obj"))
}

/// `data` is a scene file `s.toml`, loaded as given on the command line, beside the OBJ
/// `s.obj` (`SCENE_FILE_OBJ`).
pub fn scene_file(dir: &Path, data: &[u8]) -> Result<(), Error> {
    write(&dir.join("s.obj"), SCENE_FILE_OBJ.as_bytes());
    write(&dir.join("s.toml"), data);
    run(&dir.join("s.toml"))
}

/// `data` is a render state `s.fpst` whose last 8 bytes, its checksum, the harness sets (so
/// that mutations get past it to the fields it guards; the checksum's own refusal is a unit
/// test's). The state goes through `fastpt merge s.fpst -o m.exr`: header, sample ranges, the
/// whole read, the film and the image; a state from sample 0 with `--state m.fpst`, read back,
/// and any other with `--allow-gaps`. Then its sums are added to themselves, as a merge of
/// several parts and `--resume` add to sums, and both estimators' films are built.
pub fn render_state(dir: &Path, data: &[u8]) -> Result<(), Error> {
    let path = dir.join("s.fpst");
    let mut bytes = data.to_vec();
    if let Some(body) = bytes.len().checked_sub(8) {
        let sum = state::checksum(&bytes[..body]);
        bytes[body..].copy_from_slice(&sum.to_le_bytes());
    }
    write(&path, &bytes);
    let from_zero = state::read_header(&path).is_ok_and(|h| h.samples.start == 0);
    let merged = dir.join("m.fpst");
    let _ = std::fs::remove_file(&merged);
    let state = from_zero.then(|| merged.clone());
    merge::run(&merge::Args { parts: vec![path.clone()], output: dir.join("m.exr"), state, allow_gaps: !from_zero, aov: None })?;
    if from_zero {
        state::read(&merged)?;
    }
    // As a merge with the part that follows it, which needs sample indices left for one.
    let (header, mut film) = state::read(&path)?;
    if header.samples.end.checked_add(header.samples.len() as u32).is_some() {
        for p in &mut film.pixels {
            *p = p.merged(p);
        }
    }
    film.film();
    Ok(())
}

/// A new file each time: ext4 flushes a truncated-and-rewritten file on close, which made
/// each run take tens of milliseconds.
fn write(path: &Path, bytes: &[u8]) {
    let _ = std::fs::remove_file(path);
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("fuzz harness: cannot write {}: {e}", path.display()));
}

fn options(scene: &Path, flags: &[&str]) -> Options {
    let argv = [&["fastpt", scene.to_str().expect("a UTF-8 temp path")], flags].concat();
    Cli::try_parse_from(argv).expect("the harness's flags parse").render
}

/// What `fastpt <scene>` does before writing its image, then the same at a size and depth
/// that keep one run in milliseconds (the flags override what the scene file asked for, so
/// the first `prepare` is the one that checks the file's own settings).
fn run(scene: &Path) -> Result<(), Error> {
    let desc = scene::load(scene)?;
    prepare(&options(scene, &[]), &desc)?;
    let small = ["--width", "4", "--height", "4", "--spp", "8", "--min-spp", "8", "--max-depth", "4", "--threads", "1"];
    let job = prepare(&options(scene, &small), &desc)?;
    let backend = accel::build(BackendKind::Bvh, &job.scene.mesh(), BuildOptions::default())?;
    crate::integrator::render(&job.scene, &job.camera, backend.as_ref(), &job.settings, &|_| {})?;
    Ok(())
}

/// Replays the committed corpus (`tests/fuzz_corpus/<target>/`, minimized with `cargo fuzz
/// cmin`) through the entry points: every input may be refused, none may panic. CI replays;
/// it never fuzzes (README, "Fuzzing").
#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    type Target = fn(&Path, &[u8]) -> Result<(), Error>;

    /// The inputs of `target` that panicked, by file name; also checks the corpus is there.
    fn replay(target: &str, run: Target) -> Vec<String> {
        let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_corpus").join(target);
        let mut inputs: Vec<PathBuf> = std::fs::read_dir(&corpus).expect("the committed corpus").map(|e| e.unwrap().path()).collect();
        inputs.sort();
        assert!(inputs.len() >= 10, "{}: only {} inputs", corpus.display(), inputs.len());
        let dir = std::env::temp_dir().join(format!("fastpt-fuzz-{target}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (mut refused, mut panicked) = (0, Vec::new());
        for input in &inputs {
            let bytes = std::fs::read(input).unwrap();
            match std::panic::catch_unwind(|| run(&dir, &bytes)) {
                Ok(Ok(())) => {}
                Ok(Err(_)) => refused += 1,
                Err(_) => panicked.push(input.file_name().unwrap().to_string_lossy().into_owned()),
            }
        }
        println!("{target}: {} inputs, {refused} refused, {} panicked", inputs.len(), panicked.len());
        std::fs::remove_dir_all(&dir).unwrap();
        panicked
    }

    #[test]
    fn obj_mtl_corpus_never_panics() {
        let panicked = replay("obj_mtl", obj_mtl);
        assert!(panicked.is_empty(), "panicked: {panicked:?}");
    }

    #[test]
    fn scene_file_corpus_never_panics() {
        let panicked = replay("scene_file", scene_file);
        assert!(panicked.is_empty(), "panicked: {panicked:?}");
    }

    #[test]
    fn render_state_corpus_never_panics() {
        let panicked = replay("render_state", render_state);
        assert!(panicked.is_empty(), "panicked: {panicked:?}");
    }
}
