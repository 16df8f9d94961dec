"""pymavlink as a signed ground station against `skein sitl` with `sitl.signing` on (run by
tests/interop_pymavlink.rs). pymavlink's own signing checks the SITL's signatures: an
independent implementation of MAVLink 2 signing.

Usage: pymavlink_signed.py GCS_PORT KEY_HEX. Exits non-zero with a message on the first
failed check.
"""
import math
import sys
import time

from pymavlink import mavutil

from gcs import fail, first, pump, setpoint

port = int(sys.argv[1])
key = bytes.fromhex(sys.argv[2])
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
RTL = (4 << 16) | (5 << 24)  # PX4 AUTO.RTL
LOITER = (4 << 16) | (3 << 24)  # PX4 AUTO.LOITER


def ack(sysid, timeout, command=None):
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if msg is not None and msg.get_srcSystem() == sysid and command in (None, msg.command):
            return msg
    return None


def heartbeat_mode(sysid):
    return first(m, "HEARTBEAT", sysid).custom_mode


def armed(sysid):
    return bool(first(m, "HEARTBEAT", sysid).base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def command(sysid, cmd, p1=0, p2=0, p3=0):
    m.mav.command_long_send(sysid, 1, cmd, 0, p1, p2, p3, 0, 0, 0, 0)


def rtl(sysid):
    command(sysid, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 5)


def try_offboard(roll):
    """One setpoint, DO_SET_MODE OFFBOARD at once, then 3 s of setpoints at 20 Hz holding
    `roll` (PX4's pattern, as MAVSDK's offboard.start()). Returns the OFFBOARD acks, whether
    a HEARTBEAT showed OFFBOARD, and the track's change of heading in radians."""
    att = first(m, "ATTITUDE", 1)
    yaw0, pitch0, thrust0 = att.yaw, att.pitch, 0.03
    acks, offboard, headings = [], [], []

    def collect(msg):
        if msg.get_srcSystem() != 1:
            return
        if msg.get_type() == "COMMAND_ACK" and msg.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE:
            acks.append(msg.result)
        if msg.get_type() == "HEARTBEAT" and msg.custom_mode == 6 << 16:
            offboard.append(msg)
        if msg.get_type() == "GLOBAL_POSITION_INT":
            headings.append(math.atan2(msg.vy, msg.vx))

    setpoint(m, 0.0, pitch0, yaw0, thrust0)
    command(1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6)
    pump(m, 3.0, lambda: setpoint(m, roll, pitch0 + 0.02, yaw0, thrust0), collect)
    turn = math.remainder(headings[-1] - headings[0], 2 * math.pi) if len(headings) > 1 else 0.0
    return acks, bool(offboard), turn


# 1. Unsigned: the vehicle hears nothing of us. A disarm in flight, an offboard start with
#    a 30° bank, and an RTL get no ack and change nothing.
if heartbeat_mode(1) != LOITER or not armed(1):
    fail("vehicle 1 is not armed and loitering at the start")
command(1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
if ack(1, 1.5) is not None:
    fail("an unsigned disarm was acknowledged")
if not armed(1):
    fail("an unsigned disarm disarmed the vehicle")
acks, offboard, turn = try_offboard(math.radians(30))
if acks or offboard:
    fail(f"an unsigned offboard start: acks {acks}, OFFBOARD shown {offboard}")
rtl(1)
if ack(1, 1.5) is not None:
    fail("an unsigned DO_SET_MODE was acknowledged")
if heartbeat_mode(1) != LOITER:
    fail("an unsigned command changed the mode")

# 2. Signed with the vehicle's key: arming is acknowledged, the offboard start is accepted
#    and a held 30° right bank turns the track right; then RTL is acknowledged and shown.
m.setup_signing(key, sign_outgoing=True)
command(1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
a = ack(1, 3.0, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
if a is None or a.result != mavutil.mavlink.MAV_RESULT_ACCEPTED or not armed(1):
    fail(f"a signed arm got {a}")
acks, offboard, turn = try_offboard(math.radians(30))
if acks != [mavutil.mavlink.MAV_RESULT_ACCEPTED] or not offboard:
    fail(f"a signed offboard start: acks {acks}, OFFBOARD shown {offboard}")
if turn <= math.radians(10):
    fail(f"a signed right bank turned the track by {math.degrees(turn):.1f} deg")
rtl(1)
a = ack(1, 3.0, mavutil.mavlink.MAV_CMD_DO_SET_MODE)
if a is None or a.result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
    fail(f"a signed DO_SET_MODE got {a}")
deadline = time.time() + 3
while heartbeat_mode(1) != RTL:
    if time.time() > deadline:
        fail("vehicle 1 never showed RTL")

# 3. Its frames are signed, and pymavlink found every signature good.
s = m.mav.signing
if s.goodsig_count < 10 or s.badsig_count != 0:
    fail(f"signatures: {s.goodsig_count} good, {s.badsig_count} bad")
print(
    f"ok: unsigned disarm, offboard and RTL ignored; signed arm, offboard (right turn "
    f"{math.degrees(turn):.0f} deg) and RTL obeyed; {s.goodsig_count} good signatures, 0 bad",
    flush=True,
)
