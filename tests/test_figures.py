"""Contact-law and time-series figures: PNG files are written (Agg, no display)."""
import numpy as np
import pytest

from sinterdem import Material, ParameterError
from sinterdem.figures import default_material, force_overlap_figure, healing_potential_figure, plot_timeseries
from sinterdem.io import CSVWriter

PNG = b"\x89PNG\r\n\x1a\n"


def is_png(p):
    return p.exists() and p.stat().st_size > 1000 and p.read_bytes()[:8] == PNG


def test_force_overlap_figure(tmp_path):
    p = force_overlap_figure(default_material(), 5e-6, path=tmp_path / "sub" / "f.png")
    assert is_png(p)
    assert is_png(force_overlap_figure(Material.from_ratios(k2=1e8, k1_k2=0.2, kc_k2=1.0), 5e-6, 4e-6,
                                       path=tmp_path / "pair.png"))
    # no adhesion, and a linear spring (k1 = k2: no plastic limit)
    assert is_png(force_overlap_figure(Material(k1=1e4, k2=1e4), 1e-3, path=tmp_path / "lin.png"))
    fig = force_overlap_figure(default_material(), 5e-6)  # no path: the Figure itself
    assert len(fig.axes) == 1 and len(fig.axes[0].lines) >= 4


def test_healing_potential_figure(tmp_path):
    assert is_png(healing_potential_figure(tmp_path / "h.png"))
    fig = healing_potential_figure(None, kappa_1=0.5, kappa_t_values=(0.1, 1.0))
    assert len(fig.axes[0].lines) == 2
    with pytest.raises(ParameterError):
        healing_potential_figure(tmp_path / "x.png", kappa_1=1.5)


def test_plot_timeseries(tmp_path):
    csv = tmp_path / "ts.csv"
    with CSVWriter(csv, [("time", "s"), ("step", ""), ("sigma_zz", "Pa"), ("pressure", "Pa")]) as w:
        for i in range(20):
            w.write([i * 1e-6, i, float(np.sin(i)), 1.0 + i])
    assert is_png(plot_timeseries(csv, "time", ["sigma_zz", "pressure"], tmp_path / "p.png", logy=False))
    assert is_png(plot_timeseries(csv, "step", "pressure", tmp_path / "q.png", logx=True, logy=True))
    with pytest.raises(ParameterError, match="did you mean 'pressure'"):
        plot_timeseries(csv, "time", ["presure"], tmp_path / "r.png")


def test_plot_one_stage_of_a_run(tmp_path):
    import json

    csv = tmp_path / "thermo.csv"
    with CSVWriter(csv, [("step", ""), ("pressure", "Pa"), ("stage", "-")]) as w:
        for i in range(30):
            w.write([i, 1.0 + i, i // 10])
    (tmp_path / "config.json").write_text(json.dumps({"stage": [{"name": n} for n in ("prep", "relax", "compress")]}))
    for stage in (2, "2", "compress"):
        fig_path = plot_timeseries(csv, "step", "pressure", tmp_path / f"s{stage}.png", stage=stage)
        assert is_png(fig_path)
    import matplotlib.pyplot as plt

    plt.close("all")
    # the stage's rows alone: plot into a Figure and read its line back
    from sinterdem import figures

    data = figures._stage_rows({"stage": np.array([0.0, 0, 1, 2, 2])}, csv, "compress")
    assert data.tolist() == [False, False, False, True, True]
    with pytest.raises(ParameterError, match=r"allowed a stage number \[0, 1, 2\] or name .*'compress'"):
        plot_timeseries(csv, "step", "pressure", tmp_path / "x.png", stage="compres")
    with pytest.raises(ParameterError, match=r"stages in .*: \[0, 1, 2\]"):
        plot_timeseries(csv, "step", "pressure", tmp_path / "x.png", stage=5)
    bare = tmp_path / "bare.csv"
    with CSVWriter(bare, [("step", ""), ("pressure", "Pa")]) as w:
        w.write([0, 1.0])
    with pytest.raises(ParameterError, match="no 'stage' column"):
        plot_timeseries(bare, "step", "pressure", tmp_path / "x.png", stage=0)


def test_plot_several_stages_and_formats_by_suffix(tmp_path):
    """`--stage load,healed` plots the loading before and after a heal together; the file's
    suffix picks the format (fig.pdf was written as PNG bytes), and an unknown one is refused
    before anything is written; 'p' suggests the column it begins."""
    import json

    from sinterdem import figures

    csv = tmp_path / "thermo.csv"
    with CSVWriter(csv, [("step", ""), ("pressure", "Pa"), ("stage", "-")]) as w:
        for i in range(30):
            w.write([i, 1.0 + i, i // 10])
    (tmp_path / "config.json").write_text(json.dumps({"stage": [{"name": n} for n in ("prep", "load", "healed")]}))
    rows = figures._stage_rows({"stage": np.array([0.0, 0, 1, 2, 2])}, csv, "load,healed")
    assert rows.tolist() == [False, False, True, True, True]
    assert figures._stage_rows({"stage": np.array([0.0, 1, 2])}, csv, [0, "healed"]).tolist() == [True, False, True]
    pdf = plot_timeseries(csv, "step", "pressure", tmp_path / "f.pdf", stage="load,healed")
    assert pdf.read_bytes()[:5] == b"%PDF-"
    svg = plot_timeseries(csv, "step", "pressure", tmp_path / "f.svg")
    assert b"<svg" in svg.read_bytes()[:500]
    with pytest.raises(ParameterError, match=r"suffix '\.xyz' is invalid: allowed \.png, \.pdf, \.svg"):
        plot_timeseries(csv, "step", "pressure", tmp_path / "f.xyz")
    assert not (tmp_path / "f.xyz").exists()
    with pytest.raises(ParameterError, match="did you mean 'pressure'"):
        plot_timeseries(csv, "step", "p", tmp_path / "f.png")
