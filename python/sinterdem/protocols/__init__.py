"""The review's experiments as runnable protocols (see docs/protocols.md).

- `swelling.swelling` (run_swelling): isotropic compression by radius growth in a periodic box (Fig. 2);
- `preparation.prepare` (prepare): pressure-sintering preparation, two stages, saves the sample;
- `uniaxial.uniaxial` (run_uniaxial): compression / tension of a prepared sample (Fig. 3);
- `self_healing`, `heal_branch`: global and local healing at a list of strains (Fig. 4);
- `efficiency`: healing strength s and strain e against named references;
- `demo.demo`, `paper.paper` (run_demo, run_paper): the few-minute demo and the whole paper with report.md.

Each protocol writes its time series (CSV with units, writers.Thermo), its plots (PNG,
matplotlib Agg) and a done-marker (done.json) so that finished work is not recomputed; each
can run alone or chained through saved restarts.
"""
from . import common, demo, efficiency, figures, healing, paper, preparation, report, swelling, uniaxial
from .demo import demo as run_demo
from .efficiency import efficiency as healing_efficiency
from .healing import heal_branch, self_healing
from .paper import estimate_runtime
from .paper import paper as run_paper
from .preparation import prepare
from .swelling import swelling as run_swelling
from .uniaxial import uniaxial as run_uniaxial

# The submodules keep their names (sinterdem.protocols.uniaxial is the module; its function is
# sinterdem.protocols.uniaxial.uniaxial, also exported as run_uniaxial).
__all__ = ["run_demo", "run_paper", "estimate_runtime", "run_swelling", "prepare", "run_uniaxial",
           "self_healing", "heal_branch", "healing_efficiency", "common", "demo", "efficiency", "figures",
           "healing", "paper", "preparation", "report", "swelling", "uniaxial"]
