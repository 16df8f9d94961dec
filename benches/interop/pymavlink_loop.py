"""The comparison for `cargo bench --bench bridge`: a pymavlink loop doing the bridge's I/O
work for N vehicles on one UDP port — parse every frame, and answer each
LOCAL_POSITION_NED with a SET_ATTITUDE_TARGET to that vehicle (no control law at all, so
this is a lower bound on a Python bridge's cost). Prints its CPU as a share of one core.

Usage: pymavlink_loop.py PORT SECONDS, against `skein sitl SCENARIO` where every vehicle of
SCENARIO has `connection = "udpin:127.0.0.1:PORT"` (sysids 1..=64).
"""
import resource
import sys
import time

from pymavlink import mavutil

port, seconds = int(sys.argv[1]), float(sys.argv[2])
m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, source_component=191)
peers = {}


def recv_noting_the_source(n=None):
    """mavudp.recv, also remembering who sent the datagram: pymavlink's udpin does not say,
    and its `send` goes to every client it has heard (64 datagrams per setpoint here)."""
    try:
        data, m.last_address = m.port.recvfrom(65535)
    except (BlockingIOError, ConnectionRefusedError):
        return ""
    return data


m.recv = recv_noting_the_source
answered = 0
t_end = None
start_cpu = None
while True:
    msg = m.recv_match(blocking=True, timeout=1.0)
    if msg is None:
        continue
    if start_cpu is None:
        # Measure from the first frame on, once the vehicles are streaming.
        start_wall = time.time()
        r = resource.getrusage(resource.RUSAGE_SELF)
        start_cpu = r.ru_utime + r.ru_stime
        t_end = start_wall + seconds
    if msg.get_type() == "LOCAL_POSITION_NED":
        sysid = msg.get_srcSystem()
        # Answer the socket this vehicle spoke from: the bridge's routing work.
        peers[sysid] = m.last_address
        sp = m.mav.set_attitude_target_encode(
            msg.time_boot_ms, sysid, 1, 0b00000111, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.3
        )
        m.port.sendto(sp.pack(m.mav), peers[sysid])
        answered += 1
    if time.time() >= t_end:
        break
r = resource.getrusage(resource.RUSAGE_SELF)
cpu = r.ru_utime + r.ru_stime - start_cpu
wall = time.time() - start_wall
print(f"ok: {answered} setpoints in {wall:.1f} s, CPU {100 * cpu / wall:.1f}% of a core")
