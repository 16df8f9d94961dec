"""Cross-check: trim the JSBSim J3Cub in level flight at 300 m and V (m/s), at max gross
(1220 lb: the Pilot pointmass raised by 1220 − 967.22 lb), and compare with the Skein fit."""
import jsbsim, sys, math
LBF = 4.4482216152605
def trim(v, gross_lb=1220.0):
    fdm = jsbsim.FGFDMExec(None); fdm.set_debug_level(0); fdm.load_model('J3Cub')
    fdm.set_dt(1/120)
    w0 = fdm['inertia/weight-lbs']
    fdm['inertia/pointmass-weight-lbs[0]'] = fdm['inertia/pointmass-weight-lbs[0]'] + (gross_lb - 967.22)
    fdm['ic/h-sl-ft'] = 300/0.3048; fdm['ic/vt-fps'] = v/0.3048; fdm['ic/gamma-deg'] = 0
    fdm.run_ic()
    fdm['propulsion/magneto_cmd'] = 3; fdm['propulsion/set-running'] = -1; fdm['fcs/mixture-cmd-norm'] = 1.0
    fdm['fcs/throttle-cmd-norm'] = 0.6
    fdm.run()
    try:
        fdm['simulation/do_simple_trim'] = 1
    except Exception as e:
        print('trim failed', e)
    g = lambda p: fdm[p]
    qS = g('aero/qbar-psf')*g('metrics/Sw-sqft')*LBF
    L = g('forces/fwy-aero-lbs') if False else None
    out = dict(v=v, weight_lb=g('inertia/weight-lbs'), alpha_deg=g('aero/alpha-deg'), theta_deg=g('attitude/theta-deg'),
               throttle=g('fcs/throttle-pos-norm'), elevator_rad=g('fcs/elevator-pos-rad'),
               thrust_n=g('propulsion/engine/thrust-lbs')*LBF, rpm=g('propulsion/engine/engine-rpm'),
               cl=g('aero/cl-squared')**0.5, qS_n=qS, rho=g('atmosphere/rho-slugs_ft3')*515.3788,
               lift_alpha_n=g('aero/force/Lift_alpha')*LBF, lift_propwash_n=g('aero/force/Lift_propwash')*LBF,
               lift_elev_n=g('aero/force/Lift_elevator')*LBF,
               drag_basic_n=g('aero/force/Drag_basic')*LBF, drag_ind_n=g('aero/force/Drag_induced')*LBF,
               drag_gear_n=g('aero/force/Drag_gear')*LBF, drag_elev_n=g('aero/force/Drag_elevator')*LBF,
               Re=g('aero/Re'), trim_ok=g('simulation/trim-completed'))
    out['drag_total_n'] = out['drag_basic_n']+out['drag_ind_n']+out['drag_gear_n']+out['drag_elev_n']
    return out, fdm
if __name__ == '__main__':
    for v in map(float, sys.argv[1:] or ['29']):
        o, fdm = trim(v)
        for k, x in o.items(): print(f"  {k} = {x:.5g}" if isinstance(x, float) else f"  {k} = {x}")
