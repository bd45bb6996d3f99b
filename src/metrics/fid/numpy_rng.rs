//! NumPy's legacy `RandomState` (MT19937) as far as KID needs it: seeding with a 32-bit integer and
//! `choice(n, m, replace=False)`, so that the KID subsets are the very rows torch-fidelity and clean-fid draw.
//!
//! `RandomState(seed)` fills the Mersenne-Twister state with the reference `init_genrand(seed)`. `choice` without
//! replacement and without weights is `permutation(n)[:m]`, and the permutation is a Fisher–Yates shuffle of
//! `arange(n)` from the last index down, each swap partner drawn by `random_interval(i)`: 32-bit outputs masked to
//! the smallest all-ones mask covering `i`, rejected while above `i`. The stored subset indices of the fixtures
//! check this bit for bit. torch-fidelity calls it on a `RandomState(seed)`, clean-fid on the global generator,
//! which `np.random.seed(seed)` seeds the same way.

const N: usize = 624;
const M: usize = 397;

/// The MT19937 generator of NumPy's `RandomState`.
#[derive(Debug, Clone)]
pub struct NumpyRandomState {
    key: [u32; N],
    pos: usize,
}

impl NumpyRandomState {
    /// `np.random.RandomState(seed)`.
    pub fn new(seed: u32) -> Self {
        let mut key = [0u32; N];
        key[0] = seed;
        for i in 1..N {
            let prev = key[i - 1];
            key[i] = 1_812_433_253u32.wrapping_mul(prev ^ (prev >> 30)).wrapping_add(i as u32);
        }
        Self { key, pos: N }
    }

    fn twist(&mut self) {
        for i in 0..N {
            let y = (self.key[i] & 0x8000_0000) | (self.key[(i + 1) % N] & 0x7fff_ffff);
            let mag = if y & 1 == 1 { 0x9908_b0df } else { 0 };
            self.key[i] = self.key[(i + M) % N] ^ (y >> 1) ^ mag;
        }
        self.pos = 0;
    }

    /// The next 32-bit output (`genrand_int32`).
    pub fn next_u32(&mut self) -> u32 {
        if self.pos >= N {
            self.twist();
        }
        let mut y = self.key[self.pos];
        self.pos += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    /// NumPy's `random_interval(max)`: uniform in [0, max] by masked rejection.
    pub fn interval(&mut self, max: u32) -> u32 {
        if max == 0 {
            return 0;
        }
        let mask = u32::MAX >> max.leading_zeros();
        loop {
            let v = self.next_u32() & mask;
            if v <= max {
                return v;
            }
        }
    }

    /// `permutation(n)`: a shuffled `0..n`. Panics when `n` exceeds 2³² (NumPy switches to 64-bit draws there).
    pub fn permutation(&mut self, n: usize) -> Vec<usize> {
        assert!(n as u64 <= 1 << 32, "permutations longer than 2^32 are not supported");
        let mut a: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = self.interval(i as u32) as usize;
            a.swap(i, j);
        }
        a
    }

    /// `choice(n, m, replace=False)`: the first `m` of a permutation of `0..n` (requires m ≤ n).
    pub fn choice_without_replacement(&mut self, n: usize, m: usize) -> Vec<usize> {
        assert!(m <= n, "cannot choose {m} of {n} without replacement");
        let mut p = self.permutation(n);
        p.truncate(m);
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first outputs of `init_genrand(5489)`, the reference MT19937 sequence (mt19937ar.c's default seed).
    #[test]
    fn reference_sequence_of_the_default_seed() {
        let mut r = NumpyRandomState::new(5489);
        let first: Vec<u32> = (0..3).map(|_| r.next_u32()).collect();
        assert_eq!(first, [3_499_211_612, 581_869_302, 3_890_346_734]);
    }

    #[test]
    fn permutation_is_a_permutation() {
        let mut r = NumpyRandomState::new(2020);
        let mut p = r.permutation(1000);
        p.sort_unstable();
        assert!(p.iter().enumerate().all(|(i, &v)| i == v));
    }
}
