"""Figures of the paper: Fig. 2 (swelling), Fig. 3 (stress-strain for several kc), Fig. 4
(self-healing) and s(e), the contact law (Fig. 1, eq. 1), and the picture of the sample at
tensile failure (where contacts broke and where healing acted) with its ParaView files."""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..simulation import Simulation
from . import common as cm
from . import uniaxial as ux


# ----------------------------------------------------------------------------- contacts

def contact_table(sim: Simulation) -> Dict[Tuple[int, int], Dict[str, Any]]:
    """Particle-particle contacts keyed by the (smaller, larger) particle ids."""
    sim.prepare()
    c = sim.contacts()
    ids = sim.ids
    pp = ~c["is_wall"]
    out = {}
    for k in np.nonzero(pp)[0]:
        a, b = int(ids[c["i"][k]]), int(ids[c["j"][k]])
        out[(min(a, b), max(a, b))] = {"healed": bool(c["healed"][k]), "kc": float(c["kc"][k]),
                                       "f_n": float(c["f_n"][k])}
    return out


def _by_id(sim: Simulation):
    ids = sim.ids
    order = np.argsort(ids)
    pos = sim.positions[order]
    rad = sim.radii[order]
    return ids[order], pos, rad


def failure_state(sim_start: Simulation, sim_fail: Simulation) -> Dict[str, Any]:
    """Contacts broken between two states (by particle ids), per particle counts, and the
    profile of the broken fraction along z."""
    c0 = contact_table(sim_start)
    c1 = contact_table(sim_fail)
    broken = [k for k in c0 if k not in c1]
    new = [k for k in c1 if k not in c0]
    healed = [k for k, v in c1.items() if v["healed"]]
    ids, pos, rad = _by_id(sim_fail)
    index = {int(i): n for n, i in enumerate(ids)}
    nb = np.zeros(len(ids), dtype=np.int32)
    nh = np.zeros(len(ids), dtype=np.int32)
    for a, b in broken:
        nb[index[a]] += 1
        nb[index[b]] += 1
    for a, b in healed:
        nh[index[a]] += 1
        nh[index[b]] += 1
    zlo, zhi = sim_fail.wall("zlo").point[2], sim_fail.wall("zhi").point[2]
    bins = np.linspace(0.0, 1.0, 11)

    def zmid(keys):
        return np.array([0.5 * (pos[index[a], 2] + pos[index[b], 2]) for a, b in keys]) if keys else np.zeros(0)

    zb = (zmid(broken) - zlo) / (zhi - zlo)
    z0 = (zmid(list(c0)) - zlo) / (zhi - zlo) if c0 else np.zeros(0)
    hb, _ = np.histogram(np.clip(zb, 0, 1), bins)
    h0, _ = np.histogram(np.clip(z0, 0, 1), bins)
    frac = np.where(h0 > 0, hb / np.maximum(h0, 1), 0.0)
    centre = 0.5 * (bins[1:] + bins[:-1])
    return {"broken": broken, "new": new, "healed": healed, "n_start": len(c0), "n_end": len(c1),
            "n_broken": len(broken), "n_healed": len(healed), "ids": ids, "pos": pos, "rad": rad,
            "index": index, "broken_per_particle": nb, "healed_per_particle": nh,
            "profile_z": centre, "profile_broken_fraction": frac,
            "z_max_broken": float(centre[int(np.argmax(frac))]) if len(frac) else math.nan}


