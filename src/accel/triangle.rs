//! Watertight ray–triangle intersection (Woop, Benthin and Wald 2013, as in pbrt-v4).
//! Rays through a shared edge or vertex hit at least one of the triangles sharing it.

use crate::geometry::gamma;
use glam::Vec3;

/// Per-ray set-up, shared by every triangle the ray is tested against.
#[derive(Clone, Copy, Debug)]
pub struct WatertightRay {
    org: Vec3,
    /// Axis permutation that makes the largest direction component z.
    kx: usize,
    ky: usize,
    kz: usize,
    /// Shear that maps the permuted direction to +z.
    sx: f32,
    sy: f32,
    sz: f32,
}

impl WatertightRay {
    #[inline]
    pub fn new(org: Vec3, dir: Vec3) -> WatertightRay {
        let a = dir.abs();
        let kz = if a.x > a.y {
            if a.x > a.z {
                0
            } else {
                2
            }
        } else if a.y > a.z {
            1
        } else {
            2
        };
        let kx = if kz == 2 { 0 } else { kz + 1 };
        let ky = if kx == 2 { 0 } else { kx + 1 };
        let dz = dir[kz];
        WatertightRay { org, kx, ky, kz, sx: -dir[kx] / dz, sy: -dir[ky] / dz, sz: 1.0 / dz }
    }

    /// `(t, u, v)` of a hit with `tmin < t < tmax`, barycentrics as Embree (`u` weights p1).
    #[inline(always)]
    pub fn intersect(&self, p0: Vec3, p1: Vec3, p2: Vec3, tmin: f32, tmax: f32) -> Option<(f32, f32, f32)> {
        match self.kz {
            0 => self.intersect_axes::<1, 2, 0>(p0, p1, p2, tmin, tmax),
            1 => self.intersect_axes::<2, 0, 1>(p0, p1, p2, tmin, tmax),
            _ => self.intersect_axes::<0, 1, 2>(p0, p1, p2, tmin, tmax),
        }
    }

    /// The dominant axis of the direction: 0, 1 or 2. Callers that test many triangles
    /// against one ray dispatch on it once and call `intersect_axes` directly.
    #[inline(always)]
    pub fn dominant_axis(&self) -> usize {
        self.kz
    }

