"""Contacts crossing horizontal planes z = const in a state: count per unit area and summed
tensile strength |f_min| n_z, against z/L (the sample's weak planes)."""
import sys, numpy as np
from sinterdem.simulation import Simulation
s = Simulation.load(sys.argv[1]); s.prepare()
c = s.contacts(); pp = ~c['is_wall']
pos = s.positions; i = c['i'][pp]; j = c['j'][pp]
zi, zj = pos[i, 2], pos[j, 2]
fmin = np.abs(c['f_min'][pp]); nz = np.abs(c['normal'][pp][:, 2])
zlo, zhi = s.wall('zlo').point[2], s.wall('zhi').point[2]
L = zhi - zlo
zs = np.linspace(0.02, 0.98, 49)
cnt, st = [], []
for z in zs:
    zc = zlo + z * L
    m = (np.minimum(zi, zj) < zc) & (np.maximum(zi, zj) >= zc)
    cnt.append(m.sum()); st.append((fmin[m] * nz[m]).sum())
cnt = np.array(cnt); st = np.array(st)
print('L/d = %.2f' % (L / (2 * np.mean(s.radii))))
for z, n, f in zip(zs, cnt, st):
    print('%.2f %4d %.3g %s' % (z, n, f, '#' * int(n / 5)))
# per-particle coordination profile
cpp = s.contacts_per_particle()
