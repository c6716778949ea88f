//! Scenes: loading (`load`), and the compiled form the integrator renders (`Scene`), which
//! holds only what the scene uses: no normal or UV arrays it lacks, no textures it lacks.

mod cache;
mod file;
mod load;
mod mtl;

pub(crate) use cache::content_hash;
pub use cache::{CacheUse, SceneCache, Source};
pub use file::{default_cone_delta, CameraFile, DirLight, PointLight, RenderFile, SceneFile, SpotLight};
pub use load::{load, load_cached, Geometry, MaterialDesc, SceneDesc};

/// Fails unless `path` is a regular file (or a link to one): a device such as `/dev/zero` or
/// a pipe has no end, and reading it whole would never finish.
pub(crate) fn check_regular_file(path: &std::path::Path) -> Result<(), String> {
    match std::fs::metadata(path) {
        Ok(m) if !m.is_file() => Err("not a regular file".into()),
        Ok(_) => Ok(()),
        Err(e) => Err(e.to_string()),
    }
}

/// The text of the scene input at `path`, a regular file (`check_regular_file`).
pub(crate) fn read_text(path: &std::path::Path) -> Result<String, String> {
    check_regular_file(path)?;
    std::fs::read_to_string(path).map_err(|e| e.to_string())
}

use crate::accel::{Hit, Mesh};
use crate::geometry::{ErrPoint, ErrPointX8};
use crate::light::{Light, LightCollection, LightSelect};
use crate::material::Material;
use crate::simd::{f32x8, Vec3x8, LANES};
use glam::{Vec2, Vec3A};
use rayon::prelude::*;
use std::sync::Arc;

/// See `Scene::precision_warning`.
pub const FAR_LIMIT: f32 = 1000.0;

/// Triangles from which `Scene::prefetch_hits` pays: their records (material, corners, face
/// normal: 32 bytes) then outgrow a 1 MiB L2 cache.
const PREFETCH_TRIANGLES: usize = 1 << 15;

pub struct Scene {
    pub positions: Arc<Vec<Vec3A>>,
    pub triangles: Arc<Vec<[u32; 3]>>,
    /// Unit geometric normal per triangle, from its winding: precomputed because every hit
    /// needs one.
    face_normals: Vec<Vec3A>,
    normals: Option<Arc<Vec<Vec3A>>>,
    uvs: Option<Vec<Vec2>>,
    triangle_material: Vec<u32>,
    pub materials: Vec<Material>,
    pub lights: LightCollection,
    pub bounds: (Vec3A, Vec3A),
    /// Zero-area or non-finite-area triangles left out.
    pub skipped_triangles: usize,
    /// Triangles left out because an earlier one has the same three corners (in any order):
    /// a duplicate emitter would double what light sampling sees but not what rays hit.
    pub duplicate_triangles: usize,
    /// True when the scene had no emitter and a white environment was added.
    pub default_environment: bool,
}

/// What the integrator needs at a hit point.
#[derive(Clone, Copy, Debug)]
pub struct Interaction {
    pub p: ErrPoint,
    /// Unit geometric normal of the triangle's winding (front side).
    pub ng: Vec3A,
    /// Unit shading normal, on the same side as `ng` and as `ng` on the side of `wo`.
    pub ns: Vec3A,
    pub uv: Vec2,
    pub material: u32,
}

/// The values of `values` at each lane's three corners, as lanes per corner.
#[inline(always)]
fn gather_corners(values: &[Vec3A], corners: &[[u32; 3]; LANES]) -> [Vec3x8; 3] {
    let mut v = [[Vec3A::ZERO; LANES]; 3];
    for (i, c) in corners.iter().enumerate() {
        for k in 0..3 {
            v[k][i] = values[c[k] as usize];
        }
    }
    [Vec3x8::from_lanes(&v[0]), Vec3x8::from_lanes(&v[1]), Vec3x8::from_lanes(&v[2])]
}

/// `Interaction` for eight lanes, without texture coordinates or material.
#[derive(Clone, Copy, Debug)]
pub struct InteractionX8 {
    pub p: ErrPointX8,
    pub ng: Vec3x8,
    pub ns: Vec3x8,
}

/// Extra lights and the environment, from the scene file and the command line.
#[derive(Clone, Debug, Default)]
pub struct ExtraLights {
    pub point_lights: Vec<PointLight>,
    pub spot_lights: Vec<SpotLight>,
    pub dir_lights: Vec<DirLight>,
    pub environment: Option<Vec3A>,
}

