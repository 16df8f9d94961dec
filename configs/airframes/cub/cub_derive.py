import numpy as np
FT2 = 0.09290304; LB = 0.45359237; G = 9.80665
S = 178.5*FT2; rho = 0.0023092079479768396*515.378818; m = 1220*LB; W = m*G
cl0, cla, clmax, cd0, kd = 0.6210, 6.4674, 1.8306, 0.02290, 0.05168
thr = [0,0.3,0.5,0.7,1.0]; spd=[0,20,30,40]
T = np.array([[108.4,199.6,303.8,461.2,670.7],[61.3,179.7,312.7,492.6,700.9],[-23.5,115.3,244.1,462.4,744.8],[-116.6,41.1,181.6,378.5,686.3]])
def row(v): return np.array([np.interp(v, spd, T[:,i]) for i in range(5)])
print(f"S={S:.4f} m2 rho={rho:.4f} m={m:.2f} kg W={W:.1f} N  as-loaded {967.22*LB:.2f} kg")
for V in [28.5,28.8,29.0,29.2,30.0,31.1]:
    qS = 0.5*rho*V*V*S; print(f"V={V}: qS={qS:.1f}  L0/W fit={qS*cl0/W:.4f}  table(0.5339)={qS*0.5339/W:.4f}")
V=29.0; qS=0.5*rho*V*V*S; CL=W/qS; D=qS*(cd0+kd*CL**2); r=row(V)
print(f"cruise V={V}: CL={CL:.4f} alpha_fit={np.degrees((CL-cl0)/cla):.3f} deg  D={D:.1f} N  row={r.round(1)}  throttle={np.interp(D, r, thr):.4f} Tmax={r[-1]:.1f}")
vs = np.sqrt(2*W/(rho*S*clmax)); print(f"Vs(clmax={clmax})={vs:.3f} 1.2Vs={1.2*vs:.2f}; Vs(1.6428)={np.sqrt(2*W/(rho*S*1.6428)):.3f}")
print(f"force bound 1.5W = {1.5*W:.0f} N; mass bounds {0.5*m:.1f}..{2*m:.1f}")
vv = np.linspace(15,45,30001); Dv = 0.5*rho*vv**2*S*cd0 + 2*kd*W**2/(rho*vv**2*S); Tv = np.array([row(x)[-1] for x in vv])
ok = vv[Tv>=Dv]; print(f"level flight possible (Skein model, full throttle) from {ok.min():.2f} to {ok.max():.2f} m/s (stall {vs:.2f}); min-drag speed {vv[Dv.argmin()]:.2f} m/s D={Dv.min():.1f}")
