"""Healing efficiency of the better-connected sample (stage 2 relaxed with mu = 0, C = 5.71):
tension, unhealed + strong (kc/k2 = 20) + healed at e = 1.0, 1.5."""
from sinterdem.protocols import healing as hl
h = hl.self_healing('/tmp/i4/s/mu0.restart', '/tmp/i4/hmu0', mode='tension', strains=[], e_values=[1.0, 1.5],
                    scale='paper', rate=500.0, grid=40, scheduler='inline', progress=False)
u, s = h['unhealed'], h['strong']
print(f"RESULT unhealed peak {u['peak_sigma0']:.5g} at {u['strain_at_peak']:.5g} C_i {u['stiffness_sigma0']:.3g}; strong peak {s['peak_sigma0']:.5g} at {s['strain_at_peak']:.5g}")
for r in h['efficiency']:
    print(f"RESULT eps_SH {r['eps_SH']:+.5f} sigma_SH {r['sigma_SH_sigma0']:.5g} e {r['e_strong_unhealed']:.3f} s {r['s_strong_unhealed']:.3f}")
