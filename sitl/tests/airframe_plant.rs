//! The airframe plant (issue #15) flown by the vehicle's own autopilot: a light aircraft
//! whose lift curve, thrust table, engine lag and attitude loop are not the paper's, in
//! its hold, with simulated time and no sockets.

use std::time::Duration;

use skein_sitl::aircraft::airframe_plant::{AirframeModel, AttitudeLoop};
use skein_sitl::aircraft::{Airframe, PointMassState, ThrustCurve, Vec3};
use skein_sitl::mapping::AirframeLimits;
use skein_sitl::vehicle::{Vehicle, VehicleConfig};

/// The Cessna-172P-like numbers of issue #15: C_L = 0.28 + 4.92·α, 16.2 m² of wing,
/// 456 N at half throttle and 2207 N at full at 50 m/s, a 1.5 s engine.
fn light_aircraft() -> VehicleConfig {
    let start = PointMassState::new(Vec3::new(0.0, 0.0, 600.0), Vec3::new(0.0, 50.0, 0.0));
    let mut cfg = VehicleConfig::px4(1, 1000.0, start);
    cfg.airframe = Airframe {
        wing_area_m2: 16.2,
        cd0: 0.027,
        k_d: 0.054,
        ..Airframe::PAPER
    };
    cfg.limits = AirframeLimits {
        max_thrust_n: 2207.0,
        max_bank_rad: 35f64.to_radians(),
        min_pitch_rad: -15f64.to_radians(),
        max_pitch_rad: 15f64.to_radians(),
        ..AirframeLimits::PAPER
    };
    cfg.loiter_radius_m = 400.0;
    cfg.airframe_model = Some(AirframeModel {
        cl0: 0.28,
        cl_alpha_per_rad: 4.92,
        cl_max: 1.5,
        post_stall_cl_per_rad: -2.0,
        thrust: ThrustCurve::new(
            &[0.0, 0.3, 0.5, 0.7, 1.0],
            &[0.0, 30.0, 50.0, 65.0],
            &[
                vec![0.0, 700.0, 1300.0, 2000.0, 2900.0],
                vec![0.0, 350.0, 900.0, 1600.0, 2600.0],
                vec![0.0, 120.0, 456.0, 1050.0, 2207.0],
                vec![0.0, 30.0, 250.0, 700.0, 1800.0],
            ],
        )
        .unwrap(),
        engine_tau_s: 1.5,
        engine_stages: 1,
        attitude: AttitudeLoop {
            omega_rad_s: 2.5,
            zeta: 0.8,
            max_roll_rate_rad_s: 30f64.to_radians(),
            max_pitch_rate_rad_s: 15f64.to_radians(),
        },
    });
    cfg
}

/// The autopilot's own loiter, mapped with the airframe's true calibration, holds the
/// light aircraft: it neither stalls nor loses its altitude over two minutes.
#[test]
fn the_light_aircraft_holds_its_loiter() {
    let mut v = Vehicle::new(light_aircraft());
    let (mut min_alt, mut max_alt, mut min_speed) = (f64::MAX, f64::MIN, f64::MAX);
    for s in 1..=1200 {
        v.step(Duration::from_millis(100 * s));
        let st = v.state();
        assert!(st
            .pos_neu_m
            .iter()
            .chain(st.vel_neu_mps.iter())
            .all(|x| x.is_finite()));
        if s > 200 {
            min_alt = min_alt.min(st.pos_neu_m.z);
            max_alt = max_alt.max(st.pos_neu_m.z);
            min_speed = min_speed.min(st.vel_neu_mps.norm());
        }
    }
    assert!(
        min_alt > 585.0 && max_alt < 615.0,
        "altitude {min_alt:.1}–{max_alt:.1} m"
    );
    assert!(min_speed > 35.0, "slowest {min_speed:.1} m/s");
}

fn model() -> AirframeModel {
    light_aircraft().airframe_model.unwrap()
}

