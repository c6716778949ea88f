//! Replays the committed fuzz corpus (`tests/fuzz_corpus/<target>/`, minimized with `cargo
//! fuzz cmin`) through the fuzz targets' own entry points (`fastpt::testing::fuzz`): every
//! input may be refused, none may panic. CI replays; it never fuzzes (README, "Fuzzing").

use std::path::{Path, PathBuf};

type Target = fn(&Path, &[u8]) -> Result<(), fastpt::error::Error>;

/// The inputs of `target` that panicked, by file name; also checks the corpus is there.
fn replay(target: &str, run: Target) -> Vec<String> {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_corpus").join(target);
    let mut inputs: Vec<PathBuf> = std::fs::read_dir(&corpus).expect("the committed corpus").map(|e| e.unwrap().path()).collect();
    inputs.sort();
    assert!(inputs.len() >= 10, "{}: only {} inputs", corpus.display(), inputs.len());
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fastpt-test-fuzz-{target}"));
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
    let panicked = replay("obj_mtl", fastpt::testing::fuzz::obj_mtl);
    assert!(panicked.is_empty(), "panicked: {panicked:?}");
}

#[test]
fn scene_file_corpus_never_panics() {
    let panicked = replay("scene_file", fastpt::testing::fuzz::scene_file);
    assert!(panicked.is_empty(), "panicked: {panicked:?}");
}

#[test]
fn render_state_corpus_never_panics() {
    let panicked = replay("render_state", fastpt::testing::fuzz::render_state);
    assert!(panicked.is_empty(), "panicked: {panicked:?}");
}
