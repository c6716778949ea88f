//! The optional sidecar scene file (`<scene>.toml`). Keys are the command-line flag names.

use crate::error::Error;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Default, Clone, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct SceneFile {
    /// The OBJ, relative to this file; required when the `.toml` is given on the command line.
    pub obj: Option<PathBuf>,
    #[serde(default)]
    pub camera: CameraFile,
    #[serde(default)]
    pub render: RenderFile,
    #[serde(default)]
    pub point_light: Vec<PointLight>,
    #[serde(default)]
    pub spot_light: Vec<SpotLight>,
    #[serde(default)]
    pub dir_light: Vec<DirLight>,
    /// Constant environment radiance.
    pub environment: Option<[f32; 3]>,
}

#[derive(Debug, Default, Clone, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct CameraFile {
    pub eye: Option<[f32; 3]>,
    pub look_at: Option<[f32; 3]>,
    pub up: Option<[f32; 3]>,
    pub fov: Option<f32>,
}

/// Render defaults; each overrides the built-in default and is overridden by its flag.
#[derive(Debug, Default, Clone, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct RenderFile {
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub spp: Option<u32>,
    pub max_depth: Option<u32>,
    pub rr_depth: Option<u32>,
    pub light_select: Option<crate::light::LightSelect>,
    pub sampler: Option<crate::sampler::Sampler>,
    pub seed: Option<u64>,
    pub time: Option<f64>,
    pub target_error: Option<f32>,
    pub error_floor: Option<f32>,
    pub min_spp: Option<u32>,
    pub quality: Option<crate::preset::Quality>,
    pub denoise: Option<bool>,
    pub denoise_quality: Option<crate::denoise::DenoiseQuality>,
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct PointLight {
    pub position: [f32; 3],
    /// W/sr per channel.
    pub intensity: [f32; 3],
}

/// A spot light at `position` aimed at `look-at` (pbrt's `spot`: cone half-angle and the
/// width of its smooth edge, in degrees).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct SpotLight {
    pub position: [f32; 3],
    pub look_at: [f32; 3],
    /// W/sr per channel on the axis.
    pub intensity: [f32; 3],
    #[serde(default = "default_cone_angle")]
    pub cone_angle: f32,
    #[serde(default = "default_cone_delta")]
    pub cone_delta: f32,
}

pub fn default_cone_angle() -> f32 {
    30.0
}

pub fn default_cone_delta() -> f32 {
    5.0
}

/// A directional light travelling along `direction`, with `irradiance` in W/m².
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct DirLight {
    pub direction: [f32; 3],
    pub irradiance: [f32; 3],
}

impl RenderFile {
    /// The ranges the flags of the same names enforce.
    fn check(&self) -> Result<(), String> {
        for (key, size) in [("width", self.width), ("height", self.height)] {
            if size.is_some_and(|n| !(1..=65536).contains(&n)) {
                return Err(format!("render.{key}: must be in 1..=65536"));
            }
        }
        if self.spp == Some(0) {
            return Err("render.spp: must be at least 1".into());
        }
        if self.min_spp.is_some_and(|n| n < 8) {
            return Err("render.min-spp: must be at least 8".into());
        }
        let positive = |v: Option<f64>| v.is_none_or(|v| v.is_finite() && v > 0.0);
        let floats = [("time", self.time), ("target-error", self.target_error.map(f64::from)), ("error-floor", self.error_floor.map(f64::from))];
        match floats.iter().find(|(_, v)| !positive(*v)) {
            Some((key, _)) => Err(format!("render.{key}: must be a positive finite number")),
            None => Ok(()),
        }
    }
}