def _slab_panel(a, st: Mapping[str, Any], sim: Simulation, title: str, show_healed: bool) -> None:
    pos, rad, index = st["pos"], st["rad"], st["index"]
    ymid = 0.5 * (sim.wall("ylo").point[1] + sim.wall("yhi").point[1])
    half = 1.2 * float(np.mean(rad))
    inslab = np.abs(pos[:, 1] - ymid) < half
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle

    sel = np.nonzero(inslab)[0]
    circles = [Circle((pos[i, 0] * 1e6, pos[i, 2] * 1e6), rad[i] * 1e6) for i in sel]
    col = PatchCollection(circles, facecolor="0.88", edgecolor="0.6", lw=0.3)
    a.add_collection(col)

    def segs(keys):
        out = []
        for k1, k2 in keys:
            i, j = index[k1], index[k2]
            m = 0.5 * (pos[i] + pos[j])
            if abs(m[1] - ymid) < half:
                out.append([(pos[i, 0] * 1e6, pos[i, 2] * 1e6), (pos[j, 0] * 1e6, pos[j, 2] * 1e6)])
        return out

    if show_healed:
        a.add_collection(LineCollection(segs(st["healed"]), colors="tab:blue", lw=1.2, label="healed"))
    a.add_collection(LineCollection(segs(st["broken"]), colors="tab:red", lw=1.2, label="broken"))
    a.set_aspect("equal")
    a.autoscale_view()
    a.set(xlabel="x [um]", ylabel="z [um]", title=title)
    a.legend(fontsize=7, loc="upper right")


def plane_profile(sim: Simulation, planes: int = 49) -> Dict[str, Any]:
    """The particle contacts that cross horizontal planes z = const (between the z walls) in a
    state, and their summed tensile strength |f_min| |n_z| (N): the sample's weak planes. A
    bar under uniaxial tension carries the same force through every plane, so it breaks where
    the fewest, weakest contacts cross. Returns z/L of the planes, the counts, the strengths,
    the bulk mean count (planes with 0.25 <= z/L <= 0.75) and the weakest plane near each wall
    (z/L < 0.25, > 0.75) and in the bulk."""
    sim.prepare()
    c = sim.contacts()
    pp = ~c["is_wall"]
    pos = sim.positions
    zi, zj = pos[c["i"][pp], 2], pos[c["j"][pp], 2]
    zmin, zmax = np.minimum(zi, zj), np.maximum(zi, zj)
    fmin = np.abs(c["f_min"][pp]) * np.abs(c["normal"][pp][:, 2])
    zlo, zhi = sim.wall("zlo").point[2], sim.wall("zhi").point[2]
    zs = np.linspace(0.0, 1.0, planes + 2)[1:-1]
    counts, strength = [], []
    for z in zs:
        m = (zmin < zlo + z * (zhi - zlo)) & (zmax >= zlo + z * (zhi - zlo))
        counts.append(int(m.sum()))
        strength.append(float(fmin[m].sum()))
    counts_a = np.asarray(counts, dtype=float)
    # planes between a wall and the centres of its first particle layer are crossed by no
    # particle contact: only planes that some contact crosses count
    has = counts_a > 0
    bulk = has & (zs >= 0.25) & (zs <= 0.75)
    out: Dict[str, Any] = {"z": zs.tolist(), "count": counts, "strength": strength,
                           "bulk_count": float(np.mean(counts_a[bulk])) if bulk.any() else math.nan}
    for name, m in (("low", has & (zs < 0.25)), ("high", has & (zs > 0.75)), ("bulk", bulk)):
        if m.any():
            k = np.nonzero(m)[0][int(np.argmin(counts_a[m]))]
            out[f"weakest_{name}"] = {"z": float(zs[k]), "count": counts[k], "strength": strength[k]}
    return out


