"""Run configs: the schema, validation messages, building, running and exact resumes."""
import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sinterdem import ConfigError, Material, ParameterError, Simulation, TimeStepError
from sinterdem.config import (SCHEMA, build_simulation, check_setup, load_config, run_case, schema_markdown,
                              validate)
from sinterdem.io import read_csv
from sinterdem.packing import read_xyzr, write_xyzr

from conftest import kill_and_rerun

ROOT = Path(__file__).resolve().parents[1]
# sweep specs (sweep_*.toml) are not run configs: tests/test_sweep.py covers them
EXAMPLES = sorted(p for p in (ROOT / "examples").glob("*.toml") if not p.name.startswith("sweep_"))

# A small, quick case: 2 species, walls, every kind of stage change.
SMALL = """
seed = 3
dt_factor = 0.02

[box]
lo = [0.0, 0.0, 0.0]
hi = [8e-5, 8e-5, 8e-5]
periodic = [true, true, false]

[materials.grain]
ratios = { k2 = 5e4, k1_k2 = 0.5, ks_k2 = 0.2, gamma_n = 5e-6, gt_gn = 0.2, gb_gn = 4.0, gbr_gn = 1.0, mu = 1.0 }

[[species]]
name = "a"
material = "grain"

[[species]]
name = "b"
material = { base = "grain", kc = 1e3 }

[[pair_material]]
a = "a"
b = "b"
material = { base = "grain", ratios = { kc_k2 = 0.1 } }

[packing]
kind = "random_loose"
count = 300
radii = { distribution = "uniform", min = 4.5e-6, max = 5.5e-6 }
velocity_std = 0.05

[[wall]]
name = "bottom"
face = "z-"

[[wall]]
name = "top"
face = "z+"
material = { base = "grain", mu_s = 0.01 }

[[stage]]
name = "settle"
steps = 3000
walls.top.motion = { kind = "servo", target = 1e7, gain = 1e-6, max_speed = 1.0 }

[[stage]]
name = "press"
max_steps = 150000
stop = { quantity = "wall_stress", wall = "top", above = 7e5, check_every = 700, min_steps = 1000 }
heal = { kc_k2 = 0.2, where = "near_tensile_limit", fraction = 0.5, every = 900 }
walls.top.motion = { kind = "servo", target = 5e7, gain = 1e-7, max_speed = 1.0, ramp_time = 2e-6 }

[[stage]]
name = "hold"
steps = 4000
strain_reference = true
growth_rate = 100.0
walls."*".material = { base = "grain", kc = 0.0 }
box_servo = { target = 3e5, max_rate = 1e4, axes = "xy", every = 200 }

[output]
thermo = 250
vtk = 7000
restart_every_s = 0.2
"""


