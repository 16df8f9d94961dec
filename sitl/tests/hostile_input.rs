//! Hostile bytes never panic the SITL and never make its telemetry non-finite.

use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use proptest::prelude::*;
use skein_protocol::codec::{decode_datagram, DecodeStats, StreamDecoder};
use skein_sitl::aircraft::{PointMassState, Vec3};
use skein_sitl::vehicle::{Vehicle, VehicleConfig};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Random datagrams, and random messages of every kind the dialect can decode from
    /// them, go through the codec and the vehicle; the vehicle keeps flying with finite
    /// state and finite telemetry.
    #[test]
    fn random_bytes_never_panic_or_poison(datagrams in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..300), 1..20)) {
        let initial = PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(0.0, 40.0, 0.0));
        let mut v = Vehicle::new(VehicleConfig::px4(1, 1.8, initial));
        let mut stats = DecodeStats::default();
        let mut stream = StreamDecoder::default();
        for (k, d) in datagrams.iter().enumerate() {
            let now = Duration::from_millis(10 * k as u64);
            let mut frames = decode_datagram(d, &mut stats);
            frames.extend(stream.push(d, &mut stats));
            for (h, m) in &frames {
                v.handle_message(now, h, m);
            }
            while let Some(t) = v.poll_transmit(now) {
                if let MavMessage::ATTITUDE(a) = t.message {
                    prop_assert!(a.roll.is_finite() && a.pitch.is_finite() && a.yaw.is_finite());
                }
            }
        }
        v.step(Duration::from_secs(2));
        prop_assert!(v.state().is_finite());
        prop_assert!(v.applied_force_n().iter().all(|x| x.is_finite()));
    }
}
