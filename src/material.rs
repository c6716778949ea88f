//! Compiled materials: what a surface reflects and emits, with textures only where used.
//!
//! # MTL mapping
//! Each MTL material becomes one of the [`Surface`] kinds below. [`Material::bsdf`] resolves its
//! texture at a hit point and builds the [`Bsdf`] (see `bsdf.rs` for the models).
//!
//! | MTL | fastpt |
//! |---|---|
//! | `illum` 0 or 1 | Lambertian `Kd` (`map_Kd`); `Ks` is ignored |
//! | `illum` 2, 10 or none, `Ns` ≤ 10⁴ | Lambertian `Kd` + normalized modified Phong lobe `Ks` with exponent `Ns` |
//! | `illum` 2, 10 or none, `Ns` > 10⁴ | Lambertian `Kd` + ideal mirror `Ks` |
//! | `illum` 3, 5 or 8 | Lambertian `Kd` + ideal mirror `Ks` (`Ns` ignored); with `Kd` 0, a pure mirror |
//! | `illum` 4, 6, 7 or 9 | smooth dielectric (glass) with IOR `Ni` against vacuum; `Kd`/`Ks` ignored |
//! | `Ke` | emitted radiance, front side only, added to any of the above |
//!
//! - Defaults: a missing `Kd` is 0.5 grey when the material has no non-zero `Ks`, and 0
//!   otherwise, so `illum 3` with `Ks 1 1 1` alone is a perfect mirror. A missing `Ks` is 0, a
//!   missing `Ns` is 1, and a missing or non-positive `Ni` is 1.5.
//! - Energy: negative coefficients count as 0. Where `Kd + Ks` exceeds 1 in some channel, both
//!   are divided by the largest sum, and a lone `Kd` or `Ks` above 1 is scaled the same way.
//! - The mirror reflects exactly `Ks` at every angle (no Fresnel term; `illum 5`'s "Fresnel on" is
//!   not modelled). In the diffuse + mirror mix, the mirror is sampled with probability
//!   P_s = mean(`Ks`) / (mean(`Kd`) + mean(`Ks`)).
//! - Glass: exact unpolarized Fresnel, total internal reflection, and `Ni 1` is invisible. The
//!   front (the side the triangle's winding faces) is outside, so closed meshes must be wound
//!   outwards. Radiance is scaled by 1/η² on entering and η² on leaving, as in Mitsuba.
//! - Not read: `Ka`, `d`/`Tr`, `Tf`, and the texture maps other than `map_Kd` (`map_Ka`,
//!   `map_Ks`, `map_Ns`, `map_d` and bump maps), which `unread_textures` names for a warning.

use crate::bsdf::Bsdf;
use crate::error::Error;
use crate::scene::MaterialDesc;
use glam::{Vec2, Vec3A};
use std::borrow::Cow;
use std::path::Path;
use std::sync::Arc;

/// Albedo of faces without a material, and of a material that gives neither `Kd` nor `Ks`.
pub const DEFAULT_ALBEDO: f32 = 0.5;
/// `Ns` above which a Phong lobe is an ideal mirror. 10⁴ is the sharpest lobe the χ² tests
/// cover, a cone of about 1° (the MTL convention stops at 1000).
pub const MIRROR_SHININESS: f32 = 10_000.0;
/// IOR of glass without `Ni` (crown glass; Mitsuba's `bk7` default is 1.5046).
pub const DEFAULT_IOR: f32 = 1.5;
const DEFAULT_SHININESS: f32 = 1.0;

#[derive(Clone, Debug)]
pub enum Texture {
    Constant(Vec3A),
    Image(Arc<ImageTexture>),
}

impl Texture {
    #[inline]
    pub fn eval(&self, uv: Vec2) -> Vec3A {
        match self {
            Texture::Constant(c) => *c,
            Texture::Image(image) => image.bilinear(uv),
        }
    }

    pub fn uses_uv(&self) -> bool {
        matches!(self, Texture::Image(_))
    }
}

/// The most memory a texture's decoded image may take.
pub const MAX_TEXTURE_BYTES: u64 = 512 << 20;

/// Linear RGB texels, decoded once from sRGB at load time.
#[derive(Debug)]
pub struct ImageTexture {
    width: usize,
    height: usize,
    texels: Vec<Vec3A>,
}

