"""Measure the J3Cub's thrust in JSBSim at fixed true airspeed: the aircraft's state is held
by disabling FGPropagate (simulation/models/FGPropagate/enabled = 0), so the engine and
propeller (FGPiston + FGPropeller, integrated in FGPropulsion) settle at that airspeed."""
import jsbsim, json, sys
LBF = 4.4482216152605
H_M = 300.0
def make(v_mps, throttle, mixture=1.0):
    fdm = jsbsim.FGFDMExec(None); fdm.set_debug_level(0)
    fdm.load_model('J3Cub')
    fdm.set_dt(1/120)
    fdm['ic/h-sl-ft'] = H_M/0.3048
    fdm['ic/vt-fps'] = v_mps/0.3048
    fdm['ic/gamma-deg'] = 0.0; fdm['ic/alpha-deg'] = 0.0; fdm['ic/beta-deg'] = 0.0
    fdm['ic/theta-deg'] = 0.0; fdm['ic/phi-deg'] = 0.0; fdm['ic/psi-true-deg'] = 0.0
    fdm.run_ic()
    fdm['fcs/mixture-cmd-norm'] = mixture
    fdm['fcs/throttle-cmd-norm'] = throttle
    fdm['propulsion/magneto_cmd'] = 3
    fdm['propulsion/set-running'] = -1     # all engines running
    fdm['propulsion/fuel_freeze'] = 1
    fdm['simulation/models/FGPropagate/enabled'] = 0   # hold position, attitude, velocity
    return fdm
def settle(fdm, t_s=30.0):
    n = int(t_s/fdm.get_delta_t())
    hist = []
    for k in range(n):
        fdm.run()
        if k % 12 == 0: hist.append(fdm['propulsion/engine/thrust-lbs'])
    return hist
if __name__ == '__main__':
    out = {}
    for v in [0, 20, 30, 40]:
        for th in [0.0, 0.3, 0.5, 0.7, 1.0]:
            fdm = make(v, th)
            h = settle(fdm, 30.0)
            last = h[-10:]
            rec = dict(v=v, throttle=th, thrust_lbs=fdm['propulsion/engine/thrust-lbs'],
                       thrust_n=fdm['propulsion/engine/thrust-lbs']*LBF,
                       spread_last1s_lbs=max(last)-min(last),
                       rpm=fdm['propulsion/engine/engine-rpm'], prop_rpm=fdm['propulsion/engine/propeller-rpm'],
                       hp=fdm['propulsion/engine/power-hp'], J=fdm['propulsion/engine/advance-ratio'],
                       map_inhg=fdm['propulsion/engine/map-inhg'], vt_mps=fdm['velocities/vt-fps']*0.3048,
                       ct=fdm['propulsion/engine/thrust-coefficient'])
            print(json.dumps(rec)); sys.stdout.flush()
