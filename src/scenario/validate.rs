//! Raw TOML → validated [`Scenario`]. Each check names the field it rejects.

use skein_sitl::aircraft::airframe_plant::{AirframeModel, AttitudeLoop, MAX_ENGINE_STAGES};
use skein_sitl::aircraft::{Airframe, PointMassState, ThrustCurve};
use skein_sitl::mapping::AirframeLimits;
use skein_sitl::profile::presets;

use super::raw::RawController;
use super::raw::{
    RawBound, RawEpoch, RawKind, RawPlantModel, RawScenario, RawSign, RawThrustCurve, RawVariant,
};
use super::{
    BridgeConfig, ControllerConfig, Epoch, GuardConfig, LawConfig, PlantConfig, SafetySection, Scenario,
    ScenarioError, SecurityConfig, SitlConfig, VehicleConfig,
};
use crate::control::trajectory::Infeasibility;
use crate::control::{
    AdaptationOptions, BacksteppingVariant, CommonConfig, FaultTolerantOptions, ForceBounds, Gains, Graph,
    SignSmoothing,
};
use crate::control::{AxisGains, Vec3};
use crate::trim::TrimConfig;
use skein_protocol::connection::Connection;
use skein_protocol::mode::Mode;

type Result<T> = std::result::Result<T, ScenarioError>;

use super::check::Checker;

pub fn parse(text: &str, file: &str) -> Result<Scenario> {
    parse_inner(text, file, true)
}

/// [`parse`] of a file merged with its bases: line numbers would point into the merge,
/// so errors name only the field.
pub fn parse_merged(text: &str, file: &str) -> Result<Scenario> {
    parse_inner(text, file, false)
}

fn parse_inner(text: &str, file: &str, lines: bool) -> Result<Scenario> {
    let c = Checker { file };
    let de = toml::Deserializer::new(text);
    let raw: RawScenario = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let at = inner.span().filter(|_| lines).map(|s| {
            let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
            format!(" (line {line})")
        });
        let field = if path == "." {
            String::new()
        } else {
            one_based(&path)
        };
        c.err(
            field,
            format!("{}{}", inner.message().trim(), at.unwrap_or_default()),
        )
    })?;
    build(&c, raw)
}

/// A serde path with the scenario's lists of tables counted from 1, as every other message
/// counts vehicles, events and expectations: `vehicle[0].mass` is `vehicle[1].mass`.
fn one_based(path: &str) -> String {
    let mut out = String::with_capacity(path.len());
    let mut rest = path;
    while let Some(open) = rest.find('[') {
        let (head, tail) = rest.split_at(open);
        out.push_str(head);
        let close = tail.find(']').unwrap_or(tail.len() - 1);
        let listed = ["vehicle", "event", "expect"].iter().any(|n| head.ends_with(n));
        match tail[1..close].parse::<usize>() {
            Ok(k) if listed => out.push_str(&format!("[{}]", k + 1)),
            _ => out.push_str(&tail[..=close]),
        }
        rest = &tail[close + 1..];
    }
    out.push_str(rest);
    out
}