def small_cfg(tmp_path, text=SMALL, name="small.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def message(excinfo):
    return str(excinfo.value)


# ----------------------------------------------------------------------------- schema and examples


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_examples_validate(path):
    cfg = load_config(path)
    assert cfg["stage"] and cfg["species"]
    assert validate(cfg, source=str(path)) == cfg  # validation is idempotent
    assert check_setup(cfg).n > 0  # and its set-up builds (what `sinterdem validate` checks)


def test_validate_builds_the_set_up_and_finds_what_the_run_would(tmp_path, capsys):
    """`sinterdem validate` builds the simulation as a run starts it, so that problems found
    only with the particles in the box are reported before a run (a review found each of
    these passing validate and refused by run at once), and writes nothing."""
    from sinterdem.cli import main

    packing = 'kind = "random_loose"\ncount = 300\nradii = { distribution = "uniform", min = 4.5e-6, max = 5.5e-6 }'
    (tmp_path / "pk.txt").write_text("# x y z r\n3 8e-5\n1e-5 1e-5 1e-5 4e-6\n3e-5 3e-5 3e-5 4e-6\n")
    cases = {
        "wall normal": SMALL.replace("periodic = [true, true, false]", "periodic = [true, true, true]"),
        "cylinder axis": SMALL.replace('[[wall]]\nname = "bottom"', '[[wall]]\nname = "die"\nshape = "cylinder"\n'
                                       'axis = "z"\npoint = [4e-5, 4e-5, 0]\nradius = 5.0\n\n[[wall]]\nname = "bottom"'),
        "packing.spacing": SMALL.replace('kind = "random_loose"\ncount = 300',
                                         'kind = "cubic_lattice"\nlattice = [30, 30, 30]\nspacing = 1e-5'),
        "particle diameter": SMALL.replace("min = 4.5e-6, max = 5.5e-6", "min = 4.5, max = 5.5"),
        "N = 3 but 2 rows": SMALL.replace(packing, 'kind = "file"\nfile = "pk.txt"'),
    }
    for what, text in cases.items():
        path = small_cfg(tmp_path, text, name="case.toml")
        load_config(path)  # the file itself is valid
        assert main(["validate", str(path)]) == 2, what
        err = capsys.readouterr().err
        assert err.startswith("sinterdem: error: ") and what in err and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["case.toml", "pk.txt"]
    assert main(["validate", str(small_cfg(tmp_path))]) == 0
    assert "300 particles, dt = " in capsys.readouterr().out


def test_docs_config_md_in_sync():
    doc = (ROOT / "docs" / "config.md").read_text()
    assert doc == schema_markdown(), "regenerate: sinterdem schema > docs/config.md"


def test_docs_example_validates():
    import re
    import tomllib

    block = re.search(r"```toml\n(.*?)```", schema_markdown(), re.S).group(1)
    cfg = validate(tomllib.loads(block), source="docs/config.md")
    assert [s["name"] for s in cfg["stage"]] == ["grow", "press"]


def test_every_key_has_a_description_and_numbers_a_unit():
    for sec, keys in SCHEMA.items():
        for name, k in keys.items():
            assert k.description, (sec, name)
            if k.type in ("int", "float", "float[3]"):
                assert k.unit, (sec, name)


# ----------------------------------------------------------------------------- bad input


def test_unknown_key_did_you_mean(tmp_path):
    p = small_cfg(tmp_path, SMALL.replace("velocity_std", "velocty_std"))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    m = message(e)
    assert str(p) in m and "packing.velocty_std: unknown key; did you mean 'velocity_std'?" in m


def test_negative_radius_names_file_key_range_unit(tmp_path):
    p = small_cfg(tmp_path, SMALL.replace("min = 4.5e-6", "min = -4.5e-6"))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    m = message(e)
    assert str(p) in m and "packing.radii.min" in m and "> 0" in m and "(m)" in m


def test_material_key_in_dotted_path(tmp_path):
    text = SMALL.replace('material = { base = "grain", kc = 1e3 }', 'material = { k1 = -1.0, k2 = 1e4 }')
    with pytest.raises(ConfigError) as e:
        load_config(small_cfg(tmp_path, text))
    assert "species[1].material.k1: -1.0 is invalid: allowed a finite number > 0 (N/m)" in message(e)


def test_material_cross_check_from_core(tmp_path):
    text = SMALL.replace('material = { base = "grain", kc = 1e3 }', 'material = { k1 = 2e4, k2 = 1e4 }')
    with pytest.raises(ConfigError) as e:
        load_config(small_cfg(tmp_path, text))
    assert "species[1].material" in message(e) and "k1" in message(e)


def test_nan_and_inf_refused(tmp_path):
    for bad in ("nan", "inf", "-inf"):
        with pytest.raises(ConfigError) as e:
            load_config(small_cfg(tmp_path, SMALL.replace("velocity_std = 0.05", f"velocity_std = {bad}")))
        assert "packing.velocity_std" in message(e) and "finite" in message(e)


def test_wrong_types(tmp_path):
    cases = [("count = 300", 'count = "300"', "packing.count", "an integer"),
             ("count = 300", "count = 300.5", "packing.count", "an integer"),
             ("seed = 3", "seed = true", "seed", "an integer"),
             ("periodic = [true, true, false]", "periodic = [1, 1, 0]", "box.periodic", "true/false"),
             ("hi = [8e-5, 8e-5, 8e-5]", "hi = [8e-5, 8e-5]", "box.hi", "3 finite numbers"),
             ('kind = "random_loose"', 'kind = "random_lose"', "packing.kind", "did you mean 'random_loose'")]
    for old, new, key, allowed in cases:
        assert old in SMALL
        with pytest.raises(ConfigError) as e:
            load_config(small_cfg(tmp_path, SMALL.replace(old, new, 1)))
        assert key in message(e) and allowed in message(e), message(e)


def test_missing_required(tmp_path):
    with pytest.raises(ConfigError) as e:
        load_config(small_cfg(tmp_path, SMALL.replace('name = "bottom"\n', "")))
    assert "wall[0].name: missing required value (a string)" in message(e)
    with pytest.raises(ConfigError) as e:
        validate({"dt": 1e-9, "species": [], "packing": {"kind": "file"}, "stage": []}, source="case")
    m = message(e)
    assert m.startswith("case: ") and "packing.file: missing required value" in m


def test_several_problems_reported_together(tmp_path):
    text = SMALL.replace("seed = 3", "seed = -3").replace("count = 300", "count = 0").replace("thermo = 250",
                                                                                             "thermo = -1")
    with pytest.raises(ConfigError) as e:
        load_config(small_cfg(tmp_path, text))
    m = message(e)
    assert "3 problems" in m and "seed" in m and "packing.count" in m and "output.thermo" in m


def test_semantic_checks(tmp_path):
    cases = [
        ("dt_factor = 0.02", "dt_factor = 0.02\ndt = 1e-10", "dt: give exactly one of dt"),
        ('wall = "top", above', 'wall = "tpo", above', "stage[1].stop.wall: unknown wall 'tpo'"),
        ("walls.top.motion = { kind = \"servo\", target = 1e7",
         "walls.topp.motion = { kind = \"servo\", target = 1e7", "did you mean 'top'?"),
        ('a = "a"\nb = "b"', 'a = "a"\nb = "c"', "pair_material[0].b: unknown species 'c'"),
        ('material = "grain"', 'material = "grian"', "unknown material 'grian'; did you mean 'grain'?"),
        # a species named like a material: the name is listed once
        ('name = "a"\nmaterial = "grain"', 'name = "grain"\nmaterial = "grian"', "(known: grain, b)"),
        ("count = 300", "volume_fraction = 0.2\ncount = 300", "give exactly one of count or volume_fraction"),
        ("steps = 3000", "steps = 3000\nmax_steps = 4000", "stage[0].steps: give exactly one of steps or max_steps"),
        ("hi = [8e-5, 8e-5, 8e-5]", "hi = [8e-5, -8e-5, 8e-5]", "box.hi[1]"),
        ('distribution = "uniform", min = 4.5e-6, max = 5.5e-6', 'distribution = "uniform", min = 5.5e-6, max = 4.5e-6',
         "packing.radii"),
        ('distribution = "uniform", min', 'distribution = "uniform", mean = 5e-6, min', "packing.radii.mean: not used"),
    ]
    for old, new, expect in cases:
        assert old in SMALL, old
        with pytest.raises(ConfigError) as e:
            load_config(small_cfg(tmp_path, SMALL.replace(old, new, 1)))
        assert expect in message(e), message(e)


def test_not_toml_and_missing_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("seed = = 1\n")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_config(p)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nothere.toml")
    p.write_bytes(b"\xff\xfe seed = 1")
    with pytest.raises(ConfigError):
        load_config(p)


def test_dt_above_stability_limit_at_run_start(tmp_path):
    text = SMALL.replace("dt_factor = 0.02", "dt = 1e-8")
    cfg = load_config(small_cfg(tmp_path, text))  # valid: t_c is known only at the start
    with pytest.raises(TimeStepError) as e:
        run_case(cfg, tmp_path / "out", progress=False)
    m = message(e)
    assert "small.toml: dt:" in m and "dt = 1e-8" in m and "t_c =" in m and "allow_large_dt" in m
    assert "set allow_large_dt = true to override" in m  # the config's key, not the keyword
    cfg["allow_large_dt"] = True
    sim = build_simulation(cfg)
    sim.run(10)  # allowed now


def test_dt_factor_above_the_limit_refused_by_validate(tmp_path):
    """dt_factor is dt/t_c: above 1/10 it could never run, so validation says so at once."""
    for old, new, key in (("dt_factor = 0.02", "dt_factor = 0.5", "small.toml: dt_factor: 0.5 is invalid"),
                          ("[[stage]]", "[[stage]]\ndt_factor = 0.2", "stage[0].dt_factor: 0.2 is invalid")):
        p = small_cfg(tmp_path, SMALL.replace(old, new, 1))
        with pytest.raises(ConfigError) as e:
            load_config(p)
        assert key in message(e) and "allowed <= 0.1" in message(e) and "allow_large_dt = true" in message(e)
        load_config(small_cfg(tmp_path, "allow_large_dt = true\n" + SMALL.replace(old, new, 1)))
    # 0.1 itself runs: 0.1 t_c can round one ulp above t_c/10, which the run-start check allows
    for k2 in ("5e4", "6e4", "8e4"):
        text = SMALL.replace("dt_factor = 0.02", "dt_factor = 0.1").replace("k2 = 5e4", f"k2 = {k2}")
        sim = build_simulation(load_config(small_cfg(tmp_path, text)))
        sim.check_time_step()


# ----------------------------------------------------------------------------- fuzzing the loader

_scalars = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(min_value=-2**70, max_value=2**70),
                     st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
                     st.sampled_from(["random_loose", "file", "fixed", "servo", "gaussian", "a", "top", "*",
                                      "energy_ratio", "strain", "x", "grain"]))
