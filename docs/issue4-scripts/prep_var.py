import sys, json
from sinterdem.protocols import preparation as prep
name = sys.argv[1]
ov = {}
for a in sys.argv[2:]:
    k, v = a.split('=')
    ov[k] = None if v == 'None' else float(v)
r = prep.prepare(f'/tmp/i4/prep_{name}', scale='paper', progress=False, vtk=False, **ov)
for st in ('stage1', 'stage2'):
    s = r[st]
    print(f"RESULT {name} {st}: v={s['v']:.4f} C={s['C']:.3f} C*(2)={s['C_no_rattlers_min2']:.3f} p/s0={s['p_sigma0']:.3g} steps={s['steps']} wall={s['wall_s']:.0f}s")