def failure_picture(start: os.PathLike, fail: os.PathLike, png: os.PathLike, vtk_dir: os.PathLike,
                    healed: Optional[os.PathLike] = None, healed_start: Optional[os.PathLike] = None,
                    labels: Sequence[str] = ("unhealed at tensile failure", "locally healed")) -> Dict[str, Any]:
    """The sample at tensile failure: a mid-plane (y) slice with the contacts broken since the
    start of loading (red) and, for a healed run, the healed contacts (blue); the profile of
    the broken fraction along the loading axis; and the ParaView files of the same moment
    (VTKSeries of the state plus particles with their broken/healed contact counts and the
    broken contacts as lines)."""
    from ..io.vtk import write_contacts, write_particles
    from ..writers import VTKSeries

    s0 = Simulation.load(start)
    s1 = Simulation.load(fail)
    st = failure_state(s0, s1)
    panels = [(st, s1, labels[0], False)]
    sth = None
    if healed is not None:
        sh = Simulation.load(healed)
        sth = failure_state(Simulation.load(healed_start) if healed_start else s0, sh)
        panels.append((sth, sh, labels[1], True))
    fig, ax = cm.new_figure(4.2 * (len(panels) + 1), 4.4, ncols=len(panels) + 1)
    for k, (stt, sim, lab, sh_) in enumerate(panels):
        _slab_panel(ax[0, k], stt, sim, lab, sh_)
    a = ax[0, -1]
    a.plot(st["profile_broken_fraction"], st["profile_z"], "o-", color="tab:red", label=labels[0])
    if sth is not None:
        a.plot(sth["profile_broken_fraction"], sth["profile_z"], "s--", color="tab:blue", label=labels[1])
    a.set(xlabel="fraction of contacts broken", ylabel="z / L (bottom to top wall)",
          title="where the sample broke")
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    cm.save_figure(fig, png)
    vtk_dir = Path(vtk_dir)
    VTKSeries(vtk_dir, prefix="failure_").write(s1)
    for tag, stt in (("failure", st), ("healed", sth)):
        if stt is None:
            continue
        write_particles(vtk_dir / f"{tag}_damage_particles.vtu", stt["pos"], stt["rad"],
                        {"id": stt["ids"].astype(np.int64), "broken_contacts": stt["broken_per_particle"],
                         "healed_contacts": stt["healed_per_particle"]})
        pairs = np.array([(stt["index"][a], stt["index"][b]) for a, b in stt["broken"]], dtype=np.int64).reshape(-1, 2)
        write_contacts(vtk_dir / f"{tag}_broken_contacts.vtu", stt["pos"], pairs,
                       {"broken": np.ones(len(pairs), dtype=np.uint8)})
    if sth is not None:
        VTKSeries(vtk_dir, prefix="healed_").write(sh)
    out = {"png": str(png), "vtk_dir": str(vtk_dir), "n_broken": st["n_broken"], "n_start": st["n_start"],
           "z_max_broken": st["z_max_broken"],
           "broken_fraction_profile": st["profile_broken_fraction"].tolist()}
    if sth is not None:
        out.update(healed_n_healed=sth["n_healed"], healed_n_broken=sth["n_broken"],
                   healed_z_max_broken=sth["z_max_broken"])
    return out


def failure_restart(unhealed: Mapping[str, Any], drop: float = 0.7) -> str:
    """The saved state of a tension run just after failure: the first saved strain past the
    peak where |stress| <= drop |peak| (else the final state)."""
    c = ux.read_curve(unhealed["csv"])
    e, s = np.asarray(c["strain"]), np.asarray(c["sigma_axial_sigma0"])
    ip = int(np.argmin(s))  # tension: most negative
    post = np.nonzero((np.arange(len(s)) > ip) & (np.abs(s) <= drop * abs(s[ip])))[0]
    saved = sorted(((float(k), v) for k, v in unhealed.get("restarts", {}).items()), key=lambda x: -x[0])
    if len(post):
        eps_f = e[int(post[0])]
        for k, path in saved:  # strains are negative: first saved beyond eps_f
            if k <= eps_f and Path(path).exists():
                return path
    return unhealed["final_restart"]


# ----------------------------------------------------------------------------- paper figures

