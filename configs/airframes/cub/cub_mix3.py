import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cub_thrust import make, settle, LBF
for mix in [1.0, 0.9, 0.8, 0.7, 0.6]:
    fdm = make(30, 1.0, mix); fdm['fcs/mixture-cmd-norm']=mix; settle(fdm, 20)
    print(mix, fdm['fcs/mixture-pos-norm'], round(fdm['propulsion/engine/thrust-lbs']*LBF,1), 'N rpm', round(fdm['propulsion/engine/engine-rpm']), 'hp', round(fdm['propulsion/engine/power-hp'],1), 'AFR', round(fdm['propulsion/engine/AFR'],2))
