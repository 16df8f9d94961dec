//! `skein calibrate` (issue #15) recovers the airframe plant's C_L0, C_Lα, thrust slope
//! and engine lag within 10 % from the identification flight it flies itself, read back
//! from its tlog as any flight's would be.

use skein::calibrate::{fit, manoeuvre, tlog};

fn within(got: f64, want: f64, share: f64) -> bool {
    (got - want).abs() <= share * want.abs()
}

#[test]
fn the_identification_flight_recovers_both_airframes() {
    for name in ["light-aircraft", "small-uav"] {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/airframes/{name}.toml"));
        let s = skein::scenario::load(&path).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("id.tlog");
        manoeuvre::fly(&s, 0, &log).unwrap();
        let bytes = std::fs::read(&log).unwrap();
        let samples = tlog::samples(&bytes, s.vehicles[0].system_id);
        assert!(samples.len() > 2500, "{name}: {} samples", samples.len());
        let c = fit(&samples, s.vehicles[0].mass_kg, &s.plant.airframe).unwrap();
        let m = s.plant.airframe_model.unwrap();
        let (lo, hi) = c.throttle_range;
        let slope =
            (m.thrust.thrust_n(hi, c.airspeed_mps) - m.thrust.thrust_n(lo, c.airspeed_mps)) / (hi - lo);
        assert!(within(c.cl0, m.cl0, 0.10), "{name}: C_L0 {} vs {}", c.cl0, m.cl0);
        assert!(
            within(c.cl_alpha_per_rad, m.cl_alpha_per_rad, 0.10),
            "{name}: C_Lα {} vs {}",
            c.cl_alpha_per_rad,
            m.cl_alpha_per_rad
        );
        assert!(
            within(c.thrust_slope_n, slope, 0.10),
            "{name}: dT/dδ {} vs {slope}",
            c.thrust_slope_n
        );
        assert!(
            (c.engine_tau_s - m.engine_tau_s).abs() <= 0.1 + 1e-9,
            "{name}: τ {} vs {}",
            c.engine_tau_s,
            m.engine_tau_s
        );
        assert!(c.config_lines().contains("cl0 = "), "{}", c.config_lines());
    }
}

/// A tlog with nothing of the vehicle in it is refused with the reason, not fitted.
#[test]
fn a_log_without_the_vehicle_is_refused() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/airframes/light-aircraft.toml");
    let s = skein::scenario::load(&path).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("id.tlog");
    manoeuvre::fly(&s, 0, &log).unwrap();
    let samples = tlog::samples(&std::fs::read(&log).unwrap(), 77);
    let e = fit(&samples, 1000.0, &s.plant.airframe).unwrap_err();
    assert!(e.to_string().contains("usable samples"), "{e}");
}
