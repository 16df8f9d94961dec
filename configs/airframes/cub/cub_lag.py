"""Engine + propeller lag of the JSBSim J3Cub at a held 30 m/s, 300 m: settle at throttle a,
step the throttle command to b, and time thrust to 63 % (and 95 %) of the change."""
import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cub_thrust import make, settle, LBF
V = float(sys.argv[1]) if len(sys.argv) > 1 else 30.0
DT = float(sys.argv[2]) if len(sys.argv) > 2 else 1/120
for a, b in [(0.3,0.7),(0.5,1.0),(0.0,1.0),(0.6,0.7),(0.7,0.6),(0.7,0.3),(1.0,0.5)]:
    fdm = make(V, a); fdm.set_dt(DT); settle(fdm, 30)
    t0 = fdm['propulsion/engine/thrust-lbs']
    fdm['fcs/throttle-cmd-norm'] = b
    ts = []; tt = 0.0
    for k in range(int(30/DT)):
        fdm.run(); tt += DT; ts.append((tt, fdm['propulsion/engine/thrust-lbs']))
    t1 = ts[-1][1]
    def cross(f):
        lvl = t0 + f*(t1-t0)
        for t, x in ts:
            if (x-lvl)*(t1-t0) >= 0: return t
    print(f"V={V} {a}->{b}: {t0*LBF:.1f} N -> {t1*LBF:.1f} N, t63={cross(0.632):.3f} s, t95={cross(0.95):.3f} s, t95/3={cross(0.95)/3:.3f}, first-step jump={(ts[0][1]-t0)/(t1-t0)*100:.1f}%")
