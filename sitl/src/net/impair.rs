//! Seeded link impairments: loss, latency with jitter, duplication, reordering and timed
//! cuts, applied per vehicle and per direction in simulated time. Pure: the driver pushes
//! datagrams in and pops the ones due.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::time::Duration;

use rand::Rng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

/// What a link does to datagrams. The default is a perfect link.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Impairment {
    /// Probability that a datagram is lost, 0..1.
    pub loss: f64,
    /// One-way delay added to every datagram, ms.
    pub latency_ms: f64,
    /// Uniform extra delay in [0, jitter], ms.
    pub jitter_ms: f64,
    /// Probability that a datagram is delivered twice.
    pub duplicate: f64,
    /// Probability that a datagram is held back by one more latency (so later ones overtake it).
    pub reorder: f64,
    /// Intervals [start, end) of simulated time, s, during which nothing gets through.
    pub cuts_s: Vec<[f64; 2]>,
}

impl Impairment {
    pub fn is_perfect(&self) -> bool {
        *self == Impairment::default()
    }

    /// Why this impairment is not meaningful, if it is not.
    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in [
            ("loss", self.loss),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{name} = {p} must be a probability in [0, 1]"));
            }
        }
        for (name, ms) in [("latency_ms", self.latency_ms), ("jitter_ms", self.jitter_ms)] {
            if !(ms.is_finite() && ms >= 0.0) {
                return Err(format!("{name} = {ms} must be ≥ 0"));
            }
        }
        for [a, b] in &self.cuts_s {
            if !(a.is_finite() && b.is_finite() && *a >= 0.0 && b > a) {
                return Err(format!("cut [{a}, {b}] must satisfy 0 ≤ start < end"));
            }
        }
        Ok(())
    }

    fn cut_at(&self, now: Duration) -> bool {
        let t = now.as_secs_f64();
        self.cuts_s.iter().any(|[a, b]| t >= *a && t < *b)
    }
}

/// One direction of one impaired link.
#[derive(Debug, Clone)]
pub struct ImpairedQueue {
    cfg: Impairment,
    rng: Pcg64Mcg,
    /// (deliver at, arrival order) → datagram; the order keeps equal times first-in first-out.
    queue: BinaryHeap<Reverse<(Duration, u64, Vec<u8>)>>,
    counter: u64,
    pub dropped: u64,
}

impl ImpairedQueue {
    /// A queue drawing from `rng` (see [`crate::seed::link_impairment`]).
    pub fn new(cfg: Impairment, rng: Pcg64Mcg) -> Self {
        Self {
            cfg,
            rng,
            queue: BinaryHeap::new(),
            counter: 0,
            dropped: 0,
        }
    }

    /// Offers a datagram sent at `now`.
    pub fn push(&mut self, now: Duration, datagram: &[u8]) {
        if self.cfg.cut_at(now) || self.rng.random::<f64>() < self.cfg.loss {
            self.dropped += 1;
            return;
        }
        let copies = if self.rng.random::<f64>() < self.cfg.duplicate {
            2
        } else {
            1
        };
        for _ in 0..copies {
            let mut delay_ms = self.cfg.latency_ms + self.cfg.jitter_ms * self.rng.random::<f64>();
            if self.rng.random::<f64>() < self.cfg.reorder {
                delay_ms += self.cfg.latency_ms.max(1.0);
            }
            let at = now + Duration::from_secs_f64(delay_ms / 1000.0);
            self.counter += 1;
            self.queue.push(Reverse((at, self.counter, datagram.to_vec())));
        }
    }

    /// The next datagram due by `now`, if any.
    pub fn pop_due(&mut self, now: Duration) -> Option<Vec<u8>> {
        match self.queue.peek() {
            Some(Reverse((at, _, _))) if *at <= now => self.queue.pop().map(|Reverse((_, _, d))| d),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rng(seed: u64) -> Pcg64Mcg {
        use rand::SeedableRng;
        Pcg64Mcg::seed_from_u64(seed)
    }

    fn drain(q: &mut ImpairedQueue, until: Duration) -> Vec<Vec<u8>> {
        std::iter::from_fn(|| q.pop_due(until)).collect()
    }

    #[test]
    fn perfect_link_delivers_everything_at_once_in_order() {
        let mut q = ImpairedQueue::new(Impairment::default(), rng(1));
        for k in 0..10u8 {
            q.push(Duration::from_millis(k as u64), &[k]);
        }
        let got = drain(&mut q, Duration::from_millis(9));
        assert_eq!(got, (0..10u8).map(|k| vec![k]).collect::<Vec<_>>());
    }

    #[test]
    fn loss_latency_and_seeding() {
        let cfg = Impairment {
            loss: 0.2,
            latency_ms: 50.0,
            jitter_ms: 10.0,
            ..Default::default()
        };
        let run = |seed| {
            let mut q = ImpairedQueue::new(cfg.clone(), rng(seed));
            for k in 0..10_000u32 {
                q.push(Duration::from_millis(k as u64), &k.to_le_bytes());
            }
            assert!(
                q.pop_due(Duration::from_millis(49)).is_none(),
                "nothing before the latency"
            );
            (drain(&mut q, Duration::from_secs(100)), q.dropped)
        };
        let (a, dropped) = run(7);
        assert_eq!(run(7).0, a, "same seed, same deliveries");
        assert_ne!(run(8).0, a);
        assert!((1800..2200).contains(&dropped), "20 % of 10 000 lost: {dropped}");
        assert_eq!(a.len() as u64 + dropped, 10_000);
    }

    #[test]
    fn cuts_drop_everything_inside_them() {
        let cfg = Impairment {
            cuts_s: vec![[1.0, 2.0]],
            ..Default::default()
        };
        let mut q = ImpairedQueue::new(cfg, rng(1));
        for ms in [500u64, 1000, 1500, 1999, 2000] {
            q.push(Duration::from_millis(ms), &[0]);
        }
        assert_eq!(drain(&mut q, Duration::from_secs(3)).len(), 2);
        assert_eq!(q.dropped, 3);
    }

    #[test]
    fn duplication_and_reordering_happen() {
        let cfg = Impairment {
            duplicate: 0.5,
            reorder: 0.3,
            latency_ms: 5.0,
            ..Default::default()
        };
        let mut q = ImpairedQueue::new(cfg, rng(3));
        for k in 0..1000u32 {
            q.push(Duration::from_millis(k as u64), &k.to_le_bytes());
        }
        let got: Vec<u32> = drain(&mut q, Duration::from_secs(10))
            .iter()
            .map(|d| u32::from_le_bytes(d[..4].try_into().unwrap()))
            .collect();
        assert!(got.len() > 1300 && got.len() < 1700, "{}", got.len());
        assert!(got.windows(2).any(|w| w[1] < w[0]), "some datagrams overtaken");
    }

    #[test]
    fn bad_impairments_are_rejected() {
        assert!(Impairment {
            loss: 1.5,
            ..Default::default()
        }
        .validate()
        .is_err());
        assert!(Impairment {
            latency_ms: f64::NAN,
            ..Default::default()
        }
        .validate()
        .is_err());
        assert!(Impairment {
            cuts_s: vec![[3.0, 2.0]],
            ..Default::default()
        }
        .validate()
        .is_err());
        assert!(Impairment::default().validate().is_ok());
    }
}
