//! Every random choice in softpose draws from a ChaCha8 generator built here, so the same seed
//! gives the same result on every machine and in every build.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The generator behind every random choice: ChaCha8, the same numbers on every platform.
pub type Rng = ChaCha8Rng;

/// A generator for one (seed, stream) pair. Streams are independent: scene `i` of a dataset uses
/// stream `i`, so a shard can make its scenes without making the others.
pub fn seeded(seed: u64, stream: u64) -> Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

#[cfg(test)]
mod tests {
    use rand::Rng as _;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(super::seeded(7, 3), |r, _: u64| Some(r.random()))
            .collect();
        let b: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(super::seeded(7, 3), |r, _: u64| Some(r.random()))
            .collect();
        let c: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(super::seeded(7, 4), |r, _: u64| Some(r.random()))
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
