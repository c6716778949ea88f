//! The denoiser's feature layers (`--aov albedo,normal,depth`): albedo is the material's
//! reflectance, normals are unit and face the camera, depth is the camera ray's exact hit
//! distance, and a mirror passes on the albedo of what it reflects.

use crate::common::{render_bvh, scene_path, temp_dir};
use fastpt::film::{Features, Film};
use glam::Vec3A;
use std::path::PathBuf;

const FEATURES: [&str; 2] = ["--aov", "variance,spp,albedo,normal,depth"];

fn features(film: &Film) -> &Features {
    film.features.as_ref().expect("the render recorded features")
}

/// A camera at the origin looking down +z (up +y, vertical fov 40°), with `obj` and `mtl`.
fn scene(name: &str, obj: &str, mtl: &str) -> PathBuf {
    let dir = temp_dir(name);
    std::fs::write(dir.join("s.mtl"), mtl).unwrap();
    std::fs::write(dir.join("s.obj"), format!("mtllib s.mtl\n{obj}")).unwrap();
    std::fs::write(dir.join("s.toml"), "[camera]\neye = [0, 0, 0]\nlook-at = [0, 0, 1]\nup = [0, 1, 0]\nfov = 40\n").unwrap();
    dir.join("s.obj")
}

/// A square at z = `z` spanning ±`half` in x and y (normals face whichever side a ray comes
/// from, so the winding does not matter here).
fn quad(z: f32, half: f32, material: &str, first_vertex: u32) -> String {
    let v = [(-half, -half), (half, -half), (half, half), (-half, half)].map(|(x, y)| format!("v {x} {y} {z}\n")).concat();
    let (a, b, c, d) = (first_vertex, first_vertex + 1, first_vertex + 2, first_vertex + 3);
    format!("{v}usemtl {material}\nf {a} {b} {c}\nf {a} {c} {d}\n")
}

#[test]
fn a_lambertian_planes_albedo_normal_and_depth_are_exact() {
    let (d, size) = (3.0f32, 32u32);
    let path = scene("features-plane", &quad(d, 100.0, "wall", 1), "newmtl wall\nKd 0.25 0.5 0.75\n");
    let film = render_bvh(&path, &[&["--width", "32", "--height", "32", "--spp", "8"][..], &FEATURES[..]].concat()).0;
    let f = features(&film);
    let tan = (20f64).to_radians().tan();
    let pixel = 2.0 * tan / size as f64;
    for y in 0..size {
        for x in 0..size {
            let i = (y * size + x) as usize;
            assert!((f.albedo[i] - Vec3A::new(0.25, 0.5, 0.75)).abs().max_element() < 1e-6, "pixel ({x}, {y}): albedo {}", f.albedo[i]);
            assert!((f.normal[i] - Vec3A::NEG_Z).length() < 1e-6, "pixel ({x}, {y}): normal {}", f.normal[i]);
            // A ray through image-plane point (u, v) at unit distance meets z = d after
            // d·√(1 + u² + v²): the pixel's mean lies between the nearest and farthest points
            // of its footprint (the film is square; image right is −x, which does not matter
            // for a radial distance).
            let span = |k: u32| (-tan + k as f64 * pixel, -tan + (k + 1) as f64 * pixel);
            let ((u0, u1), (v0, v1)) = (span(x), span(y));
            let near = |a: f64, b: f64| if a <= 0.0 && b >= 0.0 { 0.0 } else { a.abs().min(b.abs()) };
            let far = |a: f64, b: f64| a.abs().max(b.abs());
            let lo = d as f64 * (1.0 + near(u0, u1).powi(2) + near(v0, v1).powi(2)).sqrt();
            let hi = d as f64 * (1.0 + far(u0, u1).powi(2) + far(v0, v1).powi(2)).sqrt();
            let depth = f.depth[i] as f64;
            assert!(depth >= lo * (1.0 - 1e-6) && depth <= hi * (1.0 + 1e-6), "pixel ({x}, {y}): depth {depth}, expected {lo}..{hi}");
        }
    }
}

#[test]
fn through_a_mirror_the_features_are_those_of_the_reflected_object() {
    // The camera faces a mirror at z = 2; behind the camera a wall at z = −4 faces it.
    let obj = quad(2.0, 100.0, "mirror", 1) + &quad(-4.0, 100.0, "wall", 5);
    let mtl = "newmtl mirror\nKd 0 0 0\nKs 1 1 1\nillum 3\nnewmtl wall\nKd 0.6 0.4 0.2\n";
    let path = scene("features-mirror", &obj, mtl);
    let film = render_bvh(&path, &[&["--width", "16", "--height", "16", "--spp", "4"][..], &FEATURES[..]].concat()).0;
    let f = features(&film);
    for i in 0..f.albedo.len() {
        assert!((f.albedo[i] - Vec3A::new(0.6, 0.4, 0.2)).abs().max_element() < 1e-6, "pixel {i}: albedo {} is not the wall's", f.albedo[i]);
        // The wall faces +z, towards the reflected rays.
        assert!((f.normal[i] - Vec3A::Z).length() < 1e-6, "pixel {i}: normal {}", f.normal[i]);
        // Depth is the camera ray's: to the mirror (at most 2·√(1 + 2·tan²20°) = 2.25 in a
        // corner), not on to the wall.
        assert!(f.depth[i] >= 2.0 && f.depth[i] <= 2.25, "pixel {i}: depth {}", f.depth[i]);
    }
}

