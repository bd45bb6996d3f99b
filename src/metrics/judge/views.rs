//! The three judged viewpoints and their weights: 135°, 180° and 225° of azimuth (0° = facing the camera), weighted
//! 0.25, 0.5 and 0.25 as AvatarBack's eq. 10 gives them. [`Views`] holds one value per viewpoint and serialises as
//! `{"135": …, "180": …, "225": …}`.

use serde::{Deserialize, Serialize};

/// The judged azimuths in degrees, in file order.
pub const VIEWS: [u32; 3] = [135, 180, 225];

/// One value per judged viewpoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Views<T> {
    /// The rear three-quarter view at 135°.
    #[serde(rename = "135")]
    pub v135: T,
    /// The rear view at 180°.
    #[serde(rename = "180")]
    pub v180: T,
    /// The rear three-quarter view at 225°.
    #[serde(rename = "225")]
    pub v225: T,
}

impl<T> Views<T> {
    /// Builds the three values from a function of the azimuth.
    pub fn from_fn(mut f: impl FnMut(u32) -> T) -> Self {
        Self { v135: f(135), v180: f(180), v225: f(225) }
    }

    /// Like [`Views::from_fn`] for a fallible function (the first error wins, in [`VIEWS`] order).
    pub fn try_from_fn<E>(mut f: impl FnMut(u32) -> Result<T, E>) -> Result<Self, E> {
        Ok(Self { v135: f(135)?, v180: f(180)?, v225: f(225)? })
    }

    /// The value for `azimuth`; `None` when it is not one of [`VIEWS`].
    pub fn get(&self, azimuth: u32) -> Option<&T> {
        match azimuth {
            135 => Some(&self.v135),
            180 => Some(&self.v180),
            225 => Some(&self.v225),
            _ => None,
        }
    }

    /// `(azimuth, value)` pairs in [`VIEWS`] order.
    pub fn iter(&self) -> impl Iterator<Item = (u32, &T)> {
        [(135, &self.v135), (180, &self.v180), (225, &self.v225)].into_iter()
    }

    /// Applies `f` to each value.
    pub fn map<U>(&self, mut f: impl FnMut(u32, &T) -> U) -> Views<U> {
        Views { v135: f(135, &self.v135), v180: f(180, &self.v180), v225: f(225, &self.v225) }
    }
}

/// The weight of each view in S = 0.5·S₁₈₀ + 0.25·S₁₃₅ + 0.25·S₂₂₅.
pub fn view_weights() -> Views<f64> {
    Views { v135: 0.25, v180: 0.5, v225: 0.25 }
}

/// The weighted sum Σ_θ w_θ·x_θ with [`view_weights`].
pub fn weighted(values: &Views<f64>) -> f64 {
    let w = view_weights();
    w.v135 * values.v135 + w.v180 * values.v180 + w.v225 * values.v225
}
