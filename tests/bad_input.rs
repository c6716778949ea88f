//! Hostile input end to end on the binary: every case exits 2 with one stderr line naming the
//! file (or flag) and the problem, never panics, and writes no output. Cases already in
//! tests/cli.rs (a missing OBJ, MTL or texture, a missing output directory) are not repeated.

use crate::common::{assert_rejected, fastpt, stderr, temp_dir, write_scene, TRIANGLE};
use std::path::Path;

/// Small and quick: bad input must be refused long before these matter.
const SMALL: [&str; 6] = ["--width", "8", "--height", "8", "--spp", "1"];

/// `scene` rendered to `output` with `SMALL` and then `flags` is rejected with `needles`.
fn assert_render_rejected(scene: &Path, output: &Path, flags: &[&str], needles: &[&str]) {
    let args = [&[scene.to_str().unwrap(), "-o", output.to_str().unwrap(), "-q"], &SMALL[..], flags].concat();
    assert_rejected(&args, output, needles);
}

const V3: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";

#[test]
fn bad_obj_files_are_refused_with_their_line() {
    let dir = temp_dir("bad-obj");
    let out = dir.join("out.png");
    let cases: Vec<(String, &[&str])> = vec![
        // Truncated in a vertex, and cut mid-face.
        ("v 0 0 0\nv 1 0 0\nv 0 1".into(), &["s.obj:3", "`v` with 2 numbers"]),
        (format!("{V3}f 1 2"), &["s.obj:4", "face with 2 vertices"]),
        (format!("{V3}f 1 2 -"), &["s.obj:4", "`-` is not a `v` index"]),
        // Indices: negative past the start, zero, past the end, overflowing, into empty arrays.
        (format!("{V3}f 1 2 -4\n"), &["s.obj:4", "`v` index -4 out of range"]),
        (format!("{V3}f 0 1 2\n"), &["s.obj:4", "`v` index 0 out of range"]),
        (format!("{V3}f 1 2 4\n"), &["s.obj:4", "`v` index 4 out of range"]),
        (format!("{V3}f 1 2 99999999999999999999\n"), &["s.obj:4", "not a `v` index"]),
        (format!("{V3}f 1/1 2/1 3/1\n"), &["s.obj:4", "`vt` index 1 out of range"]),
        (format!("{V3}vn 0 0 1\nf 1//1 2//1 3//2\n"), &["s.obj:5", "`vn` index 2 out of range"]),
        (format!("{V3}f 1/1/1/1 2 3\n"), &["s.obj:4", "not a face vertex"]),
        // A face that refers to a vertex defined only after it.
        ("v 0 0 0\nv 1 0 0\nf 1 2 3\nv 0 1 0\n".into(), &["s.obj:3", "`v` index 3 out of range"]),
        // A 2-vertex face among good ones is not silently dropped.
        (format!("{V3}f 1 2 3\nf 1 2\n"), &["s.obj:5", "face with 2 vertices"]),
        // Non-finite vertex data, used by a face or not, with or without a texture.
        ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n".into(), &["s.obj:2", "non-finite number in `v`"]),
        ("v 0 0 0\nv 1 0 0\nv 0 -inf 0\nf 1 2 3\n".into(), &["s.obj:3", "non-finite number in `v`"]),
        // w = 0 divides the position by zero.
        ("v 0 0 0\nv 1 0 0 0\nv 0 1 0\nf 1 2 3\n".into(), &["s.obj:2", "non-finite number in `v`"]),
        (format!("{V3}vn 0 0 NaN\nvn 0 0 1\nvn 0 0 1\nf 1//1 2//2 3//3\n"), &["s.obj:4", "non-finite number in `vn`"]),
        (format!("{V3}vn 0 0 1e39\nf 1 2 3\n"), &["s.obj:4", "non-finite number in `vn`"]),
        (format!("{V3}vt 0 inf\nvt 0 0\nvt 1 1\nf 1/1 2/2 3/3\n"), &["s.obj:4", "non-finite number in `vt`"]),
        (format!("{V3}f 1 2 3\nvt nan 0\n"), &["s.obj:5", "non-finite number in `vt`"]),
        (format!("{V3}vt 0 zero\nf 1 2 3\n"), &["s.obj:4", "`zero` is not a number"]),
    ];
    for (obj, needles) in &cases {
        let scene = write_scene(&dir, obj, None);
        assert_render_rejected(&scene, &out, &[], needles);
    }
    // Binary garbage: every byte value, so not UTF-8.
    std::fs::write(dir.join("s.obj"), (0..=255u8).cycle().take(4096).collect::<Vec<u8>>()).unwrap();
    assert_render_rejected(&dir.join("s.obj"), &out, &[], &["s.obj", "cannot read OBJ", "UTF-8"]);
}

