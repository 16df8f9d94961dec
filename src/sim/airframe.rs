//! The airframe plant in `skein sim` (issue #15), as the SITL flies it: the force a
//! vehicle's controller (or its autopilot's hold) asks for becomes an attitude setpoint
//! through the mapping, once per control tick, and the airframe's attitude loop, lift curve
//! and engine turn that setpoint into the force at every plant step.
//!
//! The formation controller's force goes through the mapping the bridge uses, with the
//! calibration the scenario believes (`[limits]`); the autopilot's own hold through the
//! airframe's true one, as the SITL's does. So a mis-calibrated mapping costs here what
//! it costs live, and the rehearsal before flight sees it.

use skein_protocol::setpoint::AttitudeSetpoint;
use skein_sitl::aircraft::airframe_plant::{setpoint_on_air_path, AirframeDynamics, AirframeModel};
use skein_sitl::aircraft::{Airframe, Plant};
use skein_sitl::mapping::{force_to_setpoint, AirframeLimits, FlightPath};

use crate::control::envelope::Envelope;
use crate::control::Vec3;
use crate::trim::{TrimConfig, TrimEstimate, TrimEstimator};

/// One vehicle's airframe in the simulator: its dynamics, both mappings, and the setpoint
/// it flies until the next control tick.
#[derive(Debug, Clone)]
pub(super) struct AirframeFlight {
    dynamics: AirframeDynamics,
    airframe: Airframe,
    /// What the bridge believes (`[limits]`), and what the autopilot knows.
    believed: AirframeLimits,
    truth: AirframeLimits,
    /// The bridge's online trim of the believed mapping, when configured.
    trim: Option<TrimEstimator>,
    setpoint: AttitudeSetpoint,
    /// The wind of the last plant step, NEU m/s: the autopilot's hold maps on the airspeed.
    wind_neu_mps: Vec3,
}

impl AirframeFlight {
    pub(super) fn new(
        model: AirframeModel,
        airframe: Airframe,
        believed: AirframeLimits,
        trim: Option<(TrimConfig, f64)>,
    ) -> Self {
        Self {
            trim: trim.map(|(c, mass_kg)| TrimEstimator::new(c, mass_kg)),
            dynamics: AirframeDynamics::new(model),
            airframe,
            believed,
            truth: model.true_limits(&believed),
            wind_neu_mps: Vec3::zeros(),
            setpoint: AttitudeSetpoint {
                roll_rad: 0.0,
                pitch_rad: 0.0,
                yaw_rad: 0.0,
                thrust: 0.0,
            },
        }
    }

    /// The setpoint for `force_wind_n` on the plant's present path: mapped as the bridge
    /// maps it when `formation` (the controller's force, through the online trim when
    /// configured, which learns from the measured velocity `sample` at its time), else as
    /// the autopilot does.
    pub(super) fn command(
        &mut self,
        force_wind_n: &Vec3,
        plant: &Plant,
        formation: bool,
        sample: Option<(f64, Vec3)>,
    ) {
        let path = FlightPath::from_velocity(&plant.state.vel_neu_mps, &plant.axes());
        self.setpoint = match (&mut self.trim, formation) {
            (Some(trim), true) => {
                trim.map(sample, force_wind_n, &path, &self.airframe, &self.believed)
                    .0
            }
            (_, true) => force_to_setpoint(force_wind_n, &path, &self.airframe, &self.believed).0,
            (_, false) => setpoint_on_air_path(
                force_wind_n,
                &path,
                &plant.state.vel_neu_mps,
                &self.wind_neu_mps,
                &self.airframe,
                &self.truth,
            ),
        };
    }

    /// The mapping the controller's force will go through on the path of `vel_neu_mps`
    /// (the believed calibration, through the trim when configured).
    pub(super) fn envelope(&self, vel_neu_mps: &Vec3, plant: &Plant) -> Envelope {
        let path = FlightPath::from_velocity(vel_neu_mps, &plant.axes());
        crate::trim::envelope(self.trim.as_ref(), &path, &self.airframe, &self.believed)
    }

    /// The setpoint flown until the next control tick.
    pub(super) fn setpoint(&self) -> AttitudeSetpoint {
        self.setpoint
    }

    /// The online trim's corrections, when configured.
    pub(super) fn trim_estimate(&self) -> Option<TrimEstimate> {
        self.trim.as_ref().map(TrimEstimator::estimate)
    }

    /// The force the airframe makes over one plant step of `dt_s` from `plant`'s state in
    /// the steady wind `wind_neu_mps` (its lift and thrust on the airspeed).
    pub(super) fn fly(&mut self, plant: &Plant, wind_neu_mps: &Vec3, dt_s: f64) -> Vec3 {
        let path = FlightPath::from_velocity(&plant.state.vel_neu_mps, &plant.axes());
        let sp = self.setpoint;
        self.wind_neu_mps = *wind_neu_mps;
        self.dynamics.step_in_wind(
            sp.roll_rad,
            sp.pitch_rad,
            sp.thrust,
            &path,
            &plant.state.vel_neu_mps,
            wind_neu_mps,
            &self.airframe,
            dt_s,
        )
    }
}