fn build(c: &Checker<'_>, raw: RawScenario) -> Result<Scenario> {
    let meta = &raw.scenario;
    if meta.name.trim().is_empty() {
        return Err(c.err("scenario.name", "must not be empty"));
    }
    let duration_s = c.positive("scenario.duration_s", meta.duration_s)?;
    let plant_rate_hz = c.positive("scenario.plant_rate_hz", meta.plant_rate_hz)?;
    let control_rate_hz = c.positive("scenario.control_rate_hz", meta.control_rate_hz)?;
    let ratio = plant_rate_hz / control_rate_hz;
    if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-9 {
        return Err(c.err(
            "scenario.control_rate_hz",
            format!("{control_rate_hz} Hz must divide plant_rate_hz = {plant_rate_hz} Hz"),
        ));
    }
    let trace_rate_hz = c.positive("scenario.trace_rate_hz", meta.trace_rate_hz)?;
    let divergence_bound_m = c.positive("scenario.divergence_bound_m", meta.divergence_bound_m)?;

    let trajectory = raw
        .trajectory
        .build()
        .map_err(|e| c.err(trajectory_field(&e.field), e.reason))?;

    let n = raw.vehicles.len();
    if n == 0 {
        return Err(c.err("vehicle", "the scenario has no [[vehicle]] entries"));
    }
    if raw.formation.offsets_m.len() != n {
        return Err(c.err(
            "formation.offsets_m",
            format!(
                "has {} offsets but there are {n} [[vehicle]] entries",
                raw.formation.offsets_m.len()
            ),
        ));
    }
    let offsets_m = raw
        .formation
        .offsets_m
        .iter()
        .enumerate()
        .map(|(k, o)| c.vec3(&format!("formation.offsets_m[{}]", k + 1), *o))
        .collect::<Result<Vec<_>>>()?;

    let graph = build_graph(c, &raw, n)?;
    let controller = build_controller(c, &raw)?;
    let attitude_limits = build_attitude_limits(c, &raw)?;
    let trim = build_trim(c, &raw)?;
    let plant = build_plant(c, &raw, &attitude_limits)?;

    let mut vehicles = Vec::with_capacity(n);
    for (k, v) in raw.vehicles.iter().enumerate() {
        let f = |name: &str| format!("vehicle[{}].{name}", k + 1);
        let mass_kg = c.positive(&f("mass_kg"), v.mass_kg)?;
        let mass_estimate_kg = c.positive(&f("mass_estimate_kg"), v.mass_estimate_kg)?;
        let pos = c.vec3(&f("pos_m"), v.pos_m)?;
        let vel = c.vec3(&f("vel_mps"), v.vel_mps)?;
        let d_hat0_n = match v.d_hat0_n {
            Some(d) => c.non_negative(&f("d_hat0_n"), d)?,
            None => 0.0,
        };
        if let Some((lo, hi)) = controller.common.adaptation.mass_bounds_kg {
            if !(lo..=hi).contains(&mass_estimate_kg) {
                return Err(c.err(
                    f("mass_estimate_kg"),
                    format!("{mass_estimate_kg} kg lies outside controller.adaptation.mass_bounds_kg [{lo}, {hi}]"),
                ));
            }
        }
        let system_id = v.sysid.unwrap_or_else(|| u8::try_from(k + 1).unwrap_or(0));
        if system_id == 0 {
            return Err(c.err(
                f("sysid"),
                "MAVLink system ids are 1..=255; give each vehicle one",
            ));
        }
        let connection = v
            .connection
            .clone()
            .unwrap_or_else(|| format!("udpin:0.0.0.0:{}", px4_offboard_port(system_id)));
        let connection = Connection::parse(&connection).map_err(|r| c.err(f("connection"), r))?;
        // Vehicles are keyed by (link, sysid): a sysid must be unique on its connection.
        if let Some(other) = vehicles
            .iter()
            .position(|o: &VehicleConfig| o.system_id == system_id && o.connection == connection)
        {
            return Err(c.err(
                f("sysid"),
                format!("{system_id} is also vehicle[{}]'s on {connection}", other + 1),
            ));
        }
        let sitl_link = match &v.sitl_connection {
            Some(text) => match Connection::parse(text).map_err(|r| c.err(f("sitl_connection"), r))? {
                Connection::Serial { .. } => {
                    return Err(c.err(f("sitl_connection"), "the SITL flies UDP and TCP links only"))
                }
                link => Some(link),
            },
            None => connection.mirror(),
        };
        let peer = match &v.peer {
            Some(text) => text
                .parse()
                .map_err(|e| c.err(f("peer"), format!("`{text}` is not HOST:PORT: {e}")))?,
            None => std::net::SocketAddr::from(([127, 0, 0, 1], 15000 + k as u16 + 1)),
        };
        v.link.validate().map_err(|r| c.err(f("link"), r))?;
        if !v.link.is_perfect() && matches!(sitl_link, Some(Connection::TcpIn(_) | Connection::TcpOut(_))) {
            return Err(c.err(
                f("link"),
                "impairments act on datagrams and apply to udpin:/udpout: links only",
            ));
        }
        let (key_file, key) = match &v.key_file {
            Some(name) => {
                let (path, key) = load_key_file(c, &f("key_file"), name)?;
                (Some(path), Some(key))
            }
            None => (None, None),
        };
        let home_m = match v.home_m {
            None => Vec3::zeros(),
            Some(h) => {
                let home = Vec3::new(h[0], h[1], h[2]);
                if !home.iter().all(|x| x.is_finite())
                    || home.norm() > crate::link::origin::MAX_ORIGIN_DISTANCE_M
                {
                    return Err(c.err(
                        f("home_m"),
                        format!(
                            "{h:?}: expected finite metres within {} km of the mission frame's origin",
                            crate::link::origin::MAX_ORIGIN_DISTANCE_M / 1000.0
                        ),
                    ));
                }
                home
            }
        };
        vehicles.push(VehicleConfig {
            home_m,
            key_file,
            key,
            mass_kg,
            mass_estimate_kg,
            initial: PointMassState::new(pos, vel),
            d_hat0_n,
            system_id,
            connection,
            sitl_link,
            peer,
            flavour: v.autopilot,
            impairment: v.link.clone(),
        });
    }
    let sitl = build_sitl(c, &raw)?;
    let bridge = build_bridge(c, &raw)?;
    let guard = build_guard(c, &raw)?;
    let security = build_security(c, &raw, &vehicles)?;
    let safety = build_safety(c, &raw)?;
    // The bridge anchors the mission frame at the first origin it hears unless told where:
    // with homes apart, which vehicle is heard first would move the whole mission.
    if let Some(k) = vehicles.iter().position(|v| v.home_m != Vec3::zeros()) {
        let field = format!("vehicle[{k}].home_m");
        if bridge.frame == crate::link::Placement::SharedLocal {
            return Err(c.err(
                field,
                "vehicles with homes apart have local frames apart: fly them with frame = \"origins\"",
            ));
        }
        if bridge.origin.is_none() {
            return Err(c.err(
                field,
                "vehicles with different homes need `[bridge] origin` = [lat, lon, alt_m], the mission \
                 frame's origin: otherwise the first vehicle heard anchors it, and the trajectory moves with it",
            ));
        }
    }
    if vehicles.iter().any(|v| v.system_id == bridge.system_id) {
        return Err(c.err(
            "bridge.sysid",
            format!("{} is a vehicle's system id", bridge.system_id),
        ));
    }

    let mut scenario = Scenario {
        name: meta.name.clone(),
        description: meta.description.clone(),
        source: c.file.to_string(),
        duration_s,
        seed: meta.seed,
        plant_rate_hz,
        control_rate_hz,
        trace_rate_hz,
        divergence_bound_m,
        plan: crate::control::Plan::fixed(trajectory.clone(), offsets_m.clone()),
        trajectory,
        offsets_m,
        graph,
        controller,
        plant,
        vehicles,
        sitl,
        bridge,
        guard,
        security,
        safety,
        attitude_limits,
        trim,
        events: Vec::new(),
        expects: Vec::new(),
        infeasible: Vec::new(),
    };
    // Before anything that loops over the run (the checks below sample it).
    if let Some((field, reason)) = scenario.work_problem(scenario.duration_s) {
        return Err(c.err(field, reason));
    }
    scenario
        .check_link_keys()
        .map_err(|(field, reason)| c.err(field, reason))?;
    if raw.limits.check_trajectory {
        scenario
            .check_trajectory(&scenario.trajectory, 1.0)
            .map_err(|problems| infeasible(c, &problems))?;
    }
    let mission = super::mission::build(c, &raw.events, &raw.expects, &mut scenario)?;
    scenario.events = mission.events;
    scenario.expects = mission.expects;
    scenario.infeasible = super::feasibility::findings(&scenario);
    Ok(scenario)
}

