"""Broken-contact profile along z (fraction of the prepared sample's contacts broken, 10 slabs)."""
import sys, glob, numpy as np
from sinterdem.simulation import Simulation
from sinterdem.protocols import figures as fg
start = Simulation.load(sys.argv[1])
for f in sys.argv[2:]:
    s = Simulation.load(f)
    st = fg.failure_state(start, s)
    fr = st['profile_broken_fraction']
    print('%-60s n_broken %4d zmax %.2f  profile %s' % (f.split('/')[-2][-30:] + '/' + f.split('/')[-1], st['n_broken'], st['z_max_broken'], ' '.join('%.2f' % x for x in fr)))