def fig2(path: os.PathLike, panels: Sequence[Tuple[str, Sequence[Tuple[str, Mapping]]]]) -> str:
    """Fig. 2: v against p d/k1, one panel per parameter family."""
    from .swelling import _draw

    fig, ax = cm.new_figure(5.0 * len(panels), 4.2, ncols=len(panels))
    for k, (title, curves) in enumerate(panels):
        _draw(ax[0, k], curves)
        ax[0, k].set_title(title)
    return cm.save_figure(fig, path)


def fig3(path: os.PathLike, curves: Sequence[Tuple[str, Mapping, Mapping]]) -> str:
    """Fig. 3: axial stress against strain, compression (positive) and tension (negative)."""
    fig, ax = cm.new_figure(6.4, 4.6)
    a = ax[0, 0]
    colors = {}
    for label, c, kw in curves:
        kw = dict(kw)
        if label in colors:
            kw.setdefault("color", colors[label])
            lab = None
        else:
            lab = label
        ln, = a.plot(c["strain"], c["sigma_axial_sigma0"], label=lab, **kw)
        colors.setdefault(label, ln.get_color())
    a.axhline(0, color="k", lw=0.5)
    a.axvline(0, color="k", lw=0.5)
    a.set(xlabel="axial strain (L0 - L)/L0", ylabel="axial stress / sigma_0",
          title="uniaxial compression (+) and tension (-)")
    a.grid(alpha=0.3)
    a.legend(fontsize=7, title="kc/k2", title_fontsize=7)
    return cm.save_figure(fig, path)


def s_of_e(path: os.PathLike, tables: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    """Healing strength s against healing strain e, both references, both modes."""
    fig, ax = cm.new_figure(9.0, 4.0, ncols=2)
    for k, (ref, title) in enumerate((("strong_unhealed", "sigma_max strong, eps_max unhealed"),
                                      ("unhealed", "both from the unhealed curve"))):
        a = ax[0, k]
        for mode, rows in tables.items():
            e = [r[f"e_{ref}"] for r in rows]
            s = [r[f"s_{ref}"] for r in rows]
            a.plot(e, s, "o-" if mode == "compression" else "s--", label=mode)
        a.axhline(1.0, color="k", lw=0.5)
        a.axhline(0.4, color="0.5", lw=0.5, ls=":")
        a.set(xlabel="e = eps_SH / eps_max", ylabel="s = sigma_SH / sigma_max", title=title)
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    return cm.save_figure(fig, path)


def contact_law(path: os.PathLike, k2: float = 5e4, k1_k2: float = 0.5, r: float = 5e-6,
                kc_values: Sequence[float] = (0.0, 0.2, 1.0, 5.0)) -> str:
    """Review Fig. 1 and eq. (1): force against overlap for a loading/unloading/tension cycle
    (several kc), and the healing potential -c/p_max against Phi for the review's kc."""
    from .. import contact
    from ..material import Material

    fig, ax = cm.new_figure(10.0, 4.0, ncols=2)
    a = ax[0, 0]
    for kc in kc_values:
        m = Material.from_ratios(k2=k2, k1_k2=k1_k2, kc_k2=kc, phi_f=0.05)
        cy = contact.cycle(m, r, r)
        a.plot(cy["overlap"] / r, cy["force"] / (k2 * r), label=f"kc/k2={kc:g}")
    a.axhline(0, color="k", lw=0.5)
    a.set(xlabel="overlap / R", ylabel="f / (k2 R)", title="contact law (review Fig. 1)")
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    a = ax[0, 1]
    phi = np.linspace(0, 1, 101)
    for kt in (0, 0.1, 0.2, 0.4, 0.5, 0.6, 1, 2, 5, 20):
        a.plot(phi, contact.healing_potential(phi, 0.2, kt), label=f"{kt:g}")
    a.set(xlabel="Phi = p / p_max", ylabel="-c / p_max", title="healing potential, kappa_1 = 1/5 (eq. 1)")
    a.grid(alpha=0.3)
    a.legend(fontsize=6, title="kc/k2", title_fontsize=6, ncol=2)
    return cm.save_figure(fig, path)
