//! `--quality preview|balanced|final`: named points on the speed/accuracy trade. Each preset
//! fills in the settings that neither a flag nor the scene file sets; the values are the most
//! efficient ones `fastpt converge` measured at each error level on the three test scenes
//! (README, "Presets"), among unbiased settings only: `--max-depth 3` was more efficient at 16
//! spp but is biased, so presets leave the depth alone; roulette from the first bounce
//! (`--rr-depth 1`) won at no level on a quiet machine, so they leave that alone too.

use crate::sampler::Sampler;
use serde::Deserialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Quality {
    /// A quick look: 16 spp, relMSE about 1.5e-2 on the Cornell box.
    Preview,
    /// 256 spp, about 7e-4.
    Balanced,
    /// 1024 spp, about 2e-4.
    Final,
}

/// What a preset sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Preset {
    pub spp: u32,
    pub sampler: Sampler,
}

impl Quality {
    pub fn preset(self) -> Preset {
        match self {
            Quality::Preview => Preset { spp: 16, sampler: Sampler::Sobol },
            Quality::Balanced => Preset { spp: 256, sampler: Sampler::Sobol },
            Quality::Final => Preset { spp: 1024, sampler: Sampler::Sobol },
        }
    }
}
