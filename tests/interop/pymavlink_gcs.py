"""pymavlink as a ground station against `skein sitl` (run by tests/interop_pymavlink.rs).

Usage: pymavlink_gcs.py GCS_PORT. Exits non-zero with a message on the first failed check.
"""
import math
import socket
import sys
import time

from pymavlink import mavutil

from gcs import fail, pump, setpoint, wait as wait_on

port = int(sys.argv[1])
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)


def wait(pred, timeout, what):
    return wait_on(m, pred, timeout, what)


# 1. Heartbeats from all four vehicles, PX4 fixed-wing, in AUTO.LOITER.
seen = {}
deadline = time.time() + 5
while len(seen) < 4 and time.time() < deadline:
    msg = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
    if msg is not None:
        seen[msg.get_srcSystem()] = msg
if sorted(seen) != [1, 2, 3, 4]:
    fail(f"heartbeats from {sorted(seen)}")
for sysid, hb in seen.items():
    if hb.autopilot != mavutil.mavlink.MAV_AUTOPILOT_PX4 or hb.type != mavutil.mavlink.MAV_TYPE_FIXED_WING:
        fail(f"vehicle {sysid}: autopilot {hb.autopilot}, type {hb.type}")
    if hb.custom_mode != (4 << 16) | (3 << 24):
        fail(f"vehicle {sysid}: custom_mode {hb.custom_mode:#x}")

# 2. GLOBAL_POSITION_INT and LOCAL_POSITION_NED agree, in the documented units.
gpos = wait(lambda x: x.get_type() == "GLOBAL_POSITION_INT" and x.get_srcSystem() == 1, 3, "GLOBAL_POSITION_INT")
lpos = wait(lambda x: x.get_type() == "LOCAL_POSITION_NED" and x.get_srcSystem() == 1, 3, "LOCAL_POSITION_NED")
if abs(gpos.relative_alt / 1000.0 + lpos.z) > 2.0:
    fail(f"relative_alt {gpos.relative_alt} mm vs local z {lpos.z} m")
lat0, lon0, r = 47.397742, 8.545594, 6371000.0
north = math.radians(gpos.lat / 1e7 - lat0) * r
east = math.radians(gpos.lon / 1e7 - lon0) * r * math.cos(math.radians(lat0))
if math.hypot(north - lpos.x, east - lpos.y) > 3.0:
    fail(f"lat/lon gives ({north:.1f}, {east:.1f}) m, local says ({lpos.x:.1f}, {lpos.y:.1f})")
if abs(gpos.vx / 100.0 - lpos.vx) > 0.5 or abs(gpos.vz / 100.0 - lpos.vz) > 0.5:
    fail("GLOBAL_POSITION_INT velocities are not cm/s NED")

# 3. Arm vehicle 1 and get an ack addressed to us.
m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
ack = wait(lambda x: x.get_type() == "COMMAND_ACK" and x.get_srcSystem() == 1, 3, "COMMAND_ACK")
if ack.result != 0 or ack.target_system != 245 or ack.target_component != 190:
    fail(f"arm ack {ack}")

# 4. Garbage bytes at the SITL's GCS socket, then everything still works.
#    The SITL's address is the source of what we heard (pymavlink's udpin keeps its
#    senders in `clients`); without one there is nothing to test, and that is a failure,
#    not a skip.
junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
src = next(iter(getattr(m, "clients", ())), None)
if not src:
    fail("no source address for the SITL's GCS socket: cannot send it junk")
junk.sendto(b"\xfd\x09\x00\x00\x00garbage\xfe\xff\x00" * 20, src)

# 5. OFFBOARD: one attitude setpoint, then DO_SET_MODE at once (PX4 accepts OFFBOARD while
#    a setpoint is recent), streaming at 20 Hz from then on; then a held 30° right bank
#    must turn the vehicle right (heading increases).
# Hold the loiter's own pitch and a little thrust, so the airframe stays near its speed.
att = wait(lambda x: x.get_type() == "ATTITUDE" and x.get_srcSystem() == 1, 3, "ATTITUDE")
yaw0, pitch0, thrust0 = att.yaw, att.pitch, 0.03
setpoint(m, 0.0, pitch0, yaw0, thrust0)
acks = []
offboard = []


def collect(msg):
    if msg.get_srcSystem() != 1:
        return
    if msg.get_type() == "COMMAND_ACK" and msg.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE:
        acks.append(msg.result)
    if msg.get_type() == "HEARTBEAT" and msg.custom_mode == 6 << 16:
        offboard.append(msg)


m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
pump(m, 1.5, lambda: setpoint(m, 0.0, pitch0, yaw0, thrust0), collect)
if acks != [0]:
    fail(f"OFFBOARD acks {acks}")
if not offboard:
    fail("no HEARTBEAT in OFFBOARD")
headings = []


def track(msg):
    if msg.get_type() == "GLOBAL_POSITION_INT" and msg.get_srcSystem() == 1:
        headings.append(math.atan2(msg.vy, msg.vx))


pump(m, 3.0, lambda: setpoint(m, math.radians(30), pitch0 + 0.02, yaw0, thrust0), track)
if len(headings) < 10:
    fail("too few positions while turning")
turn = math.remainder(headings[-1] - headings[0], 2 * math.pi)
if turn <= math.radians(10):
    fail(f"a right bank turned the track by {math.degrees(turn):.1f} deg")
print(f"ok: 4 vehicles, positions consistent, armed, OFFBOARD accepted, right turn {math.degrees(turn):.0f} deg", flush=True)
