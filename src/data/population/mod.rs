//! A population of procedural 360° heads for training and evaluating the built-in generator prior.
//!
//! Each seed draws a subject ([`subject`]): identity (shape coefficients), a little expression, skin tone, hair
//! colour, one of ten hairstyles with continuous length, volume, hairline and parting, eye colour, brows and an
//! optional beard. Subjects are placed in the generator's canonical frame by a documented similarity ([`frame`]) and
//! rendered from PanoHead-convention cameras over the full 360° of yaw with jittered pitch ([`views`]) into images,
//! masks and 25-value labels ([`render`]); a rendered set is cached on disk so training reads it once ([`cache`]).
//!
//! Seeds are split ([`SeedSplit`]): training reads only [`TRAIN_SEEDS`]; [`HELD_OUT_SEEDS`] is reserved for
//! evaluation (held-out inversion, the method's acceptance subjects) and no training path accepts it.

pub mod cache;
pub mod frame;
pub mod render;
pub mod subject;
pub mod views;

use std::ops::Range;

pub use cache::{PopulationImages, PopulationSpec};
pub use frame::GeneratorFrame;
pub use subject::PopulationSubject;
pub use views::ViewSpec;

/// Seeds training may read.
pub const TRAIN_SEEDS: Range<u64> = 0..1_000_000;
/// Seeds reserved for evaluation; training refuses them.
pub const HELD_OUT_SEEDS: Range<u64> = 1_000_000..2_000_000;

/// Which part of the seed space a set of subjects comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SeedSplit {
    /// [`TRAIN_SEEDS`].
    Train,
    /// [`HELD_OUT_SEEDS`].
    HeldOut,
}

impl SeedSplit {
    /// The seed range of the split.
    pub fn range(self) -> Range<u64> {
        match self {
            SeedSplit::Train => TRAIN_SEEDS,
            SeedSplit::HeldOut => HELD_OUT_SEEDS,
        }
    }

    /// The `index`-th seed of the split.
    pub fn seed(self, index: u64) -> u64 {
        self.range().start + index
    }
}

/// A seed outside the split it was asked for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("seed {seed} is not in the {split:?} seeds {start}..{end}", start = .range.start, end = .range.end)]
pub struct SeedOutOfSplit {
    /// The seed.
    pub seed: u64,
    /// The split it should belong to.
    pub split: SeedSplit,
    /// The split's range.
    pub range: Range<u64>,
}

/// Checks that every seed belongs to `split`.
pub fn check_seeds(seeds: &[u64], split: SeedSplit) -> Result<(), SeedOutOfSplit> {
    let range = split.range();
    match seeds.iter().find(|s| !range.contains(s)) {
        Some(&seed) => Err(SeedOutOfSplit { seed, split, range }),
        None => Ok(()),
    }
}
