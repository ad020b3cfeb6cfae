//! The names a user picks from: the detailing method and the sampler family. One enum each,
//! with its names in one place (sidecar, command line via clap, reports via serde).

use std::fmt;
use std::str::FromStr;

/// DDIM steps by default (refinement every 5: 10 refinement events, as the paper's 100 of 1000).
pub const DEFAULT_DDIM_STEPS: usize = 50;
/// DDPM steps: the full schedule, as the paper.
pub const DEFAULT_DDPM_STEPS: usize = 1000;

fn names<'a>(it: impl Iterator<Item = &'a str>) -> String {
    it.map(|s| format!("`{s}`")).collect::<Vec<_>>().join(", ")
}

/// How the blocking constrains the sampler.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Constraint refinement of the keys with per-joint tolerances (the paper's method).
    #[default]
    Refine,
    /// R alone on the blocking as authored (every tolerance 1).
    NoTolerance,
    /// Blend R's and U's x0 predictions, R weighted by the tolerance on key frames only.
    Blend,
    /// As `Blend`, the weight falling linearly to 0 over the soft-mask width around each key.
    #[value(name = "softmask")]
    #[serde(rename = "softmask")]
    SoftMask,
    /// U with reconstruction guidance towards the keys' posed joints.
    Guidance,
    /// CondMDI-style: R with the keys' posed joints imposed exactly at their frames.
    Inbetween,
}

impl Method {
    /// All methods, in documentation order.
    pub const ALL: [Method; 6] =
        [Method::Refine, Method::NoTolerance, Method::Blend, Method::SoftMask, Method::Guidance, Method::Inbetween];

    /// The name used in the sidecar and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Method::Refine => "refine",
            Method::NoTolerance => "no-tolerance",
            Method::Blend => "blend",
            Method::SoftMask => "softmask",
            Method::Guidance => "guidance",
            Method::Inbetween => "inbetween",
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL
            .iter()
            .copied()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown method `{s}`; expected one of: {}", names(Method::ALL.iter().map(|m| m.name()))))
    }
}

/// The sampler family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SamplerKind {
    /// Deterministic DDIM sampling (few steps).
    #[default]
    Ddim,
    /// Ancestral DDPM sampling (the full schedule).
    Ddpm,
}

impl SamplerKind {
    /// All kinds.
    pub const ALL: [SamplerKind; 2] = [SamplerKind::Ddim, SamplerKind::Ddpm];

    /// The name used in the sidecar and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            SamplerKind::Ddim => "ddim",
            SamplerKind::Ddpm => "ddpm",
        }
    }

    /// Default number of denoising steps for this kind.
    pub fn default_steps(self) -> usize {
        match self {
            SamplerKind::Ddim => DEFAULT_DDIM_STEPS,
            SamplerKind::Ddpm => DEFAULT_DDPM_STEPS,
        }
    }
}

impl fmt::Display for SamplerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SamplerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        SamplerKind::ALL
            .iter()
            .copied()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown sampler kind `{s}`; expected one of: {}", names(SamplerKind::ALL.iter().map(|k| k.name()))))
    }
}
