//! The binary end to end: bad input gives one line on stderr naming the file and the problem,
//! exit code 2, and no output file.

use crate::common::{assert_rejected, fastpt, scene_path, stderr, temp_dir, write_scene, TRIANGLE};

#[test]
fn bad_scenes_are_reported_with_their_file() {
    let dir = temp_dir("cli-scenes");
    let out = dir.join("out.exr");
    let o = out.to_str().unwrap();

    let missing = dir.join("missing.obj");
    assert_rejected(&[missing.to_str().unwrap(), "-o", o], &out, &["missing.obj", "cannot read OBJ"]);

    let broken = write_scene(&dir, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", None);
    assert_rejected(&[broken.to_str().unwrap(), "-o", o], &out, &["s.obj:4", "out of range"]);

    let no_mtl = write_scene(&dir, &format!("mtllib nothere.mtl\nusemtl a\n{TRIANGLE}"), None);
    assert_rejected(&[no_mtl.to_str().unwrap(), "-o", o], &out, &["nothere.mtl", "cannot read MTL"]);

    let bad_mtl = write_scene(&dir, &format!("mtllib s.mtl\nusemtl a\n{TRIANGLE}"), Some("newmtl a\nKd 1 1\n"));
    assert_rejected(&[bad_mtl.to_str().unwrap(), "-o", o], &out, &["s.mtl:2", "Kd"]);

    let no_texture = write_scene(&dir, &format!("mtllib s.mtl\nusemtl a\n{TRIANGLE}"), Some("newmtl a\nmap_Kd gone.png\n"));
    assert_rejected(&[no_texture.to_str().unwrap(), "-o", o], &out, &["gone.png", "cannot read texture"]);

    let nan = write_scene(&dir, "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", None);
    assert_rejected(&[nan.to_str().unwrap(), "-o", o], &out, &["s.obj:2", "non-finite"]);

    let inf = write_scene(&dir, "v 0 0 0\nv 1 0 0\nv 0 1e39 0\nf 1 2 3\n", None);
    assert_rejected(&[inf.to_str().unwrap(), "-o", o], &out, &["s.obj:3", "non-finite"]);

    let flat = write_scene(&dir, "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", None);
    assert_rejected(&[flat.to_str().unwrap(), "-o", o], &out, &["s.obj", "zero area"]);

    std::fs::write(dir.join("bad.toml"), "obj = \"s.obj\"\n[camera]\nfov = \"wide\"\n").unwrap();
    assert_rejected(&[dir.join("bad.toml").to_str().unwrap(), "-o", o], &out, &["bad.toml:3"]);
}

#[test]
fn bad_flags_and_outputs_are_rejected_before_rendering() {
    let dir = temp_dir("cli-flags");
    let out = dir.join("out.exr");
    let o = out.to_str().unwrap();
    let scene = scene_path("cornell-box/cornell-box.obj");
    let s = scene.to_str().unwrap();
    assert_rejected(&[s, "-o", o, "--spp", "many"], &out, &["--spp"]);
    assert_rejected(&[s, "-o", o, "--spp", "0"], &out, &["--spp"]);
    assert_rejected(&[s, "-o", o, "--eye", "1,2"], &out, &["--eye", "3 comma-separated"]);
    assert_rejected(&[s, "-o", o, "--point-light", "1,2,3"], &out, &["--point-light", "x,y,z:r,g,b"]);
    assert_rejected(&[s, "-o", o, "--fov", "180"], &out, &["--fov"]);
    assert_rejected(&[s, "-o", o, "--light-select", "random"], &out, &["--light-select"]);
    assert_rejected(&[s, "-o", o, "--sampler", "halton"], &out, &["--sampler"]);
    assert_rejected(&[s, "-o", o, "--eye", "278,273,-800", "--look-at", "278,273,-800"], &out, &["degenerate camera"]);
    let unwritable = dir.join("no-such-dir").join("out.exr");
    assert_rejected(&[s, "-o", unwritable.to_str().unwrap()], &dir.join("out.exr"), &["no-such-dir", "cannot write output"]);
    let wrong_ext = dir.join("out.jpg");
    assert_rejected(&[s, "-o", wrong_ext.to_str().unwrap()], &wrong_ext, &["out.jpg", "unknown output format"]);
}

#[test]
fn a_good_render_writes_the_image_and_one_summary_line() {
    let dir = temp_dir("cli-good");
    // One zero-area triangle among good ones: skipped, counted, and the render goes on.
    let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\n";
    let scene = write_scene(&dir, obj, None);
    let out = dir.join("out.png");
    let run = fastpt(&[scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "16", "--height", "8", "--spp", "2"]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(0), "{err}");
    assert!(err.contains("skipped 1 zero-area triangles"), "{err}");
    assert!(err.contains("no light; using a uniform white environment"), "{err}");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    assert!(stdout.starts_with("16x8, 2 spp,") && stdout.contains("Mrays/s") && stdout.contains("0 non-finite"), "{stdout}");
    let image = image::open(&out).unwrap();
    assert_eq!((image.width(), image.height()), (16, 8));
    assert!(!err.contains("not read"), "{err}");
}

/// Texture statements fastpt does not read are named in one warning per material, and the
/// render goes on; a material without them gets none.
#[test]
fn unread_texture_statements_are_named_in_a_warning() {
    let dir = temp_dir("cli-unread-textures");
    let obj = format!("mtllib s.mtl\nusemtl a\n{TRIANGLE}usemtl b\nf 1 3 2\n");
    let scene = write_scene(&dir, &obj, Some("newmtl a\nKd 0.5\nmap_Ks -s 2 2 1 spec.png\nmap_d alpha.png\nbump n.png\nnewmtl b\nKd 0.5\n"));
    let out = dir.join("out.png");
    let run = fastpt(&[scene.to_str().unwrap(), "-o", out.to_str().unwrap(), "--width", "8", "--height", "8", "--spp", "1"]);
    let err = stderr(&run);
    assert_eq!(run.status.code(), Some(0), "{err}");
    assert!(err.contains("s.obj: material `a`: map_Ks, map_d, bump map not read (fastpt reads only map_Kd)"), "{err}");
    assert_eq!(err.matches("not read").count(), 1, "material b has nothing unread: {err}");
    assert!(out.exists());
}

/// The job `flags` resolve to for `scene`, loaded as `desc`, or the error clap or `prepare`
/// gives.
fn prepared(scene: &std::path::Path, desc: &fastpt::scene::SceneDesc, flags: &[&str]) -> Result<fastpt::cli::Job, String> {
    use clap::Parser;
    let argv = [&["fastpt", scene.to_str().unwrap()], flags].concat();
    let options = fastpt::cli::Cli::try_parse_from(argv).map_err(|e| e.to_string())?.render;
    fastpt::cli::prepare(&options, desc).map_err(|e| e.to_string())
}

/// The render settings `flags` resolve to for `scene`, whose sidecar `s.toml` is `toml`.
fn settings(scene: &std::path::Path, toml: &str, flags: &[&str]) -> fastpt::integrator::RenderSettings {
    std::fs::write(scene.with_file_name("s.toml"), toml).unwrap();
    prepared(scene, &fastpt::scene::load(scene).unwrap(), flags).unwrap().settings
}

#[test]
fn the_sampler_comes_from_the_flag_then_the_scene_file() {
    use fastpt::sampler::Sampler;
    let dir = temp_dir("cli-sampler");
    let scene = write_scene(&dir, TRIANGLE, None);
    let sampler = |toml: &str, flags: &[&str]| settings(&scene, toml, flags).sampler;
    assert_eq!(sampler("", &[]), Sampler::Independent);
    assert_eq!(sampler("[render]\nsampler = \"sobol\"\n", &[]), Sampler::Sobol);
    assert_eq!(sampler("[render]\nsampler = \"sobol\"\n", &["--sampler", "independent"]), Sampler::Independent);
    std::fs::write(dir.join("s.toml"), "[render]\nsampler = \"halton\"\n").unwrap();
    let out = dir.join("out.exr");
    assert_rejected(&[scene.to_str().unwrap(), "-o", out.to_str().unwrap()], &out, &["s.toml", "halton"]);
}

#[test]
fn a_quality_preset_fills_in_only_what_flags_and_the_scene_file_leave_open() {
    use fastpt::preset::Quality;
    let dir = temp_dir("cli-quality");
    let scene = write_scene(&dir, TRIANGLE, None);
    let settings = |toml: &str, flags: &[&str]| {
        let s = settings(&scene, toml, flags);
        (s.spp, s.sampler, s.rr_depth)
    };
    for quality in [Quality::Preview, Quality::Balanced, Quality::Final] {
        let name = clap::ValueEnum::to_possible_value(&quality).unwrap().get_name().to_string();
        let p = quality.preset();
        assert_eq!(settings("", &["--quality", &name]), (p.spp, p.sampler, 3), "{name}");
        assert_eq!(settings(&format!("[render]\nquality = \"{name}\"\n"), &[]), (p.spp, p.sampler, 3), "{name} in the scene file");
        assert_eq!(
            settings("[render]\nspp = 3\n", &["--quality", &name, "--sampler", "independent"]),
            (3, fastpt::sampler::Sampler::Independent, 3),
            "{name} under explicit settings"
        );
    }
    assert_ne!(Quality::Preview.preset().spp, Quality::Final.preset().spp);
    let out = dir.join("out.exr");
    std::fs::write(dir.join("s.toml"), "").unwrap();
    assert_rejected(&[scene.to_str().unwrap(), "--quality", "ultra", "-o", out.to_str().unwrap()], &out, &["ultra"]);
}

#[test]
fn a_closed_output_pipe_ends_fastpt_without_a_panic() {
    use std::os::unix::process::ExitStatusExt;
    // The pipe's reader is gone before fastpt writes, so its first line meets EPIPE.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_fastpt"))
        .args(["-V", "--verbose"])
        .env("RUST_BACKTRACE", "0")
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    assert!(!stderr(&out).contains("panicked"), "{}", stderr(&out));
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{:?}", out.status);
}

/// Each limit of a flag holds exactly: the last accepted value is accepted, the next one is
/// refused, whether clap or `prepare` checks it.
#[test]
fn flags_at_their_limits_are_accepted_and_one_step_past_refused() {
    let dir = temp_dir("cli-limits");
    let scene = write_scene(&dir, TRIANGLE, None);
    let desc = fastpt::scene::load(&scene).unwrap();
    let job = |flags: &[&str]| prepared(&scene, &desc, flags);
    let accepted: &[&[&str]] = &[
        &["--fov", "1e-3"],
        &["--fov", "179.9"],
        // Exactly `MAX_PIXELS`.
        &["--width", "8192", "--height", "4096"],
        &["--target-error", "0.01", "--min-spp", "8", "--spp", "8"],
        &["--time", "1e-9"],
        &["--environment", "0,0,0"],
        &["--point-light", "0,1,0:0,0,0"],
    ];
    for flags in accepted {
        if let Err(e) = job(flags) {
            panic!("{flags:?} refused: {e}");
        }
    }
    let refused: &[(&[&str], &str)] = &[
        (&["--fov", "0"], "field of view"),
        (&["--fov", "180"], "field of view"),
        (&["--width", "8193", "--height", "4096"], "limit"),
        (&["--target-error", "0.01", "--min-spp", "7"], "--min-spp"),
        (&["--target-error", "0.01", "--min-spp", "9", "--spp", "8"], "more than spp"),
        (&["--time", "0"], "not a positive number"),
        (&["--environment", "0,-1e-30,0"], "non-negative"),
        (&["--point-light", "0,1,0:0,-1e-30,0"], "non-negative"),
    ];
    for (flags, needle) in refused {
        match job(flags) {
            Ok(_) => panic!("{flags:?} accepted"),
            Err(e) => assert!(e.contains(needle), "{flags:?}: `{e}` does not say `{needle}`"),
        }
    }
    let aovs = |list: &str| job(&["--aov", list]).unwrap().aovs;
    assert!(aovs("none").is_empty());
    assert_eq!(aovs("variance, spp,variance"), [fastpt::film::Aov::Variance, fastpt::film::Aov::Spp]);
}
