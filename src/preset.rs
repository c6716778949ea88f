//! `--quality preview|balanced|final`: named points on the speed/accuracy trade. Each preset
//! fills in the settings that neither a flag nor the scene file sets; the values are the most
//! efficient ones `fastpt converge` measured at each error level (README, "Presets").

use crate::sampler::Sampler;
use serde::Deserialize;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Quality {
    /// A quick look: relMSE around 1e-2 on the test scenes.
    Preview,
    /// Around 1e-3.
    Balanced,
    /// Around 2e-4.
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
            Quality::Preview => Preset { spp: 16, sampler: Sampler::Sobol, rr_depth: 3 },
            Quality::Balanced => Preset { spp: 256, sampler: Sampler::Sobol, rr_depth: 3 },
            Quality::Final => Preset { spp: 1024, sampler: Sampler::Sobol, rr_depth: 3 },
        }
    }
}
