"""pymavlink as a signed ground station against `skein sitl` with `sitl.signing` on (run by
tests/interop_pymavlink.rs). pymavlink's own signing checks the SITL's signatures: an
independent implementation of MAVLink 2 signing.

Usage: pymavlink_signed.py GCS_PORT KEY_HEX. Exits non-zero with a message on the first
failed check.
"""
import sys
import time

from pymavlink import mavutil

port = int(sys.argv[1])
key = bytes.fromhex(sys.argv[2])
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190)
RTL = (4 << 16) | (5 << 24)  # PX4 AUTO.RTL
LOITER = (4 << 16) | (3 << 24)  # PX4 AUTO.LOITER


def fail(why):
    print("FAIL:", why, flush=True)
    sys.exit(1)


def heartbeat_mode(sysid, timeout=3.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if msg is not None and msg.get_srcSystem() == sysid:
            return msg.custom_mode
    fail(f"no HEARTBEAT from {sysid}")


def ack(sysid, timeout):
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if msg is not None and msg.get_srcSystem() == sysid:
            return msg
    return None


def rtl(sysid):
    m.mav.command_long_send(sysid, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 5, 0, 0, 0, 0)


# 1. Unsigned: the vehicle hears nothing of us. No ack, and it stays in its loiter.
if heartbeat_mode(1) != LOITER:
    fail("vehicle 1 is not loitering at the start")
rtl(1)
if ack(1, 2.0) is not None:
    fail("an unsigned DO_SET_MODE was acknowledged")
if heartbeat_mode(1) != LOITER:
    fail("an unsigned DO_SET_MODE changed the mode")

# 2. Signed with the vehicle's key: acknowledged, and the HEARTBEAT shows RTL.
m.setup_signing(key, sign_outgoing=True)
rtl(1)
a = ack(1, 3.0)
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
print(f"ok: unsigned ignored; signed obeyed; {s.goodsig_count} good signatures, 0 bad", flush=True)
