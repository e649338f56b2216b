"""Physics of the protocols at small scale (a few hundred particles, coarse rates).

The default run takes about a minute on two cores; the paper-scale runs are marked slow.
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import pytest

import sinterdem as sd
from sinterdem.protocols import common as cm
from sinterdem.protocols import efficiency as eff
from sinterdem.protocols import healing as hl
from sinterdem.protocols import preparation as prep
from sinterdem.protocols import swelling as sw
from sinterdem.protocols import uniaxial as ux
from sinterdem.runner import Interrupted

QUICK_PREP = dict(n=250)


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    d = tmp_path_factory.mktemp("prep")
    res = prep.prepare(d, scale="quick", progress=False, vtk=False, **QUICK_PREP)
    return d, res


@pytest.fixture(scope="module")
def healing_run(prepared, tmp_path_factory):
    """Tension: unhealed, strong (kc/k2 = 20 from the start), healed at zero strain and at
    e = 0.5 of the unhealed peak strain."""
    d = tmp_path_factory.mktemp("heal")
    _, pr = prepared
    return hl.self_healing(pr["restart"], d, mode="tension", strains=[0.0], e_values=[0.5], scale="quick",
                           eps_max=0.04, rate=2500.0, grid=16, progress=False)


# ----------------------------------------------------------------------------- preparation

def test_servo_reaches_and_holds_pressure(prepared):
    d, res = prepared
    s1 = res["stage1"]
    assert s1["criterion_met"]
    for name, s in s1["wall_stress_sigma0"].items():
        assert s == pytest.approx(0.04, rel=0.01), name
    # the volume average agrees with the walls in the quasi-static state
    assert s1["p_sigma0"] == pytest.approx(0.04, rel=0.03)
    # held: 20000 further steps under the same servo change the wall stress and v very little
    sim = sd.Simulation.load(d / "stage1.restart")
    sim.run(20000)
    s0 = sim.meta["protocol"]["sigma0"]
    for w in sim.walls:
        assert w.stress / s0 == pytest.approx(0.04, rel=0.02), w.name
    assert sim.volume_fraction() == pytest.approx(s1["v"], rel=0.005)
    # a dense, well connected packing (review: v = 0.676, C = 7.17 at N ~ 1000)
    assert 0.62 < s1["v"] < 0.70
    assert s1["C"] > 5.5


def test_sigma0_is_k1_over_twice_the_samples_mean_radius(prepared):
    """The spec's sigma_0 = k1/(2 R_mean) with R_mean the sample's mean radius (it took the
    nominal R until a review found the docs and spec saying R_mean)."""
    _, pr = prepared
    sim = sd.Simulation.load(pr["restart"])
    m = sim.meta["protocol"]
    assert m["R_mean"] == pytest.approx(float(np.mean(sim.radii)), rel=1e-12)
    assert m["R_mean"] != m["R_nominal"]
    assert m["sigma0"] == pytest.approx(m["k1"] / (2.0 * m["R_mean"]), rel=1e-15)


def test_stage2_relaxes_to_small_confinement(prepared):
    _, res = prepared
    s2 = res["stage2"]
    assert s2["criterion_met"]
    for name, s in s2["wall_stress_sigma0"].items():
        assert s == pytest.approx(4e-5, rel=0.3), name
    # released: lower density than under pressure, but still a connected solid
    assert s2["v"] < res["stage1"]["v"]
    assert s2["v"] > 0.55
    assert s2["C_no_rattlers_min2"] > 3.5


def test_adhesion_holds_the_sample_together(prepared, tmp_path):
    """At near-zero confinement only adhesion gives the sample tensile strength: with kc = 0
    the axial stress never becomes tensile (beyond noise), with kc/k2 = 1/5 it carries a
    tensile stress of the order of 1e-3 sigma_0."""
    _, pr = prepared
    kw = dict(mode="tension", eps_max=0.02, rate=4000.0, scale="quick", progress=False)
    weak = ux.uniaxial(pr["restart"], tmp_path / "kc0", kc_k2=0.0, **kw)
    glued = ux.uniaxial(pr["restart"], tmp_path / "kc02", **kw)
    assert glued["peak_sigma0"] < -3e-4
    assert weak["peak_sigma0"] > -2e-5
    assert abs(glued["peak_sigma0"]) > 20 * abs(weak["peak_sigma0"])


def test_resume_skips_finished_stage(prepared):
    d, res = prepared
    t = time.monotonic()
    again = prep.prepare(d, scale="quick", progress=False, vtk=False, **QUICK_PREP)
    assert time.monotonic() - t < 2.0
    assert again["stage2"]["v"] == res["stage2"]["v"]


# ----------------------------------------------------------------------------- uniaxial

def test_tensile_peak_below_compressive_peak(prepared, healing_run, tmp_path):
    _, pr = prepared
    comp = ux.uniaxial(pr["restart"], tmp_path / "c", mode="compression", eps_max=0.05, rate=2500.0,
                       scale="quick", progress=False)
    ten = healing_run["unhealed"]
    assert comp["peak_sigma0"] > 0 and ten["peak_sigma0"] < 0
    assert comp["strain_at_peak"] > 0 and ten["strain_at_peak"] < 0
    # review: about five times (Luding 2008: 6-7); here at least twice
    assert comp["peak_sigma0"] > 2.0 * abs(ten["peak_sigma0"])
    # the initial stiffness is set by the preparation: similar in tension and compression
    assert comp["stiffness_sigma0"] > 0 and ten["stiffness_sigma0"] > 0
    assert 0.2 < comp["stiffness_sigma0"] / ten["stiffness_sigma0"] < 5
    # wall stress and volume average agree (quasi-static)
    assert comp["peak_volume_sigma0"] == pytest.approx(comp["peak_sigma0"], rel=0.05)
    # the time series has the strain and stress columns
    c = ux.read_curve(comp["csv"])
    for col in ("strain", "sigma_axial_sigma0", "sigma_zz_sigma0", "sigma_xx", "volume_fraction", "C", "E_kin"):
        assert col in c
    assert c["strain"][-1] == pytest.approx(0.05, rel=1e-3)
    # the lateral walls keep p_s (spec): at the preparation's gain they lagged the lateral
    # expansion by several p_s (median 11.5 p_s in a review's quick compression), at 30 times
    # it 1.0-1.4 p_s
    p_s = 4e-5
    for curve in (c, ux.read_curve(ten["csv"])):
        lateral = np.asarray(curve["lateral_stress_sigma0"]) / p_s
        assert np.median(lateral) < 2.0 and lateral.max() < 4.0, (np.median(lateral), lateral.max())
    assert cm.read_json(tmp_path / "c" / "done.json")["config"]["lateral_gain"] == ux.LATERAL_GAIN == 30.0


# ----------------------------------------------------------------------------- healing

def _branch(run, eps):
    return min(run["branches"], key=lambda b: abs(b["eps_heal"] - eps))


def test_healed_curve_above_unhealed(healing_run):
    un = ux.read_curve(healing_run["unhealed"]["csv"])
    b = [b for b in healing_run["branches"] if abs(b["eps_heal"]) > 1e-6]
    assert b, healing_run["branches"]
    b = b[0]
    h = ux.read_curve(b["csv"])
    e = np.asarray(h["strain"])
    after = e < b["eps_heal"] - 0.002  # tension: strains beyond the healing strain
    su = np.interp(-e[after], -np.asarray(un["strain"]), un["sigma_axial_sigma0"])
    sh = np.asarray(h["sigma_axial_sigma0"])[after]
    # tensile stresses are negative: healed carries more tension than unhealed
    assert np.mean(sh < su) > 0.9
    assert b["peak_after_sigma0"] < 2.0 * healing_run["unhealed"]["peak_sigma0"]
    # bounded by the strong envelope (within noise), s between 0.3 and 1.1
    row = next(r for r in healing_run["efficiency"] if abs(r["eps_SH"] - b["eps_heal"]) < 1e-12)
    assert 0.3 < row["s_strong_unhealed"] < 1.1
    assert row["e_strong_unhealed"] == pytest.approx(0.5, abs=0.1)
    assert b["n_healed"] > 0


def test_healing_at_zero_strain_equals_strong_sample(healing_run):
    """Healing all contacts at zero strain (branch from the restart saved at eps = 0) is the
    strong sample (kc/k2 = 20 set before the loading): the same contacts get the same kc
    at the same step, so the curves must agree to round-off; we allow 1e-6 of the peak
    (far below the 1e-3 run-to-run scatter of a changed protocol)."""
    b0 = _branch(healing_run, 0.0)
    assert abs(b0["eps_heal"]) < 1e-9
    strong = ux.read_curve(healing_run["strong"]["csv"])
    healed = ux.read_curve(b0["csv"])
    n = min(len(strong["strain"]), len(healed["strain"]))
    assert n > 50
    assert np.allclose(strong["strain"][:n], healed["strain"][:n], rtol=0, atol=1e-12)
    scale = abs(healing_run["strong"]["peak_sigma0"])
    diff = np.max(np.abs(np.asarray(strong["sigma_axial_sigma0"][:n]) - np.asarray(healed["sigma_axial_sigma0"][:n])))
    assert diff <= 1e-6 * scale
    assert b0["peak_after_sigma0"] == pytest.approx(healing_run["strong"]["peak_sigma0"], rel=1e-6)


def test_local_healing_heals_only_near_limit(prepared, healing_run, tmp_path):
    un = healing_run["unhealed"]
    from pathlib import Path

    saved = sorted(Path(un["csv"]).parent.glob("restarts/eps_-*.restart"))
    restart = saved[2]  # an early strain of the unhealed tension run
    b = hl.heal_branch(restart, tmp_path / "local", 20.0, where="near_tensile_limit", fraction=0.9,
                       repeat_every=1000, progress=False)
    sim = sd.Simulation.load(b["final_restart"])
    c = sim.contacts()
    pp = ~c["is_wall"]
    healed = c["healed"][pp]
    assert 0 < b["n_healed"]
    assert 0 < healed.sum() < pp.sum()  # some, not all
    k2 = sim.meta["protocol"]["k2"]
    assert np.allclose(c["kc"][pp][healed], 20 * k2)
    # contacts formed after healing keep the material's kc (local healing does not change it)
    assert sim.pair_material().kc == pytest.approx(0.2 * k2)


def test_a_healing_branch_books_its_losses_from_the_healing_on(healing_run, tmp_path):
    """`heal_branch(track_losses=True)` from a restart of an untracked loading: the branch's
    losses by mechanism add up to the ledger's residual over the branch (independent code),
    and its curve is the untracked branch's; efficiency rows carry them."""
    from pathlib import Path

    un = healing_run["unhealed"]
    restart = sorted(Path(un["csv"]).parent.glob("restarts/eps_-*.restart"))[2]
    plain = hl.heal_branch(restart, tmp_path / "plain", 20.0, progress=False)
    res = hl.heal_branch(restart, tmp_path / "tracked", 20.0, progress=False, track_losses=True)
    assert "losses" not in plain and res["losses"]["plastic"] > 0
    c = ux.read_curve(res["csv"])
    booked = sum(c[f"E_diss_{k}"] for k in ("viscous", "friction", "plastic", "background"))
    assert booked[0] == 0.0 and booked[-1] == pytest.approx(res["losses"]["total"], rel=1e-12)
    assert booked[-1] == pytest.approx(c["E_diss"][-1] - c["E_diss"][0], rel=2e-2)
    assert ux.read_curve(plain["csv"])["sigma_axial_sigma0"] == pytest.approx(c["sigma_axial_sigma0"], rel=1e-12)
    row = eff.efficiency(healing_run["unhealed"], healing_run["strong"], [res])[0]
    assert row["E_diss_after_heal_total"] == res["losses"]["total"]
    assert not any(k.startswith("E_diss") for k in eff.efficiency(healing_run["unhealed"],
                                                                    healing_run["strong"], [plain])[0])