/// The triangles of `g` (increasing indices) that repeat the corners of an earlier one with
/// positive area: by position, not index, since exporters repeat vertices; -0.0 and 0.0 are
/// one corner. Sorting (hash, index) records finds them in parallel, where a hash set of the
/// corner sets took 0.4 s of a 1.3M-triangle load.
fn duplicates(g: &Geometry) -> Vec<u32> {
    // Sorting 16-byte (hash, index) records, not the 40-byte corner sets themselves: on the
    // 1.3M-triangle sphere that sort was the largest item of a load from the scene cache.
    // Every triangle's, so that rayon writes the list in place (filtering out the zero-area
    // ones first made it collect pieces and join them).
    let mut records: Vec<(u64, u32)> = (0..g.triangles.len() as u32).into_par_iter().map(|i| (corner_hash(&corner_set(g, i)), i)).collect();
    records.par_sort_unstable();
    duplicates_among(g, &records)
}

/// `duplicates` from `records`, the (hash of `corner_set(i)`, i) of every triangle i, sorted:
/// a triangle is a duplicate if an earlier one has its corner set (the same hash, then the
/// same corners, so that a collision is no duplicate) and its area is positive. Equal corner
/// sets have equal areas, so the area is asked only of the (few) repeats.
fn duplicates_among(g: &Geometry, records: &[(u64, u32)]) -> Vec<u32> {
    let mut duplicates = Vec::new();
    for run in records.chunk_by(|a, b| a.0 == b.0).filter(|run| run.len() > 1) {
        // Sorted, not each compared with every earlier one: n log n for any run, even one of
        // crafted hash collisions.
        // Equal corner sets end up adjacent, the earliest triangle first.
        let mut sets: Vec<([[u32; 3]; 3], u32)> = run.iter().map(|&(_, i)| (corner_set(g, i), i)).collect();
        sets.sort_unstable();
        for pair in sets.windows(2) {
            if pair[0].0 == pair[1].0 && with_area(&g.positions, &g.triangles[pair[1].1 as usize]).is_some() {
                duplicates.push(pair[1].1);
            }
        }
    }
    duplicates.sort_unstable();
    duplicates
}

/// Triangle `i`'s corner positions as bits (−0 as +0), in order, so that equal sets compare
/// equal whatever the winding or the vertices' indices.
#[inline]
fn corner_set(g: &Geometry, i: u32) -> [[u32; 3]; 3] {
    let mut corners = g.triangles[i as usize].map(|v| (g.positions[v as usize] + Vec3A::ZERO).to_array().map(f32::to_bits));
    corners.sort_unstable();
    corners
}

#[inline]
fn corner_hash(corners: &[[u32; 3]; 3]) -> u64 {
    let mut bytes = [0u8; 36];
    for (chunk, word) in bytes.chunks_exact_mut(4).zip(corners.as_flattened()) {
        chunk.copy_from_slice(&word.to_le_bytes());
    }
    xxhash_rust::xxh3::xxh3_64(&bytes)
}

/// Triangle `tri`'s corners, their cross product and its area, if the area is positive and
/// finite: the triangles a scene keeps (`Scene::skipped_triangles`).
#[inline]
fn with_area(positions: &[Vec3A], tri: &[u32; 3]) -> Option<([Vec3A; 3], Vec3A, f32)> {
    let p = tri.map(|i| positions[i as usize]);
    let cross = (p[1] - p[0]).cross(p[2] - p[0]);
    let area = 0.5 * cross.length();
    (area > 0.0 && area.is_finite()).then_some((p, cross, area))
}

