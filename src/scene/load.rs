//! OBJ + MTL (+ sidecar `.toml`) to a validated `SceneDesc`. Every error names its file.

use super::cache::{self, CacheUse, Entry, SceneCache, Source};
use super::file::SceneFile;
use super::mtl;
use crate::error::Error;
use crate::material::ImageTexture;
use glam::{Vec2, Vec3A};
use std::cell::RefCell;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A material as the MTL gave it, with its texture already read if it has one.
#[derive(Debug, Clone)]
pub struct MaterialDesc {
    /// Every parsed MTL field, kept for materials that use more than `Kd`/`Ke`.
    pub mtl: tobj::Material,
    pub diffuse_texture: Option<Arc<ImageTexture>>,
}

/// A scene's vertices and triangles as loaded. The arrays the compiled scene keeps as they are
/// are shared with it rather than copied (at 1.3M triangles a copy touched 36 MB of fresh
/// memory, about 40 ms on a VM whose page faults take 4 µs each).
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    pub positions: Arc<Vec<Vec3A>>,
    /// Per-vertex shading normals, only when the OBJ has `vn` (zero where a mesh lacks them).
    pub normals: Option<Arc<Vec<Vec3A>>>,
    /// Per-vertex texture coordinates, only when a material has a texture.
    pub uvs: Option<Vec<Vec2>>,
    pub triangles: Arc<Vec<[u32; 3]>>,
    /// Material index per triangle; the material count means the default material.
    pub triangle_material: Vec<u32>,
    /// The triangles (increasing indices into `triangles`) that repeat an earlier one's
    /// corners (`scene::duplicates`), which the scene leaves out. Found when the OBJ is
    /// parsed, and kept in its scene-cache entry: at 1.3M triangles the search took 0.1 s.
    pub duplicates: Vec<u32>,
}

impl Geometry {
    /// The tobj meshes' arrays, concatenated.
    fn from_meshes(meshes: &[ObjMesh], default_material: u32, with_uvs: bool) -> Geometry {
        let any_normals = meshes.iter().any(|m| !m.normals.is_empty());
        let (mut positions, mut normals, mut uvs) = (Vec::new(), any_normals.then(Vec::new), with_uvs.then(Vec::new));
        let (mut triangles, mut triangle_material) = (Vec::new(), Vec::new());
        for mesh in meshes {
            let base = positions.len() as u32;
            let count = mesh.positions.len() / 3;
            positions.extend(mesh.positions.chunks_exact(3).map(|p| Vec3A::new(p[0], p[1], p[2])));
            if let Some(normals) = &mut normals {
                if mesh.normals.len() == mesh.positions.len() {
                    normals.extend(mesh.normals.chunks_exact(3).map(|n| Vec3A::new(n[0], n[1], n[2])));
                } else {
                    normals.extend(std::iter::repeat_n(Vec3A::ZERO, count));
                }
            }
            if let Some(uvs) = &mut uvs {
                if mesh.texcoords.len() == 2 * count {
                    uvs.extend(mesh.texcoords.chunks_exact(2).map(|t| Vec2::new(t[0], t[1])));
                } else {
                    uvs.extend(std::iter::repeat_n(Vec2::ZERO, count));
                }
            }
            let material = mesh.material_id.unwrap_or(default_material);
            for tri in mesh.indices.chunks_exact(3) {
                triangles.push([base + tri[0], base + tri[1], base + tri[2]]);
                triangle_material.push(material);
            }
        }
        let mut geometry = Geometry {
            positions: Arc::new(positions),
            normals: normals.map(Arc::new),
            uvs,
            triangles: Arc::new(triangles),
            triangle_material,
            duplicates: Vec::new(),
        };
        geometry.duplicates = super::duplicates(&geometry);
        geometry
    }

    /// Whether every array has its length, every corner a vertex and the duplicates are
    /// increasing triangle indices: what a scene-cache entry must hold (its checksum only
    /// says that it was written whole).
    pub fn is_consistent(&self) -> bool {
        let (vertices, triangles) = (self.positions.len(), self.triangles.len());
        self.normals.as_ref().is_none_or(|n| n.len() == vertices)
            && self.uvs.as_ref().is_none_or(|t| t.len() == vertices)
            && self.triangle_material.len() == triangles
            && self.triangles.iter().all(|t| t.iter().all(|&v| (v as usize) < vertices))
            && self.duplicates.windows(2).all(|d| d[0] < d[1])
            && self.duplicates.last().is_none_or(|&d| (d as usize) < triangles)
    }
}