def test_preparation_books_each_stages_losses_when_asked(tmp_path):
    """`prepare(track_losses=True)`: each stage's losses by mechanism add up to the ledger's
    residual over that stage; the sample is the untracked run's, bit for bit, and its
    restart does not track."""
    kw = dict(scale="quick", progress=False, vtk=False, n=80)
    plain = prep.prepare(tmp_path / "plain", **kw)
    res = prep.prepare(tmp_path / "tracked", track_losses=True, **kw)
    assert "losses" not in plain["stage1"] and "losses" not in plain["stage2"]
    for st in ("stage1", "stage2"):
        c = ux.read_curve(tmp_path / "tracked" / f"{st}.csv")
        booked = sum(c[f"E_diss_{k}"] for k in ("viscous", "friction", "plastic", "background"))
        assert booked[-1] - booked[0] == pytest.approx(res[st]["losses"]["total"], rel=1e-9)
        assert res[st]["losses"]["total"] == pytest.approx(c["E_diss"][-1] - c["E_diss"][0], rel=2e-3), st
        assert res[st]["v"] == plain[st]["v"] and res[st]["C"] == plain[st]["C"]
    assert not sd.Simulation.load(res["restart"]).track_losses


# ----------------------------------------------------------------------------- swelling

def test_swelling_density_rises_with_pressure(tmp_path):
    r = sw.swelling(tmp_path / "sw", scale="quick", progress=False)
    v = r["v_at"]
    assert r["v_end"] >= 0.75
    assert v["0.001"] < v["0.01"] < v["0.04"] < v["0.1"]
    assert 0.3 < v["0.001"] < 0.66
    d = sw.read(r["csv"])
    assert np.all(np.diff(d["radius"]) >= 0)  # radii only grow
    # masses follow the radii: the growth keeps rho (checked on the final state)
    sim = sd.Simulation.load(tmp_path / "sw" / "final.restart")
    m = sim.masses
    a = sim.radii
    assert np.allclose(m, 2000.0 * 4.0 / 3.0 * math.pi * a**3, rtol=1e-12)


