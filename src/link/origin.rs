//! The mission frame: one local frame for the whole fleet, built from each vehicle's own.
//!
//! Each autopilot reports LOCAL_POSITION_NED in its own local frame, whose origin is its
//! estimator's reference point (PX4's `vehicle_local_position.ref_lat/ref_lon/ref_alt`;
//! ArduPilot's EKF origin, `AP_AHRS::get_relative_position_NED_origin`). Both report that
//! origin as GPS_GLOBAL_ORIGIN: PX4 in its stream (`mavlink/streams/GPS_GLOBAL_ORIGIN.hpp`,
//! sent when the reference changes, and on MAV_CMD_REQUEST_MESSAGE), ArduPilot only when
//! asked (`GCS_Common.cpp::send_gps_global_origin`, MSG_ORIGIN). Aircraft that booted at
//! different places (one field's parking spots, or different fields) have origins metres
//! to kilometres apart, so their local frames disagree by that much. The bridge places
//! every vehicle in one mission frame: its local position plus its origin's position in
//! the mission frame, a constant per origin.

use mavlink::dialects::common::GPS_GLOBAL_ORIGIN_DATA;
use skein_sitl::aircraft::Vec3;

/// PX4's `CONSTANTS_RADIUS_OF_EARTH` (`src/lib/geo/geo.h`), m: the sphere its local
/// frames are projected on.
pub const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// Origins farther than this from the mission frame's are refused, m: beyond it the
/// vehicles' tangent planes tilt apart by more than 0.03° and a flat mission frame stops
/// being one (and no formation spans it).
pub const MAX_ORIGIN_DISTANCE_M: f64 = 100_000.0;

/// A geodetic point: WGS84 latitude and longitude, and altitude above mean sea level.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoPoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

/// Why a GPS_GLOBAL_ORIGIN was not believed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OriginRefusal {
    /// Latitude beyond ±90° or longitude beyond ±180°.
    OffTheGlobe,
    /// 0°, 0°: what an estimator without a fix leaves in the fields.
    NullIsland,
    /// More than 20 km below or 100 km above sea level.
    AbsurdAltitude,
}

impl GeoPoint {
    /// The origin a GPS_GLOBAL_ORIGIN reports (degrees × 10⁷, millimetres), if believable.
    pub fn from_message(m: &GPS_GLOBAL_ORIGIN_DATA) -> Result<Self, OriginRefusal> {
        if m.latitude.unsigned_abs() > 900_000_000 || m.longitude.unsigned_abs() > 1_800_000_000 {
            return Err(OriginRefusal::OffTheGlobe);
        }
        if m.latitude == 0 && m.longitude == 0 {
            return Err(OriginRefusal::NullIsland);
        }
        if !(-20_000_000..=100_000_000).contains(&m.altitude) {
            return Err(OriginRefusal::AbsurdAltitude);
        }
        Ok(Self {
            lat_deg: f64::from(m.latitude) * 1e-7,
            lon_deg: f64::from(m.longitude) * 1e-7,
            alt_m: f64::from(m.altitude) * 1e-3,
        })
    }

    /// Where `other` lies in the north-east-up frame anchored here, m: horizontally the
    /// azimuthal equidistant projection PX4 uses for its own local frame
    /// (`MapProjection::project`, `src/lib/geo/geo.cpp`), which keeps the distance and
    /// bearing from the anchor exact; vertically the difference of altitudes (the earth's
    /// curvature, d²/2R, is 3 cm at 600 m and ignored).
    pub fn neu_of(&self, other: &GeoPoint) -> Vec3 {
        let (ref_lat, ref_lon) = (self.lat_deg.to_radians(), self.lon_deg.to_radians());
        let (lat, lon) = (other.lat_deg.to_radians(), other.lon_deg.to_radians());
        let (sin_lat, cos_lat) = lat.sin_cos();
        let (ref_sin_lat, ref_cos_lat) = ref_lat.sin_cos();
        let cos_d_lon = (lon - ref_lon).cos();
        let arg = (ref_sin_lat * sin_lat + ref_cos_lat * cos_lat * cos_d_lon).clamp(-1.0, 1.0);
        let c = arg.acos();
        let k = if c.abs() > 0.0 { c / c.sin() } else { 1.0 };
        let north = k * (ref_cos_lat * sin_lat - ref_sin_lat * cos_lat * cos_d_lon) * EARTH_RADIUS_M;
        let east = k * cos_lat * (lon - ref_lon).sin() * EARTH_RADIUS_M;
        Vec3::new(north, east, other.alt_m - self.alt_m)
    }

    /// The point at `neu_m` from here: the inverse of [`Self::neu_of`]
    /// (PX4's `MapProjection::reproject`).
    pub fn offset_by(&self, neu_m: &Vec3) -> GeoPoint {
        let (ref_lat, ref_lon) = (self.lat_deg.to_radians(), self.lon_deg.to_radians());
        let (ref_sin_lat, ref_cos_lat) = ref_lat.sin_cos();
        let x_rad = neu_m.x / EARTH_RADIUS_M;
        let y_rad = neu_m.y / EARTH_RADIUS_M;
        let c = x_rad.hypot(y_rad);
        let (lat, lon) = if c.abs() > 0.0 {
            let (sin_c, cos_c) = c.sin_cos();
            let lat = (cos_c * ref_sin_lat + (x_rad * sin_c * ref_cos_lat) / c).asin();
            let lon = ref_lon + (y_rad * sin_c).atan2(c * ref_cos_lat * cos_c - x_rad * ref_sin_lat * sin_c);
            (lat, lon)
        } else {
            (ref_lat, ref_lon)
        };
        GeoPoint {
            lat_deg: lat.to_degrees(),
            lon_deg: lon.to_degrees(),
            alt_m: self.alt_m + neu_m.z,
        }
    }

