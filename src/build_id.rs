// The build id that build.rs gives the binary as FASTPT_BUILD_ID and render states carry. This
// file is included by build.rs and, for its tests, compiled into the test build only.

/// FNV-1a over `root`'s Cargo.toml and Cargo.lock and every file under `root/src`: each
/// file's path relative to `root`, then its contents, each prefixed by its length. Relative,
/// so that a clone elsewhere gets the same id; a missing file counts as empty.
pub fn source_hash(root: &std::path::Path) -> std::io::Result<u64> {
    let mut files = vec![root.join("Cargo.lock"), root.join("Cargo.toml")];
    let mut dirs = vec![root.join("src")];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir)? {
            let path = entry?.path();
            if path.is_dir() {
                dirs.push(path);
            } else {
                files.push(path);
            }
        }
    }
    files.sort();
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for file in &files {
        let name = file.strip_prefix(root).unwrap_or(file).to_string_lossy().into_owned();
        let contents = std::fs::read(file).unwrap_or_default();
        for part in [name.as_bytes(), &contents] {
            for &b in (part.len() as u64).to_le_bytes().iter().chain(part) {
                hash = (hash ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    Ok(hash)
}

#[cfg(test)]
mod tests {
    use super::source_hash;
    use std::fs;
    use std::path::{Path, PathBuf};

    fn tree(at: &Path, b: &str) -> PathBuf {
        fs::create_dir_all(at.join("src/sub")).unwrap();
        fs::write(at.join("Cargo.toml"), "[package]").unwrap();
        fs::write(at.join("Cargo.lock"), "version = 4").unwrap();
        fs::write(at.join("src/a.rs"), "fn a() {}").unwrap();
        fs::write(at.join("src/sub/b.rs"), b).unwrap();
        at.to_path_buf()
    }

    #[test]
    fn the_build_id_follows_the_sources_and_not_where_they_are() {
        let dir = std::env::temp_dir().join(format!("fastpt-build-id-{}", std::process::id()));
        let id = |root: &Path| source_hash(root).unwrap();
        let one = tree(&dir.join("one"), "fn b() {}");
        let clone = tree(&dir.join("elsewhere/clone"), "fn b() {}");
        assert_eq!(id(&one), id(&clone), "a clone in another folder");
        let edited = tree(&dir.join("edited"), "fn b() { }");
        assert_ne!(id(&one), id(&edited), "a file in a subfolder edited");
        let renamed = tree(&dir.join("renamed"), "fn b() {}");
        fs::rename(renamed.join("src/a.rs"), renamed.join("src/c.rs")).unwrap();
        assert_ne!(id(&one), id(&renamed), "a file renamed");
        let added = tree(&dir.join("added"), "fn b() {}");
        fs::write(added.join("src/d.rs"), "").unwrap();
        assert_ne!(id(&one), id(&added), "an empty file added");
        let locked = tree(&dir.join("locked"), "fn b() {}");
        fs::write(locked.join("Cargo.lock"), "version = 3").unwrap();
        assert_ne!(id(&one), id(&locked), "another dependency lock");
        fs::remove_dir_all(&dir).unwrap();
    }
}
