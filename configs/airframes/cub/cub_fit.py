import numpy as np
# J3Cub.xml, aero/force/Lift_alpha (USA-35B), columns Re = 1668183, 3707224
A = np.array([-1.57,-0.3491,-0.2443,-0.1745,-0.0873,0.0,0.0873,0.1309,0.1745,0.2182,0.2618,0.3054,0.3491,1.57])
CL_lo = np.array([0,-0.0085,-0.5085,-0.5085,0.1017,0.5339,1.2204,1.4746,1.5000,1.6201,1.5645,1.4272,1.3138,0])
CL_hi = np.array([0,-0.5085,-0.8136,-0.5085,0.1017,0.5339,1.2204,1.4746,1.6272,1.7797,1.8306,1.6272,1.4238,0])
CD_lo = np.array([1.4091,0.1898,0.1567,0.0307,0.0216,0.0189,0.0216,0.0289,0.0332,0.0435,0.0757,0.1408,0.1898,1.4091])
CD_hi = np.array([1.4091,0.1736,0.0494,0.0290,0.0208,0.0187,0.0208,0.0279,0.0315,0.0402,0.0707,0.1125,0.1736,1.4091])
K_IND, CD_GEAR = 0.0485, 0.0040
sel = (A >= -0.09) & (A <= 0.135)
print("linear-range alpha (rad):", A[sel], "deg:", np.degrees(A[sel]).round(2))
print("CL lo == CL hi in range:", np.allclose(CL_lo[sel], CL_hi[sel]), " CD lo/hi:", CD_lo[sel], CD_hi[sel])
def linfit(a, y):
    M = np.vstack([np.ones_like(a), a]).T
    x = np.linalg.lstsq(M, y, rcond=None)[0]; r = y - M @ x
    return x, r
(cl0, cla), r = linfit(A[sel], CL_hi[sel])
print(f"LIFT fit -5..7.5 deg: cl0={cl0:.4f} cl_alpha={cla:.4f}/rad  residuals(table-fit)={r.round(4)} rms={np.sqrt(np.mean(r**2)):.4f} max={abs(r).max():.4f}")
for lo, hi, name in [(-0.09,0.09,'-5..5'),(-0.01,0.135,'0..7.5'),(-0.18,0.135,'-10..7.5')]:
    s = (A>=lo)&(A<=hi); (c0,ca),rr = linfit(A[s], CL_hi[s]); print(f"  alt fit {name}: cl0={c0:.4f} cla={ca:.4f} rms={np.sqrt(np.mean(rr**2)):.4f}")
print("cl_max high-Re peak", CL_hi.max(), "at", np.degrees(A[CL_hi.argmax()]).round(2), "deg; low-Re peak", CL_lo.max(), "at", np.degrees(A[CL_lo.argmax()]).round(2))
for col, CD, name in [(CL_hi, CD_hi, 'high-Re'), (CL_lo, CD_lo, 'low-Re')]:
    cl = col[sel]; cd = CD[sel] + CD_GEAR + K_IND*cl**2
    M = np.vstack([np.ones_like(cl), cl**2]).T
    (cd0, kd) = np.linalg.lstsq(M, cd, rcond=None)[0]; rr = cd - M @ np.array([cd0,kd])
    print(f"DRAG fit {name}: points CL={cl.round(4)} CD={cd.round(5)} -> cd0={cd0:.5f} k_d={kd:.5f} residuals={rr.round(5)} rms={np.sqrt(np.mean(rr**2)):.5f} max rel={abs(rr/cd).max()*100:.1f}%")
# Re interpolation of CL peak (JSBSim linear in column var, clamped)
def peak(re):
    w = np.clip((re-1668183)/(3707224-1668183),0,1); c = CL_lo + w*(CL_hi-CL_lo); return c.max(), np.degrees(A[c.argmax()])
print("Re per m/s at 300 m (JSBSim aero/Re at 30 m/s = 3209770.6):", 3209770.6/30)
for v in [17.0,17.3,18.0,18.3,20,29,30]:
    re = 3209770.6/30*v; print(f"  V={v}: Re={re:.3e}, CL peak={peak(re)[0]:.4f} at {peak(re)[1]:.1f} deg")
