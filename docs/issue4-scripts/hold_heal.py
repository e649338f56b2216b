"""Stop - heal - resume (the review: 'the sample is temporarily stopped, and self-healing is
activated'): from a restart along the unhealed tension ramp, hold the moving wall for HOLD
steps, heal all contacts to kc/k2 = KC (new contacts too), then resume with a new cosine ramp
from rest over the remaining displacement at the same largest strain rate.
usage: hold_heal.py RESTART HOLD KC [NAME]"""
import sys, math, numpy as np
from sinterdem.simulation import Simulation, Fixed, CosineRamp
from sinterdem.protocols import uniaxial as ux
rs, hold, kc = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
sim = Simulation.load(rs, threads=1)
ld = sim.meta['loading']; p = sim.meta['protocol']; s0 = p['sigma0']
sim.prepare()
nc0 = len(sim.contacts()['i'])
eps_h = ux.strain(sim)
E, S = [eps_h], [ux.axial_stress(sim) / s0]
if hold > 0:
    sim.wall('zhi').set_motion(Fixed())
    sim.run(hold)
e = sim.energies()
print(f"hold {hold} steps: strain {eps_h:+.5f} -> {ux.strain(sim):+.5f}, stress {S[0]:.5g} -> {ux.axial_stress(sim)/s0:.5g}, "
      f"contacts {nc0} -> {len(sim.contacts()['i'])}, Ek/Eel {e['kinetic']/e['elastic']:.2g}")
n = sim.heal(kc * p['k2'], new_contacts=True)
L0 = ld['L0']
rem = ld['eps_max'] - ux.strain(sim)          # remaining strain (negative in tension)
amp = ld['sign'] * abs(rem) * L0  # along the wall normal: + into the sample (compression)
period = math.pi * abs(rem) / (2.0 * ld['rate'])
sim.wall('zhi').set_motion(CosineRamp(amplitude=amp, period=period))
steps = int(math.ceil(period / sim.dt))
chunk = max(1, steps // 300)
done = 0
while done < steps:
    k = min(chunk, steps - done); sim.run(k); done += k
    E.append(ux.strain(sim)); S.append(ux.axial_stress(sim) / s0)
E, S = np.asarray(E), np.asarray(S)
i = int(np.argmax(ld['sign'] * S))
print(f"RESULT hold={hold} kc={kc} eps_h {eps_h:+.5f} healed {n} peak_after {S[i]:.5g} at {E[i]:+.5f} end strain {E[-1]:+.5f}")
