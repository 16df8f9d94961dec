"""Four JSBSim Cessna 172P, each behind a PX4-like MAVLink 2 autopilot, for `skein fly`.

Run by tests/interop_jsbsim.rs; by hand:

    python jsbsim_px4.py SCENARIO.toml [--duration S] [--rate HZ] [--log FILE.csv]
    python jsbsim_px4.py --selftest      # the attitude loop and the hold, offline

One process flies every `[[vehicle]]` of the scenario as its own JSBSim FGFDMExec
(`c172p`, from the `jsbsim` wheel), stepped in real time (150 Hz by default), and speaks
MAVLink 2 (pymavlink's codec) on each vehicle's link the way Skein's own SITL does
(`sitl/src/vehicle/`; the connection is the mirror of the bridge's `connection`, or the
vehicle's `sitl_connection`):

- HEARTBEAT at 1 Hz from compid 1: MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_PX4, PX4's
  custom-mode packing (main << 16 | sub << 24), CUSTOM_MODE_ENABLED | STABILIZE | ARMED,
  plus GUIDED (OFFBOARD) or AUTO | GUIDED (hold, RTL);
- the SITL's default streams (SYS_STATUS, SYSTEM_TIME, EXTENDED_SYS_STATE 1 Hz,
  HOME_POSITION 0.5 Hz, GPS_RAW_INT 5 Hz, VFR_HUD 10 Hz, GLOBAL_POSITION_INT,
  LOCAL_POSITION_NED, ATTITUDE, ATTITUDE_QUATERNION at the telemetry rate), each
  changeable by MAV_CMD_SET_MESSAGE_INTERVAL (on the tick grid);
- a COMMAND_ACK to the sender for every COMMAND_LONG / COMMAND_INT addressed to it:
  DO_SET_MODE (OFFBOARD only while a SET_ATTITUDE_TARGET is younger than COM_OF_LOSS_T,
  else DENIED; AUTO.LOITER, AUTO.RTL, AUTO.MISSION), SET_MESSAGE_INTERVAL,
  REQUEST_MESSAGE (AUTOPILOT_VERSION, HOME_POSITION, GPS_GLOBAL_ORIGIN, any streamed message),
  COMPONENT_ARM_DISARM, REQUEST_AUTOPILOT_CAPABILITIES; anything else UNSUPPORTED;
- TIMESYNC and PING answered, a few PX4 parameters, an empty mission list;
- SET_ATTITUDE_TARGET as PX4 fixed-wing offboard takes it: noted in any mode (a recent
  one makes OFFBOARD available), flown only in OFFBOARD; the quaternion's roll and pitch
  (clamped to the scenario's `max_bank_deg` / `max_pitch_deg`, as FW_R_LIM / FW_P_LIM),
  yaw ignored (the turn is coordinated), `thrust` (or thrust_body[0]) straight to the
  throttle. No setpoint for COM_OF_LOSS_T (`sitl.offboard_loss_s`, 1 s): hold.

Frame: the scenario's NEU metres are the local frame whose origin is the home point on
the ground (LOCAL_POSITION_NED x = north, y = east, z = -up), as in the SITL; one
geodetic origin for every aircraft (PX4 SITL's default lat/lon, sea level, and the
JSBSim terrain there), converted both ways with the WGS-84 radii of curvature at the
origin so that the reported velocity is the position's own rate.

Each aircraft starts airborne at its scenario position and velocity, trimmed by JSBSim
(`simulation/do_simple_trim`), engine running, in hold: a clockwise orbit of
`--loiter-radius` whose circle passes through the aircraft along its track (PX4's hold
circles where it was entered), at the entry altitude and airspeed.

At exit (after `--duration`, on SIGINT/SIGTERM, or at EOF on stdin with
`--stop-on-eof`) it prints one JSON line per vehicle (`"kind": "vehicle"`) and one for
the fleet (`"kind": "fleet"`, pairwise separations); nothing else goes to stdout.
"""

import argparse
import json
import math
import os
import select
import signal
import socket
import sys
import threading
import time

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    tomllib = None

FT = 0.3048
G = 9.80665
LBF = 4.4482216152605
LB = 0.45359237

# PX4 custom modes (px4_custom_mode.h) as the SITL packs them.
PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 4, 6
PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL = 3, 4, 5
MODE_WORD = {
    "offboard": PX4_MAIN_OFFBOARD << 16,
    "hold": (PX4_MAIN_AUTO << 16) | (PX4_SUB_LOITER << 24),
    "rtl": (PX4_MAIN_AUTO << 16) | (PX4_SUB_RTL << 24),
    "mission": (PX4_MAIN_AUTO << 16) | (PX4_SUB_MISSION << 24),
}

# Message ids.
HEARTBEAT, SYS_STATUS, SYSTEM_TIME, GPS_RAW_INT = 0, 1, 2, 24
ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT = 30, 31, 32, 33
VFR_HUD, AUTOPILOT_VERSION, HOME_POSITION, EXTENDED_SYS_STATE = 74, 148, 242, 245
GPS_GLOBAL_ORIGIN = 49

# MAV_CMD numbers.
CMD_DO_SET_MODE, CMD_ARM, CMD_SET_INTERVAL = 176, 400, 511
CMD_REQUEST_MESSAGE, CMD_REQUEST_CAPABILITIES = 512, 520
ACCEPTED, DENIED, UNSUPPORTED = 0, 2, 3

# SET_ATTITUDE_TARGET type-mask bits.
THRUST_BODY_SET, THROTTLE_IGNORE, ATTITUDE_IGNORE = 32, 64, 128


def log(*args):
    print("jsbsim_px4:", *args, file=sys.stderr, flush=True)