# ----------------------------------------------------------------------------- analysis, CLI

def test_curve_analysis_and_efficiency():
    e = np.linspace(0, 0.05, 501)
    s = np.where(e < 0.02, 1.0 * e, 0.02 - 0.5 * (e - 0.02))
    a = cm.curve_analysis(e, s, 1.0)
    assert a["peak"] == pytest.approx(0.02, rel=1e-3)
    assert a["strain_at_peak"] == pytest.approx(0.02, rel=1e-3)
    assert a["stiffness"] == pytest.approx(1.0, rel=1e-9)
    t = cm.curve_analysis(-e, -s, -1.0)
    assert t["peak"] == pytest.approx(-0.02, rel=1e-3) and t["stiffness"] == pytest.approx(1.0, rel=1e-9)
    rows = eff.efficiency({"peak_sigma0": -0.001, "strain_at_peak": -0.01},
                          {"peak_sigma0": -0.008, "strain_at_peak": -0.03},
                          [{"eps_heal": -0.005, "peak_after_sigma0": -0.006}])
    r = rows[0]
    assert r["e_strong_unhealed"] == pytest.approx(0.5) and r["s_strong_unhealed"] == pytest.approx(0.75)
    assert r["e_unhealed"] == pytest.approx(0.5) and r["s_unhealed"] == pytest.approx(6.0)
    assert r["e_strong"] == pytest.approx(1 / 6) and r["s_strong"] == pytest.approx(0.75)