/// Faces of more than three vertices are split into a fan from their first vertex; a 10⁵-gon
/// (a pie: the centre, then points on a circle) gives its 99998 triangles.
#[test]
fn a_face_of_a_hundred_thousand_vertices_is_triangulated() {
    let dir = temp_dir("big-face");
    let n = 100_000;
    let mut obj = String::from("v 0 0 0\n");
    for i in 0..n - 1 {
        let angle = 6.0 * i as f64 / n as f64;
        obj += &format!("v {} {} 0\n", angle.cos(), angle.sin());
    }
    obj += "f";
    for i in 1..=n {
        obj += &format!(" {i}");
    }
    let scene = write_scene(&dir, &obj, None);
    // Over 4 MiB: without `none` each run would add a scene-cache entry for its temporary path.
    let run = fastpt(&[&["bench", scene.to_str().unwrap(), "--rays", "64", "--rounds", "1", "-q", "--scene-cache", "none"], &SMALL[..]].concat());
    let out = String::from_utf8_lossy(&run.stdout);
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
    assert!(out.contains(": 99998 triangles,"), "{out}");
}

/// A PNG that claims `width`×`height` pixels and holds none.
fn png_claiming(width: u32, height: u32) -> Vec<u8> {
    let chunk = |kind: &[u8], data: &[u8]| {
        let mut crc_input = kind.to_vec();
        crc_input.extend_from_slice(data);
        [&(data.len() as u32).to_be_bytes()[..], &crc_input, &crc32(&crc_input).to_be_bytes()].concat()
    };
    let ihdr = [&width.to_be_bytes()[..], &height.to_be_bytes(), &[8, 2, 0, 0, 0]].concat();
    [&b"\x89PNG\r\n\x1a\n"[..], &chunk(b"IHDR", &ihdr), &chunk(b"IDAT", &[]), &chunk(b"IEND", &[])].concat()
}

/// PNG's CRC-32 (ISO 3309), bit by bit: the decoder checks it before reading the size.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 == 1 { 0xEDB8_8320 ^ (crc >> 1) } else { crc >> 1 };
        }
    }
    !crc
}