/// `trajectory` or `trajectory.<sub-field>`.
fn trajectory_field(sub: &str) -> String {
    if sub.is_empty() {
        "trajectory".into()
    } else {
        format!("trajectory.{sub}")
    }
}

/// The first (earliest) problem names the field; the reason lists them all.
fn infeasible(c: &Checker<'_>, problems: &[Infeasibility]) -> ScenarioError {
    let all: Vec<String> = problems.iter().map(|p| p.to_string()).collect();
    c.err(
        trajectory_field(&problems[0].field),
        format!(
            "the airframe cannot fly this path: {} (limits.check_trajectory = false flies it anyway)",
            all.join("; also ")
        ),
    )
}

fn build_attitude_limits(c: &Checker<'_>, raw: &RawScenario) -> Result<AirframeLimits> {
    let l = &raw.limits;
    let mut out = AirframeLimits::PAPER;
    let angle = |field: &str, v: f64, max: f64| -> Result<f64> {
        let v = c.positive(field, v)?;
        if v > max {
            return Err(c.err(field, format!("{v}° is beyond {max}°")));
        }
        Ok(v.to_radians())
    };
    if let Some(b) = l.max_bank_deg {
        out.max_bank_rad = angle("limits.max_bank_deg", b, 90.0)?;
    }
    if let Some(p) = l.max_pitch_deg {
        let p = angle("limits.max_pitch_deg", p, 85.0)?;
        out.min_pitch_rad = -p;
        out.max_pitch_rad = p;
    }
    if let Some(x) = l.cl_max {
        out.cl_max = c.positive("limits.cl_max", x)?;
    }
    if let Some(x) = l.cl_alpha_per_rad {
        out.cl_alpha_per_rad = c.positive("limits.cl_alpha_per_rad", x)?;
    }
    if let Some(x) = l.cl0 {
        if !x.is_finite() || x >= out.cl_max {
            return Err(c.err(
                "limits.cl0",
                format!(
                    "{x}: C_L at zero α must be finite and below the stall C_L ({})",
                    out.cl_max
                ),
            ));
        }
        out.cl0 = x;
    }
    if let Some(t) = &l.thrust_curve {
        out.thrust_curve = Some(thrust_curve(c, "limits.thrust_curve", t)?);
    }
    if let Some(x) = l.min_lift_n {
        out.min_lift_n = c.non_negative("limits.min_lift_n", x)?;
    }
    Ok(out)
}

/// `[limits.trim]`, or the field and why not.
fn build_trim(c: &Checker<'_>, raw: &RawScenario) -> Result<Option<TrimConfig>> {
    let Some(t) = &raw.limits.trim else {
        return Ok(None);
    };
    let engine_tau_s = c.non_negative(
        "limits.trim.engine_tau_s",
        t.engine_tau_s.unwrap_or(TrimConfig::default().engine_tau_s),
    )?;
    // The integrators' defaults follow the engine: a slow engine belongs to a slow
    // airframe, whose lags the trim must stay well behind.
    let d = TrimConfig::for_engine(engine_tau_s);
    let mut out = TrimConfig {
        lift_tau_s: c.positive("limits.trim.lift_tau_s", t.lift_tau_s.unwrap_or(d.lift_tau_s))?,
        thrust_tau_s: c.positive(
            "limits.trim.thrust_tau_s",
            t.thrust_tau_s.unwrap_or(d.thrust_tau_s),
        )?,
        filter_tau_s: c.positive(
            "limits.trim.filter_tau_s",
            t.filter_tau_s.unwrap_or(d.filter_tau_s),
        )?,
        max_cl0_correction: c.non_negative(
            "limits.trim.max_cl0_correction",
            t.max_cl0_correction.unwrap_or(d.max_cl0_correction),
        )?,
        thrust_gain: d.thrust_gain,
        engine_tau_s,
    };
    if let Some([lo, hi]) = t.thrust_gain {
        let field = "limits.trim.thrust_gain";
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= 1.0 && hi >= 1.0) {
            return Err(c.err(
                field,
                format!("[{lo}, {hi}]: the range of the thrust gain must hold 1 and be positive"),
            ));
        }
        out.thrust_gain = [lo, hi];
    }
    Ok(Some(out))
}