def test_cli_commands_and_interrupt(capsys, tmp_path):
    from sinterdem.protocols import cli

    ap = argparse.ArgumentParser(prog="sinterdem")
    sub = ap.add_subparsers(dest="command", required=True)
    cli.add_commands(sub)
    for argv in (["demo", "--out", "x", "--quiet"], ["paper", "--quick", "--no-resume"], ["swelling", "--quick"],
                 ["prepare", "--quick", "--threads", "2"], ["uniaxial", "--sample", "s", "--mode", "tension"],
                 ["heal", "--sample", "s", "--e-values", "0.5 1"]):
        args = ap.parse_args(argv)
        assert callable(args.func)
    args = ap.parse_args(["paper", "--quick", "--no-resume"])
    assert args.resume is False and args.quick is True

    def boom(a):
        raise Interrupted("stage 'x' interrupted at step 5", restart=str(tmp_path / "x.ckpt"))

    rc = cli._guard(boom)(argparse.Namespace(quiet=True))
    assert rc == 130
    assert "x.ckpt" in capsys.readouterr().err


# ----------------------------------------------------------------------------- differences to the review

def test_contact_loss_and_weak_planes(prepared):
    """The diagnostics behind the report's causes: stage 2 loses the weak contacts of the
    compacted packing (more of the low-force ones than of the high-force ones), and the
    plane profile counts contacts crossing z planes, fewest next to the flat z walls."""
    from sinterdem.protocols import figures as fg

    d, res = prepared
    cl = prep.contact_loss(d / "stage1.restart", res["restart"])
    assert cl["kept"] + cl["lost"] == cl["n_stage1"]
    assert cl["n_stage2"] == cl["kept"] + cl["new"]
    assert cl["n_stage1"] == pytest.approx(res["stage1"]["C"] * res["N"] / 2, abs=1)
    cls = [c for c in cl["classes"] if c["n"] >= 5]
    assert cls[0]["lost_fraction"] > cls[-1]["lost_fraction"]
    assert cl["f_lost_over_mean"] < 1.0 < cl["f_kept_over_mean"]
    pl = fg.plane_profile(sd.Simulation.load(res["restart"]))
    assert len(pl["z"]) == len(pl["count"]) == len(pl["strength"])
    assert pl["bulk_count"] > 0
    assert pl["weakest_bulk"]["count"] > 0


