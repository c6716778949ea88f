//! The scene cache (`--scene-cache`): a hit loads the very scene a parse loads, and a changed
//! OBJ or MTL, or a damaged entry, is a miss.

use crate::common::{fastpt, scene_path, stderr, temp_dir};
use fastpt::scene::{load, load_cached, CacheUse, SceneCache};
use std::fmt::Write;
use std::path::{Path, PathBuf};

#[test]
fn a_hit_loads_the_scene_a_parse_loads_for_every_shipped_scene() {
    let mut scenes: Vec<PathBuf> = std::fs::read_dir(scene_path(""))
        .unwrap()
        .flatten()
        .flat_map(|d| std::fs::read_dir(d.path()).into_iter().flatten().flatten().map(|f| f.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "obj"))
        .collect();
    scenes.sort();
    assert!(scenes.len() >= 5, "{scenes:?}");
    let dir = temp_dir("scene-cache-shipped");
    // Every size cached, so these small scenes (normals, textures, several MTLs) all go through it.
    let cache = SceneCache { dir: dir.clone(), min_bytes: 0, max_bytes: u64::MAX };
    for scene in &scenes {
        // Debug prints each float so that it reads back to the same bits (-0.0 included).
        let parsed = format!("{:?}", load(scene).unwrap());
        let (first, written) = load_cached(scene, Some(&cache)).unwrap();
        let (second, hit) = load_cached(scene, Some(&cache)).unwrap();
        assert_eq!((written, hit), (CacheUse::Written, CacheUse::Hit), "{}", scene.display());
        assert!(format!("{first:?}") == parsed, "{}: the load that wrote the entry differs", scene.display());
        assert!(format!("{second:?}") == parsed, "{}: the load from the cache differs", scene.display());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The duplicate search's result is part of an entry: a hit must leave out the very triangles
/// a parse does, and number the rest (and the emitters among them) as a parse does.
#[test]
fn a_hit_leaves_out_the_triangles_a_parse_does() {
    let dir = temp_dir("scene-cache-duplicates");
    // An emitting quad, then a white one; then the first emitter again in another winding and
    // the second twice more, and a zero-area triangle between them.
    let obj = "mtllib d.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\nv 2 0 0\n\
               usemtl light\nf 1 2 3 4\nusemtl white\nf 5 6 7 8\nusemtl light\nf 3 1 2\nf 1 2 9\nusemtl white\nf 5 6 7\nf 7 5 6\n";
    std::fs::write(dir.join("d.obj"), obj).unwrap();
    std::fs::write(dir.join("d.mtl"), "newmtl light\nKd 0 0 0\nKe 1 1 1\nnewmtl white\nKd 0.8 0.8 0.8\n").unwrap();
    let scene = dir.join("d.obj");
    let cache = SceneCache { dir: dir.join("cache"), min_bytes: 0, max_bytes: u64::MAX };
    let parsed = load(&scene).unwrap();
    assert_eq!(parsed.geometry.duplicates, [4, 6, 7], "the test's duplicates");
    let (first, written) = load_cached(&scene, Some(&cache)).unwrap();
    let (second, hit) = load_cached(&scene, Some(&cache)).unwrap();
    assert_eq!((written, hit), (CacheUse::Written, CacheUse::Hit));
    assert_eq!(first.geometry, parsed.geometry);
    assert_eq!(second.geometry, parsed.geometry);
    let compiled = |desc| {
        let s = fastpt::scene::Scene::compile(desc, &fastpt::scene::ExtraLights::default(), fastpt::light::LightSelect::Power);
        (s.triangles.to_vec(), s.duplicate_triangles, s.skipped_triangles, s.lights.len())
    };
    assert_eq!(compiled(&second), compiled(&parsed));
    let (triangles, duplicates, skipped, lights) = compiled(&parsed);
    assert_eq!((triangles.len(), duplicates, skipped, lights), (4, 3, 1, 2));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A 160×160 grid of quads seen from above, white: an OBJ of more than 4 MiB, so the CLI's
/// cache takes it.
fn write_grid(dir: &Path) -> PathBuf {
    let n = 320;
    let mut obj = String::from("mtllib s.mtl\nusemtl floor\n");
    for y in 0..=n {
        for x in 0..=n {
            writeln!(obj, "v {:.6} 0.000000 {:.6}", x as f32 / n as f32 - 0.5, y as f32 / n as f32 - 0.5).unwrap();
        }
    }
    for y in 0..n {
        for x in 0..n {
            let v = |dx: u32, dy: u32| (y + dy) * (n + 1) + x + dx + 1;
            writeln!(obj, "f {} {} {} {}", v(0, 0), v(0, 1), v(1, 1), v(1, 0)).unwrap();
        }
    }
    assert!(obj.len() as u64 >= SceneCache::DEFAULT_MIN_BYTES, "{} bytes", obj.len());
    std::fs::write(dir.join("s.obj"), obj).unwrap();
    std::fs::write(dir.join("s.mtl"), "newmtl floor\nKd 0.8 0.8 0.8\n").unwrap();
    dir.join("s.obj")
}

#[test]
fn the_cli_reuses_an_entry_only_while_the_scene_is_unchanged() {
    let dir = temp_dir("scene-cache-cli");
    let scene = write_grid(&dir);
    let cache = dir.join("cache");
    let render = |name: &str, cache_flag: &Path| -> (bool, Vec<u8>) {
        let out_path = dir.join(name);
        let args = [scene.to_str().unwrap(), "--width", "16", "--height", "16", "--spp", "2", "--eye", "0,2,0.01", "--look-at", "0,0,0"];
        let out = fastpt(&[&args[..], &["--scene-cache", cache_flag.to_str().unwrap(), "-o", out_path.to_str().unwrap()]].concat());
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        assert!(!stderr(&out).contains("warning"), "{}", stderr(&out));
        (String::from_utf8_lossy(&out.stdout).contains("from the scene cache"), std::fs::read(out_path).unwrap())
    };
    let entries = || std::fs::read_dir(&cache).map_or(0, |d| d.count());

    let (hit, original) = render("a.exr", &cache);
    assert!(!hit && entries() == 1, "the first render parses and writes one entry");
    let (hit, again) = render("b.exr", &cache);
    assert!(hit, "the second render reads it");
    assert!(again == original, "the same image from the cache");

    // An MTL edit leaves the OBJ as it was, but its materials must not come from the cache.
    std::fs::write(dir.join("s.mtl"), "newmtl floor\nKd 0.2 0.8 0.8\n").unwrap();
    let (hit, recoloured) = render("c.exr", &cache);
    assert!(!hit && recoloured != original, "a changed MTL is a miss");
    assert!(render("d.exr", &cache) == (true, recoloured.clone()), "the rewritten entry is used");
    assert_eq!(entries(), 1, "one entry per OBJ path");

    let mut obj = std::fs::read(&scene).unwrap();
    obj.extend_from_slice(b"# an edit\n");
    std::fs::write(&scene, obj).unwrap();
    assert!(render("e.exr", &cache) == (false, recoloured.clone()), "a changed OBJ is a miss");

    // A damaged entry (here cut short) is a miss, not an error, and is rewritten.
    let entry = std::fs::read_dir(&cache).unwrap().next().unwrap().unwrap().path();
    let bytes = std::fs::read(&entry).unwrap();
    std::fs::write(&entry, &bytes[..bytes.len() / 2]).unwrap();
    assert!(render("f.exr", &cache) == (false, recoloured.clone()), "a damaged entry is a miss");
    assert!(render("g.exr", &cache) == (true, recoloured.clone()));

    std::fs::remove_dir_all(&cache).unwrap();
    assert!(render("h.exr", Path::new("none")) == (false, recoloured), "`none` parses");
    assert!(!cache.exists(), "`none` writes nothing");
    std::fs::remove_dir_all(&dir).unwrap();
}