/// A thrust table, or the field and why not.
pub(super) fn thrust_curve(c: &Checker<'_>, field: &str, t: &RawThrustCurve) -> Result<ThrustCurve> {
    ThrustCurve::new(&t.throttle, &t.airspeed_mps, &t.thrust_n).map_err(|e| c.err(field, e.to_string()))
}

fn build_guard(c: &Checker<'_>, raw: &RawScenario) -> Result<GuardConfig> {
    let g = &raw.guard;
    let d = GuardConfig::default();
    let bound = |name: &str, v: Option<RawBound>, default: Option<f64>| -> Result<Option<f64>> {
        let field = format!("guard.{name}");
        match v {
            None => Ok(default),
            Some(RawBound::Off(false)) => Ok(None),
            Some(RawBound::Off(true)) => Err(c.err(field, "a number, or false for none")),
            Some(RawBound::Value(x)) => Ok(Some(c.non_negative(&field, x)?)),
        }
    };
    let refuse = match g.rehearsal.as_deref() {
        None | Some("refuse") => true,
        Some("warn") => false,
        Some(other) => {
            return Err(c.err(
                "guard.rehearsal",
                format!("`{other}`: expected \"refuse\" or \"warn\""),
            ))
        }
    };
    let release_mode = match g.action.as_deref() {
        None | Some("hold") => Mode::Hold,
        Some("rtl") => Mode::Rtl,
        Some(other) => return Err(c.err("guard.action", format!("`{other}`: expected \"hold\" or \"rtl\""))),
    };
    let divergence_s = c.positive("guard.divergence_s", g.divergence_s.unwrap_or(10.0))?;
    let divergence =
        bound("divergence_m", g.divergence_m, d.divergence.map(|x| x.0))?.map(|m| (m, divergence_s));
    Ok(GuardConfig {
        altitude_floor_m: bound("altitude_floor_m", g.altitude_floor_m, d.altitude_floor_m)?,
        stall_margin: bound("stall_margin", g.stall_margin, d.stall_margin)?,
        min_separation_m: bound("min_separation_m", g.min_separation_m, d.min_separation_m)?,
        max_sink_mps: bound("max_sink_mps", g.max_sink_mps, d.max_sink_mps)?,
        fence_margin_m: bound("fence_margin_m", g.fence_margin_m, d.fence_margin_m)?,
        divergence,
        refuse,
        release_mode,
    })
}

/// `[safety]`: D_s > 0, γ > 0, and a range beyond D_s.
fn build_safety(c: &Checker<'_>, raw: &RawScenario) -> Result<Option<SafetySection>> {
    let Some(s) = &raw.safety else {
        return Ok(None);
    };
    let Some(d_s) = s.min_separation_m else {
        return Err(c.err(
            "safety.min_separation_m",
            "missing: D_s, the separation to keep, m",
        ));
    };
    let min_separation_m = c.positive("safety.min_separation_m", d_s)?;
    let gamma = c.positive("safety.gamma", s.gamma.unwrap_or(SAFETY_GAMMA_DEFAULT))?;
    let range_m = c.positive("safety.range_m", s.range_m.unwrap_or(SAFETY_RANGE_DEFAULT_M))?;
    if range_m <= min_separation_m {
        return Err(c.err(
            "safety.range_m",
            format!("{range_m} m must be beyond min_separation_m ({min_separation_m} m)"),
        ));
    }
    let max_age_s = c.positive(
        "safety.max_age_s",
        s.max_age_s.unwrap_or(SAFETY_MAX_AGE_DEFAULT_S),
    )?;
    Ok(Some(SafetySection {
        config: crate::control::safety::SafetyConfig {
            min_separation_m,
            gamma,
            range_m,
            max_age_s,
        },
        enabled: s.enabled.unwrap_or(true),
    }))
}

/// γ when `[safety]` gives none, s/m².
const SAFETY_GAMMA_DEFAULT: f64 = 1e-3;
/// The oldest data the filter uses when `[safety]` gives none, s.
const SAFETY_MAX_AGE_DEFAULT_S: f64 = 1.0;
/// The range when `[safety]` gives none, m.
const SAFETY_RANGE_DEFAULT_M: f64 = 300.0;

/// Where PX4 SITL instance `system_id − 1` sends its offboard link
/// (`ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`): 14540 + instance, except that
/// instances above 9 all send to 14549 "to avoid port overlaps" (14550 is the ground
/// station's), so those vehicles share one link, routed by system id.
pub fn px4_offboard_port(system_id: u8) -> u16 {
    if system_id > 10 {
        14549
    } else {
        14539 + u16::from(system_id)
    }
}