def test_relax_mu_option_reuses_stage1_and_restores_friction(prepared, tmp_path):
    """relax_mu: the stage-2 relaxation with another friction; stage 1 is reused (its marker
    ignores stage-2 parameters), the saved sample has Table 2's mu = 1 again, and without
    friction during the relaxation more contacts survive it."""
    import shutil

    d, res = prepared
    for f in ("stage1.restart", "stage1.json"):
        shutil.copy(d / f, tmp_path / f)
    r = prep.prepare(tmp_path, scale="quick", progress=False, vtk=False, relax_mu=0.0, **QUICK_PREP)
    assert r["stage1"]["v"] == res["stage1"]["v"]  # reused, not recomputed
    sim = sd.Simulation.load(r["restart"])
    assert sim.pair_material().mu_s == pytest.approx(1.0)
    assert sim.pair_material().kc == pytest.approx(0.2 * sim.meta["protocol"]["k2"])
    assert r["stage2"]["C"] > res["stage2"]["C"]
    # the default's done-marker key is unchanged by the new (unset) option
    again = prep.prepare(d, scale="quick", progress=False, vtk=False, **QUICK_PREP)
    assert again["stage2"]["C"] == res["stage2"]["C"]


def test_stiffness_windows():
    e = np.linspace(0, 0.01, 101)
    s = 0.5 * e - 10.0 * e**2
    w = cm.stiffness_windows(e, s, (2.5e-4, 1e-3, 5e-3))
    assert list(w) == ["0.00025", "0.001", "0.005"]
    assert w["0.00025"] == pytest.approx(0.5, abs=0.01)
    assert w["0.00025"] > w["0.001"] > w["0.005"]
    assert math.isnan(cm.stiffness_windows(e[:2], s[:2], (1e-4,))["0.0001"])


def test_report_states_causes_of_differences(tmp_path):
    """Every report prints, next to the numbers that differ from the review's, the cause and
    its evidence (and this run's own diagnostics when it has them)."""
    from sinterdem.protocols import report as rp

    st = {"v": 0.61, "C": 4.6, "C_no_rattlers": 0.0, "C_no_rattlers_min2": 4.6, "p_sigma0": 4e-5}
    cl = {"n_stage1": 100, "n_stage2": 70, "kept": 68, "lost": 32, "new": 2, "wall_contacts_stage1": 10,
          "wall_contacts_stage2": 5, "f_lost_over_mean": 0.4, "f_kept_over_mean": 1.3, "delta_max_lost_R": 0.03,
          "delta_max_kept_R": 0.07, "classes": [{"f_lo": 0.0, "f_hi": 0.25, "n": 10, "lost_fraction": 0.9},
                                               {"f_lo": 2.0, "f_hi": None, "n": 10, "lost_fraction": 0.0}]}
    res = {"scale": "quick", "prep": {"N": 100, "dt": 1e-10, "gain": 1e-8, "max_speed": 1.0, "prep_mu": 0.0,
                                      "width": 0.05, "stage1": st, "stage2": st, "contact_loss": cl},
           "fig3": [{"kc_k2": 0.2, "mode": "compression", "rate": 500.0, "peak_sigma0": 0.006, "strain_at_peak": 0.02,
                     "stiffness_sigma0": 0.4, "peak_volume_sigma0": 0.006,
                     "stiffness_windows": {"0.00025": 0.46, "0.001": 0.44, "0.005": 0.40}}],
           "fig4": {"tension": {"unhealed": {"kc_k2": 0.2, "peak_sigma0": -0.0013, "strain_at_peak": -0.011,
                                             "stiffness_sigma0": 0.3},
                                "strong": {"kc_k2": 20.0, "peak_sigma0": -0.0072, "strain_at_peak": -0.035,
                                           "stiffness_sigma0": 0.4},
                                "efficiency": eff.efficiency({"peak_sigma0": -0.0013, "strain_at_peak": -0.011},
                                                             {"peak_sigma0": -0.0072, "strain_at_peak": -0.035},
                                                             [{"eps_heal": -0.011, "peak_after_sigma0": -0.006}])}},
           "failure": {"n_broken": 10, "n_start": 100, "z_max_broken": 0.85, "vtk_dir": "v",
                       "planes": {"bulk_count": 135.0, "weakest_low": {"z": 0.1, "count": 99, "strength": 0.09},
                                  "weakest_high": {"z": 0.88, "count": 96, "strength": 0.1},
                                  "weakest_bulk": {"z": 0.26, "count": 121, "strength": 0.12}}}}
    from pathlib import Path

    text = Path(rp.write_report(tmp_path, res)).read_text()
    for cause in (rp.CAUSE_STAGE2, rp.CAUSE_CI, rp.CAUSE_HEALING, rp.CAUSE_FAILURE):
        assert cause in text
    assert "stage 2 lost 32 (32 %)" in text
    assert "0.460 (0.00025)" in text
    assert "z/L = 0.88, 96 contacts" in text


# ----------------------------------------------------------------------------- slow (paper scale)

