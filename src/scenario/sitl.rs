//! What `skein sitl` and `skein run` emulate: the scenario's vehicles as SITL autopilots.

use std::time::Duration;

use skein_sitl::aircraft::SensorNoise;
use skein_sitl::vehicle::{Vehicle, VehicleConfig, VehicleProfiles};

use super::Scenario;

impl Scenario {
    /// The SITL vehicles the scenario describes: its true masses, airframe, faults,
    /// disturbances, gusts and noise, and `[sitl]`'s autopilot settings.
    pub fn sitl_vehicles(&self) -> Vec<Vehicle> {
        let s = self;
        s.vehicles
            .iter()
            .enumerate()
            .map(|(k, v)| {
                // Booted at its home: its local frame is centred there, and it reports
                // that origin; the mission frame's is `[bridge] origin` (or PX4's default
                // home, where every vehicle of a scenario without homes boots).
                let mission = s.bridge.origin.unwrap_or_else(|| {
                    let o = skein_sitl::vehicle::GeoOrigin::default();
                    crate::link::origin::GeoPoint {
                        lat_deg: o.lat_deg,
                        lon_deg: o.lon_deg,
                        alt_m: o.alt_m,
                    }
                });
                let home = mission.offset_by(&v.home_m);
                let mut initial = v.initial;
                initial.pos_neu_m -= v.home_m;
                let mut cfg = VehicleConfig::px4(v.system_id, v.mass_kg, initial);
                cfg.origin = skein_sitl::vehicle::GeoOrigin {
                    lat_deg: home.lat_deg,
                    lon_deg: home.lon_deg,
                    alt_m: home.alt_m,
                };
                cfg.flavour = v.flavour;
                cfg.airframe = s.plant.airframe;
                cfg.placement = s.plant.placement;
                cfg.limits = s.airframe_limits();
                cfg.airframe_model = s.plant.airframe_model;
                cfg.plant_dt = Duration::from_secs_f64(1.0 / s.plant_rate_hz);
                cfg.telemetry_rate_hz = s.sitl.telemetry_rate_hz;
                cfg.inner_loop_tau = Duration::from_secs_f64(s.sitl.inner_loop_tau_s);
                cfg.loiter_radius_m = s.sitl.loiter_radius_m;
                cfg.offboard_loss = Duration::from_secs_f64(s.sitl.offboard_loss_s);
                cfg.guided_timeout = Duration::from_secs_f64(s.sitl.guided_timeout_s);
                cfg.start_external = s.sitl.start_offboard_ready;
                // Spread the fleet's stream phases over one telemetry period (golden-ratio
                // steps), as autopilots booted at different instants would be.
                let phase = (k as f64 * 0.618_033_988_749_894_9).fract() / s.sitl.telemetry_rate_hz;
                cfg.telemetry_phase = Duration::from_secs_f64(phase);
                let mut vehicle = Vehicle::new(cfg);
                if s.sitl.signing {
                    let key = s.vehicle_key(k).cloned().filter(|_| s.sitl.signing_provisioned);
                    vehicle.enable_signing(key, 0);
                }
                let i = k + 1;
                vehicle.set_profiles(VehicleProfiles {
                    epoch_s: 0.0,
                    effectiveness: s.plant.effectiveness.bind_vehicle(i),
                    disturbance_n: s.plant.disturbance_n.bind_vehicle(i),
                    gust_neu_mps: s.plant.gust_neu_mps.bind_vehicle(i),
                });
                if s.plant.pos_sigma_m > 0.0 || s.plant.vel_sigma_mps > 0.0 {
                    vehicle.set_noise(SensorNoise::new(
                        s.plant.pos_sigma_m,
                        s.plant.vel_sigma_mps,
                        s.seed,
                        k as u64,
                    ));
                }
                vehicle
            })
            .collect()
    }
}