    /// `intersect` with the axis permutation fixed at compile time: `KZ` must be
    /// `dominant_axis()` and (`KX`, `KY`) the next two axes cyclically.
    #[inline(always)]
    pub fn intersect_axes<const KX: usize, const KY: usize, const KZ: usize>(
        &self,
        p0: Vec3,
        p1: Vec3,
        p2: Vec3,
        tmin: f32,
        tmax: f32,
    ) -> Option<(f32, f32, f32)> {
        debug_assert_eq!((KX, KY, KZ), (self.kx, self.ky, self.kz));
        let a = (p0 - self.org).to_array();
        let b = (p1 - self.org).to_array();
        let c = (p2 - self.org).to_array();
        let (ax, ay, az) = (a[KX] + self.sx * a[KZ], a[KY] + self.sy * a[KZ], a[KZ]);
        let (bx, by, bz) = (b[KX] + self.sx * b[KZ], b[KY] + self.sy * b[KZ], b[KZ]);
        let (cx, cy, cz) = (c[KX] + self.sx * c[KZ], c[KY] + self.sy * c[KZ], c[KZ]);

        // Edge functions; each is the signed doubled area opposite a vertex.
        let mut e0 = bx * cy - by * cx;
        let mut e1 = cx * ay - cy * ax;
        let mut e2 = ax * by - ay * bx;
        if e0 == 0.0 || e1 == 0.0 || e2 == 0.0 {
            // Exactly on an edge in single precision: decide in double so that the two
            // triangles sharing the edge agree.
            e0 = (bx as f64 * cy as f64 - by as f64 * cx as f64) as f32;
            e1 = (cx as f64 * ay as f64 - cy as f64 * ax as f64) as f32;
            e2 = (ax as f64 * by as f64 - ay as f64 * bx as f64) as f32;
        }
        if (e0 < 0.0 || e1 < 0.0 || e2 < 0.0) && (e0 > 0.0 || e1 > 0.0 || e2 > 0.0) {
            return None;
        }
        let det = e0 + e1 + e2;
        if det == 0.0 {
            return None;
        }
        let (az, bz, cz) = (az * self.sz, bz * self.sz, cz * self.sz);
        let t_scaled = e0 * az + e1 * bz + e2 * cz;
        // Range test on the scaled t, without a division, for either sign of det.
        if det < 0.0 && (t_scaled >= tmin * det || t_scaled <= tmax * det) {
            return None;
        }
        if det > 0.0 && (t_scaled <= tmin * det || t_scaled >= tmax * det) {
            return None;
        }
        let inv_det = 1.0 / det;
        let t = t_scaled * inv_det;
        // Reject hits whose t is within its own rounding error of zero (pbrt-v4 §6.8.7).
        let max_z = az.abs().max(bz.abs()).max(cz.abs());
        let delta_z = gamma(3) * max_z;
        let max_x = ax.abs().max(bx.abs()).max(cx.abs());
        let max_y = ay.abs().max(by.abs()).max(cy.abs());
        let delta_x = gamma(5) * (max_x + max_z);
        let delta_y = gamma(5) * (max_y + max_z);
        let delta_e = 2.0 * (gamma(2) * max_x * max_y + delta_y * max_x + delta_x * max_y);
        let max_e = e0.abs().max(e1.abs()).max(e2.abs());
        let delta_t = 3.0 * (gamma(3) * max_e * max_z + delta_e * max_z + delta_z * max_e) * inv_det.abs();
        if t <= delta_t || !(t > tmin && t < tmax) {
            return None;
        }
        Some((t, e1 * inv_det, e2 * inv_det))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hits_inside_and_reports_embree_barycentrics() {
        let (p0, p1, p2) = (Vec3::ZERO, Vec3::X, Vec3::Y);
        let ray = WatertightRay::new(Vec3::new(0.2, 0.3, 1.0), -Vec3::Z);
        let (t, u, v) = ray.intersect(p0, p1, p2, 0.0, f32::INFINITY).unwrap();
        assert!((t - 1.0).abs() < 1e-6 && (u - 0.2).abs() < 1e-6 && (v - 0.3).abs() < 1e-6);
        // Both windings hit: the test is two-sided.
        assert!(ray.intersect(p0, p2, p1, 0.0, f32::INFINITY).is_some());
        assert!(ray.intersect(p0, p1, p2, 0.0, 0.999).is_none(), "tmax is exclusive of the hit");
        assert!(ray.intersect(p0, p1, p2, 1.001, 5.0).is_none(), "tmin is honoured");
        let miss = WatertightRay::new(Vec3::new(0.8, 0.8, 1.0), -Vec3::Z);
        assert!(miss.intersect(p0, p1, p2, 0.0, f32::INFINITY).is_none());
    }

    #[test]
    fn a_ray_through_a_shared_edge_hits_exactly_one_side_or_both() {
        // Two triangles sharing the diagonal of the unit square; rays along the diagonal.
        let (a, b, c, d) = (Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y);
        for i in 1..998 {
            // Every ray meets the plane exactly on the shared diagonal x = y.
            let s = i as f32 / 1000.0;
            let ray = WatertightRay::new(Vec3::new(s, s, 1.0), Vec3::new(1e-3, 1e-3, -1.0).normalize());
            let h1 = ray.intersect(a, b, c, 0.0, f32::INFINITY).is_some();
            let h2 = ray.intersect(a, c, d, 0.0, f32::INFINITY).is_some();
            assert!(h1 || h2, "ray {i} escaped through the shared edge");
        }
    }
}
