//! `--quality preview|balanced|final`: named points on the speed/accuracy trade. Each preset
//! fills in the settings that neither a flag nor the scene file sets; the values are the most
//! efficient ones `fastpt converge` measured at each error level on the three test scenes
//! (README, "Presets"), among unbiased settings only: `--max-depth 3` was more efficient at 16
//! spp but is biased, so presets leave the depth alone.

use crate::sampler::Sampler;
use serde::Deserialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Quality {
    /// A quick look: 16 spp, relMSE about 2e-2 on the Cornell box.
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
    pub rr_depth: u32,
}

impl Quality {
    pub fn preset(self) -> Preset {
        match self {
            // At 16 spp, roulette from the first bounce saves more time than the variance it adds.
            Quality::Preview => Preset { spp: 16, sampler: Sampler::Sobol, rr_depth: 1 },
            Quality::Balanced => Preset { spp: 256, sampler: Sampler::Sobol, rr_depth: 3 },
            Quality::Final => Preset { spp: 1024, sampler: Sampler::Sobol, rr_depth: 3 },
        }
    }
}