_keys = st.one_of(st.text(max_size=8), st.sampled_from(
    [k for sec in SCHEMA.values() for k in sec] + ["base", "ratios", "walls", "top", "*"]))
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(_keys, inner, max_size=5)), max_leaves=25)


def _only_config_errors(cfg):
    try:
        out = validate(cfg, source="fuzz")
    except ConfigError as e:
        assert str(e).startswith("fuzz: ")
    else:
        assert isinstance(out, dict)
        assert validate(out, source="fuzz") == out


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(_keys, _values, max_size=8))
def test_fuzz_random_dicts(cfg):
    _only_config_errors(cfg)


_VALID = None


def _valid():
    global _VALID
    if _VALID is None:
        import tomllib

        _VALID = tomllib.loads(SMALL)
    return copy.deepcopy(_VALID)


def _paths(d, prefix=()):
    yield prefix
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _paths(v, prefix + (i,))


@st.composite
def _mutated(draw):
    cfg = _valid()
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(cfg) if p]
        path = draw(st.sampled_from(paths))
        parent = cfg
        for k in path[:-1]:
            parent = parent[k]
        last = path[-1]
        op = draw(st.sampled_from(["delete", "replace", "rename", "add"]))
        if op == "delete":
            del parent[last]
        elif op == "replace":
            parent[last] = draw(_values)
        elif op == "rename" and isinstance(parent, dict):
            parent[draw(_keys)] = parent.pop(last)
        elif op == "add" and isinstance(parent, dict):
            parent[draw(_keys)] = draw(_values)
    return cfg


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_mutated())
def test_fuzz_mutated_valid_config(cfg):
    _only_config_errors(cfg)


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=200))
def test_fuzz_toml_text(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("fuzz") / "case.toml"
    p.write_text(text)
    try:
        load_config(p)
    except ConfigError:
        pass


# ----------------------------------------------------------------------------- materials and packings


def test_material_forms_agree():
    ratios = dict(k2=5e4, k1_k2=0.5, kc_k2=0.2, ks_k2=0.2, gamma_n=5e-6, gt_gn=0.2, gb_gn=4.0, mu=1.0)
    base = {"dt": 1e-10, "box": {"lo": [0, 0, 0], "hi": [1e-4] * 3},
            "packing": {"kind": "random_loose", "count": 2, "radii": {"distribution": "monodisperse",
                                                                        "radius": 5e-6}},
            "stage": [{"steps": 1}]}
    forms = [{"ratios": ratios},
             Material.from_ratios(**ratios).as_dict(),
             {"base": "ref", "kc": 0.2 * 5e4},
             {"base": "ref0", "ratios": {"kc_k2": 0.2}}]
    ref0 = dict(ratios, kc_k2=0.0)
    mats = []
    for f in forms:
        cfg = dict(base, materials={"ref": {"ratios": ratios}, "ref0": {"ratios": ref0}},
                   species=[{"name": "s", "material": f}])
        mats.append(build_simulation(validate(cfg)).pair_material(0, 0))
    for m in mats[1:]:
        assert m == mats[0]


def test_material_reference_cycle_refused():
    cfg = {"dt": 1e-10, "box": {"lo": [0, 0, 0], "hi": [1e-4] * 3},
           "materials": {"a": {"base": "b"}, "b": {"base": "a"}},
           "species": [{"name": "s", "material": "a"}],
           "packing": {"kind": "random_loose", "count": 2, "radii": {"distribution": "monodisperse", "radius": 5e-6}},
           "stage": [{"steps": 1}]}
    with pytest.raises(ConfigError, match="cycle"):
        validate(cfg)


def test_packings(tmp_path):
    base = {"dt_factor": 0.02, "box": {"lo": [0, 0, 0], "hi": [1e-4] * 3, "periodic": True},
            "species": [{"name": "s", "material": {"k1": 1e4, "k2": 2e4}}], "stage": [{"steps": 1}]}
    lat = dict(base, packing={"kind": "cubic_lattice", "count": 27,
                              "radii": {"distribution": "monodisperse", "radius": 5e-6}})
    sim = build_simulation(validate(lat))
    assert sim.n == 27 and np.allclose(np.sort(np.unique(sim.positions[:, 0])), [1e-4 / 6, 0.5e-4, 5e-4 / 6])
    vf = dict(base, packing={"kind": "random_loose", "volume_fraction": 0.2,
                             "radii": {"distribution": "gaussian", "mean": 5e-6, "std": 5e-7}})
    sim = build_simulation(validate(vf))
    assert abs(sim.volume_fraction() - 0.2) < 0.01
    f = tmp_path / "sub" / "pack.txt"
    f.parent.mkdir()
    f.write_text("# test\n2 4.0\n1 1 1 0.5\n3 3 3 0.5\n")
    (tmp_path / "case.toml").write_text(
        'dt = 1e-9\n[[species]]\nname = "s"\nmaterial = { k1 = 1e4, k2 = 2e4 }\n'
        '[packing]\nkind = "file"\nfile = "sub/pack.txt"\nscale = 1e-5\n[[stage]]\nsteps = 1\n')
    cfg = load_config(tmp_path / "case.toml")
    assert cfg["packing"]["file"] == str(f)
    sim = build_simulation(cfg)
    assert sim.n == 2 and np.allclose(sim.box[1], 4e-5) and np.allclose(sim.radii, 5e-6)
    f.write_text("# test\n3 4.0\n1 1 1 0.5\n")
    with pytest.raises(ConfigError, match="N = 3 but 1 rows"):
        build_simulation(cfg)
    dense = dict(base, packing={"kind": "random_loose", "count": 3000,
                                "radii": {"distribution": "monodisperse", "radius": 5e-6}, "max_tries": 5})
    with pytest.raises(ConfigError, match="packing"):
        build_simulation(validate(dense))


def test_mixtures_drawn_in_exact_proportions_and_species_columns_in_files(tmp_path):
    grain = {"k1": 1e4, "k2": 2e4}
    base = {"dt_factor": 0.02, "box": {"lo": [0, 0, 0], "hi": [1e-4] * 3, "periodic": True},
            "species": [{"name": "small", "material": grain}, {"name": "large", "material": dict(grain, kc=0.0)}],
            "stage": [{"steps": 1}]}
    small = {"distribution": "monodisperse", "radius": 3e-6}
    comps = [{"species": "small", "fraction": 0.7}, {"species": "large", "fraction": 0.3,
                                                      "radii": {"distribution": "monodisperse", "radius": 5e-6}}]
    mix = dict(base, packing={"kind": "random_loose", "count": 100, "radii": small, "component": comps})
    sim = build_simulation(validate(copy.deepcopy(mix)))
    sp, r = sim.by_id(sim.species), sim.by_id(sim.radii)
    assert list(np.bincount(sp)) == [70, 30]
    assert np.all(r[sp == 0] == 3e-6) and np.all(r[sp == 1] == 5e-6)
    assert 0 < int(np.sum(sp[:30])) < 30  # placed in a shuffled order, not species by species
    again = build_simulation(validate(copy.deepcopy(mix)))
    assert np.array_equal(again.by_id(again.positions), sim.by_id(sim.positions))
    # Hamilton's rule: 27 sites halved give 14 and 13
    lat = dict(base, packing={"kind": "cubic_lattice", "count": 27, "radii": small,
                              "component": [{"species": "small", "fraction": 0.5},
                                            {"species": "large", "fraction": 0.5}]})
    assert sorted(np.bincount(build_simulation(validate(lat)).species)) == [13, 14]
    vf = dict(base, packing={"kind": "random_loose", "volume_fraction": 0.2, "radii": small, "component": comps})
    sim = build_simulation(validate(copy.deepcopy(vf)))
    n = np.bincount(sim.species)
    assert abs(sim.volume_fraction() - 0.2) < 0.005 and abs(n[0] - 0.7 * n.sum()) <= 1
    # mistakes, each named
    for pk, msg in [
        (dict(mix["packing"], component=[dict(comps[0], fraction=0.6), comps[1]]), "fractions sum to 0.9"),
        (dict(mix["packing"], component=[dict(comps[0], species="big"), comps[1]]),
         r"component\[0\]\.species: unknown species 'big'"),
        ({k: v for k, v in mix["packing"].items() if k != "radii"}, r"component\[0\]\.radii: missing"),
        (dict(mix["packing"], species="small"), "packing.species: give packing.species or"),
        ({"kind": "random_loose", "count": 3}, "packing.radii: missing required value"),
        (dict(mix["packing"], component=[dict(comps[0], fraction=0.0), comps[1]]),
         r"component\[0\]\.fraction: 0\.0 is invalid"),
    ]:
        with pytest.raises(ConfigError, match=msg):
            validate(dict(base, packing=pk))
    # a packing file's fifth column is the species index
    f = tmp_path / "pack.txt"
    write_xyzr(f, [[1, 1, 1], [3, 3, 3], [1, 3, 1]], [0.5, 0.7, 0.5], 4.0, species=[1, 0, 1])
    pos, rad, box, species = read_xyzr(f, with_species=True)
    assert list(species) == [1, 0, 1] and len(read_xyzr(f)) == 3
    rng = np.random.default_rng(1)  # numpy scalars written as plain decimals that read back bit for bit
    p, r = rng.random((5, 3)), rng.random(5)
    write_xyzr(tmp_path / "bits.txt", p, r, np.float64(1.5))
    p2, r2, b2 = read_xyzr(tmp_path / "bits.txt")
    assert np.array_equal(p, p2) and np.array_equal(r, r2) and b2 == 1.5
    ff = dict(base, packing={"kind": "file", "file": str(f), "scale": 1e-5})
    sim = build_simulation(validate(copy.deepcopy(ff)))
    assert list(sim.by_id(sim.species)) == [1, 0, 1] and np.allclose(sim.by_id(sim.radii), [5e-6, 7e-6, 5e-6])
    with pytest.raises(ConfigError, match="has a species column; give one or the other"):
        build_simulation(validate(dict(ff, packing=dict(ff["packing"], species="small"))))
    for text, msg in [("1 1 1 0.5 2\n3 3 3 0.5 0\n", r"line 3 \('1 1 1 0.5 2'\): species 2 is invalid: allowed "
                                                      r"0\.\.1 \(an index into \[\[species\]\]: small, large\)"),
                      ("1 1 1 0.5 1\n\n3 3 3 0.5\n", r"line 5 \('3 3 3 0.5'\) has 4 columns, line 3 has 5"),
                      ("1 1 1 0.5 1.5\n3 3 3 0.5 0\n", r"line 3 \('1 1 1 0.5 1.5'\): species 1.5 is invalid"),
                      ("1 1 1 0.5 0\n3 3 3x 0.5 0\n", r"line 4 \('3 3 3x 0.5 0'\): x y z radius must be numbers"),
                      ("1 1 1 0.5 -1\n3 3 3 0.5 0\n", "line 3 .*: species -1 is invalid")]:
        f.write_text("# test\n2 4.0\n" + text)
        with pytest.raises(ConfigError, match=msg):
            build_simulation(validate(copy.deepcopy(ff)))
    with pytest.raises(ConfigError, match="not used when kind = 'file'"):
        validate(dict(ff, packing=dict(ff["packing"], component=comps)))
    # each axis within its range, the product not: refused before anything is allocated
    huge = dict(base, packing={"kind": "cubic_lattice", "lattice": [10**6] * 3, "radii": small})
    with pytest.raises(ConfigError, match=r"packing.lattice: .* has 1e\+18 sites: allowed at most 1e8"):
        validate(huge)


def test_an_index_array_of_species_is_checked_whole():
    sim = Simulation(box=((0, 0, 0), (1e-4,) * 3), dt=1e-9)
    sim.add_species("a", Material(k1=1e4, k2=2e4))
    sim.add_species("b", Material(k1=1e4, k2=2e4))
    pos = [[2e-5, 2e-5, 2e-5], [6e-5, 6e-5, 6e-5]]
    with pytest.raises(ParameterError, match=r"'species\[1\]': species index 2 is invalid: allowed 0\.\.1"):
        sim.add_particles(pos, 5e-6, species=np.array([0, 2]))
    assert sim.n == 0
    sim.add_particles(pos, 5e-6, species=np.array([1, 0]))
    assert list(sim.by_id(sim.species)) == [1, 0]


# ----------------------------------------------------------------------------- running


def test_run_case_dict_contract_and_resume_rules(tmp_path):
    cfg = load_config(small_cfg(tmp_path))
    for st_ in cfg["stage"]:
        if "steps" in st_:
            st_["steps"] = 500
    cfg["stage"][1]["max_steps"] = 1500
    out = tmp_path / "run"
    s = run_case(copy.deepcopy(cfg), str(out), progress=False)
    json.dumps(s)
    assert s["steps"] == sum(r["steps"] for r in s["stages"]) and [r["name"] for r in s["stages"]] == \
        ["settle", "press", "hold"]
    assert set(s["wall_stress"]) == {"bottom", "top"} and 0 < s["volume_fraction"] < 1
    # the time step reported against the shortest contact duration (spec), for each stage too
    assert s["dt_over_t_c"] == pytest.approx(s["dt"] / s["t_c"]) and 0 < s["dt_over_t_c"] <= 0.1
    assert all(r["dt_over_t_c"] == pytest.approx(r["dt"] / r["t_c"]) for r in s["stages"])
    for f in ("thermo.csv", "summary.json", "config.json", "restart.restart", "1_settle.restart", "3_hold.restart",
              "vtk/particles.pvd"):
        assert (out / f).exists(), f
    data, units = read_csv(out / "thermo.csv")
    assert data["step"][0] == 0 and data["step"][-1] == s["steps"] and units["top_stress"] == "Pa"
    assert len(set(data["step"].tolist())) == len(data["step"])
    # a finished run is not run again
    again = run_case(copy.deepcopy(cfg), str(out), progress=False)
    assert again == s
    # a changed config is refused, unless starting over
    cfg["stage"][0]["walls"]["top"]["motion"]["target"] = 2e7
    with pytest.raises(ConfigError, match=r"different configuration \(changed: stage\[0\]"):
        run_case(copy.deepcopy(cfg), str(out), progress=False)
    s2 = run_case(copy.deepcopy(cfg), str(out), progress=False, resume=False, threads=2)
    assert not s2["resumed"] and s2["steps"] > 0


def _tiny_file_case(tmp_path):
    f = tmp_path / "pack.txt"
    write_xyzr(f, [[1, 1, 1], [3, 3, 3]], [0.5, 0.5], 4.0)
    (tmp_path / "case.toml").write_text(
        'dt_factor = 0.02\n[[species]]\nname = "s"\nmaterial = { k1 = 1e4, k2 = 2e4, density = 1.0 }\n'
        '[packing]\nkind = "file"\nfile = "pack.txt"\n[[stage]]\nname = "go"\nsteps = 20\n'
        '[output]\nthermo = 10\nvtk = 10\n')
    return tmp_path / "case.toml", f


def test_a_run_removes_only_the_files_a_run_writes(tmp_path):
    """Starting over in a directory removes what an earlier run wrote there, by its names only
    (it once removed every *.restart, *.vtu and *.pvd, other people's files too)."""
    case, _ = _tiny_file_case(tmp_path)
    out = tmp_path / "out"
    (out / "vtk").mkdir(parents=True)
    mine = [out / "important_state.restart", out / "vtk" / "my_mesh.vtu", out / "notes.pvd"]
    for f in mine:
        f.write_text("keep me")
    run_case(case, out, progress=False)
    assert list((out / "vtk").glob("particles_*.vtu"))
    run_case(case, out, progress=False, resume=False)
    assert all(f.read_text() == "keep me" for f in mine)
    with pytest.raises(ConfigError, match="the output directory is an empty name"):
        run_case(case, "", progress=False)


def test_a_directory_in_use_by_another_run_is_refused(tmp_path):
    """Two runs into one directory interleaved their rows (NUL bytes in thermo.csv): the run
    holds a lock on its directory, and a second one is refused while it does."""
    from sinterdem.config import _lock_output

    case, _ = _tiny_file_case(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    held = _lock_output(out, "other")
    try:
        with pytest.raises(ConfigError, match=r"is in use by another run \(pid \d+ on host "):
            run_case(case, out, progress=False)
    finally:
        held.close()
    assert run_case(case, out, progress=False)["steps"] == 20


def test_a_packing_files_contents_are_part_of_the_config(tmp_path):
    """A packing file changed under an unchanged path is a different configuration (its finished
    run was once returned as the new file's result)."""
    case, f = _tiny_file_case(tmp_path)
    out = tmp_path / "out"
    assert run_case(case, out, progress=False)["n"] == 2
    write_xyzr(f, [[1, 1, 1], [3, 3, 3], [1, 3, 1]], [0.5, 0.5, 0.5], 4.0)
    with pytest.raises(ConfigError, match="different configuration"):
        run_case(case, out, progress=False)
    assert run_case(case, out, progress=False, resume=False)["n"] == 3


def test_damaged_output_of_a_run_to_continue_is_a_config_error(tmp_path, monkeypatch):
    """A run interrupted after its first stage, its thermo.csv or .pvd then damaged: resuming
    says which directory and how to start over (it was a bare ValueError / ParseError)."""
    import sinterdem.config as config
    from sinterdem.runner import Interrupted

    case, _ = _tiny_file_case(tmp_path)
    case.write_text(case.read_text() + '[[stage]]\nname = "more"\nsteps = 20\n')
    real = config._run_stage

    def stop_in_stage_2(sim, st, *a, **k):
        if st["name"] == "more":
            raise KeyboardInterrupt
        return real(sim, st, *a, **k)

    for damage, what in [(lambda out: (out / "thermo.csv").write_text("garbage\n1,2\n"), "thermo"),
                         (lambda out: (out / "vtk" / "particles.pvd").write_text("<<<"), "pvd")]:
        out = tmp_path / f"out_{what}"
        monkeypatch.setattr(config, "_run_stage", stop_in_stage_2)
        with pytest.raises(Interrupted):
            run_case(case, out, progress=False)
        monkeypatch.setattr(config, "_run_stage", real)
        damage(out)
        with pytest.raises(ConfigError, match=r"(?s)cannot continue the output in .*start over with --no-resume"):
            run_case(case, out, progress=False)
        assert run_case(case, out, progress=False, resume=False)["steps"] == 40


def _state(path):
    sim = Simulation.load(path)
    return {k: sim.by_id(getattr(sim, k)) for k in ("positions", "velocities", "angular_velocities", "radii")}, sim


def test_killed_run_resumes_with_nothing_lost(tmp_path):
    """SIGTERM, SIGINT and SIGKILL at random moments, each followed by a rerun: the thermo
    rows, the VTK series, the final state and the summary equal an uninterrupted run's."""
    case = small_cfg(tmp_path)
    ref = tmp_path / "ref"
    s_ref = run_case(case, ref, progress=False)
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "sinterdem.cli", "run", str(case), "--out", str(run), "--quiet"]
    total_rows = len(read_csv(ref / "thermo.csv")[0]["step"])
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    interrupts = 0
    for sig, frac in ((signal.SIGTERM, 0.2), (signal.SIGINT, 0.45), (signal.SIGKILL, 0.7)):
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        t0 = time.monotonic()
        while p.poll() is None and time.monotonic() - t0 < 60:
            rows = 0
            if (run / "thermo.csv").exists():
                rows = (run / "thermo.csv").read_text().count("\n") - 2
            if rows >= frac * total_rows:
                break
            time.sleep(0.005)
        if p.poll() is None:
            p.send_signal(sig)
            interrupts += 1
        out, err = p.communicate(timeout=60)
        if sig != signal.SIGKILL and p.returncode == 130:
            assert "interrupted" in err and "restart" in err and "resumes from" in err, err
        else:
            assert p.returncode in (0, -signal.SIGKILL), (p.returncode, err)
    assert interrupts >= 2
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stderr
    assert (run / "thermo.csv").read_text() == (ref / "thermo.csv").read_text()
    assert (run / "vtk" / "particles.pvd").read_text() == (ref / "vtk" / "particles.pvd").read_text()
    a, sa = _state(ref / "restart.restart")
    b, sb = _state(run / "restart.restart")
    assert sa.step == sb.step and sa.time == sb.time
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    s_run = json.loads((run / "summary.json").read_text())
    for k in ("steps", "time", "volume_fraction", "pressure", "coordination", "wall_stress", "energies", "stress"):
        assert s_run[k] == s_ref[k], k
    assert [(r["name"], r["steps"], r["met"], r["value"]) for r in s_run["stages"]] == \
        [(r["name"], r["steps"], r["met"], r["value"]) for r in s_ref["stages"]]
    assert s_run["resumed"]


def test_a_resumed_run_counts_the_wall_time_before_its_restart(tmp_path, monkeypatch):
    """summary.json's wall_s_total (and a stage's wall_s) dropped what the run spent before an
    interrupt in the stage it stopped in: the restart carries the stage's time so far."""
    from sinterdem.runner import Interrupted

    case = small_cfg(tmp_path)
    real = Simulation.run
    calls = []

    def slow(self, steps, signal_check=1000):
        c = self.meta.get("case") or {}
        if c.get("stage") == 1 and c.get("started"):
            calls.append(self.step)
            if len(calls) == 3:
                raise KeyboardInterrupt("SIGTERM")
            time.sleep(0.2)  # the time spent in stage 1 before the interrupt: 0.4 s at least
        return real(self, steps, signal_check)

    monkeypatch.setattr(Simulation, "run", slow)
    out = tmp_path / "run"
    with pytest.raises(Interrupted):
        run_case(case, out, progress=False)
    monkeypatch.setattr(Simulation, "run", real)
    s = run_case(case, out, progress=False)
    assert s["resumed"] and s["stages"][1]["wall_s"] >= 0.4, s["stages"][1]
    assert s["wall_s_total"] >= sum(r["wall_s"] for r in s["stages"]) * (1 - 1e-12)
    assert s["wall_s_total"] >= 0.4 and s["wall_s"] < s["wall_s_total"]


def test_resumed_at_a_stage_end_rewrites_its_rows_unchanged(tmp_path):
    """A run stopped right after a stage ended resumes from that stage's restart: the row of
    the stage's last step is written again with the stage that ended there (it once took the
    next stage's number), and every other row and frame equals the uninterrupted run's."""
    import shutil

    case = small_cfg(tmp_path)
    ref = tmp_path / "ref"
    run_case(case, ref, progress=False)
    for k, name in ((1, "settle"), (2, "press")):
        run = tmp_path / f"from_{name}"
        shutil.copytree(ref, run)
        (run / "summary.json").unlink()
        shutil.copy(run / f"{k}_{name}.restart", run / "restart.restart")
        s = run_case(case, run, progress=False)
        assert s["resumed"]
        assert (run / "thermo.csv").read_text() == (ref / "thermo.csv").read_text(), name
        assert (run / "vtk" / "particles.pvd").read_text() == (ref / "vtk" / "particles.pvd").read_text()
    data, _ = read_csv(ref / "thermo.csv")
    ends = [int(r["end_step"]) for r in json.loads((ref / "summary.json").read_text())["stages"]]
    for k, end in enumerate(ends):
        assert data["stage"][data["step"] == end][-1] == k


def test_interrupted_as_the_next_stage_starts_resumes_unchanged(tmp_path, monkeypatch):
    """An interrupt after the next stage has applied its changes but before its first step
    leaves a restart at the previous stage's end step: resumed, the rows equal the reference."""
    from sinterdem.runner import Interrupted

    case = small_cfg(tmp_path)
    ref = tmp_path / "ref"
    run_case(case, ref, progress=False)
    real = Simulation.run
    fired = []

    def run(self, steps, signal_check=1000):
        c = self.meta.get("case") or {}
        if not fired and c.get("stage") == 1 and c.get("started") and self.step == c["stage_ends"][0]:
            fired.append(self.step)
            raise KeyboardInterrupt("SIGTERM")
        return real(self, steps, signal_check)

    monkeypatch.setattr(Simulation, "run", run)
    out = tmp_path / "run"
    with pytest.raises(Interrupted):
        run_case(case, out, progress=False)
    assert fired and Simulation.load(out / "restart.restart").step == fired[0]
    run_case(case, out, progress=False)
    assert (out / "thermo.csv").read_text() == (ref / "thermo.csv").read_text()
    assert (out / "vtk" / "particles.pvd").read_text() == (ref / "vtk" / "particles.pvd").read_text()


def test_a_whole_float_is_an_integer_key(tmp_path):
    """TOML writes 3e5 as a float: where a key is an integer, a whole float is taken as that
    integer (as Simulation.run(1e5) is), and validating again gives the same config."""
    p = small_cfg(tmp_path)
    p.write_text(p.read_text().replace("count = 300", "count = 3e2"))
    cfg = load_config(p)
    assert cfg["packing"]["count"] == 300 and isinstance(cfg["packing"]["count"], int)
    assert validate(copy.deepcopy(dict(cfg)), base_dir=tmp_path) == cfg


# A gravity bed on a floor: a stage freezes its bottom and drives a plate of its top across,
# another loads the middle; unfreeze, freeze and load by boxes of particle centres.
PLATE = """
seed = 2
dt = 2e-4
gravity = [0.0, 0.0, -10.0]

[box]
lo = [0.0, 0.0, 0.0]
hi = [6.0, 6.0, 8.0]
periodic = [true, true, false]

[materials.grain]
k1 = 1e4
k2 = 2e4
phi_f = 0.01
k_s = 2e3
mu_s = 0.5
gamma_n = 5.0
gamma_t = 1.0
gamma_b = 5.0
density = 1.0

[[species]]
name = "g"
material = "grain"

[packing]
kind = "cubic_lattice"
lattice = [6, 6, 4]
spacing = 1.0
radii = { distribution = "uniform", min = 0.48, max = 0.49 }

[[wall]]
name = "floor"
face = "z-"

[[stage]]
name = "settle"
steps = 2000

[[stage]]
name = "shear"
steps = 2000
freeze = [{ lo = [-1.0, -1.0, -1.0], hi = [7.0, 7.0, 1.0] },
          { lo = [-1.0, -1.0, 3.0], hi = [7.0, 7.0, 9.0], velocity = [0.5, 0.0, 0.0], spin = [0.0, 1.0, 0.0] }]
load = [{ lo = [-1.0, -1.0, 1.0], hi = [7.0, 7.0, 2.0], force = [0.0, 0.0, -1.0] }]

[[stage]]
name = "release"
steps = 500
unfreeze = [{ lo = [-1.0, -1.0, 3.0], hi = [7.0, 7.0, 9.0] }]
load = [{ lo = [-1.0, -1.0, -1.0], hi = [7.0, 7.0, 9.0] }, { lo = [0.0, 0.0, 20.0], hi = [1.0, 1.0, 21.0] }]

[output]
thermo = 500
vtk = 0
"""


def test_the_command_prints_warnings_as_its_own_lines(tmp_path, capsys):
    """A warning from a run (an empty load box) reads 'sinterdem: warning: ...', not Python's
    file:line with the source line, also under --quiet."""
    import warnings

    from sinterdem.cli import main

    with warnings.catch_warnings():
        warnings.simplefilter("default")  # (the test run makes warnings errors)
        assert main(["run", str(small_cfg(tmp_path, PLATE, "plate.toml")), "--out", str(tmp_path / "r"),
                     "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "sinterdem: warning: stage[2].load[1]: no particle centre in the box" in err
    assert "UserWarning" not in err and ".py:" not in err


def test_stages_freeze_drive_load_and_unfreeze_particles_by_boxes(tmp_path):
    p = small_cfg(tmp_path, PLATE, "plate.toml")
    cfg = load_config(p)
    assert cfg["stage"][1]["freeze"][0]["velocity"] == [0.0, 0.0, 0.0], "default: at rest"
    with pytest.warns(UserWarning, match=r"stage\[2\]\.load\[1\]: no particle centre in the box"):
        run_case(cfg, tmp_path / "run", progress=False)
    shear = Simulation.load(tmp_path / "run" / "2_shear.restart")
    z = shear.positions[:, 2]
    base, plate = z < 1.0, z > 3.0
    assert base.sum() == 36 and plate.sum() == 36
    assert np.array_equal(shear.frozen, base | plate)
    assert np.all(shear.velocities[plate] == [0.5, 0, 0]) and np.all(shear.velocities[base] == 0)
    # (the loaded layer rests on the frozen base: its loads do little work, -2.9e-5 J when
    # written, against the plate's 18 J)
    assert shear.drive_work > 1.0 and shear.external_force_work != 0.0
    loaded = np.all(shear.external_forces == [0, 0, -1.0], axis=1)
    assert np.array_equal(loaded, (z >= 1.0) & (z < 2.0)) and loaded.sum() == 36
    end = Simulation.load(tmp_path / "run" / "3_release.restart")
    assert end.frozen.sum() == 36 and not end.external_forces.any()
    thermo, _ = read_csv(tmp_path / "run" / "thermo.csv")
    assert thermo["W_ext"][-1] > 0
    # hi above lo, per axis, by name
    with pytest.raises(ConfigError, match=r"stage\[1\]\.load\[0\]\.hi\[2\]: 1\.0 is invalid: allowed > "):
        load_config(small_cfg(tmp_path, PLATE.replace("hi = [7.0, 7.0, 2.0]", "hi = [7.0, 7.0, 1.0]"), "bad.toml"))


def test_stages_deform_the_periodic_box_at_their_strain_rates(tmp_path):
    text = (ROOT / "examples" / "periodic_compression.toml").read_text()
    text = text.replace("steps = 10000", "steps = 1000").replace("steps = 2000", "steps = 500")
    # (the servo stage has a test of its own)
    head, servo = text.split('[[stage]]\nname = "servo"')
    text = head + "[output]" + servo.split("[output]")[1]
    cfg = load_config(small_cfg(tmp_path, text, "pc.toml"))
    run_case(cfg, tmp_path / "run", progress=False)
    iso = Simulation.load(tmp_path / "run" / "1_isotropic.restart")
    uni = Simulation.load(tmp_path / "run" / "2_uniaxial.restart")
    hold = Simulation.load(tmp_path / "run" / "3_hold.restart")
    assert np.array_equal(uni.strain_rate, [0, 0, -0.3]) and not hold.strain_rate.any()
    side = lambda s: s.box[1] - s.box[0]  # noqa: E731
    assert side(iso) == pytest.approx([9 * np.exp(-0.3 * 0.1)] * 3, rel=1e-12)
    assert side(hold) == pytest.approx(9 * np.exp(-0.03) * np.exp([0, 0, -0.015]), rel=1e-12)
    assert hold.box_work == uni.box_work, "no work while the box holds"
    thermo, _ = read_csv(tmp_path / "run" / "thermo.csv")
    assert thermo["strain_z"][-1] == pytest.approx(1 - np.exp(-0.045), rel=1e-9)


SERVO = (ROOT / "examples" / "periodic_compression.toml").read_text().split("[[stage]]")[0] + """
[[stage]]
name = "isotropic"
steps = 8000
strain_rate = [-0.3, -0.3, -0.3]

[[stage]]
name = "servo"
steps = 10000
box_servo = { target = 300.0, max_rate = 0.3, every = 50 }

[output]
thermo = 100
vtk = 0
restart_every_s = 0.02
"""


def test_a_box_servo_stage_reaches_its_target_and_a_killed_run_resumes_it_unchanged(tmp_path):
    """The servo sets each axis's rate from the stress every 50 steps; killed inside that stage
    and rerun (from its last restart, written between two updates or right after one), the run
    gives the uninterrupted run's rows and state bit for bit."""
    case = small_cfg(tmp_path, SERVO, "servo.toml")
    ref = tmp_path / "ref"
    run_case(case, ref, progress=False)
    end = Simulation.load(ref / "restart.restart")
    # (when written: 300.0-300.5 Pa on each axis, the rates a few 1e-5 1/s)
    assert np.diag(end.stress()) == pytest.approx([300.0] * 3, rel=0.02)
    assert end.box_work > 0 and end.strain_rate.any()
    run = tmp_path / "run"
    kill_and_rerun(case, run, len(read_csv(ref / "thermo.csv")[0]["step"]), 0.75, "servo")
    assert (run / "thermo.csv").read_text() == (ref / "thermo.csv").read_text()
    a, sa = _state(ref / "restart.restart")
    b, sb = _state(run / "restart.restart")
    assert sa.step == sb.step and sa.box_work == sb.box_work
    for k in a:
        assert np.array_equal(a[k], b[k]), k


def test_a_packing_file_without_its_comment_line_is_refused(tmp_path):
    """Line 1 is a comment, line 2 'N L': a file that starts at 'N L' once read as one particle
    in a box of edge 1 (line 2 a row of numbers), and failed later as 'dt = inf'."""
    f = tmp_path / "pk.txt"
    f.write_text("2 10.0\n1 1 1 0.5\n4 4 4 0.5\n")
    with pytest.raises(ParameterError, match=r"line 2 must be 'N L'.*found '1 1 1 0.5'.*comment \(is it missing"):
        read_xyzr(f)
    text = SMALL.replace('kind = "random_loose"\ncount = 300\nradii = { distribution = "uniform", min = 4.5e-6, '
                         'max = 5.5e-6 }', 'kind = "file"\nfile = "pk.txt"')
    with pytest.raises(ConfigError, match=r"line 2 must be 'N L'.*comment \(is it missing"):
        build_simulation(load_config(small_cfg(tmp_path, text)))


def test_dt_factor_without_any_possible_contact_says_so(tmp_path):
    text = SMALL.replace("count = 300", "count = 1").replace('[[wall]]\nname = "bottom"\nface = "z-"\n\n', "")
    text = text.replace('[[wall]]\nname = "top"\nface = "z+"\nmaterial = { base = "grain", mu_s = 0.01 }\n', "")
    text = text.split("[[stage]]")[0] + '[[stage]]\nname = "s"\nsteps = 10\n'
    with pytest.raises(ConfigError, match=r"dt_factor: there is no contact duration.*1 particle.*0 wall.*give dt"):
        build_simulation(load_config(small_cfg(tmp_path, text)))


def test_summary_json_is_standard_json_when_a_value_is_not_finite(tmp_path):
    """A stop criterion's value on a gas with no contacts is infinite (E_kin / E_el with no
    elastic energy): summary.json writes it as null, not Python's Infinity, which JSON
    readers refuse."""
    text = SMALL.replace("count = 300", "count = 5").split("[[stage]]")[0]
    text += ('[[stage]]\nname = "gas"\nmax_steps = 20\n'
             'stop = { quantity = "energy_ratio", below = 1e-5, check_every = 10 }\n')
    run_case(load_config(small_cfg(tmp_path, text)), tmp_path / "out", progress=False)

    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    s = json.loads((tmp_path / "out" / "summary.json").read_text(), parse_constant=refuse)
    assert s["stages"][0]["value"] is None and s["stages"][0]["met"] is False


def test_summary_files_keep_the_order_of_their_keys(tmp_path):
    """A finished run read back printed its wall stresses alphabetically, the run itself in the
    config's order (a review): the JSON files keep the keys' order."""
    from sinterdem.config import _atomic_json

    _atomic_json(tmp_path / "s.json", {"wall_stress": {"zhi": 1.0, "xlo": 2.0, "ylo": float("nan")}})
    assert list(json.loads((tmp_path / "s.json").read_text())["wall_stress"]) == ["zhi", "xlo", "ylo"]


def test_validate_checks_each_stages_time_step_as_the_run_does(tmp_path):
    """A later stage's stiffer material against the dt it keeps passed `validate`, and the run
    stopped there after the stages before it had run. check_setup replays each stage's dt and
    materials; a stage's dt_factor is of t_c with the stage's own materials."""
    from sinterdem.config import check_setup, load_config

    case, _ = _tiny_file_case(tmp_path)
    stiff = ('[[stage]]\nname = "press"\nsteps = 10\n'
             'species_material.s = { k1 = 1e6, k2 = 2e6, density = 1.0 }\n')
    text = case.read_text().replace('[output]', stiff + '[output]')
    case.write_text(text)
    with pytest.raises(TimeStepError, match=r"case.toml: stage\[1\] \(its changes, at dt = .*\): time step"):
        check_setup(load_config(case))
    out = tmp_path / "out"
    with pytest.raises(TimeStepError, match=r"stage\[1\] \(its changes"):
        run_case(case, out, progress=False)
    case.write_text(text.replace('name = "press"\n', 'name = "press"\ndt_factor = 0.02\n'))
    sim = check_setup(load_config(case))
    res = run_case(case, tmp_path / "out2", progress=False)
    assert res["steps"] == 30
    t_c_stiff = sim.contact_duration() / 10.0  # k2 100 times larger: t_c 10 times shorter
    assert res["stages"][1]["dt"] == pytest.approx(0.02 * t_c_stiff, rel=1e-12)


def test_a_run_goes_on_with_stages_it_has_not_begun_changed_or_added(tmp_path):
    """A finished run given one more stage continues with it (the stages run are kept, not
    recomputed), and so does a run stopped at a stage end whose next stage changed; a change
    to a stage already run, or to anything else, is still refused. The rows equal those of
    the new config run from scratch."""
    import shutil

    case = small_cfg(tmp_path)
    text = case.read_text()
    more = text.rstrip() + '\n\n[[stage]]\nname = "again"\nsteps = 40\n'
    if "[output]" in text:  # the stage goes before [output]
        head, tail = text.split("[output]", 1)
        more = head + '[[stage]]\nname = "again"\nsteps = 40\n\n[output]' + tail
    out = tmp_path / "run"
    first = run_case(case, out, progress=False)
    longer = tmp_path / "longer.toml"
    longer.write_text(more)
    s = run_case(longer, out, progress=False)
    assert s["resumed"] and [r["name"] for r in s["stages"]][-1] == "again"
    assert [r["end_step"] for r in s["stages"][:-1]] == [r["end_step"] for r in first["stages"]]
    ref = tmp_path / "ref"
    s_ref = run_case(longer, ref, progress=False)
    assert (out / "thermo.csv").read_text() == (ref / "thermo.csv").read_text()
    for k in ("steps", "time", "volume_fraction", "pressure", "energies", "stress"):
        assert s[k] == s_ref[k], k
    # a stage run before changed: refused as before
    changed = tmp_path / "changed.toml"
    changed.write_text(more.replace("steps = 40", "steps = 41").replace('name = "settle"', 'name = "settle2"'))
    with pytest.raises(ConfigError, match="holds a run of a different configuration"):
        run_case(changed, out, progress=False)
    # stopped at the end of stage 1: stage 2 changed goes on from there
    mid = tmp_path / "mid"
    shutil.copytree(ref, mid)
    (mid / "summary.json").unlink()
    shutil.copy(mid / "2_press.restart", mid / "restart.restart")
    edited = tmp_path / "edited.toml"
    edited.write_text(more.replace("steps = 40", "steps = 30"))
    s_mid = run_case(edited, mid, progress=False)
    assert s_mid["resumed"] and s_mid["stages"][-1]["steps"] == 30
    ref2 = tmp_path / "ref2"
    run_case(edited, ref2, progress=False)
    assert (mid / "thermo.csv").read_text() == (ref2 / "thermo.csv").read_text()


def test_an_appended_stage_that_changes_thermos_columns_is_refused_and_config_json_kept(tmp_path):
    """A later stage with shear_rate adds gamma_* columns to thermo.csv, which the rows
    already written lack: not a continuation (it was accepted and then failed writing, with
    config.json already the new config's)."""
    case = small_cfg(tmp_path)
    out = tmp_path / "run"
    run_case(case, out, progress=False)
    before = (out / "config.json").read_text()
    head, tail = case.read_text().split("[output]", 1)
    sheared = tmp_path / "sheared.toml"
    sheared.write_text(head + '[[stage]]\nname = "shear"\nsteps = 20\nshear_rate = [0.1, 0.0, 0.0]\n\n[output]' + tail)
    with pytest.raises(ConfigError, match="holds a run of a different configuration"):
        run_case(sheared, out, progress=False)
    assert (out / "config.json").read_text() == before