impl ImageTexture {
    /// The texture at `path` and the content hash (`scene::content_hash`) of the bytes it was
    /// decoded from. The file is read once, so the hash is of what was rendered even if the
    /// file changes while it loads.
    pub fn load(path: &Path) -> Result<(ImageTexture, u128), Error> {
        let decode_error = |e: image::ImageError| match e {
            image::ImageError::Limits(_) => {
                Error::at(path, format!("texture too large: decoding it needs more than {} MiB", MAX_TEXTURE_BYTES >> 20))
            }
            e => cannot_read(path, e),
        };
        let bytes = read_texture_file(path)?;
        let hash = crate::scene::content_hash(&bytes);
        let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes));
        // As `ImageReader::open` does: the format is the extension's.
        if let Ok(format) = image::ImageFormat::from_path(path) {
            reader.set_format(format);
        }
        // The decoder checks the header's size against the limit before allocating, so a
        // header claiming 10⁶×10⁶ pixels costs nothing.
        let mut limits = image::Limits::default();
        limits.max_alloc = Some(MAX_TEXTURE_BYTES);
        reader.limits(limits);
        let image = reader.decode().map_err(decode_error)?;
        let rgb = image.to_rgb8();
        let (width, height) = (rgb.width() as usize, rgb.height() as usize);
        if width == 0 || height == 0 {
            return Err(Error::at(path, "texture has no pixels"));
        }
        let lut: Vec<f32> = (0..256).map(|i| srgb_to_linear(i as f32 / 255.0)).collect();
        let texels = rgb.pixels().map(|p| Vec3A::new(lut[p[0] as usize], lut[p[1] as usize], lut[p[2] as usize])).collect();
        Ok((ImageTexture { width, height, texels }, hash))
    }

    #[cfg(test)]
    pub fn from_texels(width: usize, height: usize, texels: Vec<Vec3A>) -> ImageTexture {
        assert_eq!(texels.len(), width * height);
        ImageTexture { width, height, texels }
    }

    /// Bilinear lookup with wrapping. OBJ's v runs up from the bottom row; images run down.
    pub fn bilinear(&self, uv: Vec2) -> Vec3A {
        let x = uv.x * self.width as f32 - 0.5;
        let y = (1.0 - uv.y) * self.height as f32 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let wrap = |i: f32, n: usize| (i as i64).rem_euclid(n as i64) as usize;
        let (xa, xb) = (wrap(x0, self.width), wrap(x0 + 1.0, self.width));
        let (ya, yb) = (wrap(y0, self.height), wrap(y0 + 1.0, self.height));
        let at = |x: usize, y: usize| self.texels[y * self.width + x];
        (at(xa, ya) * (1.0 - fx) + at(xb, ya) * fx) * (1.0 - fy) + (at(xa, yb) * (1.0 - fx) + at(xb, yb) * fx) * fy
    }
}

fn cannot_read(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::at(path, format!("cannot read texture: {e}"))
}

/// The bytes of the texture file at `path`, a regular file of at most `MAX_TEXTURE_BYTES`,
/// refused from its size before it is read into memory. An image file is rarely larger than
/// its decoded pixels, so the bound refuses almost nothing that the decode limit would take.
fn read_texture_file(path: &Path) -> Result<Vec<u8>, Error> {
    use std::io::Read;
    crate::scene::check_regular_file(path).map_err(|e| cannot_read(path, e))?;
    let too_large = || Error::at(path, format!("texture too large: the file is over {} MiB", MAX_TEXTURE_BYTES >> 20));
    let file = std::fs::File::open(path).map_err(|e| cannot_read(path, e))?;
    if file.metadata().map_err(|e| cannot_read(path, e))?.len() > MAX_TEXTURE_BYTES {
        return Err(too_large());
    }
    // Bounded again while reading, for a file that grows after the size was read.
    let mut bytes = Vec::new();
    file.take(MAX_TEXTURE_BYTES + 1).read_to_end(&mut bytes).map_err(|e| cannot_read(path, e))?;
    if bytes.len() as u64 > MAX_TEXTURE_BYTES {
        return Err(too_large());
    }
    Ok(bytes)
}

pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

pub fn linear_to_srgb(v: f32) -> f32 {
    if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

/// The kind of surface. Only its diffuse colour can be textured.
#[derive(Clone, Debug)]
pub enum Surface {
    /// Lambertian `kd` plus a normalized Phong lobe `ks` (none when `ks` is 0).
    Phong { kd: Texture, ks: Vec3A, exponent: f32 },
    /// Lambertian `kd` plus an ideal mirror `ks`.
    DiffuseMirror { kd: Texture, ks: Vec3A },
    /// Smooth dielectric; `eta` = interior IOR over exterior IOR.
    Dielectric { eta: f32 },
}

#[derive(Clone, Debug)]
pub struct Material {
    pub name: String,
    pub surface: Surface,
    /// Emitted radiance `Ke`, front side only; `None` when the material does not emit.
    pub emission: Option<Vec3A>,
    /// The BSDF of an untextured surface, built once rather than at every hit.
    constant_bsdf: Option<Bsdf>,
}

/// The material of faces without `usemtl`: Lambertian with albedo `DEFAULT_ALBEDO`.
impl Default for Material {
    fn default() -> Material {
        let surface = Surface::Phong { kd: Texture::Constant(Vec3A::splat(DEFAULT_ALBEDO)), ks: Vec3A::ZERO, exponent: DEFAULT_SHININESS };
        Material::new("(default)".into(), surface, None)
    }
}

/// The texture statements of `mtl` that fastpt does not read (the module documentation's
/// "Not read"), as the MTL spells them, so that a scene using them can say so.
pub fn unread_textures(mtl: &tobj::Material) -> Vec<&'static str> {
    let maps = [
        ("map_Ka", &mtl.ambient_texture),
        ("map_Ks", &mtl.specular_texture),
        ("map_Ns", &mtl.shininess_texture),
        ("map_d", &mtl.dissolve_texture),
        ("bump map", &mtl.normal_texture),
    ];
    maps.iter().filter(|(_, file)| file.is_some()).map(|&(statement, _)| statement).collect()
}

impl Material {
    /// Applies the MTL mapping of the module documentation.
    pub fn from_desc(desc: &MaterialDesc) -> Material {
        let m = &desc.mtl;
        let ks = m.specular.map_or(Vec3A::ZERO, Vec3A::from);
        let kd = match &desc.diffuse_texture {
            Some(image) => Texture::Image(image.clone()),
            None => {
                let missing = if ks.max_element() > 0.0 { Vec3A::ZERO } else { Vec3A::splat(DEFAULT_ALBEDO) };
                Texture::Constant(m.diffuse.map_or(missing, Vec3A::from))
            }
        };
        let exponent = m.shininess.unwrap_or(DEFAULT_SHININESS);
        let surface = match m.illumination_model {
            Some(0 | 1) => Surface::Phong { kd, ks: Vec3A::ZERO, exponent },
            Some(3 | 5 | 8) => Surface::DiffuseMirror { kd, ks },
            Some(4 | 6 | 7 | 9) => Surface::Dielectric { eta: m.optical_density.filter(|&ni| ni > 0.0).unwrap_or(DEFAULT_IOR) },
            _ if exponent > MIRROR_SHININESS => Surface::DiffuseMirror { kd, ks },
            _ => Surface::Phong { kd, ks, exponent },
        };
        Material::new(m.name.clone(), surface, m.emissive.map(Vec3A::from).filter(|e| e.max_element() > 0.0))
    }

    fn new(name: String, surface: Surface, emission: Option<Vec3A>) -> Material {
        let mut material = Material { name, surface, emission, constant_bsdf: None };
        if !material.uses_uv() {
            material.constant_bsdf = Some(material.build_bsdf(Vec2::ZERO));
        }
        material
    }

