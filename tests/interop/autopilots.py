"""A ground station for real autopilot SITL fleets (PX4 SIH, ArduPlane), for
tests/interop_autopilots.rs: it starts the instances, takes them off the way their own
developers do (PX4: NAV_TAKEOFF while disarmed, then arm; ArduPlane: TAKEOFF mode, then
arm), says when every aircraft is climbing out above a height, and then watches them on its
own link while Skein flies them on another, until its stdin closes (or --watch-s passes).
Then it prints one JSON line per aircraft and one for the fleet, and stops the instances.

Loopback only. Every wait is bounded; a failure prints `FAIL: why` and exits 1.

PX4 (etc/init.d-posix/px4-rc.mavlink): instance i's GCS link listens on UDP 18570+i (this
script), its offboard link on 14580+i sends to 14540+i (Skein). MAV_SYS_ID is i+1.
ArduPlane: instance i's SERIAL0 is TCP 5760+10i (this script), SERIAL1 5762+10i (Skein).
"""
import argparse
import struct
import json
import math
import os
import select
import signal
import subprocess
import sys
import time

from pymavlink import mavutil

# PX4's custom_mode: main mode in byte 2, sub mode in byte 3 (px4_custom_mode.h).
PX4_MAIN = {1: "manual", 2: "altctl", 3: "posctl", 4: "auto", 5: "acro", 6: "offboard", 7: "stabilized"}
PX4_AUTO = {1: "ready", 2: "takeoff", 3: "loiter", 4: "mission", 5: "rtl", 6: "land", 8: "follow", 9: "precland"}
# ArduPlane's modes (ArduPlane/mode.h).
ARDU = {16: "initialising", 0: "manual", 1: "circle", 2: "stabilize", 5: "fbwa", 6: "fbwb", 10: "auto", 11: "rtl", 12: "loiter",
        13: "takeoff", 15: "guided", 17: "qstabilize"}
EARTH_RADIUS_M = 6378137.0


def fail(why):
    print("FAIL:", why, flush=True)
    sys.exit(1)


def mode_name(autopilot, custom_mode):
    if autopilot == "px4":
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        name = PX4_MAIN.get(main, f"main{main}")
        return f"auto.{PX4_AUTO.get(sub, sub)}" if main == 4 else name
    return ARDU.get(custom_mode, f"mode{custom_mode}")


