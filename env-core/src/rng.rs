//! Random numbers without shared state.
//!
//! Event noise and message dropout use a *counter-based* generator: the value
//! for (stream, step, index) is a pure hash of those numbers. That keeps the
//! world deterministic whatever order the points are read in, lets the world
//! draw noise only where it is read (covered or observed points), and still
//! gives fresh, independent noise at every step. The hash is the SplitMix64
//! output function (Steele, Lea and Flood 2014, "Fast splittable
//! pseudorandom number generators"), applied to `key + counter * gamma`.

/// Odd "golden ratio" increment of SplitMix64.
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's finaliser: a bijective 64-bit mix with good avalanche.
#[inline(always)]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Derives an independent stream key from a seed and a tag.
pub fn stream_key(seed: u64, tag: u64) -> u64 {
    mix64(mix64(seed ^ tag.wrapping_mul(GAMMA)).wrapping_add(tag))
}

/// Uniform float in [0, 1) for `counter` in stream `key` (24 random bits).
#[inline(always)]
pub fn counter_uniform(key: u64, counter: u64) -> f32 {
    let h = mix64(key.wrapping_add(counter.wrapping_mul(GAMMA)));
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

/// A small sequential generator (SplitMix64) for reset-time draws such as
/// start positions, and for procedural maps.
#[derive(Clone, Debug)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator whose sequence is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The internal state, to save a generator mid-stream.
    pub fn state(&self) -> u64 {
        self.state
    }

    /// A generator continuing from a saved [`SplitMix64::state`].
    pub fn from_state(state: u64) -> Self {
        Self { state }
    }

    /// Standard normal draw (Box-Muller; uses two uniforms).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.next_f64(); // in (0, 1]
        let u2 = self.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GAMMA);
        mix64(self.state)
    }

    /// Uniform f64 in [0, 1) (53 random bits).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform f64 in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// Uniform integer in [0, n); `n` must be positive.
    pub fn below(&mut self, n: u64) -> u64 {
        // Multiply-shift mapping: bias is below 2^-64 * n, irrelevant here.
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counter_uniform_is_in_unit_interval_and_roughly_uniform() {
        let key = stream_key(7, 1);
        let n = 100_000;
        let mut sum = 0.0f64;
        let mut buckets = [0usize; 10];
        for c in 0..n {
            let u = counter_uniform(key, c);
            assert!((0.0..1.0).contains(&u));
            sum += u as f64;
            buckets[(u * 10.0) as usize] += 1;
        }
        let mean = sum / n as f64;
        assert!((mean - 0.5).abs() < 0.01, "mean {mean}");
        for b in buckets {
            assert!((b as f64 - 10_000.0).abs() < 500.0, "bucket {b}");
        }
    }

    #[test]
    fn different_streams_differ() {
        let a: Vec<f32> = (0..8)
            .map(|c| counter_uniform(stream_key(1, 1), c))
            .collect();
        let b: Vec<f32> = (0..8)
            .map(|c| counter_uniform(stream_key(1, 2), c))
            .collect();
        let c: Vec<f32> = (0..8)
            .map(|c| counter_uniform(stream_key(2, 1), c))
            .collect();
        assert_ne!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn splitmix_is_reproducible_and_below_is_in_range() {
        let mut a = SplitMix64::new(3);
        let mut b = SplitMix64::new(3);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
            assert!(a.below(7) < 7);
            b.below(7);
        }
    }
}
