"""Re-render the paper run's report from its paper.json with the new cause paragraphs and
diagnostics (no simulation is rerun): contact loss of stage 2, C_i against the fit window,
the prepared sample's weak planes."""
import json, copy
from pathlib import Path
from sinterdem.protocols import report as rp, preparation as prep, figures as fg, common as cm, uniaxial as ux
from sinterdem.simulation import Simulation
PF = Path('/tmp/i4/pf')
res = json.load(open(PF / 'paper.json'))
def fix(p): return str(p).replace('/tmp/proto/paper_full', str(PF))
res['figures'] = {k: fix(v) for k, v in res['figures'].items()}
res['prep']['contact_loss'] = prep.contact_loss(PF / 'prep/stage1.restart', PF / 'prep/prepared.restart')
for x in res['fig3']:
    c = ux.read_curve(fix(x['csv']))
    x['stiffness_windows'] = cm.stiffness_windows(c['strain'], c['sigma_axial_sigma0'])
res['failure']['planes'] = fg.plane_profile(Simulation.load(PF / 'prep/prepared.restart'))
res = json.loads(json.dumps(cm._clean(res)))  # as paper.json would store it
out = rp.write_report(PF, res)
print(out)