    /// The GPS_GLOBAL_ORIGIN that reports this point, rounded to its units.
    pub fn to_message(&self) -> GPS_GLOBAL_ORIGIN_DATA {
        GPS_GLOBAL_ORIGIN_DATA {
            latitude: (self.lat_deg * 1e7).round() as i32,
            longitude: (self.lon_deg * 1e7).round() as i32,
            altitude: (self.alt_m * 1e3).round() as i32,
            time_usec: 0,
        }
    }
}

impl std::fmt::Display for GeoPoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.7}°, {:.7}°, {:.1} m",
            self.lat_deg, self.lon_deg, self.alt_m
        )
    }
}

impl std::fmt::Display for OriginRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::OffTheGlobe => "latitude or longitude off the globe",
            Self::NullIsland => "0°, 0° (an estimator with no fix)",
            Self::AbsurdAltitude => "altitude beyond −20 km..100 km",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const ZURICH: GeoPoint = GeoPoint {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_m: 488.0,
    };

    /// Great-circle distance and initial bearing (haversine; an independent formula).
    fn haversine(a: &GeoPoint, b: &GeoPoint) -> (f64, f64) {
        let (p1, p2) = (a.lat_deg.to_radians(), b.lat_deg.to_radians());
        let dp = p2 - p1;
        let dl = (b.lon_deg - a.lon_deg).to_radians();
        let h = (dp / 2.0).sin().powi(2) + p1.cos() * p2.cos() * (dl / 2.0).sin().powi(2);
        let d = 2.0 * EARTH_RADIUS_M * h.sqrt().asin();
        let bearing = (dl.sin() * p2.cos()).atan2(p1.cos() * p2.sin() - p1.sin() * p2.cos() * dl.cos());
        (d, bearing)
    }

    #[test]
    fn an_origin_is_its_own_mission_frame_origin() {
        assert_eq!(ZURICH.neu_of(&ZURICH), Vec3::zeros());
    }

    #[test]
    fn one_degree_of_latitude_north_is_a_ninetieth_of_a_quarter_meridian() {
        let north = GeoPoint {
            lat_deg: ZURICH.lat_deg + 1.0,
            ..ZURICH
        };
        let p = ZURICH.neu_of(&north);
        let quarter = EARTH_RADIUS_M * std::f64::consts::FRAC_PI_2;
        assert!((p.x - quarter / 90.0).abs() < 1e-6, "{p:?}");
        assert!(p.y.abs() < 1e-6 && p.z == 0.0);
    }

    #[test]
    fn bad_origins_are_refused_with_their_reason() {
        let m = |latitude, longitude, altitude| GPS_GLOBAL_ORIGIN_DATA {
            latitude,
            longitude,
            altitude,
            time_usec: 0,
        };
        assert_eq!(
            GeoPoint::from_message(&m(900_000_001, 0, 0)),
            Err(OriginRefusal::OffTheGlobe)
        );
        assert_eq!(
            GeoPoint::from_message(&m(1, i32::MIN, 0)),
            Err(OriginRefusal::OffTheGlobe)
        );
        assert_eq!(
            GeoPoint::from_message(&m(0, 0, 488_000)),
            Err(OriginRefusal::NullIsland)
        );
        assert_eq!(
            GeoPoint::from_message(&m(473_977_420, 85_455_940, i32::MAX)),
            Err(OriginRefusal::AbsurdAltitude)
        );
        let z = GeoPoint::from_message(&m(473_977_420, 85_455_940, 488_000)).unwrap();
        assert!((z.lat_deg - ZURICH.lat_deg).abs() < 1e-9 && (z.alt_m - 488.0).abs() < 1e-9);
    }

    proptest! {
        /// The projection keeps the great-circle distance and bearing from the anchor
        /// (what azimuthal equidistant means), checked against the haversine formulas.
        #[test]
        fn the_projection_keeps_distance_and_bearing_from_the_anchor(
            lat in -80.0f64..80.0, lon in -179.0f64..179.0,
            d_m in 1.0f64..50_000.0, bearing in -3.1f64..3.1, dz in -500.0f64..500.0,
        ) {
            let anchor = GeoPoint { lat_deg: lat, lon_deg: lon, alt_m: 100.0 };
            let p = anchor.offset_by(&Vec3::new(d_m * bearing.cos(), d_m * bearing.sin(), dz));
            let (d, b) = haversine(&anchor, &p);
            prop_assert!((d - d_m).abs() < 1e-6 * d_m.max(1.0), "{d} vs {d_m}");
            let db = (b - bearing + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            prop_assert!(db.abs() < 1e-7, "bearing {b} vs {bearing}");
            let back = anchor.neu_of(&p);
            prop_assert!((back - Vec3::new(d_m * bearing.cos(), d_m * bearing.sin(), dz)).norm() < 1e-6);
        }

        /// The message's units round trip to within their resolution (1e-7°, 1 mm).
        #[test]
        fn an_origin_round_trips_through_its_message(lat in -89.0f64..89.0, lon in -179.0f64..179.0, alt in -400.0f64..9000.0) {
            let p = GeoPoint { lat_deg: lat, lon_deg: lon, alt_m: alt };
            prop_assume!(lat.abs() > 1e-6 || lon.abs() > 1e-6);
            let q = GeoPoint::from_message(&p.to_message()).unwrap();
            prop_assert!(p.neu_of(&q).norm() < 0.02);
        }
    }
}
