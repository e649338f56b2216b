"""Initial stiffness of a prepared state: compression/tension ramp as in the paper run (rate 500/s,
eps_max 0.08/0.04) up to |strain| = emax; slope of wall stress / volume average over windows."""
import sys, numpy as np
from sinterdem.simulation import Simulation
from sinterdem.protocols import uniaxial as ux
rs, mode = sys.argv[1], sys.argv[2]
emax = float(sys.argv[3]) if len(sys.argv) > 3 else 0.002
rate = float(sys.argv[4]) if len(sys.argv) > 4 else 500.0
kc = float(sys.argv[5]) if len(sys.argv) > 5 else -1
sim = Simulation.load(rs, threads=1)
if kc >= 0:
    sim.heal(kc * sim.meta['protocol']['k2'], new_contacts=True)
ux.start_loading(sim, mode, {'compression': 0.08, 'tension': 0.04}[mode], rate)
s0 = sim.meta['protocol']['sigma0']
sim.prepare()
E, S, V = [], [], []
while True:
    e = ux.strain(sim)
    E.append(e); S.append(ux.axial_stress(sim) / s0); V.append(sim.stress()[2, 2] / s0)
    if abs(e) >= emax: break
    sim.run(500)
E, S, V = map(np.asarray, (E, S, V))
out = []
for w in (2.5e-4, 5e-4, 1e-3, 2e-3):
    m = np.abs(E - E[0]) <= w
    if m.sum() >= 3:
        out.append('%g: %.3f (vol %.3f)' % (w, np.polyfit(E[m], S[m], 1)[0], np.polyfit(E[m], V[m], 1)[0]))
print(f"CI {rs.split('/')[-1]} {mode} rate={rate} kc={kc}: C={sim.coordination()['C']:.3f} v={sim.volume_fraction():.4f} ", '; '.join(out))