fn build_bridge(c: &Checker<'_>, raw: &RawScenario) -> Result<BridgeConfig> {
    let r = &raw.bridge;
    if r.sysid == 0 {
        return Err(c.err("bridge.sysid", "MAVLink system ids are 1..=255"));
    }
    let prestream_s = c.positive("bridge.prestream_s", r.prestream_s)?;
    if prestream_s <= 1.0 {
        return Err(c.err(
            "bridge.prestream_s",
            format!("{prestream_s} s: PX4 accepts OFFBOARD only after more than 1 s of setpoints"),
        ));
    }
    let retry_initial_s = c.positive("bridge.retry_initial_s", r.retry_initial_s)?;
    let retry_max_s = c.positive("bridge.retry_max_s", r.retry_max_s)?;
    if retry_max_s < retry_initial_s {
        return Err(c.err(
            "bridge.retry_max_s",
            format!("{retry_max_s} s is below bridge.retry_initial_s ({retry_initial_s} s)"),
        ));
    }
    if r.max_engage_attempts == 0 {
        return Err(c.err("bridge.max_engage_attempts", "must be at least 1"));
    }
    let stall = c.non_negative("bridge.stall_guard_mps", r.stall_guard_mps)?;
    let epoch = match &r.epoch {
        RawEpoch::Named(n) if n == "engage" => Epoch::Engage,
        RawEpoch::Named(n) if n == "boot" => Epoch::Boot,
        RawEpoch::Named(n) => {
            return Err(c.err(
                "bridge.epoch",
                format!("`{n}`: expected \"engage\", \"boot\" or Unix seconds"),
            ))
        }
        RawEpoch::UnixS(x) => Epoch::UnixS(c.non_negative("bridge.epoch", *x)?),
    };
    let frame = match r.frame.as_str() {
        "origins" => crate::link::Placement::ByOrigin,
        "shared_local" => crate::link::Placement::SharedLocal,
        other => {
            return Err(c.err(
                "bridge.frame",
                format!("`{other}`: expected \"origins\" or \"shared_local\""),
            ))
        }
    };
    let origin = match r.origin {
        None => None,
        Some([lat, lon, alt]) => {
            if !(lat.is_finite() && lat.abs() <= 90.0 && lon.is_finite() && lon.abs() <= 180.0) {
                return Err(c.err(
                    "bridge.origin",
                    format!("[{lat}, {lon}, {alt}]: latitude is −90..90° and longitude −180..180°"),
                ));
            }
            if !(alt.is_finite() && (-20_000.0..=100_000.0).contains(&alt)) {
                return Err(c.err(
                    "bridge.origin",
                    format!("altitude {alt} m: expected −20 000..100 000 m above sea level"),
                ));
            }
            if frame == crate::link::Placement::SharedLocal {
                return Err(c.err(
                    "bridge.origin",
                    "a mission frame origin places vehicles by their origins; it has no meaning with \
                     frame = \"shared_local\"",
                ));
            }
            Some(crate::link::origin::GeoPoint {
                lat_deg: lat,
                lon_deg: lon,
                alt_m: alt,
            })
        }
    };
    Ok(BridgeConfig {
        frame,
        origin,
        system_id: r.sysid,
        component_id: r.compid,
        own_stale_s: c.positive("bridge.own_stale_s", r.own_stale_s)?,
        neighbour_max_age_s: c.positive("bridge.neighbour_max_age_s", r.neighbour_max_age_s)?,
        extrapolate_neighbours: r.extrapolate_neighbours,
        heartbeat_timeout_s: c.positive("bridge.heartbeat_timeout_s", r.heartbeat_timeout_s)?,
        prestream_s,
        retry_initial_s,
        retry_max_s,
        max_engage_attempts: r.max_engage_attempts,
        shutdown_timeout_s: c.positive("bridge.shutdown_timeout_s", r.shutdown_timeout_s)?,
        discovery_timeout_s: c.positive("bridge.discovery_timeout_s", r.discovery_timeout_s)?,
        reengage: r.reengage,
        quiet_streams: r.quiet_streams,
        stall_guard_mps: (stall > 0.0).then_some(stall),
        epoch,
    })
}

fn build_sitl(c: &Checker<'_>, raw: &RawScenario) -> Result<SitlConfig> {
    let r = &raw.sitl;
    let gcs = match r.gcs.as_str() {
        "none" => None,
        text => match Connection::parse(text).map_err(|e| c.err("sitl.gcs", e))? {
            Connection::UdpOut(addr) => Some(addr),
            _ => {
                return Err(c.err(
                    "sitl.gcs",
                    "the shared GCS link is `udpout:HOST:PORT` or \"none\"",
                ))
            }
        },
    };
    Ok(SitlConfig {
        gcs,
        telemetry_rate_hz: c.positive("sitl.telemetry_rate_hz", r.telemetry_rate_hz)?,
        inner_loop_tau_s: c.non_negative("sitl.inner_loop_tau_s", r.inner_loop_tau_s)?,
        loiter_radius_m: c.positive("sitl.loiter_radius_m", r.loiter_radius_m)?,
        offboard_loss_s: c.positive("sitl.offboard_loss_s", r.offboard_loss_s)?,
        guided_timeout_s: c.positive("sitl.guided_timeout_s", r.guided_timeout_s)?,
        start_offboard_ready: r.start_offboard_ready,
        signing: r.signing,
        signing_provisioned: r.signing_provisioned,
    })
}

