//! The progress bar: passes, samples reached, elapsed time and ETA, and with a target error
//! the fraction of pixels that meet it.

use crate::integrator::{Progress, RenderSettings};
use indicatif::{ProgressBar, ProgressStyle};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Bar positions are per mille of the render's estimated completion.
const LENGTH: u64 = 1000;

pub struct Bar {
    bar: ProgressBar,
    start: Instant,
    /// Samples expected in all (`--spp` renders); `None` when a budget or target decides.
    total_samples: Option<u64>,
    time: Option<f64>,
    samples: AtomicU64,
}

impl Bar {
    /// A bar on stderr, or a hidden one when `quiet` or stderr is not a terminal.
    pub fn new(settings: &RenderSettings, pixels: u64, visible: bool) -> Bar {
        let bar = if visible {
            let bar = ProgressBar::new(LENGTH);
            bar.set_style(
                ProgressStyle::with_template("{bar:30} {percent:>3}% {msg} [{elapsed_precise}, ETA {eta}]").expect("a valid progress template"),
            );
            bar
        } else {
            ProgressBar::hidden()
        };
        let fixed = settings.time.is_none() && settings.adaptive.is_none();
        Bar {
            bar,
            start: Instant::now(),
            total_samples: fixed.then(|| pixels * settings.spp as u64),
            time: settings.time,
            samples: AtomicU64::new(0),
        }
    }

    fn set_fraction(&self, fraction: f64) {
        self.bar.set_position((fraction.clamp(0.0, 1.0) * LENGTH as f64) as u64);
    }

    fn time_fraction(&self) -> f64 {
        self.time.map_or(0.0, |t| self.start.elapsed().as_secs_f64() / t)
    }

    pub fn update(&self, event: Progress) {
        match event {
            Progress::Samples(n) => {
                let done = self.samples.fetch_add(n, Ordering::Relaxed) + n;
                match self.total_samples {
                    Some(total) => self.set_fraction(done as f64 / total as f64),
                    None if self.time.is_some() => self.set_fraction(self.time_fraction()),
                    None => {}
                }
            }
            Progress::Pass(report) => {
                let spp = if report.spp_min == report.spp_max {
                    format!("{} spp", report.spp_max)
                } else {
                    format!("{}-{} spp", report.spp_min, report.spp_max)
                };
                let mut message = format!("pass {}, {spp}", report.pass);
                if self.total_samples.is_none() && self.time.is_none() || report.converged > 0 {
                    let converged = report.converged as f64 / report.pixels as f64;
                    message += &format!(", {:.1}% converged", 100.0 * converged);
                    self.set_fraction(converged.max(self.time_fraction()));
                }
                self.bar.set_message(message);
            }
        }
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