    /// The BSDF at a hit point with texture coordinates `uv`: borrowed for an untextured
    /// surface, so a hit copies nothing.
    #[inline]
    pub fn bsdf(&self, uv: Vec2) -> Cow<'_, Bsdf> {
        match &self.constant_bsdf {
            Some(bsdf) => Cow::Borrowed(bsdf),
            None => Cow::Owned(self.build_bsdf(uv)),
        }
    }

    fn build_bsdf(&self, uv: Vec2) -> Bsdf {
        match &self.surface {
            Surface::Phong { kd, ks, exponent } => Bsdf::phong(kd.eval(uv), *ks, *exponent),
            Surface::DiffuseMirror { kd, ks } => Bsdf::diffuse_mirror(kd.eval(uv), *ks),
            Surface::Dielectric { eta } => Bsdf::dielectric(*eta),
        }
    }

    /// The albedo of an untextured Lambertian surface: the one BSDF the shading lanes take.
    #[inline]
    pub fn lambertian_albedo(&self) -> Option<Vec3A> {
        match self.constant_bsdf {
            Some(Bsdf::Lambertian { albedo }) => Some(albedo),
            _ => None,
        }
    }

    pub fn uses_uv(&self) -> bool {
        match &self.surface {
            Surface::Phong { kd, .. } | Surface::DiffuseMirror { kd, .. } => kd.uses_uv(),
            Surface::Dielectric { .. } => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_trips() {
        for i in 0..=20 {
            let v = i as f32 / 20.0;
            assert!((linear_to_srgb(srgb_to_linear(v)) - v).abs() < 1e-5);
        }
    }

    #[test]
    fn bilinear_wraps_and_flips_v() {
        // 2×1 texture: left red, right green. v is irrelevant for a single row.
        let tex = ImageTexture::from_texels(2, 1, vec![Vec3A::X, Vec3A::Y]);
        assert!((tex.bilinear(Vec2::new(0.25, 0.5)) - Vec3A::X).length() < 1e-6);
        assert!((tex.bilinear(Vec2::new(0.75, 0.5)) - Vec3A::Y).length() < 1e-6);
        // Halfway across the wrap seam, the two texels blend equally.
        assert!((tex.bilinear(Vec2::new(1.0, 0.5)) - Vec3A::new(0.5, 0.5, 0.0)).length() < 1e-6);
        assert!((tex.bilinear(Vec2::new(2.25, 0.5)) - Vec3A::X).length() < 1e-6);
        // 1×2 texture: top row red. OBJ v = 1 is the top of the image.
        let tall = ImageTexture::from_texels(1, 2, vec![Vec3A::X, Vec3A::Y]);
        assert!((tall.bilinear(Vec2::new(0.5, 0.75)) - Vec3A::X).length() < 1e-6);
    }

    /// An MTL material with the given statements (`None`: absent).
    fn mtl(illum: Option<u8>, kd: Option<[f32; 3]>, ks: Option<[f32; 3]>, ns: Option<f32>, ni: Option<f32>) -> tobj::Material {
        tobj::Material {
            name: "m".into(),
            illumination_model: illum,
            diffuse: kd,
            specular: ks,
            shininess: ns,
            optical_density: ni,
            ..Default::default()
        }
    }

    /// The BSDF at uv (0, 0) of an untextured MTL material.
    fn bsdf_of(mtl: tobj::Material) -> Bsdf {
        Material::from_desc(&MaterialDesc { mtl, diffuse_texture: None }).bsdf(Vec2::ZERO).into_owned()
    }

    #[test]
    fn mtl_mapping() {
        let (half, grey, ks3) = (Vec3A::splat(0.5), Vec3A::splat(DEFAULT_ALBEDO), Vec3A::splat(0.3));
        let (h, k) = (Some([0.5; 3]), Some([0.3; 3]));
        assert_eq!(bsdf_of(mtl(None, None, None, None, None)), Bsdf::lambertian(grey));
        assert_eq!(bsdf_of(mtl(None, Some([0.2, 0.3, 0.4]), Some([0.0; 3]), None, None)), Bsdf::lambertian(Vec3A::new(0.2, 0.3, 0.4)));
        assert_eq!(bsdf_of(mtl(Some(1), h, h, Some(20.0), None)), Bsdf::lambertian(half), "illum 1 has no specular");
        assert_eq!(bsdf_of(mtl(Some(2), h, k, Some(20.0), None)), Bsdf::phong(half, ks3, 20.0));
        assert_eq!(bsdf_of(mtl(None, h, k, Some(20.0), None)), Bsdf::phong(half, ks3, 20.0), "no illum: as illum 2");
        assert_eq!(bsdf_of(mtl(Some(2), None, k, None, None)), Bsdf::phong(Vec3A::ZERO, ks3, DEFAULT_SHININESS), "Ks without Kd");
        assert_eq!(bsdf_of(mtl(Some(2), None, k, Some(1e4), None)), Bsdf::phong(Vec3A::ZERO, ks3, 1e4), "the threshold is glossy");
        assert_eq!(bsdf_of(mtl(Some(2), h, k, Some(10_001.0), None)), Bsdf::diffuse_mirror(half, ks3));
        // The mirror reflects exactly Ks.
        assert_eq!(bsdf_of(mtl(Some(3), None, Some([1.0; 3]), None, None)), Bsdf::Mirror { reflectance: Vec3A::ONE });
        let coloured = Some([0.9, 0.8, 0.7]);
        assert_eq!(bsdf_of(mtl(Some(3), Some([0.0; 3]), coloured, Some(5.0), None)), Bsdf::Mirror { reflectance: Vec3A::new(0.9, 0.8, 0.7) });
        for illum in [3, 5, 8] {
            assert_eq!(bsdf_of(mtl(Some(illum), h, k, None, None)), Bsdf::diffuse_mirror(half, ks3), "illum {illum}");
        }
        for illum in [4, 6, 7, 9] {
            assert_eq!(bsdf_of(mtl(Some(illum), h, k, None, Some(1.33))), Bsdf::Dielectric { eta: 1.33 }, "illum {illum}");
        }
        assert_eq!(bsdf_of(mtl(Some(7), None, None, None, None)), Bsdf::Dielectric { eta: DEFAULT_IOR });
        assert_eq!(bsdf_of(mtl(Some(7), None, None, None, Some(0.0))), Bsdf::Dielectric { eta: DEFAULT_IOR });
        assert_eq!(bsdf_of(mtl(Some(7), None, None, None, Some(1.0))), Bsdf::Dielectric { eta: 1.0 });
        // Kd + Ks = 1.5 in red: both are divided by 1.5.
        let Bsdf::Phong { kd, ks, .. } = bsdf_of(mtl(Some(2), Some([0.9, 0.3, 0.3]), Some([0.6; 3]), Some(10.0), None)) else { panic!("not Phong") };
        assert!((kd - Vec3A::new(0.6, 0.2, 0.2)).abs().max_element() < 1e-6 && (ks - Vec3A::splat(0.4)).abs().max_element() < 1e-6);
    }

    #[test]
    fn emission_and_default_material() {
        let light = tobj::Material { emissive: Some([1.0, 2.0, 3.0]), ..mtl(None, Some([0.0; 3]), None, None, None) };
        let light = Material::from_desc(&MaterialDesc { mtl: light, diffuse_texture: None });
        assert_eq!(light.emission, Some(Vec3A::new(1.0, 2.0, 3.0)));
        assert_eq!(*light.bsdf(Vec2::ZERO), Bsdf::lambertian(Vec3A::ZERO));
        let dark = tobj::Material { emissive: Some([0.0; 3]), ..mtl(None, None, None, None, None) };
        assert_eq!(Material::from_desc(&MaterialDesc { mtl: dark, diffuse_texture: None }).emission, None);
        let default = Material::default();
        assert_eq!(*default.bsdf(Vec2::ZERO), Bsdf::Lambertian { albedo: Vec3A::splat(DEFAULT_ALBEDO) });
        assert!(!default.uses_uv() && default.emission.is_none());
    }

    #[test]
    fn only_textured_diffuse_surfaces_use_uv() {
        let image = Arc::new(ImageTexture::from_texels(2, 1, vec![Vec3A::X, Vec3A::Y]));
        let textured =
            |illum| Material::from_desc(&MaterialDesc { mtl: mtl(Some(illum), None, None, None, None), diffuse_texture: Some(image.clone()) });
        assert!(textured(2).uses_uv() && textured(3).uses_uv());
        assert!(!textured(7).uses_uv(), "glass ignores map_Kd");
        assert_eq!(*textured(2).bsdf(Vec2::new(0.25, 0.5)), Bsdf::lambertian(Vec3A::X));
    }
}