@pytest.mark.slow
def test_demo_runs_and_shows_healing(tmp_path):
    from sinterdem.protocols.demo import demo

    s = demo(tmp_path / "demo", progress=False)
    assert s["healed_above_unhealed"]
    assert s["wall_time_s"] < 300
    summary = json.loads((tmp_path / "demo" / "summary.json").read_text())
    assert summary["N"] == s["N"] and (tmp_path / "demo" / "demo.png").exists()


@pytest.mark.slow
def test_paper_scale_preparation(tmp_path):
    r = prep.prepare(tmp_path / "prep", scale="paper", progress=False)
    assert r["stage1"]["v"] == pytest.approx(0.676, abs=0.02)
    assert r["stage1"]["C"] == pytest.approx(7.17, rel=0.1)
    assert r["stage2"]["v"] == pytest.approx(0.63, abs=0.04)


@pytest.mark.slow
def test_paper_quick_end_to_end(tmp_path):
    from sinterdem.protocols.paper import paper

    r = paper(tmp_path / "paper", scale="quick", scheduler="inline", progress=False)
    assert (tmp_path / "paper" / "report.md").exists()
    assert r["fig3_ratio"]


# ----------------------------------------------------------------------------- interrupts at exact steps

class _InterruptAt:
    """The compiled core, but a run that reaches `step` stops there as a signal would (after
    whole steps): the cases a timed signal hits only now and then."""

    def __init__(self, core, step):
        object.__setattr__(self, "_c", core)
        object.__setattr__(self, "_at", step)

    def __getattr__(self, name):
        return getattr(self._c, name)

    def __setattr__(self, name, value):
        setattr(self._c, name, value)

    def run(self, n, signal_check):
        if self._at is not None and self._c.step < self._at <= self._c.step + n:
            self._c.run(self._at - self._c.step, signal_check)
            object.__setattr__(self, "_at", None)
            raise KeyboardInterrupt("SIGTERM")
        return self._c.run(n, signal_check)


def _interrupt_loads_at(monkeypatch, step):
    real = sd.Simulation.load.__func__

    def load(cls, path, threads=1):
        sim = real(cls, path, threads)
        sim._core = _InterruptAt(sim._core, step)
        return sim

    monkeypatch.setattr(sd.Simulation, "load", classmethod(load))


def test_interrupt_at_a_row_keeps_the_row(tmp_path):
    sim = sd.Simulation(box=((0, 0, 0), (10, 10, 10)), dt=1e-3)
    sim.add_species("g", sd.Material(k1=1e4, k2=1e4, density=1.0))
    sim.add_particles([[2.0, 2.0, 2.0], [5.0, 5.0, 5.0]], [0.5, 0.5])
    rows = []
    sim.add_updater(lambda s: rows.append(s.step), sd.Periodic(10))
    sim._core = _InterruptAt(sim._core, 30)
    with pytest.raises(KeyboardInterrupt):
        sim.run(100)
    # the step it stopped at is whole: what was due there ran, as without the interrupt
    assert sim.step == 30 and rows == [10, 20, 30]


def test_a_signal_during_a_steps_operations_waits_for_them(tmp_path):
    import os
    import signal

    sim = sd.Simulation(box=((0, 0, 0), (10, 10, 10)), dt=1e-3)
    sim.add_species("g", sd.Material(k1=1e4, k2=1e4, density=1.0))
    sim.add_particles([[2.0, 2.0, 2.0], [5.0, 5.0, 5.0]], [0.5, 0.5])
    rows = []

    def first(s):
        rows.append(("first", s.step))
        if s.step == 20:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C between two operations of a step

    sim.add_updater(first, sd.Periodic(10))
    sim.add_updater(lambda s: rows.append(("second", s.step)), sd.Periodic(10))
    # Python installs its Ctrl-C handler only where SIGINT was not ignored at its start, and a
    # shell's background job starts with it ignored (this test once failed there)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            sim.run(100)
    finally:
        signal.signal(signal.SIGINT, old)
    # both operations of step 20 ran, each once, and the interrupt came after them
    assert sim.step == 20
    assert rows == [("first", 10), ("second", 10), ("first", 20), ("second", 20)]


def test_uniaxial_interrupted_at_a_save_step_resumes_exactly(prepared, tmp_path, monkeypatch):
    _, pr = prepared
    kw = dict(mode="tension", eps_max=0.01, rate=2500.0, save_at=[0.005], scale="quick", progress=False)
    ref = ux.uniaxial(pr["restart"], tmp_path / "ref", **kw)
    at = sd.Simulation.load(ref["restarts"]["-0.005000"]).step
    for stop in (at, at - 1):  # at the save's step (before it runs), and one step before
        out = tmp_path / f"cut{stop}"
        with monkeypatch.context() as m:
            _interrupt_loads_at(m, stop)
            with pytest.raises(Interrupted):
                ux.uniaxial(pr["restart"], out, **kw)
        res = ux.uniaxial(pr["restart"], out, **kw)
        assert (out / "uniaxial.csv").read_text() == (tmp_path / "ref" / "uniaxial.csv").read_text(), stop
        saved = out / "restarts" / ux.restart_name(-0.005)
        assert saved.read_bytes() == (tmp_path / "ref" / "restarts" / ux.restart_name(-0.005)).read_bytes()
        assert res["peak_sigma0"] == ref["peak_sigma0"] and res["stiffness_sigma0"] == ref["stiffness_sigma0"]


