//! Finds the Embree 4 shared library for the `embree` feature. embree4-sys only emits
//! `-l embree4` (its bindings come from headers it bundles), so the search path and the
//! run-time path are ours to give. Order: EMBREE_DIR, pkg-config `embree4`, the system
//! install (Debian 13 ships headers and the library but no .pc file), then the copy that
//! `scripts/setup-embree` provisions in `<repo>/.embree`. With the `oidn` feature it also gives
//! the binaries a run-time path to OpenImageDenoise.

use std::env;
use std::path::{Path, PathBuf};
use std::process::Command;

struct Found {
    lib_dir: PathBuf,
    /// The loader already searches system directories, so only private prefixes get an rpath.
    rpath: bool,
    origin: String,
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=EMBREE_DIR");
    println!("cargo:rerun-if-env-changed=PKG_CONFIG_PATH");
    build_id();
    oidn_rpath();
    if env::var_os("CARGO_FEATURE_EMBREE").is_none() {
        return;
    }
    let found = match find() {
        Ok(found) => found,
        Err(why) => {
            println!("cargo::error={why}");
            return;
        }
    };
    let lib = found.lib_dir.join("libembree4.so");
    println!("cargo:rerun-if-changed={}", lib.display());
    println!("cargo:rustc-link-search=native={}", found.lib_dir.display());
    if found.rpath {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", found.lib_dir.display());
    }
    println!("cargo:rustc-env=FASTPT_EMBREE_ORIGIN={} ({})", found.origin, found.lib_dir.display());
}

include!("src/build_id.rs");

/// `FASTPT_BUILD_ID` (`source_hash`), which render states carry so that samples from
/// different code are never merged. A hash, not the git commit: it also tells apart
/// uncommitted changes and builds from a tarball.
fn build_id() {
    let root = PathBuf::from(env::var("CARGO_MANIFEST_DIR").unwrap());
    let hash = source_hash(&root).unwrap_or_else(|e| panic!("cannot hash the sources for the build id: {e}"));
    println!("cargo:rerun-if-changed=src");
    println!("cargo:rerun-if-changed=Cargo.lock");
    println!("cargo:rerun-if-changed=Cargo.toml");
    println!("cargo:rustc-env=FASTPT_BUILD_ID={hash:016x}");
}

/// The `oidn` crate links OpenImageDenoise from OIDN_DIR (.cargo/config.toml sets it to the
/// copy scripts/setup-oidn provisions) but gives the binaries no run-time path to it.
fn oidn_rpath() {
    println!("cargo:rerun-if-env-changed=OIDN_DIR");
    if env::var_os("CARGO_FEATURE_OIDN").is_none() {
        return;
    }
    let Some(dir) = env::var_os("OIDN_DIR") else { return };
    let lib_dir = PathBuf::from(dir).join("lib");
    if !lib_dir.join("libOpenImageDenoise.so").exists() {
        println!(
            "cargo::error=feature `oidn` needs OpenImageDenoise 2.5 in {} (OIDN_DIR). Run `scripts/setup-oidn`, or \
             build without it: `cargo build --no-default-features --features embree`.",
            lib_dir.display()
        );
        return;
    }
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib_dir.display());
}

fn find() -> Result<Found, String> {
    if let Some(dir) = env::var_os("EMBREE_DIR") {
        let lib_dir = PathBuf::from(dir).join("lib");
        // An explicit setting that is wrong must not fall through to some other Embree.
        return if has_lib(&lib_dir) {
            Ok(Found { lib_dir, rpath: true, origin: "EMBREE_DIR".into() })
        } else {
            Err(format!("EMBREE_DIR is set but {} has no libembree4.so", lib_dir.display()))
        };
    }
    if let Some(lib_dir) = pkg_config_libdir() {
        return Ok(Found { lib_dir, rpath: true, origin: "pkg-config embree4".into() });
    }
    if let Some((lib_dir, version)) = system_embree4() {
        return Ok(Found { lib_dir, rpath: false, origin: format!("system Embree {version}") });
    }
    let lib_dir = Path::new(&env::var("CARGO_MANIFEST_DIR").unwrap()).join(".embree/lib");
    if has_lib(&lib_dir) {
        return Ok(Found { lib_dir, rpath: true, origin: "scripts/setup-embree".into() });
    }
    Err("feature `embree` needs Embree 4 and none was found (EMBREE_DIR, pkg-config embree4, \
         /usr/include/embree4 + libembree4.so, .embree/lib). Run `scripts/setup-embree`, or \
         build without it: `cargo build --no-default-features`."
        .into())
}

fn has_lib(dir: &Path) -> bool {
    dir.join("libembree4.so").exists()
}

fn pkg_config_libdir() -> Option<PathBuf> {
    let out = Command::new("pkg-config").args(["--variable=libdir", "embree4"]).output().ok()?;
    let dir = PathBuf::from(String::from_utf8(out.stdout).ok()?.trim());
    (out.status.success() && has_lib(&dir)).then_some(dir)
}

/// Debian's layout: `/usr/include/embree4/rtcore_config.h` plus `libembree4.so` in the multiarch
/// directory. Returns the directory and the header's RTC_VERSION if that is a 4.x.
fn system_embree4() -> Option<(PathBuf, String)> {
    let config = std::fs::read_to_string("/usr/include/embree4/rtcore_config.h").ok()?;
    let version: u32 = config.lines().find_map(|line| line.strip_prefix("#define RTC_VERSION ")?.trim().parse().ok())?;
    let arch = env::var("CARGO_CFG_TARGET_ARCH").ok()?;
    let lib_dir = PathBuf::from(format!("/usr/lib/{arch}-linux-gnu"));
    ((40000..50000).contains(&version) && has_lib(&lib_dir))
        .then(|| (lib_dir, format!("{}.{}.{}", version / 10000, version / 100 % 100, version % 100)))
}