def wrap_pi(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def clamp(x, lo, hi):
    return lo if x < lo else hi if x > hi else x


def quaternion_from_euler(roll, pitch, yaw):
    sr, cr = math.sin(0.5 * roll), math.cos(0.5 * roll)
    sp, cp = math.sin(0.5 * pitch), math.cos(0.5 * pitch)
    sy, cy = math.sin(0.5 * yaw), math.cos(0.5 * yaw)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def euler_from_quaternion(q):
    """Roll, pitch, yaw from [w, x, y, z]; None if not finite or far from unit length
    (Skein's skein_protocol::setpoint rule)."""
    n2 = sum(c * c for c in q)
    if not math.isfinite(n2) or abs(n2 - 1.0) > 0.1:
        return None
    n = math.sqrt(n2)
    w, x, y, z = (c / n for c in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


class GeoOrigin:
    """The local NEU frame's geodetic origin: north and east from latitude and longitude
    with WGS-84's meridian and prime-vertical radii at the origin, up = altitude above it."""

    A, E2 = 6378137.0, 6.69437999014e-3

    def __init__(self, lat_deg=47.397742, lon_deg=8.545594, alt_m=0.0):
        self.lat, self.lon, self.alt = lat_deg, lon_deg, alt_m
        s = math.sin(math.radians(lat_deg))
        w = 1.0 - self.E2 * s * s
        self.m = self.A * (1.0 - self.E2) / w**1.5
        self.n_cos = self.A / math.sqrt(w) * math.cos(math.radians(lat_deg))

    def to_geodetic(self, north, east):
        return (
            self.lat + math.degrees(north / self.m),
            self.lon + math.degrees(east / self.n_cos),
        )

    def to_local(self, lat_deg, lon_deg):
        return (
            math.radians(lat_deg - self.lat) * self.m,
            math.radians(lon_deg - self.lon) * self.n_cos,
        )


class Pid:
    """PI with a clamped integrator (PX4's rate-controller integrators are clamped too)."""

    def __init__(self, kp, ki, i_max):
        self.kp, self.ki, self.i_max, self.i = kp, ki, i_max, 0.0

    def update(self, err, dt, scale=1.0, freeze=False):
        if not freeze:
            self.i = clamp(self.i + self.ki * err * dt * scale, -self.i_max, self.i_max)
        return self.kp * err * scale + self.i


class AttitudeLoop:
    """PX4's fixed-wing attitude controller in shape (fw_att_control): roll and pitch
    errors over time constants FW_R_TC / FW_P_TC give Euler-rate setpoints, turned into
    body rates with the coordinated-turn yaw rate g·tan(φ)/V; body-rate PI plus
    feed-forward loops drive aileron, elevator and rudder, scaled by (V_trim/V)². The
    rudder also flies out sideslip. Gains tuned on JSBSim's c172p (`--selftest`)."""

    TAU_ROLL, TAU_PITCH = 0.5, 0.4
    P_MAX, Q_MAX = math.radians(40.0), math.radians(20.0)
    V_TRIM = 50.0

    def __init__(self, trim):
        self.trim = trim  # (aileron, elevator, rudder) from JSBSim's trim, normalised
        self.roll = Pid(0.5, 0.5, 0.3)
        self.pitch = Pid(1.2, 1.5, 0.6)
        self.yaw = Pid(2.0, 0.0, 0.3)
        self.beta = Pid(2.0, 3.0, 0.3)
        self.roll_ff, self.pitch_ff, self.yaw_ff = 0.7, 0.6, 0.8

    def update(self, s, roll_sp, pitch_sp, dt):
        v = max(s["vt"], 20.0)
        scale = (self.V_TRIM / v) ** 2
        phi, theta = s["phi"], s["theta"]
        # Euler-rate setpoints, then body rates (coordinated turn: ψ̇ = g·tan φ / V).
        phidot = clamp((roll_sp - phi) / self.TAU_ROLL, -self.P_MAX, self.P_MAX)
        thetadot = clamp((pitch_sp - theta) / self.TAU_PITCH, -self.Q_MAX, self.Q_MAX)
        psidot = G * math.tan(clamp(phi, -1.2, 1.2)) / v
        p_sp = phidot - math.sin(theta) * psidot
        q_sp = math.cos(phi) * thetadot + math.sin(phi) * math.cos(theta) * psidot
        r_sp = -math.sin(phi) * thetadot + math.cos(phi) * math.cos(theta) * psidot
        ail = self.trim[0] + self.roll_ff * p_sp * scale + self.roll.update(p_sp - s["p"], dt, scale)
        elev = self.trim[1] - (self.pitch_ff * q_sp * scale + self.pitch.update(q_sp - s["q"], dt, scale))
        # JSBSim's c172p: positive rudder yaws the nose left; positive β wants it right.
        rud = self.trim[2] - (
            self.yaw_ff * r_sp * scale
            + self.yaw.update(r_sp - s["r"], dt, scale)
            + self.beta.update(s["beta"], dt, scale)
        )
        return clamp(ail, -1.0, 1.0), clamp(elev, -1.0, 1.0), clamp(rud, -1.0, 1.0)


class Hold:
    """The autopilot's own hold (PX4 AUTO.LOITER, AUTO.RTL): a vector-field course law on a
    circle (as the SITL's `hold.rs`), bank limited, with altitude and airspeed hold
    (a small TECS: pitch flies the climb rate, throttle the airspeed)."""

    MAX_BANK = math.radians(25.0)

    def __init__(self, centre_ne, radius_m, alt_m, speed_mps, pitch0, throttle0, clockwise=True):
        self.c_n, self.c_e = centre_ne
        self.radius, self.alt, self.speed = radius_m, alt_m, speed_mps
        self.sense = 1.0 if clockwise else -1.0
        self.pitch0, self.throttle0 = pitch0, throttle0
        self.climb_i = 0.0
        self.speed_i = 0.0

    def update(self, s, dt):
        dn, de = s["n"] - self.c_n, s["e"] - self.c_e
        dist = math.hypot(dn, de)
        bearing = math.atan2(de, dn)
        tangent = bearing + self.sense * math.pi / 2
        desired = tangent + self.sense * math.atan(0.02 * (dist - self.radius))
        vg = max(math.hypot(s["vn"], s["ve"]), 1.0)
        course = math.atan2(s["ve"], s["vn"])
        lat = self.sense * vg * vg / self.radius + 0.6 * vg * wrap_pi(desired - course)
        roll = clamp(math.atan2(lat, G), -self.MAX_BANK, self.MAX_BANK)
        climb_cmd = clamp(0.15 * (self.alt - s["up"]), -3.0, 3.0)
        climb_err = climb_cmd - s["vup"]
        self.climb_i = clamp(self.climb_i + 0.02 * climb_err * dt, -0.15, 0.15)
        pitch = clamp(self.pitch0 + 0.04 * climb_err + self.climb_i, math.radians(-10), math.radians(12))
        speed_err = self.speed - s["vt"]
        self.speed_i = clamp(self.speed_i + 0.02 * speed_err * dt, -0.4, 0.4)
        throttle = clamp(self.throttle0 + 0.08 * speed_err + self.speed_i + 0.03 * climb_cmd, 0.0, 1.0)
        return roll, pitch, throttle


PROPS = {
    "n_lat": "position/lat-geod-deg",
    "n_lon": "position/long-gc-deg",
    "h": "position/h-sl-ft",
    "agl": "position/h-agl-ft",
    "vn": "velocities/v-north-fps",
    "ve": "velocities/v-east-fps",
    "vd": "velocities/v-down-fps",
    "vt": "velocities/vt-fps",
    "phi": "attitude/phi-rad",
    "theta": "attitude/theta-rad",
    "psi": "attitude/psi-rad",
    "p": "velocities/p-rad_sec",
    "q": "velocities/q-rad_sec",
    "r": "velocities/r-rad_sec",
    "alpha": "aero/alpha-rad",
    "beta": "aero/beta-rad",
    "thr": "fcs/throttle-pos-norm",
    "thrust": "propulsion/engine/thrust-lbs",
}
FEET = {"h", "agl", "vn", "ve", "vd", "vt"}


class Aircraft:
    """One JSBSim c172p: trimmed at a local NEU position and velocity, flown by the
    attitude loop from (roll, pitch, throttle) setpoints."""

    def __init__(self, origin, pos_neu, vel_neu, dt, model="c172p"):
        import jsbsim

        self.origin = origin
        # JSBSim's banner goes to stdout; stdout is for the summary alone.
        saved = os.dup(1)
        os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
        try:
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            fdm.load_model(model)
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        fdm.set_dt(dt)
        lat, lon = origin.to_geodetic(pos_neu[0], pos_neu[1])
        speed = math.sqrt(sum(c * c for c in vel_neu))
        fdm["ic/terrain-elevation-ft"] = origin.alt / FT
        fdm["ic/lat-geod-deg"] = lat
        fdm["ic/long-gc-deg"] = lon
        fdm["ic/h-sl-ft"] = (origin.alt + pos_neu[2]) / FT
        fdm["ic/vt-fps"] = speed / FT
        fdm["ic/psi-true-deg"] = math.degrees(math.atan2(vel_neu[1], vel_neu[0])) % 360.0
        fdm["ic/gamma-deg"] = math.degrees(math.atan2(vel_neu[2], math.hypot(vel_neu[0], vel_neu[1])))
        fdm.run_ic()
        fdm["fcs/mixture-cmd-norm"] = 1.0
        fdm["propulsion/magneto_cmd"] = 3
        fdm["propulsion/starter_cmd"] = 1
        fdm["propulsion/set-running"] = -1
        fdm["fcs/throttle-cmd-norm"] = 0.65
        fdm.run()
        self.trimmed = True
        try:
            fdm["simulation/do_simple_trim"] = 1
        except Exception as e:  # JSBSim raises when the trim does not converge
            self.trimmed = False
            log(f"trim did not converge at {pos_neu}: {e}")
        self.fdm = fdm
        self.nodes = {k: fdm.get_property_manager().get_node(p) for k, p in PROPS.items()}
        pm = fdm.get_property_manager()
        self.cmd = {
            k: pm.get_node(p)
            for k, p in [
                ("ail", "fcs/aileron-cmd-norm"),
                ("elev", "fcs/elevator-cmd-norm"),
                ("rud", "fcs/rudder-cmd-norm"),
                ("thr", "fcs/throttle-cmd-norm"),
            ]
        }
        self.mass_kg = fdm["inertia/weight-lbs"] * LB
        trim = (self.cmd["ail"].get_double_value(), self.cmd["elev"].get_double_value(),
                self.cmd["rud"].get_double_value())
        self.trim_throttle = self.cmd["thr"].get_double_value()
        self.loop = AttitudeLoop(trim)
        self.state = self.read()
        self.trim_pitch = self.state["theta"]
        self.crashed = False

    def read(self):
        s = {}
        for k, node in self.nodes.items():
            x = node.get_double_value()
            s[k] = x * FT if k in FEET else x
        n, e = self.origin.to_local(s.pop("n_lat"), s.pop("n_lon"))
        s["n"], s["e"] = n, e
        s["up"] = s.pop("h") - self.origin.alt
        s["vup"] = -s["vd"]
        s["thrust"] *= LBF
        return s

    def step(self, roll_sp, pitch_sp, throttle, dt):
        if self.crashed:
            return self.state
        ail, elev, rud = self.loop.update(self.state, roll_sp, pitch_sp, dt)
        self.cmd["ail"].set_double_value(ail)
        self.cmd["elev"].set_double_value(elev)
        self.cmd["rud"].set_double_value(rud)
        self.cmd["thr"].set_double_value(clamp(throttle, 0.0, 1.0))
        self.fdm.run()
        self.state = self.read()
        if self.state["agl"] <= 0.0 or not all(math.isfinite(v) for v in self.state.values()):
            self.crashed = True
            log(f"aircraft at {self.state.get('n'):.0f}, {self.state.get('e'):.0f} m hit the ground")
        return self.state


class Stream:
    def __init__(self, msg_id, period_ticks):
        self.id, self.default, self.period, self.next = msg_id, period_ticks, period_ticks, 0


class Link:
    """One vehicle's UDP link, the mirror of the bridge's connection: `udpout` sends to the
    address (and answers whoever replies), `udpin` listens and answers the last sender."""

    def __init__(self, spec):
        kind, host, port = spec.split(":")
        if host in ("0.0.0.0", ""):
            host = "127.0.0.1"
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        if kind == "udpout":
            self.sock.bind(("127.0.0.1", 0))
            self.peer = (host, int(port))
        elif kind == "udpin":
            self.sock.bind((host, int(port)))
            self.peer = None
        else:
            raise SystemExit(f"jsbsim_px4: {spec}: only udpin:/udpout: links are flown")
        self.spec = spec

    def send(self, data):
        if self.peer is not None and data:
            try:
                self.sock.sendto(data, self.peer)
            except OSError:
                pass  # nobody listening yet (ECONNREFUSED on loopback)

    def recv_all(self):
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                return out  # ICMP port unreachable from an earlier send
            if self.spec.startswith("udpin"):
                self.peer = addr
            out.append(data)


def mirror(connection):
    """The vehicle side of a bridge `connection` (Skein's Connection::mirror)."""
    kind, host, port = connection.split(":")
    if kind == "udpin":
        return f"udpout:{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{port}"
    if kind == "udpout":
        return f"udpin:{host}:{port}"
    raise SystemExit(f"jsbsim_px4: connection {connection}: only udp links are flown")


class Vehicle:
    """The PX4-like autopilot of one aircraft: modes, offboard rules, telemetry, commands."""

    def __init__(self, index, sysid, link, aircraft, cfg, rate_hz, mavlink):
        self.index, self.sysid, self.link, self.ac, self.cfg = index, sysid, link, aircraft, cfg
        self.rate_hz = rate_hz
        self.out = bytearray()
        self.mav = mavlink.MAVLink(self, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.m = mavlink
        self.tick_no = 0
        self.mode = "hold"
        self.armed = True
        self.last_setpoint = None  # sim time of the last SET_ATTITUDE_TARGET addressed here
        self.sp = None  # (roll, pitch, throttle) flown in OFFBOARD
        self.hold = None
        self.enter_hold(0.0)
        tele = max(1, round(rate_hz / cfg["telemetry_rate_hz"]))
        per = lambda hz: max(1, round(rate_hz / hz))
        self.streams = [
            Stream(HEARTBEAT, per(1.0)),
            Stream(SYS_STATUS, per(1.0)),
            Stream(SYSTEM_TIME, per(1.0)),
            Stream(EXTENDED_SYS_STATE, per(1.0)),
            Stream(HOME_POSITION, per(0.5)),
            Stream(GPS_RAW_INT, per(5.0)),
            Stream(VFR_HUD, per(10.0)),
            Stream(GLOBAL_POSITION_INT, tele),
            Stream(LOCAL_POSITION_NED, tele),
            Stream(ATTITUDE, tele),
            Stream(ATTITUDE_QUATERNION, tele),
        ]
        # Autopilots booted at different instants stream out of phase (as the SITL).
        for s in self.streams:
            s.next = index % tele if s.id != HEARTBEAT else 0
        self.unix0 = time.time()
        self.stats = dict(
            sysid=sysid,
            mass_kg=round(aircraft.mass_kg, 2),
            trimmed=aircraft.trimmed,
            setpoints=0,
            setpoints_offboard=0,
            nonfinite_setpoints=0,
            out_of_range_setpoints=0,
            offboard_entries=0,
            offboard_losses=0,
            offboard_denied=0,
            commands={},
        )
        self.min_agl = math.inf
        self.min_vt = math.inf
        self.min_vt_offboard = math.inf
        self.offboard_s = 0.0
        self.first_offboard = None
        self.thr_limit = [0, 0]  # setpoints flown after 30 s of OFFBOARD: at a limit, all
        self.track = [0.0, 0.0, 0.0, 0]  # Σ roll error², Σ pitch error², max |β|, samples
        self.max_roll = 0.0

    # pymavlink's MAVLink object writes frames here; they leave once per tick.
    def write(self, buf):
        self.out += buf

    def flush(self):
        if self.out:
            self.link.send(bytes(self.out))
            self.out = bytearray()

    def boot_ms(self, t):
        return int(round(t * 1000.0))

    # --- modes -------------------------------------------------------------------------
    def set_mode(self, t, mode, why):
        if mode == self.mode:
            return
        log(f"[{t:7.2f} s] vehicle {self.sysid}: {self.mode} -> {mode} ({why})")
        if mode == "offboard":
            self.stats["offboard_entries"] += 1
            if self.first_offboard is None:
                self.first_offboard = t
        self.mode = mode
        if mode in ("hold", "rtl", "mission"):
            self.enter_hold(t)

    def enter_hold(self, t):
        """PX4's hold (and RTL, and AUTO with the empty mission) as the SITL flies them: a
        clockwise circle at the entry altitude and airspeed (RTL: over home)."""
        s, ac = self.ac.state, self.ac
        speed = clamp(s["vt"], 40.0, 60.0)
        radius = self.cfg["loiter_radius_m"]
        if self.mode == "rtl":
            centre = (0.0, 0.0)
        else:
            # The circle passes through the aircraft, tangent to its track (clockwise: the
            # centre is to its right), so the hold is a gentle turn from where it is.
            course = math.atan2(s["ve"], s["vn"])
            centre = (s["n"] + radius * math.cos(course + math.pi / 2),
                      s["e"] + radius * math.sin(course + math.pi / 2))
        throttle0 = ac.trim_throttle if t == 0.0 else clamp(s["thr"], 0.3, 0.9)
        self.hold = Hold(centre, radius, s["up"], speed, ac.trim_pitch, throttle0)

    def offboard_ready(self, t):
        return self.last_setpoint is not None and t - self.last_setpoint < self.cfg["offboard_loss_s"]

    # --- one tick ----------------------------------------------------------------------
    def tick(self, t, dt, tick_no):
        if self.mode == "offboard" and not self.offboard_ready(t):
            self.stats["offboard_losses"] += 1
            self.set_mode(t, "hold", "offboard setpoints lost (COM_OF_LOSS_T)")
        s = self.ac.state
        if self.mode == "offboard" and self.sp is not None:
            roll, pitch, thr = self.sp
            self.offboard_s += dt
            self.min_vt_offboard = min(self.min_vt_offboard, s["vt"])
            if t - self.first_offboard >= 30.0:
                self.thr_limit[1] += 1
                self.thr_limit[0] += thr <= 0.0 or thr >= 1.0
            tr = self.track
            tr[0] += (roll - s["phi"]) ** 2
            tr[1] += (pitch - s["theta"]) ** 2
            tr[2] = max(tr[2], abs(s["beta"]))
            tr[3] += 1
        else:
            roll, pitch, thr = self.hold.update(s, dt)
        if not self.armed:
            thr = 0.0
        s = self.ac.step(roll, pitch, thr, dt)
        self.min_agl = min(self.min_agl, s["agl"])
        self.min_vt = min(self.min_vt, s["vt"])
        self.max_roll = max(self.max_roll, abs(s["phi"]))
        for st in self.streams:
            if st.period and tick_no >= st.next:
                st.next += st.period
                if st.next <= tick_no:
                    st.next = tick_no + st.period
                self.send_message(st.id, t)
        self.flush()

    # --- telemetry -----------------------------------------------------------------------
    def send_message(self, msg_id, t):
        m, mav, s = self.m, self.mav, self.ac.state
        ms = self.boot_ms(t) & 0xFFFFFFFF
        if msg_id == HEARTBEAT:
            base = 1 | 16 | (128 if self.armed else 0) | 8 | (0 if self.mode == "offboard" else 4)
            mav.heartbeat_send(m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_PX4, base,
                               MODE_WORD[self.mode], m.MAV_STATE_ACTIVE)
        elif msg_id == LOCAL_POSITION_NED:
            mav.local_position_ned_send(ms, s["n"], s["e"], -s["up"], s["vn"], s["ve"], s["vd"])
        elif msg_id == GLOBAL_POSITION_INT:
            lat, lon = self.ac.origin.to_geodetic(s["n"], s["e"])
            hdg = int(round(math.degrees(math.atan2(s["ve"], s["vn"])) % 360.0 * 100)) % 36000
            mav.global_position_int_send(
                ms, int(round(lat * 1e7)), int(round(lon * 1e7)),
                int(round((self.ac.origin.alt + s["up"]) * 1000)), int(round(s["up"] * 1000)),
                int(round(s["vn"] * 100)), int(round(s["ve"] * 100)), int(round(s["vd"] * 100)), hdg)
        elif msg_id == ATTITUDE:
            mav.attitude_send(ms, s["phi"], s["theta"], s["psi"], s["p"], s["q"], s["r"])
        elif msg_id == ATTITUDE_QUATERNION:
            q = quaternion_from_euler(s["phi"], s["theta"], s["psi"])
            mav.attitude_quaternion_send(ms, q[0], q[1], q[2], q[3], s["p"], s["q"], s["r"], [0.0] * 4)
        elif msg_id == SYSTEM_TIME:
            mav.system_time_send(int((self.unix0 + t) * 1e6), ms)
        elif msg_id == SYS_STATUS:
            mav.sys_status_send(0, 0, 0, 0, 12600, -1, 100, 0, 0, 0, 0, 0, 0)
        elif msg_id == EXTENDED_SYS_STATE:
            mav.extended_sys_state_send(m.MAV_VTOL_STATE_UNDEFINED, m.MAV_LANDED_STATE_IN_AIR)
        elif msg_id == VFR_HUD:
            mav.vfr_hud_send(s["vt"], math.hypot(s["vn"], s["ve"]), int(round(math.degrees(s["psi"]))) % 360,
                             int(round(s["thr"] * 100)), self.ac.origin.alt + s["up"], s["vup"])
        elif msg_id == GPS_RAW_INT:
            lat, lon = self.ac.origin.to_geodetic(s["n"], s["e"])
            cog = int(round(math.degrees(math.atan2(s["ve"], s["vn"])) % 360.0 * 100)) % 36000
            mav.gps_raw_int_send(int(t * 1e6), m.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
                                 int(round(lon * 1e7)), int(round((self.ac.origin.alt + s["up"]) * 1000)),
                                 100, 150, int(min(round(math.hypot(s["vn"], s["ve"]) * 100), 65534)), cog, 12)
        elif msg_id == HOME_POSITION:
            lat, lon = self.ac.origin.to_geodetic(0.0, 0.0)
            mav.home_position_send(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                   int(round(self.ac.origin.alt * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                   0.0, 0.0, 0.0, int(t * 1e6))
        elif msg_id == GPS_GLOBAL_ORIGIN:
            # The local frame's origin, as PX4 answers MAV_CMD_REQUEST_MESSAGE for it.
            lat, lon = self.ac.origin.to_geodetic(0.0, 0.0)
            mav.gps_global_origin_send(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                       int(round(self.ac.origin.alt * 1000)), int(t * 1e6))
        elif msg_id == AUTOPILOT_VERSION:
            caps = m.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | m.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            mav.autopilot_version_send(caps, 0x0001_0000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                       0x4A53_4253_0000_0000 | self.sysid)
        else:
            return False
        return True

    # --- input ---------------------------------------------------------------------------
    def addressed(self, ts, tc):
        return ts in (0, self.sysid) and tc in (0, 1)

    def handle(self, msg, t):
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            self.setpoint(msg, t)
        elif kind == "COMMAND_LONG":
            self.command(msg, t, [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5,
                                  msg.param6, msg.param7])
        elif kind == "COMMAND_INT":
            self.command(msg, t, [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x),
                                  float(msg.y), msg.z])
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self.mav.timesync_send(int(t * 1e9), msg.ts1)
        elif kind == "PING" and msg.target_system == 0:
            self.mav.ping_send(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
        elif kind in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ") and self.addressed(
            msg.target_system, msg.target_component
        ):
            params = [("COM_OF_LOSS_T", self.cfg["offboard_loss_s"]),
                      ("NAV_LOITER_RAD", self.cfg["loiter_radius_m"]),
                      ("FW_R_LIM", math.degrees(self.cfg["max_bank_rad"])),
                      ("FW_P_LIM_MAX", math.degrees(self.cfg["max_pitch_rad"])),
                      ("FW_P_LIM_MIN", -math.degrees(self.cfg["max_pitch_rad"]))]
            for k, (name, value) in enumerate(params):
                wanted = kind == "PARAM_REQUEST_LIST" or msg.param_index == k or (
                    msg.param_index < 0 and msg.param_id == name)
                if wanted:
                    self.mav.param_value_send(name.encode(), value, self.m.MAV_PARAM_TYPE_REAL32, len(params), k)
        elif kind == "MISSION_REQUEST_LIST" and self.addressed(msg.target_system, msg.target_component):
            self.mav.mission_count_send(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)

    def setpoint(self, msg, t):
        if not self.addressed(msg.target_system, msg.target_component):
            return
        st = self.stats
        st["setpoints"] += 1
        # PX4 notes the setpoint in any mode (it makes OFFBOARD available).
        self.last_setpoint = t
        mask = msg.type_mask
        euler = None
        if not mask & ATTITUDE_IGNORE:
            euler = euler_from_quaternion([float(c) for c in msg.q])
            if euler is None:
                st["nonfinite_setpoints"] += 1
                return
        thrust = None
        if not mask & THROTTLE_IGNORE:
            thrust = float(msg.thrust_body[0]) if mask & THRUST_BODY_SET else float(msg.thrust)
            if not math.isfinite(thrust):
                st["nonfinite_setpoints"] += 1
                thrust = None
        bank, pitch_lim = self.cfg["max_bank_rad"], self.cfg["max_pitch_rad"]
        if (euler is not None and (abs(euler[0]) > bank + math.radians(3.0)
                                   or abs(euler[1]) > pitch_lim + math.radians(0.5))) or (
            thrust is not None and not 0.0 <= thrust <= 1.0
        ):
            st["out_of_range_setpoints"] += 1
        if self.mode != "offboard":
            return
        st["setpoints_offboard"] += 1
        roll, pitch, thr = self.sp if self.sp is not None else (0.0, self.ac.trim_pitch, self.ac.trim_throttle)
        if euler is not None:
            roll = clamp(euler[0], -bank, bank)
            pitch = clamp(euler[1], -pitch_lim, pitch_lim)
        if thrust is not None:
            thr = clamp(thrust, 0.0, 1.0)
        self.sp = (roll, pitch, thr)

    def command(self, msg, t, p):
        if not self.addressed(msg.target_system, msg.target_component):
            return
        cmd = msg.command
        counts = self.stats["commands"]
        counts[str(cmd)] = counts.get(str(cmd), 0) + 1
        result = UNSUPPORTED
        if cmd == CMD_DO_SET_MODE:
            result = self.command_set_mode(t, p)
        elif cmd == CMD_ARM:
            self.armed = math.isfinite(p[0]) and int(p[0]) == 1
            result = ACCEPTED
        elif cmd == CMD_SET_INTERVAL:
            result = self.set_interval(p[0], p[1])
        elif cmd == CMD_REQUEST_MESSAGE:
            ok = math.isfinite(p[0]) and p[0] >= 0 and self.send_message(int(p[0]), t)
            result = ACCEPTED if ok else DENIED
        elif cmd == CMD_REQUEST_CAPABILITIES:
            self.send_message(AUTOPILOT_VERSION, t)
            result = ACCEPTED
        self.mav.command_ack_send(cmd, result, 0, 0, msg.get_srcSystem() & 0xFF, msg.get_srcComponent())

    def command_set_mode(self, t, p):
        if not all(math.isfinite(x) for x in p[:3]) or int(p[0]) & 1 == 0:
            return UNSUPPORTED
        main, sub = int(p[1]), int(p[2])
        if main == PX4_MAIN_OFFBOARD:
            if not self.offboard_ready(t):
                self.stats["offboard_denied"] += 1
                return DENIED
            self.sp = None
            self.set_mode(t, "offboard", "commanded")
        elif main == PX4_MAIN_AUTO and sub == PX4_SUB_LOITER:
            self.set_mode(t, "hold", "commanded")
        elif main == PX4_MAIN_AUTO and sub == PX4_SUB_RTL:
            self.set_mode(t, "rtl", "commanded")
        elif main == PX4_MAIN_AUTO and sub == PX4_SUB_MISSION:
            self.set_mode(t, "mission", "commanded")
        else:
            return UNSUPPORTED
        return ACCEPTED

    def set_interval(self, msg_id, interval_us):
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)) or msg_id < 0:
            return DENIED
        stream = next((s for s in self.streams if s.id == int(msg_id)), None)
        if stream is None:
            return DENIED
        if interval_us < -0.5:
            stream.period = 0
        elif interval_us < 0.5:
            stream.period = stream.default
        elif interval_us < 1000:
            return DENIED
        else:
            stream.period = max(1, round(interval_us * 1e-6 * self.rate_hz))
        stream.next = self.tick_no
        return ACCEPTED

    def summary(self):
        st = dict(self.stats)
        tr = self.track
        s = self.ac.state
        st.update(
            kind="vehicle",
            final_mode=self.mode,
            crashed=self.ac.crashed,
            time_offboard_s=round(self.offboard_s, 2),
            first_offboard_s=None if self.first_offboard is None else round(self.first_offboard, 2),
            min_agl_m=round(self.min_agl, 2),
            min_airspeed_mps=round(self.min_vt, 2),
            min_airspeed_offboard_mps=None if math.isinf(self.min_vt_offboard) else round(self.min_vt_offboard, 2),
            throttle_at_limit_after_30s=None if self.thr_limit[1] == 0 else round(self.thr_limit[0] / self.thr_limit[1], 4),
            roll_tracking_rms_deg=None if tr[3] == 0 else round(math.degrees(math.sqrt(tr[0] / tr[3])), 3),
            pitch_tracking_rms_deg=None if tr[3] == 0 else round(math.degrees(math.sqrt(tr[1] / tr[3])), 3),
            max_sideslip_offboard_deg=round(math.degrees(tr[2]), 3),
            max_roll_deg=round(math.degrees(self.max_roll), 2),
            final_pos_neu_m=[round(s["n"], 1), round(s["e"], 1), round(s["up"], 1)],
            final_airspeed_mps=round(s["vt"], 2),
        )
        return st


def load_scenario(path):
    if tomllib is None:
        raise SystemExit("jsbsim_px4: reading the scenario needs Python 3.11 (tomllib)")
    with open(path, "rb") as f:
        sc = tomllib.load(f)
    limits = sc.get("limits", {})
    sitl = sc.get("sitl", {})
    cfg = dict(
        max_bank_rad=math.radians(limits.get("max_bank_deg", 35.0)),
        max_pitch_rad=math.radians(limits.get("max_pitch_deg", 15.0)),
        offboard_loss_s=float(sitl.get("offboard_loss_s", 1.0)),
        telemetry_rate_hz=float(sitl.get("telemetry_rate_hz", 50.0)),
        loiter_radius_m=600.0,
    )
    vehicles = []
    for k, v in enumerate(sc["vehicle"]):
        sysid = int(v.get("sysid", k + 1))
        conn = v.get("sitl_connection") or mirror(v.get("connection", f"udpin:0.0.0.0:{14539 + sysid}"))
        vehicles.append(dict(sysid=sysid, link=conn, pos=v["pos_m"], vel=v["vel_mps"]))
    return cfg, vehicles


def separations(vehicles):
    out = {}
    for a in range(len(vehicles)):
        for b in range(a + 1, len(vehicles)):
            sa, sb = vehicles[a].ac.state, vehicles[b].ac.state
            out[(a, b)] = math.sqrt((sa["n"] - sb["n"]) ** 2 + (sa["e"] - sb["e"]) ** 2 + (sa["up"] - sb["up"]) ** 2)
    return out


def fly(args):
    from pymavlink.dialects.v20 import common as mavlink

    cfg, specs = load_scenario(args.scenario)
    cfg["loiter_radius_m"] = args.loiter_radius
    origin = GeoOrigin(alt_m=args.origin_alt)
    dt = 1.0 / args.rate
    vehicles = []
    for k, v in enumerate(specs):
        ac = Aircraft(origin, v["pos"], v["vel"], dt)
        veh = Vehicle(k, v["sysid"], Link(v["link"]), ac, cfg, args.rate, mavlink)
        veh.tick_no = 0
        vehicles.append(veh)
        log(f"vehicle {v['sysid']} on {v['link']}: {ac.mass_kg:.1f} kg, trimmed {ac.trimmed}, "
            f"throttle {ac.trim_throttle:.3f}, pitch {math.degrees(ac.trim_pitch):.2f} deg")

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    if args.stop_on_eof:
        def watch():
            try:
                while sys.stdin.buffer.read(4096):
                    pass
            except OSError:
                pass
            stop.set()
        threading.Thread(target=watch, daemon=True).start()

    logf = open(args.log, "w") if args.log else None
    if logf:
        cols = ["t"]
        for v in vehicles:
            cols += [f"{c}{v.sysid}" for c in ("mode", "n", "e", "up", "vt", "phi", "theta", "psi",
                                               "roll_sp", "pitch_sp", "thr_sp", "thr", "alpha", "beta")]
        logf.write(",".join(cols) + "\n")
    socks = {v.link.sock.fileno(): v for v in vehicles}
    min_sep = {pair: math.inf for pair in separations(vehicles)}
    min_sep_all_offboard = math.inf
    t0 = time.monotonic()
    tick = 0
    overruns = 0
    late_ticks = 0
    max_tick = int(args.duration * args.rate) if args.duration else None
    while not stop.is_set() and (max_tick is None or tick < max_tick):
        # Input first, at the sim time of the coming tick.
        t = tick * dt
        for v in vehicles:
            v.tick_no = tick
            for data in v.link.recv_all():
                for msg in v.mav.parse_buffer(data) or []:
                    if msg.get_type() != "BAD_DATA":
                        v.handle(msg, t)
            v.flush()
        for v in vehicles:
            v.tick(t, dt, tick)
        seps = separations(vehicles)
        all_offboard = all(v.mode == "offboard" for v in vehicles)
        for pair, d in seps.items():
            min_sep[pair] = min(min_sep[pair], d)
            if all_offboard:
                min_sep_all_offboard = min(min_sep_all_offboard, d)
        if logf and tick % max(1, round(args.rate / 10)) == 0:
            row = [f"{t:.3f}"]
            for v in vehicles:
                s = v.ac.state
                sp = v.sp if (v.mode == "offboard" and v.sp) else (math.nan, math.nan, math.nan)
                row += [v.mode] + [f"{x:.4f}" for x in (s["n"], s["e"], s["up"], s["vt"], s["phi"], s["theta"],
                                                         s["psi"], sp[0], sp[1], sp[2], s["thr"], s["alpha"],
                                                         s["beta"])]
            logf.write(",".join(row) + "\n")
        tick += 1
        # Real time: the next tick is due at t0 + tick·dt; wait for input until then.
        due = t0 + tick * dt
        now = time.monotonic()
        if now > due + 0.25:
            overruns += 1
            t0 += now - due  # fell far behind (a stalled host): slip rather than rush
            continue
        if now > due + dt:
            late_ticks += 1
        while now < due:
            ready, _, _ = select.select(list(socks), [], [], due - now)
            for fd in ready:
                v = socks[fd]
                for data in v.link.recv_all():
                    for msg in v.mav.parse_buffer(data) or []:
                        if msg.get_type() != "BAD_DATA":
                            v.handle(msg, tick * dt)
                v.flush()
            now = time.monotonic()
    wall = time.monotonic() - t0
    if logf:
        logf.close()
    for v in vehicles:
        print(json.dumps(v.summary()), flush=True)
    pairs = {f"{vehicles[a].sysid}-{vehicles[b].sysid}": round(d, 2) for (a, b), d in min_sep.items()}
    print(json.dumps(dict(
        kind="fleet",
        sim_s=round(tick * dt, 2),
        wall_s=round(wall, 2),
        rate_hz=args.rate,
        overruns=overruns,
        late_ticks=late_ticks,
        min_separation_m=round(min(min_sep.values()), 2),
        min_separation_all_offboard_m=None if math.isinf(min_sep_all_offboard) else round(min_sep_all_offboard, 2),
        pair_min_separation_m=pairs,
    )), flush=True)


def selftest(args):
    """Offline (no network, as fast as it goes): trim at 50 m/s, then step the attitude
    loop through roll and pitch setpoints, and fly the hold; prints what it measured."""
    origin = GeoOrigin()
    dt = 1.0 / args.rate
    ac = Aircraft(origin, [0.0, 0.0, 300.0], [0.0, args.speed, 0.0], dt)
    print(json.dumps(dict(mass_kg=ac.mass_kg, trimmed=ac.trimmed, throttle=ac.trim_throttle,
                          pitch_deg=math.degrees(ac.trim_pitch), trim=ac.loop.trim)))
    t = 0.0
    thr = ac.trim_throttle
    plan = [(0, 0.0, ac.trim_pitch), (5, math.radians(30), ac.trim_pitch + math.radians(1.5)),
            (15, math.radians(-30), ac.trim_pitch + math.radians(1.5)), (25, 0.0, ac.trim_pitch),
            (32, 0.0, ac.trim_pitch + math.radians(5)), (38, 0.0, ac.trim_pitch - math.radians(3)),
            (44, math.radians(35), math.radians(4)), (56, 0.0, ac.trim_pitch)]
    k = 0
    rows = []
    while t < 62:
        while k + 1 < len(plan) and t >= plan[k + 1][0]:
            k += 1
        _, r, p = plan[k]
        s = ac.step(r, p, thr, dt)
        t += dt
        rows.append((t, r, p, s["phi"], s["theta"], s["beta"], s["vt"], s["up"], s["p"], s["q"]))
    for k, (start, r, p) in enumerate(plan):
        end = plan[k + 1][0] if k + 1 < len(plan) else 62
        seg = [x for x in rows if start <= x[0] < end]
        if not seg:
            continue
        # time to 90 % of a roll step, overshoot, and the error over the last second
        r0 = seg[0][3]
        reach = next((x[0] - start for x in seg if abs(x[3] - r0) >= 0.9 * abs(r - r0)), None) if abs(r - r0) > 0.05 else None
        over = max((abs(x[3]) - abs(r)) for x in seg) if abs(r) > 0.05 else 0.0
        last = [x for x in seg if x[0] > end - 1]
        print(json.dumps(dict(
            at_s=start, roll_sp_deg=round(math.degrees(r), 1), pitch_sp_deg=round(math.degrees(p), 2),
            roll_t90_s=None if reach is None else round(reach, 2),
            roll_overshoot_deg=round(math.degrees(over), 2),
            roll_err_deg=round(math.degrees(sum(x[3] - r for x in last) / len(last)), 2),
            pitch_err_deg=round(math.degrees(sum(x[4] - p for x in last) / len(last)), 2),
            max_beta_deg=round(math.degrees(max(abs(x[5]) for x in seg)), 2),
            vt=round(last[-1][6], 1), up=round(last[-1][7], 1))))
    # The hold from here: 60 s of orbit.
    s = ac.state
    course = math.atan2(s["ve"], s["vn"])
    R = args.loiter_radius
    centre = (s["n"] + R * math.cos(course + math.pi / 2), s["e"] + R * math.sin(course + math.pi / 2))
    hold = Hold(centre, R, 300.0, args.speed, ac.trim_pitch, ac.trim_throttle)
    dist, alt, spd = [], [], []
    t = 0.0
    while t < 90:
        r, p, th = hold.update(ac.state, dt)
        s = ac.step(r, p, th, dt)
        t += dt
        if t > 30:
            dist.append(math.hypot(s["n"] - centre[0], s["e"] - centre[1]))
            alt.append(s["up"])
            spd.append(s["vt"])
    print(json.dumps(dict(hold_radius_m=[round(min(dist), 1), round(max(dist), 1)],
                          hold_alt_m=[round(min(alt), 1), round(max(alt), 1)],
                          hold_speed_mps=[round(min(spd), 1), round(max(spd), 1)])))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?")
    ap.add_argument("--duration", type=float, default=None, help="stop after S seconds (default: run on)")
    ap.add_argument("--rate", type=float, default=150.0, help="JSBSim steps per second (default 150)")
    ap.add_argument("--origin-alt", type=float, default=0.0, help="altitude AMSL of home, m (default 0)")
    ap.add_argument("--loiter-radius", type=float, default=600.0, help="hold orbit radius, m (default 600)")
    ap.add_argument("--log", help="write a 10 Hz CSV of every aircraft's state and setpoint")
    ap.add_argument("--stop-on-eof", action="store_true", help="stop at EOF on stdin")
    ap.add_argument("--selftest", action="store_true", help="fly the attitude loop offline and report")
    ap.add_argument("--speed", type=float, default=50.0, help="--selftest's trim airspeed, m/s (default 50)")
    args = ap.parse_args()
    if args.selftest:
        return selftest(args)
    if not args.scenario:
        ap.error("a scenario file is needed (or --selftest)")
    fly(args)


if __name__ == "__main__":
    main()
