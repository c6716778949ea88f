//! `scripts/slurm-render` on a real single-node Slurm cluster (`scripts/slurm-test-cluster`):
//! the Cornell box as 4 shards gives the bytes of one render; a shard that fails gets the
//! merge cancelled and is named with the command that reruns it, and rerunning it gives the
//! bytes of one render again. Where Slurm is not installed (or the test is not root), the
//! test says so on the terminal (past the test harness's capture) and skips; where it is
//! installed but the cluster does not come up, the test fails.

use crate::common::{scene_path, stderr};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Instant;

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts").join(name)
}

/// Stops the cluster and removes the scratch folder it runs in, whatever happens to the test.
struct Cluster {
    dir: PathBuf,
    scratch: PathBuf,
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new(script("slurm-test-cluster")).arg("stop").arg(&self.dir).status();
        let _ = std::fs::remove_dir_all(&self.scratch);
    }
}

/// Straight to the terminal: the harness captures `eprintln!` of passing tests.
fn loudly(message: &str) {
    let _ = writeln!(std::io::stderr().lock(), "\n*** tests/slurm.rs: {message} ***\n");
}

#[test]
fn slurm_renders_shards_merges_them_and_names_a_failed_shard() {
    // In the system's temp folder, not Cargo's target/tmp: munged and slurmd run as their own
    // users, who cannot enter a private checkout (a `mktemp -d` clone is mode 0700).
    let dir = std::env::temp_dir().join(format!("fastpt-test-{}-slurm", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let start = Instant::now();
    let cluster_dir = dir.join("cluster");
    let up = Command::new(script("slurm-test-cluster")).arg("start").arg(&cluster_dir).output().unwrap();
    let _cluster = Cluster { dir: cluster_dir.clone(), scratch: dir.clone() };
    // Exit code 3: Slurm is not available here (see the script).
    if up.status.code() == Some(3) {
        loudly(&format!("SKIPPED: Slurm is not available here: {}", stderr(&up).trim()));
        return;
    }
    assert!(up.status.success(), "Slurm is installed but the test cluster did not come up: {}", stderr(&up).trim());
    let conf = cluster_dir.join("slurm.conf");
    let bin = env!("CARGO_BIN_EXE_fastpt");
    let scene = scene_path("cornell-box/cornell-box.obj");
    let flags = ["--width", "48", "--height", "32"];
    let single = dir.join("single.exr");
    let out = Command::new(bin).arg(&scene).args(flags).args(["--spp", "64", "-q", "-o"]).arg(&single).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let farm = dir.join("farm.exr");
    let slurm_render = |fastpt: &Path| -> Output {
        Command::new(script("slurm-render"))
            .arg(&scene)
            .args(["--shards", "4", "--spp", "64", "--wait", "--timeout", "120", "--fastpt"])
            .arg(fastpt)
            .arg("-o")
            .arg(&farm)
            .arg("--")
            .args(flags)
            .env("SLURM_CONF", &conf)
            .output()
            .unwrap()
    };
    let identical = || std::fs::read(&farm).unwrap() == std::fs::read(&single).unwrap();

    let submitted = Instant::now();
    let out = slurm_render(Path::new(bin));
    let turnaround = submitted.elapsed().as_secs_f64();
    let printed = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{printed}{}", stderr(&out));
    assert!(printed.contains("shards: job ") && printed.contains("merge: job "), "the job ids: {printed}");
    assert!(identical(), "4 shards on Slurm merged into other bytes than one render");

    // Shard 2 gets a bad flag, once.
    std::fs::remove_file(&farm).unwrap();
    let wrapper = dir.join("fail-once.sh");
    let marker = dir.join("failed-once");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\nif [ \"$SLURM_ARRAY_TASK_ID\" = 2 ] && [ ! -e {m} ]; then touch {m}; exec {bin} \"$@\" --no-such-flag; fi\nexec {bin} \"$@\"\n",
            m = marker.display()
        ),
    )
    .unwrap();
    Command::new("chmod").arg("+x").arg(&wrapper).status().unwrap();
    let out = slurm_render(&wrapper);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("merge job") && err.contains("CANCELLED"), "the merge is cancelled: {err}");
    assert!(err.contains("shard 2 (samples 32..48) FAILED") && err.contains("--no-such-flag"), "the failed shard and its error: {err}");
    assert!(!err.contains("shard 0") && !err.contains("shard 1 ") && !err.contains("shard 3"), "only shard 2 failed: {err}");
    assert!(!farm.exists(), "no image from a failed farm render");
    let rerun = err.lines().find_map(|l| l.strip_prefix("slurm-render: rerun: ")).unwrap_or_else(|| panic!("no rerun command: {err}"));
    assert!(rerun.contains("--array=2 "), "{rerun}");
    let out = Command::new("timeout").args(["120", "bash", "-c", rerun]).env("SLURM_CONF", &conf).output().unwrap();
    assert!(out.status.success(), "{rerun}: {}", stderr(&out));
    assert!(identical(), "the rerun shard merged into other bytes than one render");
    loudly(&format!("Slurm: 4 shards + merge turned around in {turnaround:.1} s; the whole test took {:.1} s", start.elapsed().as_secs_f64()));
}
