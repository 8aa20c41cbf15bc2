//! The name of one training run of a study, [`RunId`]: its folder `runs/ID`, its stage
//! `train/ID` and its policy `eval/ID/...`. It prints ([`std::fmt::Display`]) and parses
//! ([`std::str::FromStr`]) here and nowhere else.

use std::fmt;
use std::str::FromStr;

use anyhow::{Result, anyhow, ensure};
use ocirl_agents::trust::BetaScale;

/// The row label of the shared pre-trainings ([`RunId::Pretrain`]): `pretrain`.
pub const PRETRAINED: &str = "pretrain";

/// One training run of a study.
#[derive(Debug, Clone, PartialEq)]
pub enum RunId {
    /// A table row's run: an algorithm or a variant (`label`) trained with `seed`: `a2c-s0`,
    /// `a2cfdoc-episodes-s1`.
    Row {
        /// The algorithm's or the variant's name.
        label: String,
        /// The training seed.
        seed: u64,
    },
    /// One of Fig. 7's A2CfDoC runs, with the trust margin `beta` on `scale`:
    /// `sweep-abs100-s0`, `sweep-frac0.03-s0`.
    Sweep {
        /// How the margin is scaled.
        scale: BetaScale,
        /// The margin.
        beta: f64,
        /// The training seed.
        seed: u64,
    },
    /// A pre-training that A2CfD and A2CfDoC runs of `seed` start from: `pretrain-s0`, then
    /// `pretrain-s0-2`, `pretrain-s0-3`, ... for further pre-training settings of that seed.
    Pretrain {
        /// The training seed.
        seed: u64,
        /// Which of the seed's pre-trainings, from 1.
        n: usize,
    },
}

impl RunId {
    /// The run of table row `label` with `seed`: [`RunId::Row`], or the seed's first shared
    /// pre-training for the row [`PRETRAINED`].
    pub fn of_row(label: &str, seed: u64) -> Self {
        if label == PRETRAINED {
            RunId::Pretrain { seed, n: 1 }
        } else {
            RunId::Row {
                label: label.to_owned(),
                seed,
            }
        }
    }

    /// The training seed.
    pub fn seed(&self) -> u64 {
        match self {
            RunId::Row { seed, .. } | RunId::Sweep { seed, .. } | RunId::Pretrain { seed, .. } => {
                *seed
            }
        }
    }

    /// The stage that trains it: `train/ID`.
    pub fn stage(&self) -> String {
        format!("train/{self}")
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunId::Row { label, seed } => write!(f, "{label}-s{seed}"),
            RunId::Sweep {
                scale: BetaScale::Absolute,
                beta,
                seed,
            } => write!(f, "sweep-abs{beta}-s{seed}"),
            RunId::Sweep {
                scale: BetaScale::FractionOfExpert,
                beta,
                seed,
            } => write!(f, "sweep-frac{beta}-s{seed}"),
            RunId::Pretrain { seed, n: 1 } => write!(f, "{PRETRAINED}-s{seed}"),
            RunId::Pretrain { seed, n } => write!(f, "{PRETRAINED}-s{seed}-{n}"),
        }
    }
}

impl FromStr for RunId {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = || anyhow!("`{s}` is not a run id (`ALGO-sSEED`, `sweep-absBETA-sSEED`, ...)");
        let seed_of = |t: &str| t.parse::<u64>().map_err(|_| bad());
        let sweep = [
            ("sweep-abs", BetaScale::Absolute),
            ("sweep-frac", BetaScale::FractionOfExpert),
        ];
        for (prefix, scale) in sweep {
            if let Some(rest) = s.strip_prefix(prefix) {
                let (beta, seed) = rest.rsplit_once("-s").ok_or_else(bad)?;
                let beta: f64 = beta.parse().map_err(|_| bad())?;
                let id = RunId::Sweep {
                    scale,
                    beta,
                    seed: seed_of(seed)?,
                };
                // One spelling per run: `sweep-abs300.0-s0` is not `sweep-abs300-s0`.
                ensure!(id.to_string() == s, bad());
                return Ok(id);
            }
        }
        if let Some(rest) = s.strip_prefix("pretrain-s") {
            let id = match rest.split_once('-') {
                None => RunId::Pretrain {
                    seed: seed_of(rest)?,
                    n: 1,
                },
                Some((seed, n)) => RunId::Pretrain {
                    seed: seed_of(seed)?,
                    n: n.parse().map_err(|_| bad())?,
                },
            };
            ensure!(id.to_string() == s, bad());
            return Ok(id);
        }
        let (label, seed) = s.rsplit_once("-s").ok_or_else(bad)?;
        ensure!(!label.is_empty(), bad());
        let id = RunId::of_row(label, seed_of(seed)?);
        ensure!(id.to_string() == s, bad());
        Ok(id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_print_and_parse_back() {
        let ids = [
            (RunId::of_row("bc", 0), "bc-s0"),
            (
                RunId::of_row("a2cfdoc-episodes-mean", 12),
                "a2cfdoc-episodes-mean-s12",
            ),
            (
                RunId::Sweep {
                    scale: BetaScale::Absolute,
                    beta: 300.0,
                    seed: 0,
                },
                "sweep-abs300-s0",
            ),
            (
                RunId::Sweep {
                    scale: BetaScale::FractionOfExpert,
                    beta: 0.03,
                    seed: 1,
                },
                "sweep-frac0.03-s1",
            ),
            (RunId::of_row(PRETRAINED, 3), "pretrain-s3"),
            (RunId::Pretrain { seed: 0, n: 2 }, "pretrain-s0-2"),
        ];
        for (id, text) in ids {
            assert_eq!(id.to_string(), text);
            assert_eq!(text.parse::<RunId>().unwrap(), id, "{text}");
            assert_eq!(id.stage(), format!("train/{text}"));
        }
        for bad in [
            "bc",
            "-s0",
            "bc-sx",
            "sweep-abs-s0",
            "sweep-abs300.0-s0",
            "pretrain-s0-1",
        ] {
            assert!(bad.parse::<RunId>().is_err(), "{bad}");
        }
    }
}