class Aircraft:
    def __init__(self, args, index):
        self.args = args
        self.index = index
        self.instance = args.first_instance + index
        self.sysid = self.instance + 1 if args.autopilot == "px4" else index + 1
        self.work = os.path.join(args.work, str(self.instance))
        os.makedirs(self.work, exist_ok=True)
        self.proc = None
        self.link = None
        self.mode = None
        self.armed = False
        self.rel_alt_m = None
        self.pos = None  # (lat_deg, lon_deg, alt_m)
        self.airspeed_mps = None
        self.modes_seen = []
        self.summary = {"kind": "vehicle", "sysid": self.sysid, "min_rel_alt_m": math.inf, "min_airspeed_mps": math.inf,
                        "rudder_samples": 0, "rudder_at_limit": 0, "max_abs_roll_deg": 0.0, "watched_s": 0.0,
                        "time_commanded_s": 0.0, "roll_samples_after_30s": 0, "roll_at_limit_after_30s": 0}

    def home(self):
        """This instance's home: the shared --home, moved by its --home-offsets-m."""
        lat, lon, alt, hdg = self.args.home
        if self.args.home_offsets_m:
            n, e, u = self.args.home_offsets_m[self.index]
            lat, lon = geodetic(self.args.home, n, e)
            alt += u
        return lat, lon, alt, hdg

    def start(self):
        a = self.args
        log = open(os.path.join(self.work, "out.log"), "w")
        lat, lon, alt, hdg = self.home()
        if a.autopilot == "px4":
            etc = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(a.bin))), "etc")
            env = dict(os.environ, PX4_SYS_AUTOSTART="10041", PX4_SIMULATOR="sihsim", PX4_SIM_MODEL="sihsim_airplane",
                       PX4_HOME_LAT=str(lat), PX4_HOME_LON=str(lon), PX4_HOME_ALT=str(alt))
            cmd = [a.bin, "-i", str(self.instance), "-d", etc]
        else:
            parm = os.path.join(self.work, "vehicle.parm")
            with open(parm, "w") as f:
                f.write(f"SYSID_THISMAV {self.sysid}\nTKOFF_ALT {a.takeoff_alt_m}\n")
            defaults = os.path.join(os.path.dirname(os.path.abspath(a.bin)), "plane.parm") + "," + parm
            env = dict(os.environ)
            cmd = [a.bin, "--model", "plane", "--speedup", str(a.speedup), "-I", str(self.instance),
                   "--home", f"{lat},{lon},{alt},{hdg}", "--defaults", defaults, "--serial0", "tcp:0"]
        # Its own process group, so that stopping it stops whatever it starts.
        self.proc = subprocess.Popen(cmd, cwd=self.work, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    def connect(self, deadline):
        a = self.args
        while time.time() < deadline:
            if self.proc.poll() is not None:
                fail(f"instance {self.instance} exited with {self.proc.returncode} (see {self.work}/out.log)")
            try:
                if a.autopilot == "px4":
                    url = f"udpout:127.0.0.1:{18570 + self.instance}"
                else:
                    url = f"tcp:127.0.0.1:{5760 + 10 * self.instance}"
                self.link = mavutil.mavlink_connection(url, source_system=245, source_component=190)
                break
            except OSError:
                time.sleep(0.5)
        else:
            fail(f"could not connect to instance {self.instance}")
        while time.time() < deadline:
            self.link.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = self.link.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if hb is not None and hb.get_srcSystem() == self.sysid:
                self.on_message(hb)
                return
        fail(f"no HEARTBEAT from instance {self.instance} (sysid {self.sysid})")

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.link.mav.command_long_send(self.sysid, 1, cmd, 0, *p)

    def set_param(self, name, value, kind=mavutil.mavlink.MAV_PARAM_TYPE_REAL32):
        self.link.mav.param_set_send(self.sysid, 1, name.encode(), float(value), kind)

    def request_streams(self):
        if self.args.autopilot == "ardu_plane":
            for msg_id, hz in ((33, 10), (74, 10), (36, 10), (30, 10)):  # GLOBAL_POSITION_INT, VFR_HUD, SERVO, ATTITUDE
                self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def on_message(self, m):
        kind = m.get_type()
        if m.get_srcSystem() != self.sysid:
            return
        if kind == "HEARTBEAT" and m.type != mavutil.mavlink.MAV_TYPE_GCS:
            self.armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            name = mode_name("px4" if self.args.autopilot == "px4" else "ardu", m.custom_mode)
            if name != self.mode:
                self.mode = name
                self.modes_seen.append(name)
                if MARK[0] is not None and "mode_after_mark" not in self.summary:
                    self.summary["mode_after_mark"] = name
                    self.summary["s_to_mode_after_mark"] = round(time.time() - MARK[0], 3)
        elif kind == "GLOBAL_POSITION_INT":
            self.rel_alt_m = m.relative_alt / 1000.0
            self.pos = (m.lat * 1e-7, m.lon * 1e-7, m.alt / 1000.0)
            self.vel_neu_mps = (m.vx / 100.0, m.vy / 100.0, -m.vz / 100.0)
        elif kind == "VFR_HUD":
            self.airspeed_mps = m.airspeed
        elif kind == "SERVO_OUTPUT_RAW" and self.args.autopilot == "ardu_plane":
            self.summary["rudder_samples"] += 1
            # SERVO4 (rudder) at ArduPilot's default SERVOn_MIN/MAX, 1100..1900 µs (plane.parm
            # does not set them); the real rudder check saw 1900 µs at its stop.
            if m.servo4_raw <= 1105 or m.servo4_raw >= 1895:
                self.summary["rudder_at_limit"] += 1
        elif kind == "ATTITUDE" and commanded(self.args.autopilot, self.mode):
            roll_deg = abs(math.degrees(m.roll))
            self.summary["max_abs_roll_deg"] = max(self.summary["max_abs_roll_deg"], roll_deg)
            if self.summary["time_commanded_s"] > 30.0:
                # At the bank Skein limits its setpoints to, less 2° of tracking error.
                self.summary["roll_samples_after_30s"] += 1
                if roll_deg >= self.args.bank_limit_deg - 2.0:
                    self.summary["roll_at_limit_after_30s"] += 1

    def pump(self):
        while True:
            m = self.link.recv_match(blocking=False)
            if m is None:
                return
            self.on_message(m)

    def stop(self):
        if self.proc and self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(timeout=5)
            except (subprocess.TimeoutExpired, ProcessLookupError):
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait()


def commanded(autopilot, mode):
    return mode == ("offboard" if autopilot == "px4" else "guided")


def take_off(fleet, args):
    """Each aircraft in turn, `stagger_s` apart so that they climb out spaced along the
    runway heading: PX4 gets NAV_TAKEOFF while disarmed and then arm (arming first left
    the SIH airplane rolling on the ground); ArduPlane gets TAKEOFF mode and then arm,
    repeated until its EKF lets it arm."""
    deadline = time.time() + args.timeout_s
    for k, ac in enumerate(fleet):
        ac.request_streams()
        if args.autopilot == "px4":
            ac.set_param("MIS_TAKEOFF_ALT", args.takeoff_alt_m)
        t_next = time.time()
        while not ac.armed:
            if time.time() > deadline:
                fail(f"instance {ac.instance} did not arm within {args.timeout_s} s (mode {ac.mode})")
            if time.time() >= t_next:
                if args.autopilot == "px4":
                    ac.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, math.nan)
                else:
                    ac.link.set_mode(ac.link.mode_mapping()["TAKEOFF"])
                ac.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                t_next = time.time() + 2.0
            heartbeat_all(fleet)
            for other in fleet:
                other.pump()
            time.sleep(0.05)
        print(json.dumps({"kind": "armed", "sysid": ac.sysid, "t_s": round(time.time() - START, 1)}), flush=True)
        spaced = time.time() + (args.stagger_s if k + 1 < len(fleet) else 0.0)
        while time.time() < spaced:
            heartbeat_all(fleet)
            for other in fleet:
                other.pump()
            time.sleep(0.05)
    while True:
        if time.time() > deadline:
            fail("not all aircraft climbed above " + f"{args.ready_alt_m} m: " +
                 str([(a.sysid, a.rel_alt_m, a.mode) for a in fleet]))
        heartbeat_all(fleet)
        for ac in fleet:
            ac.pump()
        if all(a.rel_alt_m is not None and a.rel_alt_m > args.ready_alt_m for a in fleet):
            return
        time.sleep(0.05)