/// `[security]`: the key file, resolved beside the scenario file and loaded (a loose
/// mode warns, a world-readable one is refused).
fn build_security(c: &Checker<'_>, raw: &RawScenario, vehicles: &[VehicleConfig]) -> Result<SecurityConfig> {
    let Some(name) = &raw.security.key_file else {
        if let Some(k) = vehicles.iter().position(|v| v.key.is_none()) {
            if raw.sitl.signing && raw.sitl.signing_provisioned {
                return Err(c.err(
                    "sitl.signing",
                    format!(
                        "provisioned vehicles need a key, and vehicle[{}] has none: set security.key_file \
                         (or its key_file, or sitl.signing_provisioned = false)",
                        k + 1
                    ),
                ));
            }
        }
        return Ok(SecurityConfig::default());
    };
    let (path, key) = load_key_file(c, "security.key_file", name)?;
    Ok(SecurityConfig {
        key_file: Some(path),
        key: Some(key),
    })
}

/// The key file `name` of `field`, resolved beside the scenario file and loaded (a loose
/// mode warns, a world-readable one is refused, naming the field).
fn load_key_file(
    c: &Checker<'_>,
    field: &str,
    name: &str,
) -> Result<(std::path::PathBuf, skein_protocol::signing::SecretKey)> {
    let path = std::path::Path::new(c.file)
        .parent()
        .unwrap_or(std::path::Path::new("."))
        .join(name);
    let loaded = crate::keyfile::load(&path).map_err(|r| c.err(field, r))?;
    if let Some(w) = loaded.warning {
        tracing::warn!("{field}: {w}");
    }
    Ok((path, loaded.key))
}

fn build_graph(c: &Checker<'_>, raw: &RawScenario, n: usize) -> Result<Graph> {
    let g = &raw.graph;
    let given = [g.weights.is_some(), g.edges.is_some(), g.topology.is_some()]
        .iter()
        .filter(|x| **x)
        .count();
    if given != 1 {
        return Err(c.err("graph", "give exactly one of `weights`, `edges` or `topology`"));
    }
    if let Some(rows) = &g.weights {
        return Graph::from_matrix(rows, n).map_err(|e| c.err("graph.weights", e.to_string()));
    }
    if let Some(edges) = &g.edges {
        return Graph::from_edges(n, edges).map_err(|e| c.err("graph.edges", e.to_string()));
    }
    let topology = g.topology.as_deref().unwrap_or_default();
    let weight = c.positive("graph.weight", g.weight.unwrap_or(1.0))?;
    match topology {
        "ring" => Ok(Graph::ring(n, weight)),
        "complete" => Ok(Graph::complete(n, weight)),
        "none" => Ok(Graph::empty(n)),
        other => Err(c.err(
            "graph.topology",
            format!("unknown topology `{other}` (ring, complete, none)"),
        )),
    }
}

/// `controller.k2_axes` and `k3_axes`, or the field and why not.
fn per_axis_gains(c: &Checker<'_>, r: &RawController, k2: f64, k3: f64) -> Result<Option<AxisGains>> {
    if r.k2_axes.is_none() && r.k3_axes.is_none() {
        return Ok(None);
    }
    if r.kind != RawKind::Backstepping {
        let field = if r.k2_axes.is_some() {
            "controller.k2_axes"
        } else {
            "controller.k3_axes"
        };
        return Err(c.err(
            field,
            "per-axis gains are for controller (20) (kind = \"backstepping\")",
        ));
    }
    let axes = |name: &str, v: Option<[f64; 3]>, scalar: f64| -> Result<Vec3> {
        let v = v.unwrap_or([scalar; 3]);
        for (i, x) in v.iter().enumerate() {
            c.positive(&format!("controller.{name}[{i}]"), *x)?;
        }
        Ok(Vec3::from(v))
    };
    Ok(Some(AxisGains {
        k2_wind: axes("k2_axes", r.k2_axes, k2)?,
        k3_wind: axes("k3_axes", r.k3_axes, k3)?,
    }))
}

