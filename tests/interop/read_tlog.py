"""Reads a Skein flight.tlog with pymavlink: the SET_ATTITUDE_TARGET stream must be there,
for every vehicle, with finite unit quaternions and thrust in 0..1.

Usage: read_tlog.py PATH
"""
import math
import sys

from pymavlink import mavutil

log = mavutil.mavlink_connection(sys.argv[1], dialect="common")
counts = {}
kinds = set()
while True:
    m = log.recv_match(blocking=False)
    if m is None:
        break
    kinds.add(m.get_type())
    if m.get_type() == "SET_ATTITUDE_TARGET":
        n = math.sqrt(sum(q * q for q in m.q))
        if not (abs(n - 1.0) < 1e-3 and 0.0 <= m.thrust <= 1.0):
            print("FAIL: bad setpoint", m)
            sys.exit(1)
        counts[m.target_system] = counts.get(m.target_system, 0) + 1
if sorted(counts) != [1, 2, 3, 4] or min(counts.values()) < 1000:
    print("FAIL: setpoints per vehicle", counts, sorted(kinds))
    sys.exit(1)
for needed in ["HEARTBEAT", "LOCAL_POSITION_NED", "COMMAND_LONG", "COMMAND_ACK"]:
    if needed not in kinds:
        print("FAIL: no", needed, sorted(kinds))
        sys.exit(1)
print("ok:", counts, len(kinds), "message kinds")
