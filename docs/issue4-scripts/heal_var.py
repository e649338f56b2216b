import sys, json
from sinterdem.protocols import healing as hl
U = '/tmp/i4/pf/fig4_unhealed/'
T = U + 'p0001-mode=tension_save_at=_-0.003_-0.005_-0.007/restarts/'
C = U + 'p0000-mode=compression_save_at=_0.019_0.022_0.026_0.045/restarts/'
runs = [("T1_e0.98_kc20_noNew", T + 'eps_-0.01073.restart', 20.0, False),
        ("C1_e0.97_kc1_noNew", C + 'eps_+0.02200.restart', 1.0, False),
        ("T4_e0.98_kc1", T + 'eps_-0.01073.restart', 1.0, True),
        ("T3_e0.53_kc1", T + 'eps_-0.00585.restart', 1.0, True),
        ("T5_e1.51_kc1", T + 'eps_-0.01658.restart', 1.0, True),
        ("T2_e0.53_kc20_noNew", T + 'eps_-0.00585.restart', 20.0, False),
        ("C2_e0.97_kc0.5", C + 'eps_+0.02200.restart', 0.5, True)]
sel = sys.argv[1:] or [r[0] for r in runs]
for name, rs, kc, nc in runs:
    if name not in sel: continue
    r = hl.heal_branch(rs, '/tmp/i4/h/' + name, kc, where='all', new_contacts=nc, progress=False)
    print(f"RESULT {name}: eps_heal {r['eps_heal']:+.5f} n_healed {r['n_healed']} peak_after {r['peak_after_sigma0']:.5g} at {r['strain_at_peak_after']:.5g} wall {r['wall_s']:.0f}s", flush=True)