fn build_controller(c: &Checker<'_>, raw: &RawScenario) -> Result<ControllerConfig> {
    let r = &raw.controller;
    let k1 = c.positive("controller.k1", r.k1)?;
    let k3 = c.positive("controller.k3", r.k3)?;
    let lambda = c.non_negative("controller.lambda", r.lambda)?;
    let k2 = match (r.kind, r.k2) {
        (_, Some(k2)) => c.positive("controller.k2", k2)?,
        (RawKind::Backstepping, None) => {
            return Err(c.err("controller.k2", "controller (20) needs k2 (Eq. 18)"))
        }
        (RawKind::FaultTolerant, None) => 0.0,
    };
    let per_axis = per_axis_gains(c, r, k2, k3)?;
    let a = &r.adaptation;
    let [lo, hi] = a.mass_bounds_kg;
    c.positive("controller.adaptation.mass_bounds_kg[0]", lo)?;
    c.positive("controller.adaptation.mass_bounds_kg[1]", hi)?;
    if lo >= hi {
        return Err(c.err(
            "controller.adaptation.mass_bounds_kg",
            format!("[{lo}, {hi}] is empty"),
        ));
    }
    let adaptation = AdaptationOptions {
        mass_bounds_kg: a.mass_projection.then_some((lo, hi)),
        freeze_while_saturated: a.freeze_while_saturated,
        hold_while_xi_decays: a.hold_while_xi_decays,
        see_delivered_force: a.see_delivered_force,
        leakage_sigma: c.non_negative("controller.adaptation.leakage_sigma", a.leakage_sigma)?,
        dead_zone_mps: c.non_negative("controller.adaptation.dead_zone_mps", a.dead_zone_mps)?,
    };

    let y0 = c.positive("limits.force_bound_n", raw.limits.force_bound_n)?;
    let mut bounds = ForceBounds::symmetric(y0);
    if let Some([t_lo, t_hi]) = raw.limits.thrust_range_n {
        c.finite("limits.thrust_range_n[0]", t_lo)?;
        c.finite("limits.thrust_range_n[1]", t_hi)?;
        if t_lo >= t_hi {
            return Err(c.err("limits.thrust_range_n", format!("[{t_lo}, {t_hi}] is empty")));
        }
        bounds.lo_n.x = t_lo;
        bounds.hi_n.x = t_hi;
    }

    let stall_guard_mps = match r.stall_guard_mps {
        Some(v) => Some(c.positive("controller.stall_guard_mps", v)?),
        None => None,
    };
    let airframe = airframe(c, raw)?;
    let common = CommonConfig {
        gains: Gains {
            k1,
            k2,
            k3,
            lambda,
            per_axis,
        },
        bounds,
        airframe,
        adaptation,
        stall_guard_mps,
    };

    let law = match r.kind {
        RawKind::Backstepping => {
            if r.fault_tolerant.is_some() {
                return Err(c.err(
                    "controller.fault_tolerant",
                    "only applies to kind = \"fault_tolerant\"",
                ));
            }
            let variant = match r.variant {
                RawVariant::Compensated => BacksteppingVariant::Compensated,
                RawVariant::Literal => BacksteppingVariant::Literal,
            };
            LawConfig::Backstepping {
                variant,
                xi0_n: c.vec3("controller.xi0_n", r.xi0_n.unwrap_or([0.0; 3]))?,
            }
        }
        RawKind::FaultTolerant => {
            if r.variant != RawVariant::Compensated {
                return Err(c.err("controller.variant", "only controller (20) has a literal variant"));
            }
            if r.xi0_n.is_some() {
                return Err(c.err("controller.xi0_n", "controller (26) has no command filter"));
            }
            let ft = r.fault_tolerant.as_ref().ok_or_else(|| {
                c.err(
                    "controller.fault_tolerant",
                    "kind = \"fault_tolerant\" needs a [controller.fault_tolerant] table",
                )
            })?;
            let gamma = c.vec3("controller.fault_tolerant.gamma", ft.gamma)?;
            for k in 0..3 {
                c.non_negative(&format!("controller.fault_tolerant.gamma[{k}]"), gamma[k])?;
            }
            let kappa = c.non_negative("controller.fault_tolerant.kappa", ft.kappa)?;
            let width = c.positive("controller.fault_tolerant.sign_width_mps", ft.sign_width_mps)?;
            let sign = match ft.sign {
                RawSign::Sgn => SignSmoothing::Sgn,
                RawSign::Tanh => SignSmoothing::Tanh { width_mps: width },
                RawSign::Sat => SignSmoothing::Sat { width_mps: width },
            };
            let theta0_n = c.vec3("controller.fault_tolerant.theta0_n", ft.theta0_n)?;
            LawConfig::FaultTolerant {
                options: FaultTolerantOptions { gamma, kappa, sign },
                theta0_n,
            }
        }
    };
    Ok(ControllerConfig {
        law,
        common,
        information_exchange: r.information_exchange,
    })
}

fn airframe(c: &Checker<'_>, raw: &RawScenario) -> Result<Airframe> {
    let a = &raw.plant.airframe;
    Ok(Airframe {
        rho_kgpm3: c.positive("plant.airframe.rho_kgpm3", a.rho_kgpm3)?,
        wing_area_m2: c.positive("plant.airframe.wing_area_m2", a.wing_area_m2)?,
        cd0: c.non_negative("plant.airframe.cd0", a.cd0)?,
        k_d: c.non_negative("plant.airframe.k_d", a.k_d)?,
        k_n: c.non_negative("plant.airframe.k_n", a.k_n)?,
        min_airspeed_mps: Airframe::PAPER.min_airspeed_mps,
    })
}

/// `plant.airframe.engine_stages`: 1 (the default) to [`MAX_ENGINE_STAGES`].
fn engine_stages(c: &Checker<'_>, field: &str, v: Option<i64>) -> Result<usize> {
    match v.unwrap_or(1) {
        k if (1..=MAX_ENGINE_STAGES as i64).contains(&k) => Ok(k as usize),
        k => Err(c.err(
            field,
            format!(
                "{k} stages: the engine lag is 1 to {MAX_ENGINE_STAGES} equal first-order lags in series"
            ),
        )),
    }
}