impl Scene {
    pub fn compile(desc: &SceneDesc, extra: &ExtraLights, select: LightSelect) -> Scene {
        let mut materials: Vec<Material> = desc.materials.iter().map(Material::from_desc).collect();
        materials.push(Material::default());

        let g = &desc.geometry;
        let mut duplicate = vec![false; g.triangles.len()];
        for &d in &g.duplicates {
            duplicate[d as usize] = true;
        }
        // Each triangle's unit face normal, or zero (which a unit vector never is) when it is
        // left out; in parallel, as the pages of these arrays take most of the time.
        let mut face_normals: Vec<Vec3A> = (g.triangles.par_iter().zip(&duplicate))
            .map(|(tri, &duplicate)| match with_area(&g.positions, tri) {
                Some((_, cross, _)) if !duplicate => cross.normalize(),
                _ => Vec3A::ZERO,
            })
            .collect();
        let kept = |n: &Vec3A| *n != Vec3A::ZERO;
        let kept_count = face_normals.par_iter().filter(|n| kept(n)).count();
        let duplicate_triangles = g.duplicates.len();
        let skipped_triangles = g.triangles.len() - kept_count - duplicate_triangles;
        let (lo, hi) = (face_normals.par_iter().zip(g.triangles.par_iter()))
            .filter(|(n, _)| kept(n))
            .flat_map_iter(|(_, tri)| tri.map(|v| g.positions[v as usize]))
            .fold(|| (Vec3A::splat(f32::INFINITY), Vec3A::splat(f32::NEG_INFINITY)), |(lo, hi), p| (lo.min(p), hi.max(p)))
            .reduce(|| (Vec3A::splat(f32::INFINITY), Vec3A::splat(f32::NEG_INFINITY)), |a, b| (a.0.min(b.0), a.1.max(b.1)));
        // The emitting triangles, numbered as the kept ones are.
        let mut lights = Vec::new();
        let mut tri = 0;
        for ((&material, face), corners) in g.triangle_material.iter().zip(&face_normals).zip(g.triangles.iter()) {
            if !kept(face) {
                continue;
            }
            if let Some(radiance) = materials[material as usize].emission {
                let (p, _, area) = with_area(&g.positions, corners).expect("a kept triangle has an area");
                lights.push(Light::Triangle { tri, p, n: *face, area, radiance });
            }
            tri += 1;
        }
        // Only a scene that leaves triangles out gets arrays of its own; the rest share the
        // loaded ones.
        let (triangles, triangle_material) = if kept_count == g.triangles.len() {
            (g.triangles.clone(), g.triangle_material.clone())
        } else {
            let kept_triangles = g.triangles.iter().zip(&face_normals).filter(|(_, n)| kept(n)).map(|(t, _)| *t).collect();
            let kept_materials = g.triangle_material.iter().zip(&face_normals).filter(|(_, n)| kept(n)).map(|(m, _)| *m).collect();
            face_normals.retain(kept);
            (Arc::new(kept_triangles), kept_materials)
        };
        let (lo, hi) = if triangles.is_empty() { (Vec3A::ZERO, Vec3A::ZERO) } else { (lo, hi) };
        let radius = 0.5 * (hi - lo).length();
        lights.extend(extra.point_lights.iter().map(|l| Light::Point { position: l.position.into(), intensity: l.intensity.into() }));
        lights.extend(extra.spot_lights.iter().map(|l| Light::Spot {
            position: l.position.into(),
            axis: (Vec3A::from(l.look_at) - Vec3A::from(l.position)).normalize(),
            intensity: l.intensity.into(),
            cos_falloff_start: (l.cone_angle - l.cone_delta).to_radians().cos(),
            cos_cutoff: l.cone_angle.to_radians().cos(),
        }));
        lights.extend(
            extra.dir_lights.iter().map(|l| Light::Directional { direction: Vec3A::from(l.direction).normalize(), irradiance: l.irradiance.into() }),
        );
        let default_environment = lights.is_empty() && extra.environment.is_none();
        let environment = if default_environment { Some(Vec3A::ONE) } else { extra.environment };
        if let Some(radiance) = environment {
            lights.push(Light::Environment { radiance });
        }
        let any_uv = materials.iter().any(Material::uses_uv);
        Scene {
            positions: g.positions.clone(),
            lights: LightCollection::new(lights, triangles.len(), select, radius),
            triangles,
            face_normals,
            normals: g.normals.clone(),
            uvs: if any_uv { g.uvs.clone() } else { None },
            triangle_material,
            materials,
            bounds: (lo, hi),
            skipped_triangles,
            duplicate_triangles,
            default_environment,
        }
    }

    /// A warning when the scene (or the camera at `eye`) lies so far from the origin, for its
    /// size, that f32 rounding can show: vertices round to half an ulp of their coordinates
    /// and ray origins move off the surface by their error bound plus an ulp or two, about
    /// (γ(7) + 2ε)·|p|. Past `FAR_LIMIT` times the scene's diagonal that is more than 7·10⁻⁴
    /// of its size, and light leaks at edges and corners (measured: a furnace 3·10⁴ times
    /// its size away lost 0.6% of its energy, the Cornell box at 10⁴ times went wrong at
    /// 32² and 64 spp; at 10³ times neither did).
    pub fn precision_warning(&self, eye: Vec3A) -> Option<String> {
        let size = (self.bounds.1 - self.bounds.0).length();
        let distance = self.bounds.0.abs().max(self.bounds.1.abs()).max(eye.abs()).max_element();
        #[allow(clippy::neg_cmp_op_on_partial_ord)] // NaN-aware: a NaN distance warns nothing.
        if !(distance > FAR_LIMIT * size) {
            return None;
        }
        Some(format!(
            "the scene is {distance:.3e} from the origin, {:.0} times its size ({size:.3e}): f32 precision moves ray origins by up to {:.1e} there, \
             so light may leak at edges and corners from {:.3e} ({FAR_LIMIT} times its size) on; move the scene nearer the origin",
            distance / size,
            (crate::geometry::gamma(7) + 2.0 * f32::EPSILON) * distance,
            FAR_LIMIT * size,
        ))
    }

