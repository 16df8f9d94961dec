"""What the pymavlink ground-station scripts share (pymavlink_gcs.py, pymavlink_signed.py):
failing with a message, waiting for a message, and PX4's offboard attitude setpoints
streamed while everything that arrives is read."""
import math
import sys
import time


def fail(why):
    print("FAIL:", why, flush=True)
    sys.exit(1)


def wait(m, pred, timeout, what):
    """The first message for which pred holds, within `timeout` s; fails without one."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        msg = m.recv_match(blocking=True, timeout=0.5)
        if msg is not None and pred(msg):
            return msg
    fail(f"no {what} within {timeout} s")


def first(m, kind, sysid, timeout=3.0):
    """The next message of type `kind` from `sysid`; fails without one."""
    return wait(m, lambda x: x.get_type() == kind and x.get_srcSystem() == sysid, timeout, f"{kind} from {sysid}")


def setpoint(m, roll, pitch, yaw, thrust):
    """SET_ATTITUDE_TARGET to vehicle 1 (rates ignored), from Euler angles in radians."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
    m.mav.set_attitude_target_send(0, 1, 1, 0b00000111, q, 0, 0, 0, thrust)


def pump(m, seconds, send, on_message):
    """Calls send() every 50 ms for `seconds` while reading everything that arrives, so the
    socket buffer never fills (a full buffer would drop the replies we wait for)."""
    t0 = time.time()
    next_send = t0
    while time.time() - t0 < seconds:
        if time.time() >= next_send:
            send()
            next_send += 0.05
        msg = m.recv_match(blocking=True, timeout=0.01)
        while msg is not None:
            on_message(msg)
            msg = m.recv_match(blocking=False)