LAST_HEARTBEAT = [0.0]
MARK = [None]


def read_int32_param(ac, name, timeout_s=5.0):
    """A PX4 INT32 parameter read over the ground station's own link (its bits travel in
    PARAM_VALUE's float, as `mavlink_parameters.cpp` sends them)."""
    deadline = time.time() + timeout_s
    next_ask = 0.0
    while time.time() < deadline:
        if time.time() >= next_ask:
            ac.link.mav.param_request_read_send(ac.sysid, 1, name.encode(), -1)
            next_ask = time.time() + 1.0
        m = ac.link.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        if m is not None and m.get_srcSystem() == ac.sysid and m.param_id == name:
            return struct.unpack("<i", struct.pack("<f", m.param_value))[0]
    return None


def heartbeat_all(fleet):
    """A ground station's 1 Hz HEARTBEAT, as QGroundControl sends (PX4 forwards it onto the
    offboard link)."""
    if time.time() - LAST_HEARTBEAT[0] >= 1.0:
        LAST_HEARTBEAT[0] = time.time()
        for ac in fleet:
            ac.link.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def geodetic(ref, n, e):
    """Latitude and longitude `n`, `e` metres from `ref` on a flat earth."""
    lat = ref[0] + math.degrees(n / EARTH_RADIUS_M)
    lon = ref[1] + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(ref[0]))))
    return lat, lon


def local_m(ref, pos):
    """North, east, up of `pos` from `ref` (lat, lon, alt) on a flat earth, m."""
    n = math.radians(pos[0] - ref[0]) * EARTH_RADIUS_M
    e = math.radians(pos[1] - ref[1]) * EARTH_RADIUS_M * math.cos(math.radians(ref[0]))
    return (n, e, pos[2] - ref[2])