#[test]
fn bad_textures_are_refused_without_allocating() {
    let dir = temp_dir("bad-texture");
    let out = dir.join("out.png");
    let obj = format!("mtllib s.mtl\nusemtl a\n{V3}vt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n");
    let scene = write_scene(&dir, &obj, Some("newmtl a\nmap_Kd tex.png\n"));
    let texture = dir.join("tex.png");
    let mut good = Vec::new();
    image::RgbImage::from_pixel(4, 4, image::Rgb([200, 100, 50])).write_to(&mut std::io::Cursor::new(&mut good), image::ImageFormat::Png).unwrap();
    let cases: Vec<(Vec<u8>, &[&str])> = vec![
        ((0..=255u8).rev().cycle().take(1000).collect(), &["tex.png", "cannot read texture"]),
        (Vec::new(), &["tex.png", "cannot read texture"]),
        (good[..good.len() / 2].to_vec(), &["tex.png", "cannot read texture"]),
        // 10⁶×10⁶ RGB is 3 TB: refused from the header.
        (png_claiming(1_000_000, 1_000_000), &["tex.png", "texture too large", "512 MiB"]),
    ];
    for (bytes, needles) in &cases {
        std::fs::write(&texture, bytes).unwrap();
        assert_render_rejected(&scene, &out, &[], needles);
    }
    // A file over the limit is refused before it is read: this one is sparse, a valid PNG
    // followed by 512 MiB of holes, so reading it whole would take the memory it must not.
    std::fs::write(&texture, &good).unwrap();
    std::fs::OpenOptions::new().write(true).open(&texture).unwrap().set_len((512 << 20) + 1).unwrap();
    assert_render_rejected(&scene, &out, &[], &["tex.png", "texture too large: the file is over 512 MiB"]);
    // The same scene with the good texture renders, so the cases above fail for their bytes.
    std::fs::write(&texture, &good).unwrap();
    let run = fastpt(&[&[scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "-q"], &SMALL[..]].concat());
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
}

#[test]
fn bad_scene_files_name_the_file_and_key() {
    let dir = temp_dir("bad-toml");
    let out = dir.join("out.png");
    let scene = write_scene(&dir, TRIANGLE, None);
    let cases: &[(&str, &[&str])] = &[
        ("[render]\nspp = \"many\"\n", &["s.toml:2", "invalid type"]),
        ("[camera]\neye = [1, 2]\n", &["s.toml:2", "length"]),
        ("[render]\nseed = -1\n", &["s.toml:2", "-1"]),
        ("resolution = 3\n", &["s.toml:1", "unknown field `resolution`"]),
        ("[camera]\nzoom = 2\n", &["s.toml:2", "unknown field `zoom`"]),
        ("[camera]\nlook_at = [0, 0, 0]\n", &["s.toml:2", "unknown field `look_at`"]),
        ("[[point-light]]\nposition = [0, 1, 0]\npower = [1, 1, 1]\n", &["s.toml", "power"]),
        ("this is not toml\n", &["s.toml:1"]),
        ("[camera]\neye = [nan, 0, 5]\n", &["s.toml", "non-finite"]),
        ("[camera]\nfov = inf\n", &["s.toml", "non-finite"]),
        ("environment = [1, inf, 1]\n", &["s.toml", "non-finite"]),
        ("environment = [1, -1, 1]\n", &["s.toml", "environment", "non-negative"]),
        ("[render]\ntime = inf\n", &["s.toml", "render.time"]),
        ("[render]\ntarget-error = nan\n", &["s.toml", "render.target-error"]),
        ("[render]\nerror-floor = -0.1\n", &["s.toml", "render.error-floor"]),
        ("[render]\nmin-spp = 2\n", &["s.toml", "render.min-spp"]),
        ("[render]\nspp = 0\n", &["s.toml", "render.spp"]),
        ("[render]\nwidth = 0\n", &["s.toml", "render.width"]),
        ("[render]\nheight = 100000\n", &["s.toml", "render.height"]),
        ("[render]\nwidth = 65536\nheight = 65536\n", &["s.toml", "65536x65536", "limit"]),
        ("[camera]\nfov = 180\n", &["s.toml", "camera.fov"]),
        ("[camera]\neye = [1, 2, 3]\nlook-at = [1, 2, 3]\n", &["s.toml", "degenerate camera"]),
        ("[camera]\neye = [0, 0, 5]\nlook-at = [0, 0, 0]\nup = [0, 0, 2]\n", &["s.toml", "degenerate camera"]),
        ("[[point-light]]\nposition = [0, 1, 0]\nintensity = [1, -1, 1]\n", &["s.toml", "point light"]),
        ("[[spot-light]]\nposition = [0, 1, 0]\nlook-at = [0, 0, 0]\nintensity = [1, 1, 1]\ncone-angle = nan\n", &["s.toml", "spot light"]),
        ("[[dir-light]]\ndirection = [0, 0, 0]\nirradiance = [1, 1, 1]\n", &["s.toml", "directional light"]),
    ];
    // Without SMALL, whose flags would override the file's size.
    let rejected = |scene: &Path, needles: &[&str]| assert_rejected(&[scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "-q"], &out, needles);
    for (toml, needles) in cases {
        std::fs::write(dir.join("s.toml"), toml).unwrap();
        rejected(&scene, needles);
    }
    // Given on the command line, the file must name an OBJ that exists.
    std::fs::write(dir.join("s.toml"), "[render]\nspp = 1\n").unwrap();
    rejected(&dir.join("s.toml"), &["s.toml", "missing `obj"]);
    std::fs::write(dir.join("s.toml"), "obj = \"elsewhere.obj\"\n").unwrap();
    rejected(&dir.join("s.toml"), &["elsewhere.obj", "cannot read OBJ"]);
}