    pub fn mesh(&self) -> Mesh {
        Mesh { positions: self.positions.clone(), indices: self.triangles.clone() }
    }

    /// Starts loading what shading reads first of each hit's triangle (its material, corners
    /// and face normal), so that the cache misses of a batch overlap instead of each stalling
    /// its own vertex: on the 1.3M-triangle sphere, 6% fewer profile samples. Scenes whose
    /// triangle records fit in the L2 cache skip it, as it would only cost instructions.
    #[inline(always)]
    #[cfg_attr(not(target_arch = "x86_64"), allow(unused_variables))]
    pub fn prefetch_hits(&self, hits: &[Hit]) {
        #[cfg(target_arch = "x86_64")]
        if self.triangles.len() > PREFETCH_TRIANGLES {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            for hit in hits {
                let i = hit.prim as usize;
                if i < self.triangle_material.len() {
                    // SAFETY: SSE is in the x86-64 baseline, and a prefetch never faults.
                    unsafe {
                        _mm_prefetch::<_MM_HINT_T0>(self.triangle_material.as_ptr().wrapping_add(i).cast());
                        _mm_prefetch::<_MM_HINT_T0>(self.triangles.as_ptr().wrapping_add(i).cast());
                        _mm_prefetch::<_MM_HINT_T0>(self.face_normals.as_ptr().wrapping_add(i).cast());
                    }
                }
            }
        }
    }

    /// The material of triangle `prim`.
    #[inline]
    pub fn material(&self, prim: u32) -> &Material {
        &self.materials[self.triangle_material[prim as usize] as usize]
    }

    /// `interaction` for eight hits at once, `hits[i]` seen from lane i of `wo`, without
    /// texture coordinates or material (the lanes shade untextured surfaces). The corners are
    /// read hit by hit; the arithmetic runs in lanes, with the scalar code's bits.
    #[inline(always)]
    pub fn interactions_x8(&self, hits: &[Hit; LANES], wo: Vec3x8) -> InteractionX8 {
        // Loops, not `array::map`, as in `Vec3x8::from_lanes`.
        let (mut corners, mut ng, mut b1, mut b2) = ([[0; 3]; LANES], [Vec3A::ZERO; LANES], [0.0; LANES], [0.0; LANES]);
        for (i, hit) in hits.iter().enumerate() {
            (corners[i], ng[i], b1[i], b2[i]) = (self.triangles[hit.prim as usize], self.face_normals[hit.prim as usize], hit.u, hit.v);
        }
        let (b1, b2) = (f32x8::from(b1), f32x8::from(b2));
        let b0 = f32x8::ONE - b1 - b2;
        let p = gather_corners(&self.positions, &corners);
        let p = ErrPointX8::from_barycentric(p[0], p[1], p[2], b0, b1, b2);
        let ng = Vec3x8::from_lanes(&ng);
        let ns = match &self.normals {
            Some(n) => {
                let n = gather_corners(n, &corners);
                let ns = n[0].scale(b0) + n[1].scale(b1) + n[2].scale(b2);
                let rcp = f32x8::ONE / ns.dot(ns).sqrt();
                let ns = Vec3x8::select(rcp.is_finite() & rcp.simd_gt(f32x8::ZERO), ns.scale(rcp), ng);
                let ns = Vec3x8::select(ns.dot(ng).simd_lt(f32x8::ZERO), -ns, ns);
                Vec3x8::select((wo.dot(ns) * wo.dot(ng)).simd_gt(f32x8::ZERO), ns, ng)
            }
            None => ng,
        };
        InteractionX8 { p, ng, ns }
    }