/// The airframe plant's truths, for `plant.model = "airframe"`; refused for the paper's
/// plant, which has none of its own (it is the controller's model).
fn airframe_model(
    c: &Checker<'_>,
    raw: &RawScenario,
    limits: &AirframeLimits,
) -> Result<Option<AirframeModel>> {
    let a = &raw.plant.airframe;
    let set = [
        ("cl0", a.cl0.is_some()),
        ("cl_alpha_per_rad", a.cl_alpha_per_rad.is_some()),
        ("cl_max", a.cl_max.is_some()),
        ("post_stall_cl_per_rad", a.post_stall_cl_per_rad.is_some()),
        ("thrust_curve", a.thrust_curve.is_some()),
        ("engine_tau_s", a.engine_tau_s.is_some()),
        ("engine_stages", a.engine_stages.is_some()),
        ("attitude_omega_rad_s", a.attitude_omega_rad_s.is_some()),
        ("attitude_zeta", a.attitude_zeta.is_some()),
        ("max_roll_rate_deg_s", a.max_roll_rate_deg_s.is_some()),
        ("max_pitch_rate_deg_s", a.max_pitch_rate_deg_s.is_some()),
    ];
    if raw.plant.model == RawPlantModel::Paper {
        if let Some((name, _)) = set.iter().find(|(_, s)| *s) {
            return Err(c.err(
                format!("plant.airframe.{name}"),
                "only the airframe plant (plant.model = \"airframe\") has one of its own; the paper's plant is the controller's model",
            ));
        }
        return Ok(None);
    }
    let field = |name: &str| format!("plant.airframe.{name}");
    let cl_alpha = c.positive(
        &field("cl_alpha_per_rad"),
        a.cl_alpha_per_rad.unwrap_or(limits.cl_alpha_per_rad),
    )?;
    let cl_max = c.positive(&field("cl_max"), a.cl_max.unwrap_or(limits.cl_max))?;
    let cl0 = a.cl0.unwrap_or(0.0);
    if !cl0.is_finite() || cl0 >= cl_max {
        return Err(c.err(
            field("cl0"),
            format!("{cl0}: C_L at zero α must be finite and below the stall C_L ({cl_max})"),
        ));
    }
    let post_stall = a.post_stall_cl_per_rad.unwrap_or(-2.0);
    if !(post_stall.is_finite() && post_stall <= 0.0) {
        return Err(c.err(
            field("post_stall_cl_per_rad"),
            format!("{post_stall}: lift must not rise beyond the stall (≤ 0)"),
        ));
    }
    let thrust = match &a.thrust_curve {
        Some(t) => thrust_curve(c, &field("thrust_curve"), t)?,
        // The thrust bound of `[limits]`, as the paper's plant would give it.
        None => ThrustCurve::linear(
            raw.limits
                .thrust_range_n
                .map_or(raw.limits.force_bound_n, |r| r[1]),
        ),
    };
    let rate = |name: &str, v: Option<f64>, default: f64| -> Result<f64> {
        Ok(c.positive(&field(name), v.unwrap_or(default))?.to_radians())
    };
    Ok(Some(AirframeModel {
        cl0,
        cl_alpha_per_rad: cl_alpha,
        cl_max,
        post_stall_cl_per_rad: post_stall,
        thrust,
        engine_tau_s: c.non_negative(&field("engine_tau_s"), a.engine_tau_s.unwrap_or(0.5))?,
        engine_stages: engine_stages(c, &field("engine_stages"), a.engine_stages)?,
        attitude: AttitudeLoop {
            omega_rad_s: c.positive(
                &field("attitude_omega_rad_s"),
                a.attitude_omega_rad_s.unwrap_or(4.0),
            )?,
            zeta: c.positive(&field("attitude_zeta"), a.attitude_zeta.unwrap_or(0.8))?,
            max_roll_rate_rad_s: rate("max_roll_rate_deg_s", a.max_roll_rate_deg_s, 60.0)?,
            max_pitch_rate_rad_s: rate("max_pitch_rate_deg_s", a.max_pitch_rate_deg_s, 30.0)?,
        },
    }))
}

fn build_plant(c: &Checker<'_>, raw: &RawScenario, limits: &AirframeLimits) -> Result<PlantConfig> {
    let p = &raw.plant;
    let effectiveness = c.profile(
        "plant.effectiveness",
        p.effectiveness.as_ref(),
        presets::EFFECTIVENESS,
    )?;
    let n = raw.vehicles.len();
    // Γ must satisfy 0 < δ ≤ 1 (Eq. 25): probe each vehicle over the run.
    let steps = 200;
    for i in 1..=n {
        let bound = effectiveness.bind_vehicle(i);
        for k in 0..=steps {
            let t = raw.scenario.duration_s * k as f64 / steps as f64;
            let g = bound.eval(t);
            for j in 0..3 {
                if !(g[j] > 0.0 && g[j] <= 1.0) {
                    return Err(c.err(
                        format!("plant.effectiveness[{j}]"),
                        format!(
                            "δ = {} for vehicle {i} at t = {t:.2} s; Eq. (25) needs 0 < δ ≤ 1",
                            g[j]
                        ),
                    ));
                }
            }
        }
    }
    let profile_rate_hz = c.positive("plant.profile_rate_hz", p.profile_rate_hz)?;
    Ok(PlantConfig {
        airframe_model: airframe_model(c, raw, limits)?,
        airframe: airframe(c, raw)?,
        placement: p.fault_placement,
        profile_rate_hz: (profile_rate_hz < raw.scenario.plant_rate_hz).then_some(profile_rate_hz),
        pos_sigma_m: c.non_negative("plant.noise.pos_sigma_m", p.noise.pos_sigma_m)?,
        vel_sigma_mps: c.non_negative("plant.noise.vel_sigma_mps", p.noise.vel_sigma_mps)?,
        effectiveness,
        disturbance_n: c.profile("plant.disturbance", p.disturbance.as_ref(), presets::DISTURBANCE)?,
        gust_neu_mps: c.profile("plant.gust", p.gust.as_ref(), presets::GUST)?,
    })
}
