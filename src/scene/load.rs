//! OBJ + MTL (+ sidecar `.toml`) to a validated `SceneDesc`. Every error names its file.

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

/// The scene as loaded: plain data, validated, before compilation.
#[derive(Debug, Clone)]
pub struct SceneDesc {
    pub obj_path: PathBuf,
    pub positions: Vec<Vec3A>,
    /// Per-vertex shading normals, only when the OBJ has `vn` (zero where a mesh lacks them).
    pub normals: Option<Vec<Vec3A>>,
    /// Per-vertex texture coordinates, only when a material has a texture.
    pub uvs: Option<Vec<Vec2>>,
    pub triangles: Vec<[u32; 3]>,
    /// Material index per triangle; `materials.len()` means the default material.
    pub triangle_material: Vec<u32>,
    pub materials: Vec<MaterialDesc>,
    pub file: SceneFile,
}

/// Loads `path`: an OBJ (with `<name>.toml` beside it if present) or a `.toml` naming its OBJ.
pub fn load(path: &Path) -> Result<SceneDesc, Error> {
    let (obj_path, file) = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml")) {
        let file = SceneFile::read(path)?;
        let obj = file.obj.clone().ok_or_else(|| Error::at(path, "missing `obj = \"<file>.obj\"`"))?;
        (path.parent().unwrap_or(Path::new("")).join(obj), file)
    } else {
        let sidecar = path.with_extension("toml");
        let file = if sidecar.is_file() { SceneFile::read(&sidecar)? } else { SceneFile::default() };
        (path.to_path_buf(), file)
    };
    load_obj(&obj_path, file)
}

fn load_obj(obj_path: &Path, file: SceneFile) -> Result<SceneDesc, Error> {
    let text = std::fs::read_to_string(obj_path).map_err(|e| Error::at(obj_path, format!("cannot read OBJ: {e}")))?;
    let dir = obj_path.parent().unwrap_or(Path::new("")).to_path_buf();
    let mtl_error: RefCell<Option<Error>> = RefCell::new(None);
    let options = tobj::LoadOptions { single_index: true, triangulate: true, ignore_points: true, ignore_lines: true };
    let loaded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        tobj::load_obj_buf(&mut text.as_bytes(), &options, |name| {
            let mtl_path = dir.join(name);
            let result = std::fs::read_to_string(&mtl_path)
                .map_err(|e| Error::at(&mtl_path, format!("cannot read MTL (named by {}): {e}", obj_path.display())))
                .and_then(|t| mtl::parse(&mtl_path, &t));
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
    let materials = materials.map_err(|e| Error::at(obj_path, format!("bad material library: {e}")))?;
    let materials = materials
        .into_iter()
        .map(|m| {
            let diffuse_texture = match &m.diffuse_texture {
                Some(name) => Some(Arc::new(ImageTexture::load(&dir.join(name))?)),
                None => None,
            };
            Ok(MaterialDesc { mtl: m, diffuse_texture })
        })
        .collect::<Result<Vec<_>, Error>>()?;

    let any_normals = models.iter().any(|m| !m.mesh.normals.is_empty());
    let any_texture = materials.iter().any(|m| m.diffuse_texture.is_some());
    let mut desc = SceneDesc {
        obj_path: obj_path.to_path_buf(),
        positions: Vec::new(),
        normals: any_normals.then(Vec::new),
        uvs: any_texture.then(Vec::new),
        triangles: Vec::new(),
        triangle_material: Vec::new(),
        materials,
        file,
    };
    let default_material = desc.materials.len() as u32;
    for model in &models {
        let mesh = &model.mesh;
        let base = desc.positions.len() as u32;
        let count = mesh.positions.len() / 3;
        desc.positions.extend(mesh.positions.chunks_exact(3).map(|p| Vec3A::new(p[0], p[1], p[2])));
        if let Some(normals) = &mut desc.normals {
            if mesh.normals.len() == mesh.positions.len() {
                normals.extend(mesh.normals.chunks_exact(3).map(|n| Vec3A::new(n[0], n[1], n[2])));
            } else {
                normals.extend(std::iter::repeat_n(Vec3A::ZERO, count));
            }
        }
        if let Some(uvs) = &mut desc.uvs {
            if mesh.texcoords.len() == 2 * count {
                uvs.extend(mesh.texcoords.chunks_exact(2).map(|t| Vec2::new(t[0], t[1])));
            } else {
                uvs.extend(std::iter::repeat_n(Vec2::ZERO, count));
            }
        }
        let material = mesh.material_id.map_or(default_material, |m| m as u32);
        for tri in mesh.indices.chunks_exact(3) {
            desc.triangles.push([base + tri[0], base + tri[1], base + tri[2]]);
            desc.triangle_material.push(material);
        }
    }
    let finite3 = |v: &[Vec3A]| v.iter().all(|p| p.is_finite());
    let finite_uv = desc.uvs.as_ref().is_none_or(|u| u.iter().all(|t| t.is_finite()));
    if !finite3(&desc.positions) || !desc.normals.as_deref().is_none_or(finite3) || !finite_uv {
        return Err(non_finite_error(obj_path, &text));
    }
    if desc.triangles.is_empty() {
        return Err(Error::at(obj_path, "no faces to render"));
    }
    Ok(desc)
}

/// Names the first `v`/`vn`/`vt` line with a NaN or infinite number.
fn non_finite_error(obj_path: &Path, text: &str) -> Error {
    for (index, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        if let Some(kind @ ("v" | "vn" | "vt")) = words.next() {
            if words.any(|w| w.parse::<f32>().is_ok_and(|v| !v.is_finite())) {
                return Error::at_line(obj_path, index + 1, format!("non-finite number in `{kind}` data"));
            }
        }
    }
    Error::at(obj_path, "non-finite vertex data")
}
