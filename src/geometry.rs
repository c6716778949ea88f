//! Floating-point-robust geometry: error bounds, ray-origin offsets and shading frames.

use crate::simd::{f32x8, select, Vec3x8};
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

/// `ErrPoint` for eight lanes: the same formulas, lane by lane.
#[derive(Clone, Copy, Debug)]
pub struct ErrPointX8 {
    pub p: Vec3x8,
    pub err: Vec3x8,
}

impl ErrPointX8 {
    /// `ErrPoint::from_barycentric` lane by lane.
    #[inline(always)]
    pub fn from_barycentric(p0: Vec3x8, p1: Vec3x8, p2: Vec3x8, b0: f32x8, b1: f32x8, b2: f32x8) -> ErrPointX8 {
        let (w0, w1, w2) = (p0.scale(b0), p1.scale(b1), p2.scale(b2));
        let p = w0 + w1 + w2;
        let err = (w0.abs() + w1.abs() + w2.abs()).scale(f32x8::splat(gamma(7)));
        ErrPointX8 { p, err }
    }

    /// `ErrPoint::origins` lane by lane.
    #[inline(always)]
    pub fn origins(&self, n: Vec3x8) -> OriginsX8 {
        let offset = n.scale(n.abs().dot(self.err));
        OriginsX8 { front: step_away_x8(self.p + offset, offset), back: step_away_x8(self.p - offset, -offset), n }
    }
}

/// `step_away` lane by lane.
#[inline(always)]
fn step_away_x8(po: Vec3x8, offset: Vec3x8) -> Vec3x8 {
    Vec3x8::new(step_away_lanes(po.x, offset.x), step_away_lanes(po.y, offset.y), step_away_lanes(po.z, offset.z))
}

/// One axis of `step_away_x8`.
#[inline(always)]
fn step_away_lanes(po: f32x8, offset: f32x8) -> f32x8 {
    let sign = select(offset.simd_eq(f32x8::ZERO), f32x8::ZERO, f32x8::ONE.copysign(offset));
    po + sign * f32x8::splat(f32::EPSILON) * po.abs()
}

/// `Origins` for eight lanes.
#[derive(Clone, Copy, Debug)]
pub struct OriginsX8 {
    front: Vec3x8,
    back: Vec3x8,
    n: Vec3x8,
}

impl OriginsX8 {
    /// `Origins::towards` lane by lane.
    #[inline(always)]
    pub fn towards(&self, w: Vec3x8) -> Vec3x8 {
        Vec3x8::select(w.dot(self.n).simd_lt(f32x8::ZERO), self.back, self.front)
    }
}

/// `Frame` for eight lanes: its axes s, t, n.
#[derive(Clone, Copy, Debug)]
pub struct FrameX8 {
    s: Vec3x8,
    t: Vec3x8,
    n: Vec3x8,
}

impl FrameX8 {
    /// `Frame::from_normal` lane by lane.
    #[inline(always)]
    pub fn from_normal(n: Vec3x8) -> FrameX8 {
        let sign = f32x8::ONE.copysign(n.z);
        let a = f32x8::splat(-1.0) / (sign + n.z);
        let b = n.x * n.y * a;
        let s = Vec3x8::new(f32x8::ONE + sign * n.x * n.x * a, sign * b, -sign * n.x);
        let t = Vec3x8::new(b, sign + n.y * n.y * a, -n.y);
        FrameX8 { s, t, n }
    }

    /// `Frame::to_local`: one dot product per axis.
    #[inline(always)]
    pub fn to_local(&self, v: Vec3x8) -> Vec3x8 {
        Vec3x8::new(self.s.dot(v), self.t.dot(v), self.n.dot(v))
    }

