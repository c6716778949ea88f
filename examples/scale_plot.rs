//! Plots `scripts/scale-bench`'s CSV for docs/PERFORMANCE.md: load, build and render time and
//! peak memory against triangle count, one curve per renderer, on log-log axes.
//!
//!     cargo run --release --example scale_plot -- scale.csv docs/
use fastpt::plot::{write_log_log, Curve, LogLog};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, csv, dir] = args.as_slice() else {
        return Err("usage: scale_plot SCALE.csv OUT_DIR".into());
    };
    let text = std::fs::read_to_string(csv)?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().ok_or("empty CSV")?.split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let column = |name: &str| header.iter().position(|h| *h == name).ok_or(format!("no column {name}"));
    let (renderer, triangles) = (column("renderer")?, column("triangles")?);
    let mut names: Vec<&str> = rows.iter().map(|r| r[renderer]).collect();
    names.sort_unstable();
    names.dedup();
    for (key, label, file) in [
        ("load_s", "load time (s)", "scale-load.png"),
        ("build_s", "build time (s)", "scale-build.png"),
        ("render_s", "render time (s), 512², 16 spp", "scale-render.png"),
        ("peak_rss_mb", "peak memory (MiB)", "scale-memory.png"),
    ] {
        let c = column(key)?;
        let curves: Vec<Curve> = names
            .iter()
            .map(|&name| Curve {
                name: name.to_string(),
                points: rows.iter().filter(|r| r[renderer] == name).filter_map(|r| Some((r[triangles].parse().ok()?, r[c].parse().ok()?))).collect(),
            })
            .collect();
        let plot = LogLog { title: label, x_label: "triangles", y_label: label, guide: None };
        write_log_log(&Path::new(dir).join(file), (800, 600), &plot, &curves)?;
    }
    Ok(())
}