/// One mesh as the OBJ parse gives it: tobj's arrays (single-indexed, triangulated) and
/// material index into the MTLs' materials in the order read.
struct ObjMesh {
    positions: Vec<f32>,
    normals: Vec<f32>,
    texcoords: Vec<f32>,
    indices: Vec<u32>,
    material_id: Option<u32>,
}

/// Where an OBJ's geometry came from: a valid scene-cache entry, or tobj's meshes.
enum Loaded {
    Cached(Geometry),
    Parsed(Vec<ObjMesh>),
}

/// The scene as loaded: plain data, validated, before compilation.
#[derive(Debug, Clone)]
pub struct SceneDesc {
    pub obj_path: PathBuf,
    pub geometry: Geometry,
    pub materials: Vec<MaterialDesc>,
    pub file: SceneFile,
    /// Where `file` came from; `None` when there was no scene file.
    pub file_path: Option<PathBuf>,
    /// Every file the scene was read from, in the order read: the scene file, the OBJ, its
    /// MTLs and textures, each with the hash of what was read (render states' image hash).
    pub sources: Vec<Source>,
}

/// Loads `path`: an OBJ (with `<name>.toml` beside it if present) or a `.toml` naming its OBJ.
pub fn load(path: &Path) -> Result<SceneDesc, Error> {
    Ok(load_cached(path, None)?.0)
}

/// `load`, taking a large OBJ's parsed meshes from `cache` when its entry is valid (and
/// writing the entry when it is not): the same `SceneDesc` either way.
pub fn load_cached(path: &Path, cache: Option<&SceneCache>) -> Result<(SceneDesc, CacheUse), Error> {
    let (obj_path, file, file_source) = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml")) {
        let (file, hash) = SceneFile::read(path)?;
        let obj = file.obj.clone().ok_or_else(|| Error::at(path, "missing `obj = \"<file>.obj\"`"))?;
        (path.parent().unwrap_or(Path::new("")).join(obj), file, Some(Source { path: path.to_path_buf(), hash }))
    } else {
        let sidecar = path.with_extension("toml");
        if sidecar.is_file() {
            let (file, hash) = SceneFile::read(&sidecar)?;
            (path.to_path_buf(), file, Some(Source { path: sidecar, hash }))
        } else {
            (path.to_path_buf(), SceneFile::default(), None)
        }
    };
    load_obj(&obj_path, file, file_source, cache)
}