#[test]
fn cornell_box_normals_are_unit_and_face_the_camera() {
    let path = scene_path("cornell-box/cornell-box.obj");
    let (w, h) = (48u32, 48u32);
    let film = render_bvh(&path, &[&["--width", "48", "--height", "48", "--spp", "4"][..], &FEATURES[..]].concat()).0;
    let f = features(&film);
    // The camera of cornell-box.toml: eye (278, 273, −800) looking down +z, up +y, fov
    // 39.3077°; right-handed, so image right is −x, and row 0 is the top.
    let tan = (39.3077f32 / 2.0).to_radians().tan();
    let mut hits = 0;
    for y in 0..h {
        for x in 0..w {
            let i = (y * w + x) as usize;
            let n = f.normal[i];
            if !f.depth[i].is_finite() {
                continue;
            }
            hits += 1;
            assert!((n.length() - 1.0).abs() < 1e-5, "pixel ({x}, {y}): |normal| = {}", n.length());
            let u = (2.0 * (x as f32 + 0.5) / w as f32 - 1.0) * tan;
            let v = (1.0 - 2.0 * (y as f32 + 0.5) / h as f32) * tan;
            let ray = Vec3A::new(-u, v, 1.0).normalize();
            assert!(n.dot(ray) < 0.0, "pixel ({x}, {y}): normal {n} faces away from the camera ray {ray}");
        }
    }
    assert!(hits > (w * h) as usize / 2, "only {hits} pixels hit the box");
    // The walls' colours reach the albedo layer: Mitsuba's RGB for the red and green walls
    // have red and green, respectively, as their largest channel.
    let (left, right) = (f.albedo[(h / 2 * w + 1) as usize], f.albedo[(h / 2 * w + w - 2) as usize]);
    assert!(left.x > left.y && right.y > right.x, "left wall {left}, right wall {right}");
}

#[test]
fn renders_without_feature_layers_record_no_features() {
    let path = scene_path("cornell-box/cornell-box.obj");
    let film = render_bvh(&path, &["--width", "8", "--height", "8", "--spp", "1"]).0;
    assert!(film.features.is_none());
}

/// A texture reaches the albedo where the OBJ's texture coordinates put it, with v = 0 at
/// the image's bottom row (as in Mitsuba and pbrt): the texels' quadrants end up in the image
/// quadrants that a right-handed camera (image right is −x) and the face's `vt`s imply.
#[test]
fn a_textures_quadrants_land_where_its_texture_coordinates_put_them() {
    let (red, green, blue, white) = ([255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]);
    // 4×4 texels, each quadrant 2×2 of one colour, so that bilinear lookups inside a
    // quadrant are that colour exactly. Row 0 is the file's top.
    let texture = image::RgbImage::from_fn(4, 4, |x, y| {
        image::Rgb(match (x < 2, y < 2) {
            (true, true) => red,
            (false, true) => green,
            (true, false) => blue,
            (false, false) => white,
        })
    });
    // A square at z = 3, ±1 in x and y, with u along +x and v along +y.
    let obj = "v -1 -1 3\nv 1 -1 3\nv 1 1 3\nv -1 1 3\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nusemtl tex\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n";
    let path = scene("features-texture", obj, "newmtl tex\nmap_Kd tex.png\n");
    texture.save(path.with_file_name("tex.png")).unwrap();
    let size = 32u32;
    let side = size.to_string();
    let film = render_bvh(&path, &[&["--width", &side, "--height", &side, "--spp", "4"][..], &FEATURES[..]].concat()).0;
    let f = features(&film);
    // Image right is world −x (small u) and image top is +y (large v, the file's top rows).
    let quadrants = [((0, 0), green), ((1, 0), red), ((0, 1), white), ((1, 1), blue)];
    for ((qx, qy), texel) in quadrants {
        let expected = Vec3A::from_array(texel.map(|c| c as f32 / 255.0));
        // Pixels about each quadrant's centre, well inside the square (it spans pixels 1.4 to 30.6).
        for y in (6..10).map(|k| k + qy * size / 2) {
            for x in (6..10).map(|k| k + qx * size / 2) {
                let albedo = f.albedo[(y * size + x) as usize];
                assert!((albedo - expected).abs().max_element() < 1e-5, "pixel ({x}, {y}): albedo {albedo}, texel {expected}");
            }
        }
    }
}
