import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cub_thrust import make, settle, LBF
for v in [45.0, 50.0]:
    fdm = make(v, 1.0); settle(fdm, 30); print(f"V={v} full: {fdm['propulsion/engine/thrust-lbs']*LBF:.1f} N")
