//! The vector type of the shading lanes: `wide::f32x8`, eight paths side by side, and
//! `Vec3x8`, three of them as a structure of arrays.
//!
//! Every lane operation is the correctly rounded IEEE operation the scalar code performs, in
//! the same order, so a lane computes the scalar code's bits, in every instruction-set copy of
//! the integrator (`wide` picks SSE or AVX encodings; none contracts into an FMA).

use glam::Vec3A;
pub use wide::f32x8;

/// Paths per lane group.
pub const LANES: usize = 8;

/// Lane-wise `if mask { a } else { b }`; `mask` comes from a comparison.
#[inline(always)]
pub fn select(mask: f32x8, a: f32x8, b: f32x8) -> f32x8 {
    mask.select(a, b)
}

/// Three `f32x8`: eight vectors, one per lane.
#[derive(Clone, Copy, Debug)]
pub struct Vec3x8 {
    pub x: f32x8,
    pub y: f32x8,
    pub z: f32x8,
}

impl Vec3x8 {
    #[inline(always)]
    pub fn new(x: f32x8, y: f32x8, z: f32x8) -> Vec3x8 {
        Vec3x8 { x, y, z }
    }

    #[inline(always)]
    pub fn splat(v: Vec3A) -> Vec3x8 {
        Vec3x8 { x: f32x8::splat(v.x), y: f32x8::splat(v.y), z: f32x8::splat(v.z) }
    }

    /// Lane i holds `v[i]`.
    // Loops, not `array::map`: its closures may stay out of line, compiled without the
    // instruction-set copy's features.
    #[inline(always)]
    pub fn from_lanes(v: &[Vec3A; LANES]) -> Vec3x8 {
        let (mut x, mut y, mut z) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
        for i in 0..LANES {
            (x[i], y[i], z[i]) = (v[i].x, v[i].y, v[i].z);
        }
        Vec3x8 { x: f32x8::from(x), y: f32x8::from(y), z: f32x8::from(z) }
    }

    /// Lane i of `lanes()` is lane i's vector.
    #[inline(always)]
    pub fn lanes(self) -> [Vec3A; LANES] {
        let (x, y, z) = (self.x.to_array(), self.y.to_array(), self.z.to_array());
        let mut v = [Vec3A::ZERO; LANES];
        for i in 0..LANES {
            v[i] = Vec3A::new(x[i], y[i], z[i]);
        }
        v
    }

    /// `(x·x' + y·y') + z·z'`, the order of glam's `dot`.
    #[inline(always)]
    pub fn dot(self, o: Vec3x8) -> f32x8 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }

    #[inline(always)]
    pub fn abs(self) -> Vec3x8 {
        Vec3x8 { x: self.x.abs(), y: self.y.abs(), z: self.z.abs() }
    }

    /// Each lane's vector times that lane's scalar.
    #[inline(always)]
    pub fn scale(self, s: f32x8) -> Vec3x8 {
        Vec3x8 { x: self.x * s, y: self.y * s, z: self.z * s }
    }

    #[inline(always)]
    pub fn select(mask: f32x8, a: Vec3x8, b: Vec3x8) -> Vec3x8 {
        Vec3x8 { x: select(mask, a.x, b.x), y: select(mask, a.y, b.y), z: select(mask, a.z, b.z) }
    }

    /// Lanes where some component is not zero (NaN included), as `v != Vec3A::ZERO`.
    #[inline(always)]
    pub fn non_zero(self) -> f32x8 {
        let zero = f32x8::ZERO;
        !(self.x.simd_eq(zero) & self.y.simd_eq(zero) & self.z.simd_eq(zero))
    }
}

impl std::ops::Add for Vec3x8 {
    type Output = Vec3x8;
    #[inline(always)]
    fn add(self, o: Vec3x8) -> Vec3x8 {
        Vec3x8 { x: self.x + o.x, y: self.y + o.y, z: self.z + o.z }
    }
}

impl std::ops::Sub for Vec3x8 {
    type Output = Vec3x8;
    #[inline(always)]
    fn sub(self, o: Vec3x8) -> Vec3x8 {
        Vec3x8 { x: self.x - o.x, y: self.y - o.y, z: self.z - o.z }
    }
}

impl std::ops::Mul for Vec3x8 {
    type Output = Vec3x8;
    #[inline(always)]
    fn mul(self, o: Vec3x8) -> Vec3x8 {
        Vec3x8 { x: self.x * o.x, y: self.y * o.y, z: self.z * o.z }
    }
}

impl std::ops::Neg for Vec3x8 {
    type Output = Vec3x8;
    #[inline(always)]
    fn neg(self) -> Vec3x8 {
        Vec3x8 { x: -self.x, y: -self.y, z: -self.z }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_round_trip_and_dot_matches_glam_bit_for_bit() {
        let a: [Vec3A; LANES] = std::array::from_fn(|i| Vec3A::new(0.1 * i as f32 - 0.3, 1.0 / (i as f32 + 1.0), -7.25e-3 * i as f32));
        let b: [Vec3A; LANES] = std::array::from_fn(|i| Vec3A::new(3.3e5, -0.7 + i as f32, 1.1e-7 * i as f32));
        let (va, vb) = (Vec3x8::from_lanes(&a), Vec3x8::from_lanes(&b));
        assert_eq!(va.lanes(), a);
        let dots = va.dot(vb).to_array();
        for i in 0..LANES {
            assert_eq!(dots[i].to_bits(), a[i].dot(b[i]).to_bits(), "lane {i}");
        }
        let zero = Vec3x8::from_lanes(&std::array::from_fn(|i| if i % 2 == 0 { Vec3A::ZERO } else { Vec3A::new(0.0, f32::NAN, 0.0) }));
        assert_eq!(zero.non_zero().to_bitmask(), 0b1010_1010);
    }
}
