//! Every random stream in Skein, by purpose, in one place. Each is a pure function of a
//! seed and the stream's identity, never of threads, shards or call order, so any run can
//! be repeated alone.
//!
//! | purpose | stream | from |
//! |---|---|---|
//! | sensor noise of vehicle k | [`sensor_noise`] (PCG-64 MCG) | (scenario seed, k) |
//! | SITL link impairment of vehicle k, per direction | [`link_impairment`] (PCG-64 MCG) | (SITL seed, k, up/down) |
//! | headless link model of vehicle k | [`sim_link`] (SplitMix hash per tick) | (seed, k) |
//! | sweep run r | [`run_seed`] | (sweep base seed, r) |
//! | sweep value at `path` in a run | [`Stream::for_value`] (SplitMix64) | (run seed, path) |
//!
//! Each derivation is the one its stream has always had, so seeded results keep their
//! bits. Each varied value of a sweep draws from its own stream, keyed by its path, so
//! adding a `--vary` does not change the values the others draw.

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

/// The sensor-noise generator of vehicle `vehicle` in a run seeded with `seed`: each
/// vehicle has its own, so results do not depend on the order vehicles are processed in.
pub fn sensor_noise(seed: u64, vehicle: u64) -> Pcg64Mcg {
    let mixed = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(vehicle.wrapping_mul(0xBF58_476D_1CE4_E5B9))
        ^ 0x94D0_49BB_1331_11EB;
    Pcg64Mcg::seed_from_u64(mixed)
}

/// Which way a datagram goes on a vehicle's link (the SITL's uplink and downlink).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Towards the vehicle.
    Up = 0,
    /// From the vehicle.
    Down = 1,
}

/// The impairment generator of vehicle `vehicle`'s SITL link in `direction`.
pub fn link_impairment(seed: u64, vehicle: usize, direction: Direction) -> Pcg64Mcg {
    let dir = direction as u64;
    Pcg64Mcg::seed_from_u64(seed ^ (vehicle as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (dir << 63))
}

/// The key of vehicle `vehicle`'s headless link model (hashed with each tick's number).
pub fn sim_link(seed: u64, vehicle: usize) -> u64 {
    splitmix64(seed ^ splitmix64(vehicle as u64 + 1))
}

/// SplitMix64's output function (Steele, Lea and Flood 2014): a bijection on u64 that
/// mixes every input bit into every output bit.
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform draw in [0, 1) from the top 53 bits of `bits`.
#[inline]
pub fn unit(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// The seed of run `run` (0-based) of a sweep with base seed `base`:
/// splitmix64(splitmix64(base) XOR run). Distinct runs get distinct seeds (splitmix64 is
/// a bijection), and mixing the base first keeps sweeps with nearby base seeds (1, 2, …)
/// from sharing runs, as `base XOR run` alone would.
pub fn run_seed(base: u64, run: u64) -> u64 {
    splitmix64(splitmix64(base) ^ run)
}

/// FNV-1a, 64 bit: a stable hash of text (paths, scenario files); not cryptographic.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xCBF2_9CE4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01B3)
    })
}

/// The SplitMix64 generator: small, fast, and fully determined by its seed.
#[derive(Debug, Clone)]
pub struct Stream {
    state: u64,
}

impl Stream {
    /// The stream of the value at `path` in the run seeded with `run_seed`.
    pub fn for_value(run_seed: u64, path: &str) -> Self {
        Self {
            state: splitmix64(run_seed ^ fnv1a64(path.as_bytes())),
        }
    }

    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        splitmix64(self.state)
    }

    /// Uniform in [0, 1), with 53 random bits.
    pub fn next_unit(&mut self) -> f64 {
        unit(self.next_u64())
    }

    /// Uniform in [0, n).
    pub fn next_below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Standard normal (Box–Muller, one of the pair).
    pub fn next_normal(&mut self) -> f64 {
        let u1 = 1.0 - self.next_unit(); // (0, 1]: ln is finite
        let u2 = self.next_unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn named_streams_differ_by_vehicle_direction_and_seed() {
        use rand::Rng;
        let first = |mut r: Pcg64Mcg| r.random::<u64>();
        let noise: HashSet<u64> = (0..100).map(|k| first(sensor_noise(7, k))).collect();
        assert_eq!(noise.len(), 100);
        assert_ne!(first(sensor_noise(7, 0)), first(sensor_noise(8, 0)));
        let up = first(link_impairment(7, 3, Direction::Up));
        assert_ne!(up, first(link_impairment(7, 3, Direction::Down)));
        assert_ne!(up, first(link_impairment(7, 4, Direction::Up)));
        assert_eq!(up, first(link_impairment(7, 3, Direction::Up)));
        assert_ne!(sim_link(7, 0), sim_link(7, 1));
    }

    #[test]
    fn splitmix64_matches_the_reference_sequence() {
        // The reference generator seeded with 0 yields splitmix64(0), splitmix64(γ), …
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
        let mut s = Stream { state: 0 };
        assert_eq!(s.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn run_seeds_are_distinct_and_do_not_overlap_between_nearby_bases() {
        let a: HashSet<u64> = (0..10_000).map(|r| run_seed(1, r)).collect();
        let b: HashSet<u64> = (0..10_000).map(|r| run_seed(2, r)).collect();
        let c: HashSet<u64> = (0..10_000).map(|r| run_seed(0, r)).collect();
        assert_eq!(a.len(), 10_000);
        assert!(a.is_disjoint(&b) && a.is_disjoint(&c));
        // Pure function of (base, run).
        assert_eq!(run_seed(7, 42), run_seed(7, 42));
        assert_ne!(run_seed(7, 42), run_seed(7, 43));
    }

    #[test]
    fn value_streams_depend_on_the_path_and_the_run() {
        let x = Stream::for_value(5, "vehicle[1].mass_kg").next_u64();
        assert_eq!(x, Stream::for_value(5, "vehicle[1].mass_kg").next_u64());
        assert_ne!(x, Stream::for_value(5, "vehicle[2].mass_kg").next_u64());
        assert_ne!(x, Stream::for_value(6, "vehicle[1].mass_kg").next_u64());
    }

    #[test]
    fn draws_have_the_right_ranges_and_moments() {
        let mut s = Stream::for_value(1, "x");
        let n = 20_000;
        let (mut sum, mut sq) = (0.0, 0.0);
        for _ in 0..n {
            let u = s.next_unit();
            assert!((0.0..1.0).contains(&u));
            assert!(s.next_below(3) < 3);
            let z = s.next_normal();
            assert!(z.is_finite());
            sum += z;
            sq += z * z;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{mean} {var}");
    }
}
