# sinterdem peer benchmark: dense-periodic problem, YADE ViscElMat.
# Run by benchmarks/peers.py as:
#   yade -j THREADS -n -x yade_viscel.py INPUT STEPS RESULT_JSON VERLET_DIST
# INPUT: text file, line 1 "N Lx Ly Lz", then N lines "x y z r vx vy vz".
# ViscElMat combines the two materials' kn, cn, ks, cs in series (1/(1/a+1/b)),
# so each material gets twice the contact value:
#   contact kn=1e4, cn=5, ks=2e3, cs=1  ->  material kn=2e4, cn=10, ks=4e3, cs=2.
# NewtonIntegrator numerical damping (default 0.2) is set to 0; no gravity.
# Differences to the LAMMPS/LIGGGHTS laws (inherent to Law2_ScGeom_ViscElPhys_Basic):
# the total normal force is clipped at 0 (no viscous attraction), and the shear
# dashpot is dropped while a contact slides.
import sys, time, json, math

inp, steps, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
verlet = float(sys.argv[4]) if len(sys.argv) > 4 else 0.05
if steps < 1:
    raise SystemExit("steps must be >= 1 (O.run(0) does not mean zero steps)")

with open(inp) as f:
    head = f.readline().split()
    n = int(head[0]); lx, ly, lz = map(float, head[1:4])
    rows = [list(map(float, f.readline().split())) for _ in range(n)]

O.periodic = True
O.cell.setBox(lx, ly, lz)
mat = O.materials.append(ViscElMat(kn=2.0e4, cn=10.0, ks=4.0e3, cs=2.0,
                                   frictionAngle=math.atan(0.5), density=1.0))
bodies = []
for x, y, z, r, vx, vy, vz in rows:
    b = sphere((x, y, z), r, material=mat, fixed=False)
    b.state.vel = Vector3(vx, vy, vz)
    bodies.append(b)
O.bodies.append(bodies)

O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb()], verletDist=verlet),
    InteractionLoop([Ig2_Sphere_Sphere_ScGeom()],
                    [Ip2_ViscElMat_ViscElMat_ViscElPhys()],
                    [Law2_ScGeom_ViscElPhys_Basic()]),
    NewtonIntegrator(damping=0.0, gravity=(0, 0, 0)),
]
O.dt = 2.0e-4

def ke():
    return sum(0.5 * b.state.mass * b.state.vel.squaredNorm() for b in O.bodies)

def contacts():
    return sum(1 for i in O.interactions
               if i.isReal and i.geom.penetrationDepth > 0)

ke0 = ke()
t0 = time.perf_counter()
O.run(steps, True)
loop = time.perf_counter() - t0
res = {"loop_s": loop, "steps_done": O.iter, "atoms": len(O.bodies),
       "contacts_end": contacts(), "ke_start": ke0, "ke_end": ke(),
       "threads": getattr(O, "numThreads", None)}
with open(out, "w") as f:
    json.dump(res, f)
print("PEER_END " + json.dumps(res))
sys.stdout.flush()
import os
os._exit(0)