    /// `Frame::to_world`: s·x + t·y + n·z.
    #[inline(always)]
    pub fn to_world(&self, v: Vec3x8) -> Vec3x8 {
        self.s.scale(v.x) + self.t.scale(v.y) + self.n.scale(v.z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simd::LANES;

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

    /// Awkward normals, directions and points: axes of both signs, ±0 components, large and
    /// tiny values.
    fn lane_cases() -> Vec<[Vec3A; 3]> {
        let mut cases = vec![
            [Vec3A::Z, Vec3A::X, Vec3A::new(1e5, -3.0, 0.0)],
            [-Vec3A::Z, Vec3A::Y, Vec3A::new(-0.0, 0.0, 2.5)],
            [Vec3A::new(0.0, 0.0, -0.0).normalize_or(Vec3A::X), -Vec3A::Z, Vec3A::new(7.0e-6, 1.0, -1.0)],
            [Vec3A::new(-0.0, 1.0, 0.0), Vec3A::Z, Vec3A::ZERO],
            [Vec3A::new(1.0, 0.0, -0.0), Vec3A::new(0.6, 0.0, -0.8), Vec3A::new(3.0e4, 3.0e4, 3.0e4)],
        ];
        let rng = crate::sampling::Rng::new(7, 0, 0);
        for i in 0..59 {
            let n = crate::sampling::square_to_uniform_sphere(rng.get2(3 * i));
            let w = crate::sampling::square_to_uniform_sphere(rng.get2(3 * i + 1));
            let [c, d] = rng.get2(3 * i + 2);
            cases.push([n, w, Vec3A::new(c - 0.5, d * 100.0, (c - d) * 1e4)]);
        }
        cases
    }

    #[test]
    fn lane_frames_and_origins_give_the_scalar_bits() {
        let bits = |v: Vec3A| v.to_array().map(f32::to_bits);
        for group in lane_cases().chunks(LANES) {
            let lane = |i: usize| group[i.min(group.len() - 1)];
            let n: [Vec3A; LANES] = std::array::from_fn(|i| lane(i)[0]);
            let w: [Vec3A; LANES] = std::array::from_fn(|i| lane(i)[1]);
            let v: [Vec3A; LANES] = std::array::from_fn(|i| lane(i)[2]);
            let frames = FrameX8::from_normal(Vec3x8::from_lanes(&n));
            let (local, world) = (frames.to_local(Vec3x8::from_lanes(&w)).lanes(), frames.to_world(Vec3x8::from_lanes(&w)).lanes());
            // Corners about v, barycentrics that do not sum to 1 exactly in f32.
            let corner = |d: Vec3A| Vec3x8::from_lanes(&std::array::from_fn(|i| v[i] + d));
            let (b0, b1, b2) = (f32x8::splat(0.2), f32x8::splat(0.3), f32x8::splat(0.5));
            let points = ErrPointX8::from_barycentric(corner(Vec3A::X), corner(Vec3A::Y), corner(-Vec3A::Z), b0, b1, b2);
            let origins = points.origins(Vec3x8::from_lanes(&n));
            let (up, down) = (origins.towards(Vec3x8::from_lanes(&n)).lanes(), origins.towards(-Vec3x8::from_lanes(&n)).lanes());
            let (p, err) = (points.p.lanes(), points.err.lanes());
            for i in 0..LANES {
                let frame = Frame::from_normal(n[i]);
                assert_eq!(bits(local[i]), bits(frame.to_local(w[i])), "to_local of {:?} in the frame of {:?}", w[i], n[i]);
                assert_eq!(bits(world[i]), bits(frame.to_world(w[i])), "to_world of {:?} in the frame of {:?}", w[i], n[i]);
                let point = ErrPoint::from_barycentric(v[i] + Vec3A::X, v[i] + Vec3A::Y, v[i] - Vec3A::Z, 0.2, 0.3, 0.5);
                assert_eq!((bits(p[i]), bits(err[i])), (bits(point.p), bits(point.err)));
                let scalar = point.origins(n[i]);
                assert_eq!((bits(up[i]), bits(down[i])), (bits(scalar.towards(n[i])), bits(scalar.towards(-n[i]))), "origins at {:?}", v[i]);
            }
        }
    }
}