#[test]
fn bad_flag_values_name_the_flag() {
    let dir = temp_dir("bad-flags");
    let out = dir.join("out.png");
    let scene = write_scene(&dir, TRIANGLE, None);
    let cases: &[(&[&str], &[&str])] = &[
        (&["--spot-light", "0,2,0:0,0,0:1,1,1"], &["--spot-light", "expected x,y,z:tx,ty,tz:r,g,b:angle"]),
        (&["--spot-light", "0,2,0:0,0,0:1,1,1:200"], &["--spot-light", "angle < 180"]),
        (&["--spot-light", "0,2,0:0,2,0:1,1,1:30"], &["--spot-light", "position ≠ target"]),
        (&["--spot-light", "0,2,0:0,0,0:1,1,1:30,40"], &["--spot-light", "delta ≤ angle"]),
        (&["--spot-light", "0,2,0:0,0,0:nan,1,1:30"], &["--spot-light", "finite"]),
        (&["--spot-light", "0,2,0:0,0,0:-1,1,1:30"], &["--spot-light", "intensity ≥ 0"]),
        (&["--dir-light", "0,0,0:1,1,1"], &["--dir-light", "non-zero direction"]),
        (&["--dir-light", "0,-1,0:1,-1,1"], &["--dir-light", "irradiance ≥ 0"]),
        (&["--dir-light", "0,-1,0"], &["--dir-light", "expected dx,dy,dz:r,g,b"]),
        (&["--dir-light", "0,-1,inf:1,1,1"], &["--dir-light", "finite"]),
        (&["--environment", "-1,0,0"], &["--environment", "non-negative"]),
        (&["--environment", "1,1"], &["--environment", "3 comma-separated"]),
        (&["--environment", "1,nan,1"], &["--environment", "finite"]),
        (&["--exposure", "nan"], &["--exposure", "finite"]),
        (&["--exposure", "-inf"], &["--exposure", "finite"]),
        (&["--exposure", "bright"], &["--exposure", "not a number"]),
        (&["--threads", "0"], &["--threads", "1..=1024"]),
        (&["--width", "0"], &["--width", "1..="]),
        (&["--height", "0"], &["--height", "1..="]),
        (&["--width", "65537"], &["--width", "1..=65536"]),
        // 2^32 pixels, refused before any per-pixel allocation. These come after SMALL's 8×8,
        // so they also show that a repeated flag takes its last value.
        (&["--width", "65536", "--height", "65536"], &["--width, --height", "65536x65536", "limit"]),
        (&["--width", "8192", "--height", "8192"], &["--width, --height", "8192x8192", "limit"]),
        (&["--eye", "0,0,5", "--look-at", "0,0,0", "--up", "0,0,1"], &["--eye, --look-at, --up", "degenerate camera"]),
        (&["--fov", "nan"], &["--fov", "finite"]),
    ];
    for (flags, needles) in cases {
        assert_render_rejected(&scene, &out, flags, needles);
    }
    assert_rejected(&[], &out, &["<SCENE>"]);
    assert_rejected(&[scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--bogus"], &out, &["--bogus"]);
}

#[test]
fn a_repeated_flag_takes_its_last_value_and_repeatable_ones_add_up() {
    use clap::Parser;
    let dir = temp_dir("repeated-flags");
    let scene = write_scene(&dir, TRIANGLE, None);
    let out = dir.join("out.png");
    let args = [
        scene.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "-q",
        "--width",
        "65536",
        "--height",
        "65536",
        "--width",
        "4",
        "--height",
        "2",
        "--spp",
        "1",
    ];
    let run = fastpt(&args);
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
    assert_eq!(image::image_dimensions(&out).unwrap(), (4, 2));
    let lights = ["fastpt", "s.obj", "--point-light", "0,0,1:1,1,1", "--point-light", "0,0,2:1,1,1"];
    assert_eq!(fastpt::cli::Cli::try_parse_from(lights).unwrap().render.point_light.len(), 2);
    // Negative values are values, not flags.
    let run = fastpt(&[&[scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "-q", "--exposure", "-1.5"], &SMALL[..]].concat());
    assert_eq!(run.status.code(), Some(0), "{}", stderr(&run));
}

#[test]
fn unwritable_outputs_are_refused_and_a_good_old_image_survives() {
    let dir = temp_dir("bad-output");
    let scene = write_scene(&dir, TRIANGLE, None);
    // A path through a regular file.
    let through_file = scene.join("out.png");
    assert_rejected(
        &[&[scene.to_str().unwrap(), "-o", through_file.to_str().unwrap()], &SMALL[..]].concat(),
        &dir.join("out.png"),
        &["s.obj/out.png", "cannot write output"],
    );

    let read_only = dir.join("read-only");
    std::fs::create_dir(&read_only).unwrap();
    let mut permissions = std::fs::metadata(&read_only).unwrap().permissions();
    permissions.set_readonly(true);
    std::fs::set_permissions(&read_only, permissions).unwrap();
    if std::fs::write(read_only.join("probe"), b"").is_ok() {
        // Root (or a file system without permissions) writes anyway; nothing to test.
        println!("note: {} is writable despite its mode (running as root?); read-only case skipped", read_only.display());
    } else {
        assert_render_rejected(&scene, &read_only.join("out.png"), &[], &["read-only/out.png", "cannot write output", "ermission denied"]);
    }

    // An existing image is replaced only by a complete one: not by a run that fails on bad
    // input, nor by one killed mid-render.
    let out = dir.join("old.png");
    let mut old = Vec::new();
    image::RgbImage::from_pixel(3, 3, image::Rgb([1, 2, 3])).write_to(&mut std::io::Cursor::new(&mut old), image::ImageFormat::Png).unwrap();
    std::fs::write(&out, &old).unwrap();
    let bad = dir.join("bad.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nf 1 2 3\n").unwrap();
    let run = fastpt(&[&[bad.to_str().unwrap(), "-o", out.to_str().unwrap()], &SMALL[..]].concat());
    assert_eq!(run.status.code(), Some(2), "{}", stderr(&run));
    assert_eq!(std::fs::read(&out).unwrap(), old, "a failed run changed the old image");

    let mut render = std::process::Command::new(env!("CARGO_BIN_EXE_fastpt"))
        .args([scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "-q", "--width", "64", "--height", "64", "--time", "1000"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    render.kill().unwrap();
    assert!(render.wait().unwrap().code().is_none(), "the render ended before it was killed");
    assert_eq!(std::fs::read(&out).unwrap(), old, "a killed render changed the old image");
    let leftovers: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().ends_with(".tmp")).collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");
}

#[test]
fn bench_input_errors_are_reported_like_a_render_s() {
    let dir = temp_dir("bad-bench");
    let scene = write_scene(&dir, TRIANGLE, None);
    let s = scene.to_str().unwrap();
    // bench writes no file; the path only lets assert_rejected check for leftovers.
    let none = dir.join("none");
    let cases: &[(&[&str], &[&str])] = &[
        (&["bench"], &["<SCENE>"]),
        (&["bench", "missing.obj"], &["missing.obj", "cannot read OBJ"]),
        (&["bench", s, "--rays", "0"], &["--rays", "1..="]),
        (&["bench", s, "--rays", "134217728"], &["--rays", "1..=67108864"]),
        (&["bench", s, "--rays", "many"], &["--rays"]),
        (&["bench", s, "--rounds", "0"], &["--rounds"]),
        (&["bench", s, "--threads", "0"], &["--threads"]),
        (&["bench", s, "--width", "65536", "--height", "65536"], &["--width, --height", "limit"]),
        // A render's image and state flags would be ignored by a benchmark.
        (&["bench", s, "--state", "b.fpst"], &["--state", "does not apply to `fastpt bench`"]),
        (&["bench", s, "--samples", "0..4"], &["--samples", "does not apply"]),
        (&["bench", s, "-o", "b.exr"], &["-o/--output", "does not apply"]),
    ];
    for (args, needles) in cases {
        assert_rejected(args, &none, needles);
    }
    std::fs::write(&scene, format!("{V3}f 1 2 5\n")).unwrap();
    assert_rejected(&["bench", s], &none, &["s.obj:4", "`v` index 5 out of range"]);
}

/// A build without a feature refuses its flag before rendering (issue 10): `scripts/test`
/// runs these in its `--no-default-features` pass.
#[cfg(not(feature = "oidn"))]
#[test]
fn denoise_without_the_oidn_feature_is_refused() {
    let dir = temp_dir("no-oidn");
    let scene = write_scene(&dir, TRIANGLE, None);
    assert_render_rejected(&scene, &dir.join("out.exr"), &["--denoise"], &["--denoise", "`oidn` feature", "scripts/setup-oidn"]);
    // The scene file's key is refused alike.
    std::fs::write(dir.join("s.toml"), "[render]\ndenoise = true\n").unwrap();
    assert_render_rejected(&scene, &dir.join("out.exr"), &[], &["--denoise", "`oidn` feature"]);
}

#[cfg(not(feature = "embree"))]
#[test]
fn backend_embree_without_the_embree_feature_is_refused() {
    let dir = temp_dir("no-embree");
    let scene = write_scene(&dir, TRIANGLE, None);
    let out = dir.join("out.exr");
    assert_render_rejected(&scene, &out, &["--backend", "embree"], &["--backend embree", "`embree` feature", "--backend bvh"]);
    let s = scene.to_str().unwrap();
    assert_rejected(&["bench", s, "--backend", "embree", "--rays", "64", "--rounds", "1", "-q"], &out, &["--backend embree", "`embree` feature"]);
}

#[test]
fn devices_and_pipes_are_refused_before_reading() {
    // /dev/zero never ends (read whole, it would fill memory) and a pipe's open blocks until
    // a writer comes: inputs must be regular files, checked before they are opened.
    let dir = temp_dir("devices");
    let out = dir.join("out.png");
    let zero = Path::new("/dev/zero");
    let fifo = dir.join("fifo.obj");
    assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let obj = dir.join("zero.obj");
    std::os::unix::fs::symlink(zero, &obj).unwrap();
    assert_render_rejected(&obj, &out, &[], &["zero.obj", "cannot read OBJ: not a regular file"]);
    assert_render_rejected(&fifo, &out, &[], &["fifo.obj", "cannot read OBJ: not a regular file"]);
    let toml = dir.join("zero.toml");
    std::os::unix::fs::symlink(zero, &toml).unwrap();
    assert_render_rejected(&toml, &out, &[], &["zero.toml", "cannot read scene file: not a regular file"]);
    let scene = write_scene(&dir, &format!("mtllib /dev/zero\n{TRIANGLE}"), None);
    assert_render_rejected(&scene, &out, &[], &["/dev/zero", "cannot read MTL", "not a regular file"]);
    let obj = format!("mtllib s.mtl\nusemtl a\n{V3}vt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n");
    let scene = write_scene(&dir, &obj, Some("newmtl a\nmap_Kd /dev/zero\n"));
    assert_render_rejected(&scene, &out, &[], &["/dev/zero", "cannot read texture: not a regular file"]);
}

/// `bytes` with its last 8, the checksum (XXH3-64 of the rest), set right: a state damaged
/// in a way the checksum cannot see, as a writer's bug or a crafted file would be.
fn with_checksum(mut bytes: Vec<u8>) -> Vec<u8> {
    let body = bytes.len() - 8;
    let sum = xxhash_rust::xxh3::xxh3_64(&bytes[..body]);
    bytes[body..].copy_from_slice(&sum.to_le_bytes());
    bytes
}

/// Render states whose fields are out of what fastpt writes, with a valid checksum (found in
/// review for the render_state fuzz target): a scale exponent that would make 2^e no f64
/// (a panic with debug assertions, garbage without), a ray count no samples can trace (an
/// overflow when merged or resumed), and merge parts whose exponents differ. `--resume` and
/// `fastpt merge` refuse each.
#[test]
fn render_states_out_of_range_are_refused() {
    let dir = temp_dir("bad-state");
    let scene = write_scene(&dir, TRIANGLE, None);
    let s = scene.to_str().unwrap();
    let (a, b) = (dir.join("a.fpst"), dir.join("b.fpst"));
    // A light, so that a resumed render prints no note before its refusal.
    let flags = ["-q", "--width", "2", "--height", "1", "--point-light", "0.2,0.2,1:1,1,1"];
    for (path, samples) in [(&a, "0..2"), (&b, "2..4")] {
        let out = fastpt(
            &[&[s], &flags[..], &["--samples", samples, "--state", path.to_str().unwrap(), "-o", dir.join("x.exr").to_str().unwrap()]].concat(),
        );
        assert!(out.status.success(), "{}", stderr(&out));
    }
    std::fs::remove_file(dir.join("x.exr")).unwrap();
    let good = std::fs::read(&b).unwrap();
    let out = dir.join("out.exr");
    let bad = dir.join("bad.fpst");
    let (a_arg, bad_arg, o) = (a.to_str().unwrap(), bad.to_str().unwrap(), out.to_str().unwrap());
    let patched = |at: usize, value: &[u8]| {
        let mut bytes = good.clone();
        bytes[at..at + value.len()].copy_from_slice(value);
        std::fs::write(&bad, with_checksum(bytes)).unwrap();
    };
    for exponent in [i32::MAX, i32::MIN, 401, -401] {
        patched(52, &exponent.to_le_bytes());
        let needles = ["bad.fpst", &format!("sum scale exponent {exponent}, beyond ±400")];
        assert_rejected(&["merge", a_arg, bad_arg, "-o", o], &out, &needles);
        assert_rejected(&[&[s], &flags[..], &["--spp", "8", "--resume", bad_arg, "-o", o]].concat(), &out, &needles);
    }
    let exponent = i32::from_le_bytes(good[52..56].try_into().unwrap());
    patched(52, &(exponent + 1).to_le_bytes());
    let needle = format!("sum scale exponent {}, but {}'s is {exponent}", exponent + 1, a.display());
    assert_rejected(&["merge", a_arg, bad_arg, "-o", o], &out, &["bad.fpst", &needle]);
    // Pixel (1, 0)'s ray count, the last 8 bytes of its 156.
    patched(56 + 2 * 156 - 8, &u64::MAX.to_le_bytes());
    assert_rejected(&["merge", a_arg, bad_arg, "-o", o], &out, &["bad.fpst", "pixel (1, 0) traced 18446744073709551615 rays in 2 samples"]);
    std::fs::remove_dir_all(&dir).unwrap();
}