def watch(fleet, args):
    """Until stdin closes or --watch-s passes: the modes, heights, airspeeds, rudder and
    the fleet's closest approach while any aircraft is commanded by Skein."""
    fleet_summary = {"kind": "fleet", "min_separation_m": math.inf, "min_separation_pair": None,
                     "formation_snapshot": None}
    ref = (args.home[0], args.home[1], args.home[2])
    t_end = time.time() + args.watch_s
    last = time.time()
    stdin_open = True
    while time.time() < t_end and stdin_open:
        if select.select([sys.stdin], [], [], 0.0)[0]:
            line = sys.stdin.readline()
            if line == "":
                stdin_open = False
            elif line.strip() == "mark" and MARK[0] is None:
                # The test killed Skein now: what each aircraft does next is timed from here.
                MARK[0] = time.time()
        heartbeat_all(fleet)
        for ac in fleet:
            ac.pump()
        now = time.time()
        dt = now - last
        last = now
        for ac in fleet:
            s = ac.summary
            s["watched_s"] += dt
            if ac.rel_alt_m is not None:
                s["min_rel_alt_m"] = min(s["min_rel_alt_m"], ac.rel_alt_m)
            if commanded(args.autopilot, ac.mode):
                s["time_commanded_s"] += dt
                if ac.airspeed_mps is not None:
                    s["min_airspeed_mps"] = min(s["min_airspeed_mps"], ac.airspeed_mps)
        # The fleet as it last flew with every aircraft under Skein: positions from their
        # own GLOBAL_POSITION_INT, in the frame of the shared --home.
        if all(commanded(args.autopilot, a.mode) and a.pos for a in fleet):
            fleet_summary["formation_snapshot"] = [{"sysid": a.sysid, "pos_neu_m": local_m(ref, a.pos)}
                                                   for a in fleet]
        if any(commanded(args.autopilot, a.mode) for a in fleet):
            for i, a in enumerate(fleet):
                for b in fleet[i + 1:]:
                    if a.pos and b.pos:
                        pa, pb = local_m(ref, a.pos), local_m(ref, b.pos)
                        d = math.dist(pa, pb)
                        if d < fleet_summary["min_separation_m"]:
                            fleet_summary["min_separation_m"] = d
                            fleet_summary["min_separation_pair"] = [a.sysid, b.sysid]
        time.sleep(0.01)
    return fleet_summary


def main():
    global START
    p = argparse.ArgumentParser()
    p.add_argument("--autopilot", choices=["px4", "ardu_plane"], required=True)
    p.add_argument("--bin", required=True)
    p.add_argument("--count", type=int, default=4)
    p.add_argument("--first-instance", type=int, default=0)
    p.add_argument("--work", required=True)
    p.add_argument("--home", default="47.397742,8.545594,488.0,0.0",
                   type=lambda s: tuple(float(x) for x in s.split(",")))
    p.add_argument("--home-offsets-m", default=None,
                   type=lambda s: [tuple(float(x) for x in v.split(",")) for v in s.split(";")],
                   help="each instance's home as north,east,up metres from --home, ';'-separated")
    p.add_argument("--speedup", type=float, default=1.0)
    p.add_argument("--takeoff-alt-m", type=float, default=80.0)
    p.add_argument("--ready-alt-m", type=float, default=30.0)
    p.add_argument("--stagger-s", type=float, default=4.0)
    p.add_argument("--timeout-s", type=float, default=240.0)
    p.add_argument("--watch-s", type=float, default=600.0)
    p.add_argument("--bank-limit-deg", type=float, default=35.0)
    args = p.parse_args()
    START = time.time()
    if args.home_offsets_m and len(args.home_offsets_m) != args.count:
        fail(f"--home-offsets-m gives {len(args.home_offsets_m)} homes for {args.count} aircraft")
    fleet = [Aircraft(args, k) for k in range(args.count)]
    try:
        for ac in fleet:
            ac.start()
        deadline = time.time() + 60.0
        for ac in fleet:
            ac.connect(deadline)
        take_off(fleet, args)
        ref = (args.home[0], args.home[1], args.home[2])
        print(json.dumps({"kind": "ready", "t_s": round(time.time() - START, 1), "home": list(args.home[:3]),
                          "vehicles": [{"sysid": a.sysid, "rel_alt_m": a.rel_alt_m, "mode": a.mode,
                                        "pos_neu_m": local_m(ref, a.pos), "vel_neu_mps": a.vel_neu_mps}
                                       for a in fleet]}),
              flush=True)
        fleet_summary = watch(fleet, args)
        if args.autopilot == "px4":
            for ac in fleet:
                ac.summary["com_obl_rc_act"] = read_int32_param(ac, "COM_OBL_RC_ACT")
        for ac in fleet:
            s = ac.summary
            s["modes"] = ac.modes_seen
            s["final_mode"] = ac.mode
            s["armed"] = ac.armed
            s["rudder_at_limit_fraction"] = s["rudder_at_limit"] / max(1, s["rudder_samples"])
            s["bank_at_limit_fraction_after_30s"] = s["roll_at_limit_after_30s"] / max(1, s["roll_samples_after_30s"])
            print(json.dumps({k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in s.items()}),
                  flush=True)
        print(json.dumps({k: (None if isinstance(v, float) and math.isinf(v) else v)
                          for k, v in fleet_summary.items()}), flush=True)
    finally:
        for ac in fleet:
            ac.stop()


START = time.time()
if __name__ == "__main__":
    main()