impl SpotLight {
    /// `None` unless the axis is well defined and the angles lie in (0, 180) with delta ≤ angle.
    pub fn validated(self) -> Option<SpotLight> {
        let axis_ok = (glam::Vec3A::from(self.look_at) - glam::Vec3A::from(self.position)).length() > 0.0;
        let angles_ok = self.cone_angle > 0.0 && self.cone_angle < 180.0 && (0.0..=self.cone_angle).contains(&self.cone_delta);
        (axis_ok && angles_ok && all_finite(&[self.position, self.look_at, self.intensity]) && self.intensity.iter().all(|&i| i >= 0.0))
            .then_some(self)
    }
}

impl DirLight {
    /// `None` unless the direction is non-zero and the irradiance non-negative.
    pub fn validated(self) -> Option<DirLight> {
        let ok = glam::Vec3A::from(self.direction).length() > 0.0
            && all_finite(&[self.direction, self.irradiance])
            && self.irradiance.iter().all(|&e| e >= 0.0);
        ok.then_some(self)
    }
}

fn all_finite(vectors: &[[f32; 3]]) -> bool {
    vectors.iter().flatten().all(|v| v.is_finite())
}

impl SceneFile {
    /// The scene file at `path`, and the `content_hash` of the text read.
    pub fn read(path: &Path) -> Result<(SceneFile, u128), Error> {
        let text = super::read_text(path).map_err(|e| Error::at(path, format!("cannot read scene file: {e}")))?;
        let hash = super::cache::content_hash(text.as_bytes());
        let file: SceneFile = toml::from_str(&text).map_err(|e| {
            let what = e.message().to_string();
            let mut line = e.span().map(|s| text[..s.start].lines().count().max(1));
            // toml points an unknown key at its table's header; the key's own line helps more.
            if let (Some(table), Some(key)) = (line, what.strip_prefix("unknown field `").and_then(|rest| rest.split('`').next())) {
                let is_key = |l: &str| l.split('=').next().is_some_and(|k| k.trim() == key);
                line = text.lines().skip(table - 1).position(is_key).map(|i| table + i).or(line);
            }
            match line {
                Some(line) => Error::at_line(path, line, what),
                None => Error::at(path, what),
            }
        })?;
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        let camera = &file.camera;
        let vectors = [camera.eye, camera.look_at, camera.up, file.environment];
        if !vectors.iter().flatten().all(|v| finite(v)) || !camera.fov.is_none_or(f32::is_finite) {
            return Err(Error::at(path, "non-finite number in camera or environment"));
        }
        if file.environment.is_some_and(|e| e.iter().any(|&v| v < 0.0)) {
            return Err(Error::at(path, "environment: radiance must be non-negative"));
        }
        if camera.fov.is_some_and(|fov| !(fov > 0.0 && fov < 180.0)) {
            return Err(Error::at(path, "camera.fov: the field of view must be in (0, 180) degrees"));
        }
        if let (Some(eye), Some(look_at)) = (camera.eye, camera.look_at) {
            let view = glam::Vec3A::from(look_at) - glam::Vec3A::from(eye);
            let up = camera.up.map_or(glam::Vec3A::Y, glam::Vec3A::from);
            if view.cross(up).try_normalize().is_none() {
                return Err(Error::at(path, "degenerate camera: eye = look-at, or up parallel to the view"));
            }
        }
        file.render.check().map_err(|problem| Error::at(path, problem))?;
        if file.point_light.iter().any(|l| !finite(&l.position) || !finite(&l.intensity) || l.intensity.iter().any(|&i| i < 0.0)) {
            return Err(Error::at(path, "bad point light: needs finite numbers and intensity ≥ 0"));
        }
        if file.spot_light.iter().any(|l| l.validated().is_none()) {
            return Err(Error::at(path, "bad spot light: needs position ≠ look-at, 0 ≤ cone-delta ≤ cone-angle < 180, intensity ≥ 0"));
        }
        if file.dir_light.iter().any(|l| l.validated().is_none()) {
            return Err(Error::at(path, "bad directional light: needs a non-zero direction and irradiance ≥ 0"));
        }
        Ok((file, hash))
    }
}