    /// The surface point for a hit seen from direction `wo` (towards the viewer), computed
    /// from its barycentrics (not from `org + t·dir`, whose error grows with distance).
    #[inline]
    pub fn interaction(&self, hit: &Hit, wo: Vec3A) -> Interaction {
        let idx = self.triangles[hit.prim as usize];
        let [p0, p1, p2] = idx.map(|i| self.positions[i as usize]);
        let (b1, b2) = (hit.u, hit.v);
        let b0 = 1.0 - b1 - b2;
        let p = ErrPoint::from_barycentric(p0, p1, p2, b0, b1, b2);
        let ng = self.face_normals[hit.prim as usize];
        let ns = match &self.normals {
            Some(n) => {
                let [n0, n1, n2] = idx.map(|i| n[i as usize]);
                let ns = (b0 * n0 + b1 * n1 + b2 * n2).try_normalize().unwrap_or(ng);
                let ns = if ns.dot(ng) < 0.0 { -ns } else { ns };
                // A consistent frame: where wo lies between the geometric and the shading
                // tangent planes, shade with the geometric normal (no black rims, no leaks).
                if wo.dot(ns) * wo.dot(ng) > 0.0 {
                    ns
                } else {
                    ng
                }
            }
            None => ng,
        };
        let uv = match &self.uvs {
            Some(t) => {
                let [t0, t1, t2] = idx.map(|i| t[i as usize]);
                b0 * t0 + b1 * t1 + b2 * t2
            }
            None => Vec2::ZERO,
        };
        Interaction { p, ng, ns, uv, material: self.triangle_material[hit.prim as usize] }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicates_are_later_triangles_with_an_earlier_ones_corners_and_positive_area() {
        let positions = vec![Vec3A::ZERO, Vec3A::X, Vec3A::Y, Vec3A::new(-0.0, 0.0, 0.0), Vec3A::Z, Vec3A::new(2.0, 0.0, 0.0)];
        // A; A in another order; B; A through -0.0; a collinear C twice.
        let triangles = vec![[0, 1, 2], [2, 0, 1], [0, 1, 4], [3, 1, 2], [0, 1, 5], [5, 1, 0]];
        let g = Geometry {
            positions: Arc::new(positions),
            normals: None,
            uvs: None,
            triangle_material: vec![0; triangles.len()],
            triangles: Arc::new(triangles),
            duplicates: Vec::new(),
        };
        assert_eq!(duplicates(&g), [1, 3]);
        // Every hash colliding: only equal corner sets make duplicates.
        let mut records: Vec<(u64, u32)> = (0..g.triangles.len() as u32).map(|i| (7, i)).collect();
        records.sort_unstable();
        assert_eq!(duplicates_among(&g, &records), [1, 3]);
    }

    #[test]
    fn lane_interactions_give_the_scalar_bits() {
        // Smooth normals (the sphere) and flat walls, hit at random barycentrics, seen from
        // random sides, including grazing ones where the shading normal gives way to ng.
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/displaced-sphere/displaced-sphere.obj");
        let scene = Scene::compile(&load(&path).unwrap(), &ExtraLights::default(), LightSelect::Power);
        assert!(scene.normals.is_some());
        let bits = |v: Vec3A| v.to_array().map(f32::to_bits);
        let rng = crate::sampling::Rng::new(3, 0, 0);
        for group in 0..200u32 {
            let draw = |lane: u32, dim: u32| rng.get2(64 * group + 8 * lane + dim);
            let hits: [Hit; LANES] = std::array::from_fn(|i| {
                let prim = (draw(i as u32, 0)[0] * scene.triangles.len() as f32) as u32;
                let [_, u, v] = crate::sampling::square_to_triangle(draw(i as u32, 1));
                Hit { t: 1.0, prim: prim.min(scene.triangles.len() as u32 - 1), u, v }
            });
            let wo: [Vec3A; LANES] = std::array::from_fn(|i| {
                let n = scene.face_normals[hits[i].prim as usize];
                let w = crate::sampling::square_to_uniform_sphere(draw(i as u32, 2));
                // Every other lane nearly tangent to the triangle.
                if i % 2 == 0 {
                    w
                } else {
                    (w - n * n.dot(w) + n * 1e-3).normalize()
                }
            });
            let lanes = scene.interactions_x8(&hits, Vec3x8::from_lanes(&wo));
            let (p, err, ng, ns) = (lanes.p.p.lanes(), lanes.p.err.lanes(), lanes.ng.lanes(), lanes.ns.lanes());
            for i in 0..LANES {
                let it = scene.interaction(&hits[i], wo[i]);
                assert_eq!([p[i], err[i], ng[i], ns[i]].map(bits), [it.p.p, it.p.err, it.ng, it.ns].map(bits), "hit {:?} from {}", hits[i], wo[i]);
            }
        }
    }
}
