"""Stage-2 variants from the paper-scale stage-1 restart (N = 1000).
usage: st2.py NAME key=value ...  keys: mu2 (friction in stage 2), rel (release ramp in crossing
times), vmax (factor on max wall speed), gain (factor), gb (factor on background damping),
kc (kc/k2 set in stage 2), steps, restart (stage-1 restart), quench (zero velocities every n steps),
absmu=1 (particle Coulomb limit mu |f_n| instead of Luding's mu (f_n + kc delta))"""
import sys, math, json, numpy as np
from sinterdem.simulation import Simulation, Servo
from sinterdem.protocols import preparation as prep
name = sys.argv[1]
o = dict(mu2=1.0, rel=0.0, vmax=1.0, gain=1.0, gb=1.0, kc=0.2, steps=40000, quench=0,
         restart='/tmp/i4/pf/prep/stage1.restart', p2=4e-5)
for a in sys.argv[2:]:
    k, v = a.split('='); o[k] = v if k == 'restart' else float(v)
sim = Simulation.load(o['restart'], threads=1)
p = sim.meta['protocol']
m = sim.pair_material(0, 0)
k2 = p['k2']
sim.set_pair_material(0, 0, m.replace(mu_s=o['mu2'], mu_d=o['mu2']))
if o.get('absmu'):
    sim.set_pair_material(0, 0, sim.pair_material(0, 0).replace(coulomb='abs_normal_force'))
if o['gb'] != 1.0:
    sm = sim.species_material(0)
    sim.set_species_material(0, sm.replace(gamma_b=sm.gamma_b * o['gb'], gamma_br=sm.gamma_br * o['gb']))
    sim.set_pair_material(0, 0, sim.pair_material(0, 0).replace(mu_s=o['mu2'], mu_d=o['mu2']))
sim.heal(o['kc'] * k2, new_contacts=True)
tc = p['crossing_time_per_m'] * sim.extent(0)
rel = o['rel'] * tc
target = o['p2'] * p['sigma0']
for w in prep.WALL_NAMES:
    sim.wall(w).set_motion(Servo(target=target, gain=p['gain'] * o['gain'], max_speed=p['max_speed'] * o['vmax'],
                                 ramp_time=rel, start=p['p1'] if rel > 0 else 0.0))
sim.prepare()
nsteps = int(o['steps']) + int(rel / sim.dt)
s0 = p['sigma0']
print(f"{name}: opts {o}, dt {sim.dt:.3g}, crossing time {tc:.3g} s, release steps {int(rel/sim.dt)}")
hist = []
chunk = 2000
done = 0
while done < nsteps:
    n = min(chunk, nsteps - done)
    if o['quench']:
        q = int(o['quench'])
        for _ in range(n // q):
            sim.run(q); sim.velocities = np.zeros((sim.n, 3)); sim.angular_velocities = np.zeros((sim.n, 3))
    else:
        sim.run(n)
    done += n
    e = sim.energies()
    hist.append((sim.step, sim.volume_fraction(), sim.coordination()['C'], sim.pressure() / s0, e['kinetic'] / max(e['elastic'], 1e-300)))
for h in hist[::max(1, len(hist)//8)] + [hist[-1]]:
    print('  step %d v %.4f C %.3f p/s0 %.3g Ek/Eel %.2g' % h)
c = sim.contacts(); ww = c['is_wall']
print(f"RESULT {name}: v={hist[-1][1]:.4f} C={hist[-1][2]:.3f} p/s0={hist[-1][3]:.3g} wallcontacts={int(ww.sum())} maxEk/Eel={max(h[4] for h in hist):.3g}")
sim.set_pair_material(0, 0, sim.pair_material(0, 0).replace(mu_s=1.0, mu_d=1.0))  # Table 2 friction for loading
sim.save(f'/tmp/i4/s/{name}.restart')