fn load_obj(obj_path: &Path, file: SceneFile, file_source: Option<Source>, cache: Option<&SceneCache>) -> Result<(SceneDesc, CacheUse), Error> {
    let dir = obj_path.parent().unwrap_or(Path::new("")).to_path_buf();
    let file_path = file_source.as_ref().map(|s| s.path.clone());
    let mut sources: Vec<Source> = file_source.into_iter().collect();
    let cache = cache.filter(|c| std::fs::metadata(obj_path).is_ok_and(|m| m.is_file() && c.covers(m.len())));
    // A hit hashes the OBJ as it reads it, never holding its text: the text is three times the
    // entry, and its freed pages would stay in the heap.
    let hit = cache.and_then(|c| cached(c, obj_path));
    let (loaded, materials, mtls, obj_hash, put) = match hit {
        Some((entry, obj_hash, materials)) => (Loaded::Cached(entry.geometry), Ok(materials), entry.mtls, obj_hash, None),
        None => {
            let text = super::read_text(obj_path).map_err(|e| Error::at(obj_path, format!("cannot read OBJ: {e}")))?;
            // The check and tobj's parse each read the whole text, so they run side by side
            // (on the 10⁷-triangle sphere, load took 12.3 s one after the other); the check's
            // error, which names the line, wins when both fail.
            let (checked, loaded) = rayon::join(|| check_obj(obj_path, &text), || parse_obj(obj_path, &text, &dir));
            checked?;
            let (meshes, materials, mtls) = loaded?;
            // The hash of the text parsed, in case the file changed since the cache looked: the
            // cache's key and the image hash of render states (0.04 s of a 10⁷-triangle parse's
            // 9 s, and one read of the file fewer for every farm shard of a small OBJ).
            let obj_hash = cache::content_hash(text.as_bytes());
            (Loaded::Parsed(meshes), materials, mtls, obj_hash, cache)
        }
    };
    let materials = materials.map_err(|e| Error::at(obj_path, format!("bad material library: {e}")))?;
    sources.push(Source { path: obj_path.to_path_buf(), hash: obj_hash });
    sources.extend(mtls.iter().cloned());
    let materials = materials
        .into_iter()
        .map(|m| {
            let diffuse_texture = match &m.diffuse_texture {
                Some(name) => {
                    let path = dir.join(name);
                    let (texture, hash) = ImageTexture::load(&path)?;
                    sources.push(Source { path, hash });
                    Some(Arc::new(texture))
                }
                None => None,
            };
            Ok(MaterialDesc { mtl: m, diffuse_texture })
        })
        .collect::<Result<Vec<_>, Error>>()?;
    let from_cache = matches!(loaded, Loaded::Cached(_));
    let geometry = match loaded {
        Loaded::Parsed(meshes) => Geometry::from_meshes(&meshes, materials.len() as u32, materials.iter().any(|m| m.diffuse_texture.is_some())),
        Loaded::Cached(geometry) => geometry,
    };
    if geometry.triangles.is_empty() {
        return Err(Error::at(obj_path, "no faces to render"));
    }
    let cache_use = match put {
        Some(cache) => match cache.put(obj_path, obj_hash, &geometry, &mtls) {
            Ok(()) => CacheUse::Written,
            Err(e) => CacheUse::WriteFailed(e),
        },
        None if from_cache => CacheUse::Hit,
        None => CacheUse::Unused,
    };
    Ok((SceneDesc { obj_path: obj_path.to_path_buf(), geometry, materials, file, file_path, sources }, cache_use))
}

/// The valid cache entry of the OBJ at `obj_path` for its current contents, the OBJ's hash,
/// and its MTLs' materials, read afresh (they are small) once each is found to have its
/// recorded hash.
fn cached(cache: &SceneCache, obj_path: &Path) -> Option<(Entry, u128, Vec<tobj::Material>)> {
    let (entry, obj_hash) = cache.get(obj_path, || cache::file_hash(obj_path).ok())?;
    let mut materials = Vec::new();
    for mtl in &entry.mtls {
        let text = super::read_text(&mtl.path).ok()?;
        if cache::content_hash(text.as_bytes()) != mtl.hash {
            return None;
        }
        // As tobj merges libraries: each one's materials after the earlier ones'.
        materials.extend(mtl::parse(&mtl.path, &text).ok()?);
    }
    // The default material's index is the material count.
    let g = &entry.geometry;
    (g.triangle_material.iter().all(|&m| m as usize <= materials.len()) && g.uvs.is_some() == materials.iter().any(|m| m.diffuse_texture.is_some()))
        .then_some((entry, obj_hash, materials))
}

/// The meshes, the material libraries' results and the libraries read, in order.
type Parsed = (Vec<ObjMesh>, Result<Vec<tobj::Material>, tobj::LoadError>, Vec<Source>);