def test_swelling_interrupted_mid_row_and_at_a_row_resumes_exactly(tmp_path, monkeypatch):
    kw = dict(scale="quick", progress=False, n_side=4, rows=20)
    ref = sw.swelling(tmp_path / "ref", **kw)
    d = sw.read(tmp_path / "ref" / "swelling.csv")
    steps = [int(s) for s in d["step"]]
    row, mid = steps[5], (steps[5] + steps[6]) // 2
    for stop in (row, mid):
        out = tmp_path / f"cut{stop}"
        with monkeypatch.context() as m:
            # the first leg builds its simulation (no restart to load): interrupt it there
            real_build = sw.build

            def build(cfg, threads=1, _stop=stop):
                sim = real_build(cfg, threads=threads)
                sim._core = _InterruptAt(sim._core, _stop)
                return sim

            m.setattr(sw, "build", build)
            with pytest.raises(Interrupted):
                sw.swelling(out, **kw)
        res = sw.swelling(out, **kw)
        assert (out / "swelling.csv").read_text() == (tmp_path / "ref" / "swelling.csv").read_text(), stop
        for k in ("v_end", "C_end", "steps", "v_at", "v_low"):
            assert res[k] == ref[k], (stop, k)


def test_inline_points_get_the_commands_threads_and_resume(tmp_path):
    runner = tmp_path / "rec.py"
    runner.write_text("def rec(config, outdir):\n    return {'threads': config['threads'], 'resume': config['resume']}\n")
    out = cm.run_points(f"{runner}:rec", {"a": 1}, [("x", [1, 2])], tmp_path / "pts", scheduler="inline",
                        progress=False, resume=False, threads=3)
    assert [(r["threads"], r["resume"]) for r in out] == [(3, False), (3, False)]


def test_scheduled_points_get_the_commands_threads(tmp_path):
    """On a Dask scheduler ('sync' here) each point runs with the command's --threads too."""
    pytest.importorskip("dask")
    runner = tmp_path / "rec.py"
    runner.write_text("def rec(config, outdir):\n    return {'threads': config['threads']}\n")
    out = cm.run_points(f"{runner}:rec", {"a": 1}, [("x", [1, 2])], tmp_path / "pts", scheduler="sync",
                        progress=False, threads=2)
    assert [r["threads"] for r in out] == [2, 2]


def test_a_lowered_kc_is_relaxed_at_ps_before_loading(prepared, tmp_path):
    """Lowering kc on the prepared sample releases the contacts it held in tension: without
    a relaxation the axial stress jumps far above p_s before any strain (a transient in the
    curve's start and in C_i); with it (the default where kc is lowered) the loading starts
    from rest at p_s. A raised kc changes no force and is not relaxed (the same curve)."""
    _, pr = prepared
    kw = dict(mode="compression", eps_max=0.002, rate=4000.0, scale="quick", progress=False)
    relaxed = ux.uniaxial(pr["restart"], tmp_path / "relaxed", kc_k2=0.05, **kw)
    plain = ux.uniaxial(pr["restart"], tmp_path / "plain", kc_k2=0.05, relax=False, **kw)
    raised = ux.uniaxial(pr["restart"], tmp_path / "raised", kc_k2=1.0, **kw)
    raised_forced = ux.uniaxial(pr["restart"], tmp_path / "raised_relaxed", kc_k2=1.0, relax=True, **kw)
    assert relaxed["relax"]["met"] and relaxed["relax"]["steps"] > 0
    assert relaxed["relax"]["energy_ratio"] < ux.QUICK["relax_ratio"]
    assert "relax" not in plain and "relax" not in raised
    assert (tmp_path / "relaxed" / "uniaxial_relax.csv").exists()
    assert not (tmp_path / "relaxed" / "uniaxial_relax.ckpt").exists()
    p_s = 4e-5  # p2 of the preparation, / sigma_0

    def start(res):  # the axial stress over the first rows of the ramp (strain < 1e-5)
        c = ux.read_curve(res["csv"])
        return c["sigma_axial_sigma0"][(c["strain"] > 0) & (c["strain"] < 1e-5)]

    assert len(start(relaxed)) and len(start(plain))
    assert max(start(relaxed)) < 2 * p_s, start(relaxed)
    assert max(start(plain)) > 4 * p_s, start(plain)
    # raised kc: relaxing first is (nearly) a no-op, the curve starts the same
    assert raised_forced["relax"]["met"]
    assert max(start(raised_forced)) == pytest.approx(max(start(raised)), rel=0.1)
    # the relaxation is part of the done-marker: asking again reuses it
    t = time.monotonic()
    again = ux.uniaxial(pr["restart"], tmp_path / "relaxed", kc_k2=0.05, **kw)
    assert time.monotonic() - t < 5.0 and again["peak_sigma0"] == relaxed["peak_sigma0"]


