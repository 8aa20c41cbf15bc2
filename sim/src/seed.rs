//! Seed mixing: every seed the workspace derives from another seed comes from here.
//!
//! - [`splitmix64`] (and its output function [`mix64`]): the hash behind
//!   [`crate::episode_seed`], the reset seed of every training episode of a [`crate::VecEnv`].
//! - [`derive()`]: a seed for one [`Purpose`] (and an index, e.g. the segment or the update) of
//!   a run seed. Each purpose has its own stream, so the run's generator, the envs' seeds and
//!   libtorch's dropout masks never share one.
//! - [`keyed`]: the seed of stream `key` for a seed, `key · γ ^ seed` (the autopilot's
//!   steering noise: one stream per noise seed, one seed per episode).
//! - [`EVAL_SEED_BIT`]: the split of the seed space between training (bit 63 clear) and
//!   evaluation (bit 63 set).
//!
//! These values are frozen: datasets, checkpoints and results name their seeds, and a run must
//! repeat bit for bit. Changing a constant or a purpose's number changes every run.

/// 2^64 / φ, rounded to odd: splitmix64's increment ("golden gamma").
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// Bit 63: set in evaluation seeds, clear in every training seed (see `ocirl_agents::eval`).
/// [`crate::episode_seed`] clears it, so no training episode is an evaluation episode.
pub const EVAL_SEED_BIT: u64 = 1 << 63;

/// The output function of splitmix64 (Steele, Lea & Flood 2014; Stafford's "mix13"
/// constants): a bijection of `u64` that mixes every input bit into every output bit.
pub const fn mix64(z: u64) -> u64 {
    let z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    let z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// splitmix64 as a hash, `mix64(x + γ)`: the generator's first output when seeded with `x`
/// (the seeding generator of xoshiro). A bijection of `u64`.
pub const fn splitmix64(x: u64) -> u64 {
    mix64(x.wrapping_add(GOLDEN_GAMMA))
}

/// What a seed [`derive()`]d from a run seed is for. The numbers are frozen (they are the
/// streams of every recorded run); a new purpose takes a new number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u64)]
pub enum Purpose {
    /// The run's generator (`ChaCha8Rng`: action noise, replay sampling); index 0.
    RunRng = 1,
    /// The [`crate::VecEnv`] reset seed of a training segment; index: the segment.
    Segment = 2,
    /// Behaviour cloning's split of the demonstrations into training and validation
    /// episodes; index 0.
    ValidationSplit = 3,
    /// libtorch's generator for the dropout masks of an update; index: the update.
    Dropout = 7,
}

/// The seed for `purpose` and `index` of the run seed `seed`: `mix64` of a linear
/// combination of the three (odd multipliers, so each is a bijection of its input), shifted
/// below 2^62 so that it lies in the training half of the seed space with room to spare.
pub const fn derive(seed: u64, purpose: Purpose, index: u64) -> u64 {
    let z = seed
        .wrapping_mul(GOLDEN_GAMMA)
        .wrapping_add((purpose as u64).wrapping_mul(0xD1B5_4A32_D192_ED03))
        .wrapping_add(index.wrapping_mul(0x94D0_49BB_1331_11EB))
        .wrapping_add(0x632B_E59B_D9B4_E019);
    mix64(z) >> 2
}

/// The seed of stream `key` for `seed`: `key · γ ^ seed`. For one key a bijection of the
/// seed, for one seed a bijection of the key; keys 0 and 1 give `seed` and `γ ^ seed`.
pub const fn keyed(key: u64, seed: u64) -> u64 {
    key.wrapping_mul(GOLDEN_GAMMA) ^ seed
}

/// The stream of the start-pose noise of an episode reset with `seed` (the lateral and yaw
/// offsets of [`crate::EpisodeConfig`]): `seed ^ 0x5E_ED0F_57A2`.
pub(crate) const fn start_noise(seed: u64) -> u64 {
    seed ^ 0x005E_ED0F_57A2
}

/// The stream of the start point of a lap ([`crate::EpisodeKind::Lap`]) reset with `seed`:
/// `seed ^ 0x1A95_7A27`.
pub(crate) const fn lap_start(seed: u64) -> u64 {
    seed ^ 0x1A95_7A27
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_the_reference_sequence() {
        // The reference generator (state += golden; output = mix(state)) seeded with 0:
        // its first outputs are mix(golden), mix(2 golden).
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        assert_eq!(splitmix64(GOLDEN_GAMMA), 0x6E78_9E6A_A1B9_65F4);
    }

    /// `derive` as `ocirl_agents::train::derive_seed` spelled it (purpose and index as
    /// numbers), kept here so that the frozen values cannot drift.
    fn derive_reference(seed: u64, purpose: u64, index: u64) -> u64 {
        let mut z = seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(purpose.wrapping_mul(0xD1B5_4A32_D192_ED03))
            .wrapping_add(index.wrapping_mul(0x94D0_49BB_1331_11EB))
            .wrapping_add(0x632B_E59B_D9B4_E019);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        z >> 2
    }

    #[test]
    fn derive_keeps_its_frozen_values_and_stays_below_2_62() {
        let purposes = [
            (Purpose::RunRng, 1),
            (Purpose::Segment, 2),
            (Purpose::ValidationSplit, 3),
            (Purpose::Dropout, 7),
        ];
        for seed in [0, 1, 42, 1 << 40, u64::MAX] {
            for (purpose, number) in purposes {
                for index in [0, 1, 5, 1000, u64::MAX] {
                    let d = derive(seed, purpose, index);
                    assert_eq!(d, derive_reference(seed, number, index));
                    assert!(d < 1 << 62);
                }
            }
        }
    }

    #[test]
    fn keyed_is_the_golden_multiple_of_the_key_xor_the_seed() {
        assert_eq!(keyed(0, 77), 77);
        assert_eq!(keyed(1, 0), GOLDEN_GAMMA);
        assert_eq!(keyed(3, 5), 3u64.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 5);
    }
}
