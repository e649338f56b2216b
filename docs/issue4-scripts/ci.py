import numpy as np, sys, glob
from sinterdem.io.timeseries import read_csv
for d in sorted(glob.glob('/tmp/i4/pf/fig3/p00*')):
    if 'rate=250' in d: continue
    c,_ = read_csv(d + '/uniaxial.csv')
    e = np.asarray(c['strain']); s = np.asarray(c['sigma_axial_sigma0']); sv = np.asarray(c['sigma_zz_sigma0'])
    st=np.asarray(c['sigma_top_sigma0']); sb=np.asarray(c['sigma_bottom_sigma0'])
    out=[]
    for w in (2.5e-4, 5e-4, 1e-3, 2e-3, 5e-3):
        m = np.abs(e - e[0]) <= w
        if m.sum() >= 3:
            out.append('%g:%.3f/%.3f/%d' % (w, np.polyfit(e[m], s[m], 1)[0], np.polyfit(e[m], sv[m], 1)[0], m.sum()))
    print(d.split('/')[-1][6:], 'n=%d de=%.2e s0=%.2e' % (len(e), e[1]-e[0], s[0]), ' '.join(out))
