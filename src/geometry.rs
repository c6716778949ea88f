//! Floating-point-robust geometry: error bounds, ray-origin offsets and shading frames.

use glam::{Mat3A, Vec3A};

/// pbrt's γ(n) = nε/(1-nε) with ε = 2⁻²⁴, a bound on the relative error of n roundings.
#[inline]
pub fn gamma(n: i32) -> f32 {
    let e = n as f32 * f32::EPSILON * 0.5;
    e / (1.0 - e)
}

/// A point with a conservative per-axis bound on its floating-point error.
#[derive(Clone, Copy, Debug)]
pub struct ErrPoint {
    pub p: Vec3A,
    pub err: Vec3A,
}

impl ErrPoint {
    /// The point `b0·p0 + b1·p1 + b2·p2` and its error bound (pbrt-v4, eq. 6.31).
    #[inline]
    pub fn from_barycentric(p0: Vec3A, p1: Vec3A, p2: Vec3A, b0: f32, b1: f32, b2: f32) -> ErrPoint {
        let p = b0 * p0 + b1 * p1 + b2 * p2;
        let err = gamma(7) * ((b0 * p0).abs() + (b1 * p1).abs() + (b2 * p2).abs());
        ErrPoint { p, err }
    }

    /// Origins for rays leaving the surface (geometric normal `n`) on either side: pushed along
    /// `n` just past the error box, then rounded away, so a ray cannot re-hit the surface it
    /// leaves (pbrt-v4 `OffsetRayOrigin`). Scale-invariant: no fixed epsilon. A vertex computes
    /// both once, for its light and its BSDF ray.
    #[inline]
    pub fn origins(&self, n: Vec3A) -> Origins {
        let offset = self.offset(n);
        Origins { front: step_away(self.p + offset, offset), back: step_away(self.p - offset, -offset), n }
    }

    /// The origin for a ray towards `w` (one side of `origins`).
    #[inline]
    pub fn offset_towards(&self, n: Vec3A, w: Vec3A) -> Vec3A {
        let offset = self.offset(n);
        let offset = if w.dot(n) < 0.0 { -offset } else { offset };
        step_away(self.p + offset, offset)
    }

    /// The error box's extent along `n`, as a vector along `n`.
    #[inline]
    fn offset(&self, n: Vec3A) -> Vec3A {
        n.abs().dot(self.err) * n
    }
}

/// `po` (the point moved by `offset`) moved one more step of at least an ulp per axis in the
/// direction of `offset`. Branch-free: a step of |x|·ε moves x by one or two ulps, and a zero
/// offset component moves nothing.
#[inline]
fn step_away(po: Vec3A, offset: Vec3A) -> Vec3A {
    let sign = Vec3A::select(offset.cmpeq(Vec3A::ZERO), Vec3A::ZERO, Vec3A::ONE.copysign(offset));
    po + sign * f32::EPSILON * po.abs()
}

/// Ray origins on both sides of a surface point; see `ErrPoint::origins`.
#[derive(Clone, Copy, Debug)]
pub struct Origins {
    front: Vec3A,
    back: Vec3A,
    n: Vec3A,
}

impl Origins {
    /// The origin on `w`'s side of the surface (the front side for a tangent `w`).
    #[inline]
    pub fn towards(&self, w: Vec3A) -> Vec3A {
        if w.dot(self.n) < 0.0 {
            self.back
        } else {
            self.front
        }
    }
}

/// An orthonormal frame with `n` as its z axis, kept as the two rotations between world and
/// local coordinates so that either way is three broadcast multiply-adds.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    /// Columns s, t, n.
    local_to_world: Mat3A,
    /// Rows s, t, n.
    world_to_local: Mat3A,
}

impl Frame {
    /// Duff et al. 2017, "Building an orthonormal basis, revisited": branchless and continuous.
    #[inline]
    pub fn from_normal(n: Vec3A) -> Frame {
        let sign = 1.0f32.copysign(n.z);
        let a = -1.0 / (sign + n.z);
        let b = n.x * n.y * a;
        let s = Vec3A::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
        let t = Vec3A::new(b, sign + n.y * n.y * a, -n.y);
        let local_to_world = Mat3A::from_cols(s, t, n);
        Frame { local_to_world, world_to_local: local_to_world.transpose() }
    }

    #[inline]
    pub fn to_local(&self, v: Vec3A) -> Vec3A {
        self.world_to_local * v
    }

    #[inline]
    pub fn to_world(&self, v: Vec3A) -> Vec3A {
        self.local_to_world * v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_is_orthonormal_for_all_axes() {
        for n in [Vec3A::Z, -Vec3A::Z, Vec3A::X, -Vec3A::Y, Vec3A::new(0.3, -0.4, 0.866).normalize()] {
            let f = Frame::from_normal(n);
            let (s, t) = (f.to_world(Vec3A::X), f.to_world(Vec3A::Y));
            assert!((s.length() - 1.0).abs() < 1e-6 && (t.length() - 1.0).abs() < 1e-6);
            assert!(s.dot(t).abs() < 1e-6 && s.dot(n).abs() < 1e-6 && t.dot(n).abs() < 1e-6);
            assert!((s.cross(t) - n).length() < 1e-5, "right-handed");
            assert_eq!(f.to_world(Vec3A::Z), n);
            assert!((f.to_local(n) - Vec3A::Z).length() < 1e-6);
            let v = Vec3A::new(0.2, -0.5, 0.7);
            assert!((f.to_world(f.to_local(v)) - v).length() < 1e-6);
        }
    }

    #[test]
    fn offset_origin_leaves_the_error_box_on_the_right_side() {
        // A point far from the origin, where a fixed epsilon would be lost in rounding.
        let p0 = Vec3A::new(1e5, 1e5, 3.0);
        let p1 = Vec3A::new(1e5 + 1.0, 1e5, 3.0);
        let p2 = Vec3A::new(1e5, 1e5 + 1.0, 3.0);
        let ep = ErrPoint::from_barycentric(p0, p1, p2, 0.2, 0.3, 0.5);
        let up = ep.offset_towards(Vec3A::Z, Vec3A::new(0.1, 0.0, 1.0));
        let down = ep.offset_towards(Vec3A::Z, Vec3A::new(0.1, 0.0, -1.0));
        assert!(up.z > 3.0 + ep.err.z && down.z < 3.0 - ep.err.z);
    }
}
