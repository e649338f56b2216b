# Which stage-1 contacts are lost in stage 2 (paper-scale run): their force / delta_max
import numpy as np, sys
from sinterdem.simulation import Simulation
d='/tmp/i4/pf/prep/'
def cset(sim):
    c=sim.contacts(); ids=sim.ids
    pp=~c['is_wall']
    i=ids[c['i'][pp]]; j=ids[c['j'][pp]]
    key=np.minimum(i,j)*100000+np.maximum(i,j)
    return c,pp,key
s1=Simulation.load(d+'stage1.restart'); s1.prepare()
s2=Simulation.load(d+'prepared.restart'); s2.prepare()
c1,pp1,k1=cset(s1); c2,pp2,k2=cset(s2)
print('pp contacts stage1',pp1.sum(),'stage2',pp2.sum(),'wall contacts',(~pp1).sum(),(~pp2).sum())
kept=np.isin(k1,k2); new=~np.isin(k2,k1)
print('kept',kept.sum(),'lost',(~kept).sum(),'new in stage2',new.sum())
fn=c1['f_n'][pp1]; dm=c1['delta_max'][pp1]; ov=c1['overlap'][pp1]
fm=np.mean(fn)
for name,m in (('kept',kept),('lost',~kept)):
    print(name,'mean f/<f>=%.3f'%(fn[m].mean()/fm),'median %.3f'%(np.median(fn[m])/fm), 'delta_max/R mean %.4f'%(dm[m].mean()/5e-6))
q=np.quantile(fn/fm,[0.1,0.25,0.5,0.75,0.9]); print('f/<f> quantiles',q)
bins=[0,0.1,0.25,0.5,1,2,10]
for a,b in zip(bins[:-1],bins[1:]):
    m=(fn/fm>=a)&(fn/fm<b); print('f/<f> in [%g,%g): n=%d lost frac %.3f'%(a,b,m.sum(),(~kept[m]).mean() if m.sum() else 0))
# stage 2 state of kept contacts
f2=c2['f_hys'][pp2]; fmin=c2['f_min'][pp2]
print('stage2: frac with f_hys<0: %.3f, at tensile limit (f_hys<=0.99 f_min): %.3f'%((f2<0).mean(), (f2<=0.99*fmin).mean()))
print('mean kc/k2 stage2', c2['kc'][pp2].mean()/5e4)