def test_curve_analysis_flags_a_maximum_at_the_ramp_end_and_no_strength():
    e = np.linspace(0.0, 0.01, 200)
    hump = cm.curve_analysis(e, np.sin(np.pi * e / 0.012), 1.0)
    rising = cm.curve_analysis(e, e * 2.0, 1.0)
    assert not hump["peak_at_end"] and not hump["no_strength"]
    assert rising["peak_at_end"] and not rising["no_strength"]
    # tension (sign -1) of a curve that stays compressive: no tensile peak at all
    assert cm.curve_analysis(-e, 1e-3 + e, -1.0)["no_strength"]


def test_uniaxial_books_the_losses_by_mechanism_when_asked(prepared, tmp_path):
    """`track_losses`: the curve gets the losses by mechanism, which add up to the ledger's
    residual over the loading (independent code: the tally books each loss where it happens,
    the residual is the work less the change of what is stored); the plain run's curve is
    the same, so tracking changes nothing of the physics."""
    _, pr = prepared
    kw = dict(mode="compression", eps_max=0.02, rate=2500.0, scale="quick", progress=False)
    plain = ux.uniaxial(pr["restart"], tmp_path / "plain", **kw)
    res = ux.uniaxial(pr["restart"], tmp_path / "tracked", track_losses=True, **kw)
    assert "losses" not in plain and res["losses"]["plastic"] > 0 and res["losses"]["friction"] > 0
    c = ux.read_curve(res["csv"])
    booked = sum(c[f"E_diss_{k}"] for k in ("viscous", "friction", "plastic", "background"))
    # from the first row on (the ledger and the tally both start at the loading's start)
    diss = c["E_diss"] - c["E_diss"][0]
    assert booked[-1] - booked[0] == pytest.approx(diss[-1], rel=2e-2)
    assert ux.read_curve(plain["csv"])["sigma_axial_sigma0"] == pytest.approx(c["sigma_axial_sigma0"], rel=1e-12)


def test_a_new_sample_or_loading_at_the_same_path_is_run_again(prepared, healing_run, tmp_path):
    """Done-markers hold the identity of the restart they started from (format, length and
    CRC-32 of its header), not only its path: a review found a uniaxial run returning the
    result of a sample prepared earlier at the same path (N = 100 for a sample of 130), and
    healing branches of a loading recomputed at another rate reused with the old one."""
    import shutil
    from pathlib import Path

    _, pr = prepared
    sample = tmp_path / "sample.restart"
    shutil.copyfile(pr["restart"], sample)
    args = dict(mode="tension", eps_max=0.002, rate=8000.0, scale="quick", progress=False)
    first = ux.uniaxial(sample, tmp_path / "u", **args)
    assert ux.uniaxial(sample, tmp_path / "u", **args) == first  # the same file: done already
    other = sd.Simulation.load(sample)
    other.run(50)
    other.save(sample)
    again = ux.uniaxial(sample, tmp_path / "u", **args)
    marker = cm.read_json(tmp_path / "u" / "done.json")
    assert marker["config"]["prepared_id"] == cm.restart_identity(sample) != None  # noqa: E711
    assert again["peak_sigma0"] != first["peak_sigma0"]
    # a healing branch whose restart was overwritten by another state of the loading
    saved = sorted(Path(healing_run["unhealed"]["csv"]).parent.glob("restarts/eps_-*.restart"))
    state = tmp_path / "state.restart"
    shutil.copyfile(saved[1], state)
    b1 = hl.heal_branch(state, tmp_path / "b", 20.0, progress=False)
    shutil.copyfile(saved[2], state)
    b2 = hl.heal_branch(state, tmp_path / "b", 20.0, progress=False)
    assert b2["eps_heal"] != b1["eps_heal"]
    assert cm.restart_identity(tmp_path / "nothing") is None
