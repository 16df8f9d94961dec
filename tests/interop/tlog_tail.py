"""Reads a flight.tlog to its end with pymavlink and prints what it holds: the number of
messages, the last message's stamp (µs since the Unix epoch) and the message kinds.

Usage: tlog_tail.py PATH
"""
import sys

from pymavlink import mavutil

log = mavutil.mavlink_connection(sys.argv[1], dialect="common")
count, last_us, kinds = 0, 0, set()
while True:
    m = log.recv_match(blocking=False)
    if m is None:
        break
    if m.get_type() == "BAD_DATA":
        continue
    count += 1
    kinds.add(m.get_type())
    last_us = max(last_us, int(round(m._timestamp * 1e6)))
print(f"messages {count} last_us {last_us} kinds {','.join(sorted(kinds))}")
