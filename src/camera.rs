//! A pinhole camera. Right-handed look-at: image right is forward × up, row 0 is the top.

use crate::accel::Ray;
use glam::Vec3A;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraDesc {
    pub eye: Vec3A,
    pub look_at: Vec3A,
    pub up: Vec3A,
    /// Vertical field of view in degrees.
    pub fov: f32,
}

#[derive(Clone, Debug)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    origin: Vec3A,
    forward: Vec3A,
    /// Right and up, scaled to half the image plane at unit distance.
    right: Vec3A,
    up: Vec3A,
}

impl Camera {
    /// `None` for a degenerate set-up (eye on the target, up parallel to the view, fov out of (0,180)).
    pub fn new(desc: &CameraDesc, width: u32, height: u32) -> Option<Camera> {
        let forward = (desc.look_at - desc.eye).try_normalize()?;
        let right = forward.cross(desc.up).try_normalize()?;
        let up = right.cross(forward);
        if !(desc.fov > 0.0 && desc.fov < 180.0) || width == 0 || height == 0 {
            return None;
        }
        let half_height = (desc.fov.to_radians() * 0.5).tan();
        let half_width = half_height * width as f32 / height as f32;
        Some(Camera { width, height, origin: desc.eye, forward, right: right * half_width, up: up * half_height })
    }

    /// A primary ray through pixel (`x`, `y`) at offset `jitter` ∈ [0,1)² inside it (box filter).
    #[inline]
    pub fn ray(&self, x: u32, y: u32, jitter: [f32; 2]) -> Ray {
        let sx = 2.0 * (x as f32 + jitter[0]) / self.width as f32 - 1.0;
        let sy = 1.0 - 2.0 * (y as f32 + jitter[1]) / self.height as f32;
        let dir = (self.forward + sx * self.right + sy * self.up).normalize();
        Ray { org: self.origin, tmin: 0.0, dir, tmax: f32::INFINITY, origin: Ray::NO_ORIGIN }
    }
}

/// The pixels of a rectangle in 4×4 blocks, row-major inside each block, so 16 consecutive
/// camera rays form one coherent packet.
pub fn pixels_in_blocks(xs: std::ops::Range<u32>, ys: std::ops::Range<u32>) -> Vec<(u32, u32)> {
    let mut pixels = Vec::with_capacity(xs.len() * ys.len());
    for by in ys.clone().step_by(4) {
        for bx in xs.clone().step_by(4) {
            for y in by..(by + 4).min(ys.end) {
                for x in bx..(bx + 4).min(xs.end) {
                    pixels.push((x, y));
                }
            }
        }
    }
    pixels
}

/// Frames a bounding box: look at its centre along −z from far enough to see all of it.
pub fn frame_bounds(min: Vec3A, max: Vec3A, fov: f32, aspect: f32) -> CameraDesc {
    let center = 0.5 * (min + max);
    let radius = (0.5 * (max - min).length()).max(1e-6);
    // The narrower of the vertical and horizontal half-angles bounds a cone the sphere must fit.
    let vertical = fov.to_radians() * 0.5;
    let half = vertical.min((vertical.tan() * aspect).atan());
    let distance = radius / half.sin();
    CameraDesc { eye: center + Vec3A::Z * distance, look_at: center, up: Vec3A::Y, fov }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn embree_cornell() -> Camera {
        let desc = CameraDesc { eye: Vec3A::new(278.0, 273.0, -800.0), look_at: Vec3A::new(278.0, 273.0, 0.0), up: Vec3A::Y, fov: 37.0 };
        Camera::new(&desc, 512, 256).unwrap()
    }

    #[test]
    fn image_right_is_forward_cross_up_and_row_zero_is_top() {
        let cam = embree_cornell();
        let centre = cam.ray(256, 128, [0.0, 0.0]);
        assert!((centre.dir - Vec3A::Z).length() < 1e-6);
        let right = cam.ray(511, 128, [0.999, 0.0]);
        assert!(right.dir.x < -0.3, "image right is world −x here: {:?}", right.dir);
        let top = cam.ray(256, 0, [0.0, 0.0]);
        assert!(top.dir.y > 0.0);
        // The vertical field of view spans the image height exactly.
        let bottom = cam.ray(256, 255, [1.0, 1.0]);
        let angle = top.dir.angle_between(bottom.dir).to_degrees();
        assert!((angle - 37.0).abs() < 1e-3, "{angle}");
    }

    #[test]
    fn blocks_cover_every_pixel_once_in_4x4_groups() {
        let pixels = pixels_in_blocks(2..8, 1..6);
        let mut sorted = pixels.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), 30);
        assert_eq!(pixels.len(), 30);
        assert!(pixels[..16].iter().all(|&(x, y)| (2..6).contains(&x) && (1..5).contains(&y)), "{pixels:?}");
    }

    #[test]
    fn degenerate_cameras_are_rejected() {
        let mut desc = CameraDesc { eye: Vec3A::ZERO, look_at: Vec3A::Z, up: Vec3A::Z, fov: 40.0 };
        assert!(Camera::new(&desc, 8, 8).is_none());
        desc.up = Vec3A::Y;
        desc.fov = 180.0;
        assert!(Camera::new(&desc, 8, 8).is_none());
    }

    #[test]
    fn framing_sees_the_whole_box() {
        let (min, max) = (Vec3A::new(-3.0, 0.0, 2.0), Vec3A::new(5.0, 1.0, 4.0));
        let desc = frame_bounds(min, max, 40.0, 2.0);
        assert!(Camera::new(&desc, 200, 100).is_some());
        for corner in 0..8 {
            let c = Vec3A::new(
                if corner & 1 == 0 { min.x } else { max.x },
                if corner & 2 == 0 { min.y } else { max.y },
                if corner & 4 == 0 { min.z } else { max.z },
            );
            let d = (c - desc.eye).normalize();
            let f = (desc.look_at - desc.eye).normalize();
            assert!(d.dot(f).acos().to_degrees() < 20.0 + 1e-3, "corner {c} outside the view");
        }
    }
}