/// tobj's parse of `text`, its material libraries read from `dir` through `mtl::parse`.
fn parse_obj(obj_path: &Path, text: &str, dir: &Path) -> Result<Parsed, Error> {
    let mtl_error: RefCell<Option<Error>> = RefCell::new(None);
    let mtls: RefCell<Vec<Source>> = RefCell::new(Vec::new());
    let options = tobj::LoadOptions { single_index: true, triangulate: true, ignore_points: true, ignore_lines: true };
    let loaded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        tobj::load_obj_buf(&mut text.as_bytes(), &options, |name| {
            let path = dir.join(name);
            let result = super::read_text(&path)
                .map_err(|e| Error::at(&path, format!("cannot read MTL (named by {}): {e}", obj_path.display())))
                .inspect(|t| mtls.borrow_mut().push(Source { path: path.clone(), hash: cache::content_hash(t.as_bytes()) }))
                .and_then(|t| mtl::parse(&path, &t));
            match result {
                Ok(materials) => mtl::as_tobj(materials),
                Err(e) => {
                    mtl_error.borrow_mut().get_or_insert(e);
                    Err(tobj::LoadError::GenericFailure)
                }
            }
        })
    }))
    .map_err(|_| Error::at(obj_path, "malformed OBJ (the parser gave up)"))?;
    if let Some(e) = mtl_error.into_inner() {
        return Err(e);
    }
    let (models, materials) = loaded.map_err(|e| Error::at(obj_path, format!("malformed OBJ: {e}")))?;
    let meshes = models
        .into_iter()
        .map(|m| ObjMesh {
            positions: m.mesh.positions,
            normals: m.mesh.normals,
            texcoords: m.mesh.texcoords,
            indices: m.mesh.indices,
            material_id: m.mesh.material_id.map(|i| i as u32),
        })
        .collect();
    Ok((meshes, materials, mtls.into_inner()))
}

/// Checks the statements fastpt renders, so that bad data gets its line number: vertex data
/// finite, faces of 3 or more vertices, every index naming an element defined before it.
/// tobj would silently drop 2-vertex faces, ignore `vt`/`vn` indices into empty arrays and
/// accept NaN; faces of more than 3 vertices it splits into a fan from the first vertex.
fn check_obj(obj_path: &Path, text: &str) -> Result<(), Error> {
    // Elements defined so far: `v`, `vt`, `vn`.
    let mut counts = [0usize; 3];
    for (index, line) in text.lines().enumerate() {
        let bad = |problem: String| Error::at_line(obj_path, index + 1, problem);
        let mut words = line.split_whitespace();
        let Some(kind) = words.next() else { continue };
        let (slot, arities): (usize, &[usize]) = match kind {
            "v" => (0, &[3, 4, 6]),
            "vt" => (1, &[2, 3]),
            "vn" => (2, &[3]),
            "f" => {
                let vertices: Vec<&str> = words.collect();
                if vertices.len() < 3 {
                    return Err(bad(format!("face with {} vertices (at least 3 needed)", vertices.len())));
                }
                for vertex in vertices {
                    check_face_vertex(vertex, &counts).map_err(bad)?;
                }
                continue;
            }
            _ => continue,
        };
        let numbers: Vec<f32> =
            words.map(|w| w.parse::<f32>().map_err(|_| bad(format!("`{kind}`: `{w}` is not a number")))).collect::<Result<_, _>>()?;
        if !arities.contains(&numbers.len()) {
            return Err(bad(format!("`{kind}` with {} numbers (expects {arities:?})", numbers.len())));
        }
        // A fourth `v` number is w, which tobj divides the position by.
        let values = match numbers[..] {
            [x, y, z, w] if kind == "v" => [x / w, y / w, z / w].to_vec(),
            _ => numbers,
        };
        if !values.iter().all(|v| v.is_finite()) {
            return Err(bad(format!("non-finite number in `{kind}` data")));
        }
        counts[slot] += 1;
    }
    Ok(())
}

/// One `v`, `v/vt`, `v//vn` or `v/vt/vn` of a face: 1-based, or negative counting back.
fn check_face_vertex(vertex: &str, counts: &[usize; 3]) -> Result<(), String> {
    let parts: Vec<&str> = vertex.split('/').collect();
    if parts.len() > 3 || parts[0].is_empty() {
        return Err(format!("`{vertex}` is not a face vertex (v, v/vt, v//vn or v/vt/vn)"));
    }
    for ((part, name), &count) in parts.iter().zip(["v", "vt", "vn"]).zip(counts) {
        if part.is_empty() {
            continue;
        }
        let i: i64 = part.parse().map_err(|_| format!("`{part}` is not a `{name}` index"))?;
        if i == 0 || i.unsigned_abs() > count as u64 {
            return Err(format!("`{name}` index {i} out of range: {count} `{name}` defined before this face"));
        }
    }
    Ok(())
}
