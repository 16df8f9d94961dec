"""MAVSDK (the `mavsdk` 4.x wheel from PyPI, native library) against `skein sitl`.

Usage: mavsdk_offboard.py PORT. MAVSDK listens on udpin PORT, where vehicle 1 sends.
Checks: discovery, position, arming, offboard attitude start, and a right bank turns right.
"""
import math
import sys
import time

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.offboard import Attitude, Offboard
from mavsdk.plugins.telemetry import Telemetry

port = int(sys.argv[1])


def fail(why):
    print("FAIL:", why, flush=True)
    sys.exit(1)


sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
result = sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
if result != ConnectionResult.SUCCESS:
    fail(f"connection: {result}")
system = sdk.first_autopilot(5.0)
if system is None:
    fail("no autopilot discovered within 5 s")
telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
time.sleep(1.0)
pos = telemetry.position()
if not (40.0 < pos.latitude_deg < 55.0) or pos.relative_altitude_m < 100.0:
    fail(f"position {pos}")
action.arm()
heading0 = telemetry.heading().heading_deg
# MAVSDK's own offboard example: one initial setpoint, then start at once. Real PX4
# accepts it (offboard is available while a setpoint is recent), and so must the SITL.
offboard.set_attitude(Attitude(0.0, 2.0, heading0, 0.05))
offboard.start()
t0 = time.time()
while time.time() - t0 < 3.0:
    offboard.set_attitude(Attitude(30.0, 3.0, heading0, 0.05))
    time.sleep(0.05)
heading1 = telemetry.heading().heading_deg
turn = (heading1 - heading0 + 180.0) % 360.0 - 180.0
if turn < 10.0:
    fail(f"a right bank turned the heading by {turn:.1f} deg")
print(f"ok: discovered, position {pos.latitude_deg:.5f},{pos.longitude_deg:.5f}, armed, offboard, right turn {turn:.0f} deg", flush=True)