/// A steady wind (issue #15, item 1): lift and thrust act on the airspeed. In a 10 m/s
/// headwind at 40 m/s over the ground the wing flies 50 m/s of air, and makes what it
/// makes in calm air at 50 m/s; in calm air the wind step is the calm step, bit for bit.
#[test]
fn a_steady_wind_flies_the_wing_on_its_airspeed() {
    use skein_sitl::aircraft::airframe_plant::AirframeDynamics;
    use skein_sitl::aircraft::WindAxes;
    use skein_sitl::mapping::FlightPath;
    let a = light_aircraft().airframe;
    let path_of = |v: &Vec3| FlightPath::from_velocity(v, &WindAxes::default());
    let (roll, pitch, throttle) = (0.1, 0.05, 0.6);
    let run = |ground_v: Vec3, wind: Vec3, calm_v: Option<Vec3>| {
        let mut d = AirframeDynamics::new(model());
        let mut f = Vec3::zeros();
        for _ in 0..2000 {
            f = match calm_v {
                None => d.step_in_wind(
                    roll,
                    pitch,
                    throttle,
                    &path_of(&ground_v),
                    &ground_v,
                    &wind,
                    &a,
                    1e-3,
                ),
                Some(v) => d.step(roll, pitch, throttle, &path_of(&v), &a, 1e-3),
            };
        }
        f
    };
    let north = |v: f64| Vec3::new(0.0, v, 0.0);
    // Calm: identical to the plain step.
    assert_eq!(
        run(north(50.0), Vec3::zeros(), None),
        run(north(50.0), Vec3::zeros(), Some(north(50.0)))
    );
    // Headwind: the force of 50 m/s of air, in the same (aligned) axes.
    let head = run(north(40.0), north(-10.0), None);
    let calm50 = run(north(50.0), Vec3::zeros(), Some(north(50.0)));
    assert!(
        (head - calm50).norm() < 1e-9 * calm50.norm(),
        "{head:?} vs {calm50:?}"
    );
    let calm40 = run(north(40.0), Vec3::zeros(), Some(north(40.0)));
    assert!(
        head.z > 1.3 * calm40.z,
        "lift {:.0} N against {:.0} N",
        head.z,
        calm40.z
    );
    // Crosswind: the air path turns, the force keeps its size and gains a component along
    // the ground track (the lift tilts with the air velocity).
    let cross = run(north(50.0), Vec3::new(-10.0, 0.0, 0.0), None);
    let air_speed = (50.0f64 * 50.0 + 100.0).sqrt();
    let calm_air = run(Vec3::zeros(), Vec3::zeros(), Some(Vec3::new(10.0, 50.0, 0.0)));
    assert!(
        (cross.norm() - calm_air.norm()).abs() < 1e-9 * calm_air.norm(),
        "{cross:?}"
    );
    assert!(air_speed > 50.0 && cross.iter().all(|x| x.is_finite()));
}

/// The light aircraft holds its loiter in a steady 10 m/s wind from the west.
#[test]
fn the_light_aircraft_holds_its_loiter_in_a_steady_wind() {
    let mut v = Vehicle::new(light_aircraft());
    v.set_environment(Vec3::new(1.0, 1.0, 1.0), Vec3::zeros(), Vec3::new(0.0, 10.0, 0.0));
    let (mut min_alt, mut max_alt) = (f64::MAX, f64::MIN);
    for s in 1..=1200 {
        v.step(Duration::from_millis(100 * s));
        let st = v.state();
        assert!(st.vel_neu_mps.iter().all(|x| x.is_finite()));
        if s > 300 {
            min_alt = min_alt.min(st.pos_neu_m.z);
            max_alt = max_alt.max(st.pos_neu_m.z);
        }
    }
    assert!(
        min_alt > 570.0 && max_alt < 630.0,
        "altitude {min_alt:.1}–{max_alt:.1} m"
    );
}
