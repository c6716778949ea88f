//! OBJ + MTL + texture, split at `fastpt::fuzz::SEPARATOR`, loaded into a compiled
//! scene and rendered at 4×4.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;
use std::sync::LazyLock;

/// One scratch directory per fuzzing process (libFuzzer runs inputs one at a time).
static DIR: LazyLock<PathBuf> = LazyLock::new(|| {
    let dir = std::env::temp_dir().join(format!("fastpt-fuzz-obj-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch directory");
    dir
});

fuzz_target!(|data: &[u8]| {
    let _ = fastpt::fuzz::obj_mtl(&DIR, data);
});
