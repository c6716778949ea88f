//! `fastpt merge`: render states of one render's sample ranges (`--samples A..B --state`)
//! added into its image. The sums are exact, so the image is bit for bit the one a single
//! render of all those samples writes, whatever the split and the order of the parts.

use crate::cli::AovList;
use crate::error::Error;
use crate::film::{self, Accumulator, Aov};
use crate::state::{self, Header};
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
#[command(args_override_self = true)]
pub struct Args {
    /// Render states to merge, in any order.
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
    /// Output image: `.exr` (linear float RGB) or `.png` (sRGB 8-bit).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write the merged render state (for --resume or a later merge).
    #[arg(long, value_name = "FILE")]
    pub state: Option<PathBuf>,
    /// Merge even if some sample ranges are in no part (each gap is reported on stderr).
    #[arg(long)]
    pub allow_gaps: bool,
    /// Extra EXR layers: `variance`, `spp`, comma-separated, or `none` [default: variance,spp].
    #[arg(long, value_parser = crate::cli::parse_aovs)]
    pub aov: Option<AovList>,
}

/// Checks that `parts` (with their headers) are of one render and do not overlap; returns
/// them in sample order with the gaps between them, each as a message naming the part after it.
fn check(parts: &[(PathBuf, Header)]) -> Result<(Vec<usize>, Vec<String>), Error> {
    let (first_path, first) = &parts[0];
    let first_name = first_path.display();
    for (path, h) in &parts[1..] {
        if (h.width, h.height) != (first.width, first.height) {
            return Err(Error::at(path, format!("image size {}x{} differs from {first_name}'s {}x{}", h.width, h.height, first.width, first.height)));
        }
        if h.seed != first.seed {
            return Err(Error::at(path, format!("seed {} differs from {first_name}'s {}", h.seed, first.seed)));
        }
        if h.hash != first.hash {
            return Err(Error::at(
                path,
                format!(
                    "rendered from other scene files or settings than {first_name}, or by another fastpt build (image hash {:032x}, not {:032x})",
                    h.hash, first.hash
                ),
            ));
        }
        // The scale is a function of the scene, which the hash covers: only damage differs.
        if h.exponent != first.exponent {
            return Err(Error::at(
                path,
                format!("corrupt render state: sum scale exponent {}, but {first_name}'s is {}", h.exponent, first.exponent),
            ));
        }
    }
    let mut order: Vec<usize> = (0..parts.len()).collect();
    order.sort_by_key(|&i| (parts[i].1.samples.start, parts[i].1.samples.end));
    let mut gaps = Vec::new();
    let mut covered: Option<(usize, u32)> = None;
    for &i in &order {
        let (path, h) = &parts[i];
        let (a, b) = (h.samples.start, h.samples.end);
        let end = covered.map_or(0, |(_, end)| end);
        if let Some((j, end)) = covered.filter(|&(_, end)| a < end) {
            let (other, o) = &parts[j];
            return Err(Error::at(path, format!("samples {a}..{b} overlap {}'s {}..{}", other.display(), o.samples.start, o.samples.end.min(end))));
        }
        if a > end {
            let after = covered.map_or_else(|| "the first part".to_string(), |(j, _)| parts[j].0.display().to_string());
            gaps.push(format!("{}: samples {end}..{a}, after {after}, are in no part", path.display()));
        }
        covered = Some((i, b));
    }
    Ok((order, gaps))
}

/// Merges the parts and writes the image (and state), then prints a summary line.
pub fn run(args: &Args) -> Result<(), Error> {
    film::check_writable(&args.output)?;
    if let Some(path) = &args.state {
        film::check_creatable(path)?;
    }
    let aovs = args.aov.clone().map_or_else(|| vec![Aov::Variance, Aov::Spp], |list| list.0);
    if aovs.iter().any(|a| a.is_feature()) {
        return Err(Error::msg("--aov: render states keep radiance only, so a merge writes only the variance and spp layers"));
    }
    let parts: Vec<(PathBuf, Header)> = args.parts.iter().map(|p| state::read_header(p).map(|h| (p.clone(), h))).collect::<Result<_, _>>()?;
    let (order, gaps) = check(&parts)?;
    if let Some(gap) = gaps.first() {
        if !args.allow_gaps {
            return Err(Error::msg(format!("{gap}: merge them with --allow-gaps to do without")));
        }
        if args.state.is_some() {
            return Err(Error::msg(format!("{gap}: a render state with gaps could not be resumed, so --state is refused")));
        }
        for gap in &gaps {
            eprintln!("fastpt: warning: {gap}");
        }
    }
    let (w, h) = (parts[0].1.width, parts[0].1.height);
    let mut sums = Accumulator::new(w, h).with_exponent(parts[0].1.exponent);
    for &i in &order {
        let (path, header) = &parts[i];
        let (read, part) = state::read(path)?;
        if read != *header {
            return Err(Error::at(path, "changed while it was being merged"));
        }
        for (total, p) in sums.pixels.iter_mut().zip(&part.pixels) {
            *total = if total.count() == 0 { *p } else { total.merged(p) };
        }
    }
    let image = sums.film();
    film::write(&image, &args.output, 0.0, &aovs)?;
    let (start, end) = (parts[order[0]].1.samples.start, parts.iter().map(|(_, h)| h.samples.end).max().unwrap_or(0));
    if let Some(path) = &args.state {
        state::write(path, &Header { samples: start..end, ..parts[0].1.clone() }, &sums)?;
    }
    println!("merged {} parts: {w}x{h}, {} spp (samples {start}..{end}) -> {}", parts.len(), sums.pixels[0].count(), args.output.display());
    Ok(())
}
