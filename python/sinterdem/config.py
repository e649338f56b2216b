"""Run configurations: one TOML schema for everything the Python API sets up and runs.

    cfg = load_config("case.toml")          # validated, defaults filled (ConfigError if not)
    sim = build_simulation(cfg)             # a ready Simulation (particles, walls, dt)
    summary = run_case("case.toml")         # all stages, with output and resumable restarts

The schema is data: `SCHEMA[section][key] = Key(type, required, default, range, unit,
description, when)`. It drives validation (`validate`) and the reference in docs/config.md
(`schema_markdown`). Every problem is reported before anything runs, as a `ConfigError`
naming the file, the dotted key (e.g. `species[0].material.k1`) and the allowed values.
SI units throughout (m, s, kg, N, Pa, J).
"""
from __future__ import annotations

import contextlib
import copy
import difflib
import hashlib
import json
import math
import os
import re
import time
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, Dict, List, NamedTuple, Optional, Sequence, Tuple, Union

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib  # type: ignore[no-redef]

import numpy as np

from . import _core
from .io.files import atomic_write, json_safe
from .errors import ConfigError, ParameterError, SinterdemError, StateError, TimeStepError
from .material import Material
from .runner import defer_signals

__all__ = [
    "Key",
    "SCHEMA",
    "load_config",
    "validate",
    "build_simulation",
    "run_case",
    "schema_markdown",
]


class Key(NamedTuple):
    """One config key. type: int, float, bool, str, path, float[3], int[3], bool|bool[3],
    material (a table or the name of one), table:S, table[]:S, map:S (S a schema section).
    range: ((op, bound), ...) for numbers, a tuple of allowed strings for str.
    when: (sibling key, allowed values): the key belongs only to tables where the sibling
    (validated first) has one of these values; `required` and `default` apply there only."""

    type: str
    required: bool = False
    default: Any = None
    range: Any = None
    unit: str = "-"
    description: str = ""
    when: Optional[Tuple[str, Tuple[str, ...]]] = None


POS = ((">", 0),)
NONNEG = ((">=", 0),)
UNIT_INTERVAL = ((">=", 0), ("<=", 1))
_MAX_INT = 2**63 - 1
STEPS = ((">=", 0), ("<=", 10**15))
QUANTITIES = ("energy_ratio", "kinetic_energy", "volume_fraction", "pressure", "coordination",
              "strain", "stress", "wall_stress", "time")

_MATERIAL_SI = {
    "k1": Key("float", range=POS, unit="N/m", description="plastic (virgin) loading stiffness; k1 <= k2"),
    "k2": Key("float", range=POS, unit="N/m", description="maximal unloading stiffness"),
    "kc": Key("float", range=NONNEG, unit="N/m", description="adhesion stiffness (the review's k_t); default 0"),
    "phi_f": Key("float", range=((">", 0), ("<=", 1)), description="plasticity depth; default 0.05"),
    "k_s": Key("float", range=NONNEG, unit="N/m", description="sliding spring stiffness; default 0"),
    "k_r": Key("float", range=NONNEG, unit="N/m", description="rolling spring stiffness; default 0"),
    "k_o": Key("float", range=NONNEG, unit="N/m", description="torsion spring stiffness; default 0"),
    "mu_s": Key("float", range=NONNEG, description="static sliding friction; default 0"),
    "mu_d": Key("float", range=NONNEG, description="dynamic sliding friction; default mu_s"),
    "mu_r": Key("float", range=NONNEG, description="rolling friction; default 0"),
    "mu_o": Key("float", range=NONNEG, description="torsion friction; default 0"),
    "gamma_n": Key("float", range=NONNEG, unit="kg/s", description="normal viscous damping; default 0"),
    "gamma_t": Key("float", range=NONNEG, unit="kg/s", description="sliding viscous damping; default 0"),
    "gamma_r": Key("float", range=NONNEG, unit="kg/s", description="rolling viscous damping; default 0"),
    "gamma_o": Key("float", range=NONNEG, unit="kg/s", description="torsion viscous damping; default 0"),
    "gamma_b": Key("float", range=NONNEG, unit="kg/s",
                   description="background damping of translation (species materials only); default 0"),
    "gamma_br": Key("float", range=NONNEG, unit="kg/s",
                    description="background damping of rotation (species materials only); default 0"),
    "density": Key("float", range=POS, unit="kg/m^3", description="particle density; default 2000"),
    "coulomb": Key("str", range=("adhesive_limit", "abs_normal_force"),
                   description="Coulomb limit: max(0, f_n + kc delta) (Luding 2008) or |f_n| (YADE, "
                               "MercuryDPM); default adhesive_limit"),
}

SCHEMA: Dict[str, Dict[str, Key]] = {
    "": {
        "name": Key("str", description="a name for the case (summary only); default: the file name"),
        "description": Key("str", description="free text"),
        "seed": Key("int", False, 0, ((">=", 0), ("<=", _MAX_INT)),
                    description="seed of everything random (radii, placement, velocities)"),
        "threads": Key("int", False, 1, ((">=", 1), ("<=", 4096)),
                       description="worker threads; results are bit-identical for any count"),
        "dt": Key("float", range=POS, unit="s", description="time step; give dt or dt_factor"),
        "dt_factor": Key("float", range=((">", 0), ("<=", 1)),
                         description="time step as a fraction of the shortest contact duration t_c "
                                     "(computed once the particles exist); 0.02 = t_c/50 is a safe choice; "
                                     "above 0.1 only with allow_large_dt"),
        "allow_large_dt": Key("bool", False, False,
                              description="allow dt > t_c/10, or above half the stability limit of a "
                                          "strongly damped pair (refused at run start otherwise)"),
        "skin": Key("float", range=POS, unit="m",
                    description="Verlet skin; default 10 % of the largest diameter"),
        "prune_skin": Key("float", False, 0.0, NONNEG, unit="m",
                          description="gap below which a listed pair stays in the force loop's list "
                                      "(dynamic pruning); 0 = automatic, >= skin = off; results are "
                                      "bit-identical for any value"),
        "track_losses": Key("bool", False, False,
                            description="book the dissipation by mechanism at every step (viscous, "
                                        "friction, plastic, background: the E_diss_* columns); a step "
                                        "then takes about 2.5 times as long"),
        "gravity": Key("float[3]", False, [0.0, 0.0, 0.0], unit="m/s^2", description="gravity vector"),
        "growth_rate": Key("float", False, 0.0, unit="1/s",
                           description="g_r in da/dt = g_r a: all radii grow (masses follow)"),
        "box": Key("table:box", description="the simulation box; required unless packing.kind = 'file' "
                                            "(then the file's cube)"),
        "materials": Key("map:material", description="named materials, referred to by name elsewhere"),
        "species": Key("table[]:species", True, description="particle species (at least one)"),
        "pair_material": Key("table[]:pair_material",
                             description="contact material of a pair of different species"),
        "packing": Key("table:packing", True, description="the initial particles"),
        "wall": Key("table[]:wall", description="walls: planes and cylinders"),
        "stage": Key("table[]:stage", True, description="the stages run in order (at least one)"),
        "output": Key("table:output", False, {}, description="what is written, and where"),
    },
    "box": {
        "lo": Key("float[3]", True, unit="m", description="lower corner [x, y, z]"),
        "hi": Key("float[3]", True, unit="m", description="upper corner [x, y, z], each > lo"),
        "periodic": Key("bool|bool[3]", False, True, description="periodic along all axes, or per axis"),
    },
    "material": {
        "base": Key("str", description="start from this [materials] entry (or, if none has the name, this species' "
                                       "material), "
                                       "then apply the keys given here as changes"),
        "ratios": Key("table:ratios", description="parameters in the review's ratio form, "
                                                  "as Material.from_ratios"),
        **_MATERIAL_SI,
    },
    "ratios": {
        "k2": Key("float", range=POS, unit="N/m", description="maximal unloading stiffness"),
        "k1_k2": Key("float", range=((">", 0), ("<=", 1)), description="k1/k2"),
        "kc_k2": Key("float", range=NONNEG, description="kc/k2"),
        "ks_k2": Key("float", range=NONNEG, description="k_s/k2"),
        "kr_k2": Key("float", range=NONNEG, description="k_r/k2"),
        "ko_k2": Key("float", range=NONNEG, description="k_o/k2"),
        "gamma_n": Key("float", range=NONNEG, unit="kg/s", description="normal viscous damping"),
        "gt_gn": Key("float", range=NONNEG, description="gamma_t/gamma_n"),
        "gr_gn": Key("float", range=NONNEG, description="gamma_r/gamma_n"),
        "go_gn": Key("float", range=NONNEG, description="gamma_o/gamma_n"),
        "gb_gn": Key("float", range=NONNEG, description="gamma_b/gamma_n"),
        "gbr_gn": Key("float", range=NONNEG, description="gamma_br/gamma_n"),
        "phi_f": Key("float", range=((">", 0), ("<=", 1)), description="plasticity depth"),
        "mu": Key("float", range=NONNEG, description="sliding friction mu = mu_s = mu_d"),
        "mu_r": Key("float", range=NONNEG, description="rolling friction"),
        "mu_o": Key("float", range=NONNEG, description="torsion friction"),
        "density": Key("float", range=POS, unit="kg/m^3", description="particle density"),
        "coulomb": Key("str", range=("adhesive_limit", "abs_normal_force"), description="Coulomb limit"),
    },
    "species": {
        "name": Key("str", True, description="species name (unique)"),
        "material": Key("material", True, description="its material (also its contact material with itself)"),
    },
    "pair_material": {
        "a": Key("str", True, description="first species name"),
        "b": Key("str", True, description="second species name"),
        "material": Key("material", True, description="contact material of the pair"),
    },
    "packing": {
        "kind": Key("str", True, range=("random_loose", "cubic_lattice", "file"),
                    description="random non-overlapping placement, a simple cubic lattice, or a text file"),
        "species": Key("str", description="species of all the particles; default the first (kind 'file': "
                                          "unless the file has a species column)"),
        "radii": Key("table:radii", description="size distribution (by number); required unless every "
                                                "[[packing.component]] has its own",
                     when=("kind", ("random_loose", "cubic_lattice"))),
        "component": Key("table[]:component",
                         description="a mixture: each component's species, number fraction and radii "
                                     "(instead of packing.species)",
                         when=("kind", ("random_loose", "cubic_lattice"))),
        "count": Key("int", range=((">=", 1), ("<=", 10**8)),
                     description="number of particles (random_loose: or volume_fraction; cubic_lattice: "
                                 "a cube number, or lattice)",
                     when=("kind", ("random_loose", "cubic_lattice"))),
        "volume_fraction": Key("float", range=((">", 0), ("<", 1)),
                               description="fill the box to this solid fraction instead of a count",
                               when=("kind", ("random_loose",))),
        "max_tries": Key("int", False, 10000, ((">=", 1), ("<=", 10**9)),
                         description="placement attempts per particle", when=("kind", ("random_loose",))),
        "lattice": Key("int[3]", range=((">=", 1), ("<=", 10**6)), description="sites per axis [nx, ny, nz]",
                       when=("kind", ("cubic_lattice",))),
        "spacing": Key("float", range=POS, unit="m",
                       description="lattice spacing; default the box fitted (min over axes of length/n)",
                       when=("kind", ("cubic_lattice",))),
        "file": Key("path", True, description="text file: a comment line, a line 'N L', then N lines "
                                              "'x y z radius' or 'x y z radius species' (species: an index into "
                                              "[[species]], from 0; relative paths: to the config file)",
                    when=("kind", ("file",))),
        "scale": Key("float", False, 1.0, POS, description="multiplies the file's lengths (positions, radii, L)",
                     when=("kind", ("file",))),
        "lo": Key("float[3]", unit="m", description="fill only the box [lo, hi] within the box (default the "
                                                     "whole box; e.g. a square inside a die): particles stay "
                                                     "inside it along every axis where it is narrower than the box",
                  when=("kind", ("random_loose", "cubic_lattice"))),
        "hi": Key("float[3]", unit="m", description="upper corner of that region (with lo)",
                  when=("kind", ("random_loose", "cubic_lattice"))),
        "velocity_std": Key("float", False, 0.0, NONNEG, unit="m/s",
                            description="initial velocities: Gaussian per component, mean removed"),
    },
    "component": {
        "species": Key("str", True, description="species of this component's particles"),
        "fraction": Key("float", True, range=((">", 0), ("<=", 1)),
                        description="its share of the particles, by number (the fractions sum to 1)"),
        "radii": Key("table:radii", description="its size distribution; default packing.radii"),
    },
    "radii": {
        "distribution": Key("str", True, range=("monodisperse", "gaussian", "uniform"),
                            description="size distribution by number"),
        "radius": Key("float", True, range=POS, unit="m", description="the radius",
                      when=("distribution", ("monodisperse",))),
        "mean": Key("float", True, range=POS, unit="m", description="mean radius",
                    when=("distribution", ("gaussian",))),
        "std": Key("float", True, range=NONNEG, unit="m", description="standard deviation of the radius",
                   when=("distribution", ("gaussian",))),
        "cut": Key("float", False, 3.0, POS, description="redraw outside mean +- cut std",
                   when=("distribution", ("gaussian",))),
        "min": Key("float", True, range=POS, unit="m", description="smallest radius",
                   when=("distribution", ("uniform",))),
        "max": Key("float", True, range=POS, unit="m", description="largest radius (>= min)",
                   when=("distribution", ("uniform",))),
    },
    "wall": {
        "name": Key("str", True, description="wall name (unique; letters, digits, _ . + -)"),
        "shape": Key("str", False, "plane", ("plane", "cylinder"),
                     description="a plane, or a circular cylinder about an axis of the box (a die, a drum, a "
                                 "post; `Simulation.add_cylinder`)"),
        "face": Key("str", range=("x-", "x+", "y-", "y+", "z-", "z+"),
                    description="a face of the box (sets normal, into the box, and point); "
                                "or give normal and point", when=("shape", ("plane",))),
        "normal": Key("float[3]", description="normal pointing into the domain", when=("shape", ("plane",))),
        "point": Key("float[3]", unit="m", description="a point of the plane; a cylinder: a point of its axis"),
        "axis": Key("str", True, range=("x", "y", "z"), description="the box axis the cylinder lies along "
                                                                     "(the two across it must be bounded)",
                    when=("shape", ("cylinder",))),
        "radius": Key("float", True, range=POS, unit="m", description="the cylinder's radius (its motion moves "
                                                                      "its surface along the normal into the "
                                                                      "domain)",
                      when=("shape", ("cylinder",))),
        "inside": Key("bool", False, True, description="the particles are inside the cylinder (else outside: "
                                                       "a post)", when=("shape", ("cylinder",))),
        "spin": Key("float", False, 0.0, unit="rad/s", description="angular velocity about its axis "
                                                                   "(right-handed): a rotating drum",
                    when=("shape", ("cylinder",))),
        "material": Key("material", description="its contact material with every species; "
                                                "default the first species' material"),
        "motion": Key("table:motion", False, {"kind": "fixed"}, description="how it moves"),
        "area": Key("float", range=POS, unit="m^2",
                    description="area for its stress; default its plane's cut through the sample "
                                "(for an axis-aligned wall the box spanned by the other walls; a cylinder: "
                                "2 pi radius times the sample's extent along its axis)"),
    },
    "motion": {
        "kind": Key("str", True, range=("fixed", "linear", "cosine", "servo"),
                    description="fixed; constant speed; cosine ramp u = amplitude (1 - cos(pi t/period))/2 "
                                "from when it is set; stress control v = gain (target - sigma)"),
        "velocity": Key("float", True, unit="m/s", description="speed along the normal (positive = into the domain)",
                        when=("kind", ("linear",))),
        "amplitude": Key("float", True, unit="m", description="total displacement along the normal (positive = "
                                                              "into the domain)", when=("kind", ("cosine",))),
        "period": Key("float", True, range=POS, unit="s", description="ramp duration",
                      when=("kind", ("cosine",))),
        "target": Key("float", True, unit="Pa", description="target wall stress (compressive positive)",
                      when=("kind", ("servo",))),
        "gain": Key("float", True, range=POS, unit="m/(s Pa)", description="servo gain",
                    when=("kind", ("servo",))),
        "max_speed": Key("float", True, range=POS, unit="m/s", description="speed limit",
                         when=("kind", ("servo",))),
        "ramp_time": Key("float", False, 0.0, NONNEG, unit="s", description="the target rises linearly over this time",
                         when=("kind", ("servo",))),
        "start": Key("float", False, 0.0, unit="Pa", description="target at the start of the ramp",
                     when=("kind", ("servo",))),
    },
    "stage": {
        "name": Key("str", description="stage name (unique; letters, digits, _ . + -); default stageN"),
        "steps": Key("int", range=STEPS, description="run exactly this many steps; or max_steps"),
        "max_steps": Key("int", range=((">=", 1), ("<=", 10**15)),
                         description="step budget; with stop, the stage ends earlier when it is met"),
        "stop": Key("table:stop", description="stop criterion (with max_steps)"),
        "strain_reference": Key("bool", False, False,
                                description="measure strains from the extents at this stage's start"),
        "dt": Key("float", range=POS, unit="s", description="change the time step"),
        "dt_factor": Key("float", range=((">", 0), ("<=", 1)),
                         description="change the time step to dt_factor t_c, t_c with the stage's materials (above "
                                     "0.1 only with allow_large_dt)"),
        "growth_rate": Key("float", unit="1/s", description="change the radius growth rate"),
        "gravity": Key("float[3]", unit="m/s^2", description="change gravity"),
        "strain_rate": Key("float[3]", unit="1/s",
                           description="deform the periodic box from this stage on: the true strain rate of each "
                                       "axis (negative compresses; 0 along bounded axes; `Simulation.strain_rate`)"),
        "shear_rate": Key("float[3]", unit="1/s",
                          description="shear the periodic box from this stage on: (dv_x/dy, dv_x/dz, dv_y/dz), the "
                                      "velocity gradient above its diagonal; the cell tilts and flips (Lees-Edwards); "
                                      "each needs both of its axes periodic (`Simulation.shear_rate`)"),
        "box_servo": Key("table:box_servo", description="drive the periodic box to a normal stress during the stage "
                                                        "(`Simulation.box_servo`; not with strain_rate)"),
        "walls": Key("map:stage_wall", description="changes of walls by name ('*': every wall, before named ones)"),
        "species_material": Key("map:material", description="change a species' material by species name "
                                                            "(background damping, and its contacts with itself)"),
        "pair_material": Key("table[]:pair_material", description="change pair materials (as Simulation.set_pair_material)"),
        "heal": Key("table:heal", description="self-healing at the stage start (and every N steps)"),
        "unfreeze": Key("table[]:region", description="free the frozen particles whose centres lie in a box "
                                                      "(before freeze and load)"),
        "freeze": Key("table[]:freeze", description="freeze the particles whose centres lie in a box: a base "
                                                    "or a plate at rest, or driven at a set velocity and spin"),
        "load": Key("table[]:load", description="set a constant external force and torque on the particles "
                                                "whose centres lie in a box (replacing what they had)"),
    },
    "box_servo": {
        "target": Key("float", True, unit="Pa", description="normal stress to reach on each servoed axis "
                                                            "(compressive positive)"),
        "max_rate": Key("float", True, range=POS, unit="1/s", description="largest strain rate the servo sets"),
        "axes": Key("str", False, "xyz", description="the periodic axes it servoes (any of x, y, z); the others "
                                                     "keep their lengths"),
        "every": Key("int", False, 50, ((">=", 1), ("<=", 10**12)),
                     description="set the rates from the stress every this many steps"),
        "gain": Key("float", range=POS, unit="1/(Pa s)", description="rate per stress error; default "
                                                                     "max_rate / |target|"),
    },
    "region": {
        "lo": Key("float[3]", True, unit="m", description="lower corner; a particle is in the box when lo <= "
                                                          "its centre < hi"),
        "hi": Key("float[3]", True, unit="m", description="upper corner, each > lo"),
    },
    "freeze": {
        "lo": Key("float[3]", True, unit="m", description="lower corner; a particle is in the box when lo <= "
                                                          "its centre < hi"),
        "hi": Key("float[3]", True, unit="m", description="upper corner, each > lo"),
        "velocity": Key("float[3]", False, [0.0, 0.0, 0.0], unit="m/s",
                        description="the velocity they move at (Simulation.freeze)"),
        "spin": Key("float[3]", False, [0.0, 0.0, 0.0], unit="rad/s", description="the spin they keep"),
    },
    "load": {
        "lo": Key("float[3]", True, unit="m", description="lower corner; a particle is in the box when lo <= "
                                                          "its centre < hi"),
        "hi": Key("float[3]", True, unit="m", description="upper corner, each > lo"),
        "force": Key("float[3]", False, [0.0, 0.0, 0.0], unit="N", description="the force on each of them"),
        "torque": Key("float[3]", False, [0.0, 0.0, 0.0], unit="N m", description="the torque on each of them"),
    },
    "stop": {
        "quantity": Key("str", True, range=QUANTITIES,
                        description="energy_ratio E_kin/E_el; kinetic_energy [J]; volume_fraction; pressure [Pa]; "
                                    "coordination C; strain (L0 - L)/L0 along axis; stress component [Pa]; "
                                    "wall_stress of wall [Pa]; time [s]: the simulated time since the run's start, not the "
                                    "stage's (the criterion is first checked check_every steps into the stage)"),
        "below": Key("float", unit="unit of the quantity", description="stop when the quantity is <= this (give below or above)"),
        "above": Key("float", unit="unit of the quantity", description="stop when the quantity is >= this"),
        "axis": Key("str", range=("x", "y", "z"), description="axis of strain", when=("quantity", ("strain",))),
        "component": Key("str", range=("xx", "yy", "zz", "xy", "xz", "yz"), description="stress component",
                         when=("quantity", ("stress",))),
        "wall": Key("str", True, description="wall name", when=("quantity", ("wall_stress",))),
        "check_every": Key("int", False, 1000, ((">=", 1), ("<=", 10**12)), description="steps between checks"),
        "min_steps": Key("int", False, 0, STEPS, description="never stop before this many steps of the stage"),
    },
    "stage_wall": {
        "motion": Key("table:motion", description="new motion (from the stage start)"),
        "spin": Key("float", unit="rad/s", description="new angular velocity of a cylinder about its axis"),
        "material": Key("material", description="new contact material with every species"),
        "area": Key("float", range=POS, unit="m^2", description="new area for its stress"),
    },
    "heal": {
        "kc": Key("float", range=NONNEG, unit="N/m", description="healed adhesion stiffness; give kc or kc_k2"),
        "kc_k2": Key("float", range=NONNEG, description="healed kc relative to k2 of the first species' contacts"),
        "where": Key("str", False, "all", ("all", "near_tensile_limit"),
                     description="all contacts (global healing) or contacts in tension with f_hys <= fraction f_min"),
        "fraction": Key("float", False, 0.0, UNIT_INTERVAL, description="threshold of near_tensile_limit"),
        "walls": Key("bool", False, False, description="heal wall contacts too"),
        "new_contacts": Key("bool", False, False,
                            description="also set kc in the pair materials, so later contacts are healed"),
        "every": Key("int", range=((">=", 1), ("<=", 10**12)),
                     description="heal again every this many steps during the stage"),
    },
    "output": {
        "directory": Key("path", description="output directory (relative: to the config file); default "
                                             "runs/<config name> in the current directory; `sinterdem run --out` wins"),
        "thermo": Key("int", False, 1000, STEPS,
                      description="a thermo.csv row every this many steps (and at stage ends); 0: none"),
        "vtk": Key("int", False, 0, STEPS, description="ParaView files in vtk/ every this many steps (and at stage "
                                                       "ends); 0: none"),
        "vtk_contacts": Key("bool", False, True, description="write contacts_*.vtu too"),
        "encoding": Key("str", False, "binary", ("binary", "zlib", "ascii"),
                        description="VTK data encoding: base64 binary, the same zlib-compressed, or ascii"),
        "restart_every_s": Key("float", False, 600.0, POS, unit="s",
                               description="write restart.restart this often (wall-clock time), besides at stage "
                                           "ends and on SIGINT/SIGTERM"),
        "restart_at_stage_end": Key("bool", False, True,
                                    description="also keep <k>_<stage>.restart after each stage"),
    },
}

SECTION_DOCS: Dict[str, Tuple[str, str]] = {
    "": ("Top level", ""),
    "box": ("`[box]`", "The simulation box."),
    "materials": ("", ""),
    "species": ("`[[species]]`", "One table per species, in order (species 0 first)."),
    "material": ("Materials", "Wherever a material is asked for, give a table, or the name of a `[materials]` "
                              "entry or of a species (`material = \"grain\"`). A table is built in this order: "
                              "start from `base` (or the defaults); apply `ratios`; apply the SI keys. Without "
                              "`base` it needs k1 and k2, or ratios.k2 and ratios.k1_k2. With `base`, each ratio "
                              "given is converted with the k2 and gamma_n of the result (k2 and gamma_n from "
                              "`ratios` if given there); parameters not given keep the base's values."),
    "ratios": ("Material ratios (`ratios = {...}`)", "The review's form, as `Material.from_ratios`: "
                                                     "stiffnesses relative to k2, viscosities relative to gamma_n."),
    "pair_material": ("`[[pair_material]]`", "The contact material of two species (by default a species' contacts "
                                             "with earlier species use its own material)."),
    "packing": ("`[packing]`", "The initial particles. Keys marked with a condition belong only to that kind."),
    "component": ("`[[packing.component]]`", "A mixture of species for kind `random_loose` or `cubic_lattice`: "
                                             "each particle's component is drawn in the exact proportions (counts "
                                             "rounded by largest remainder) and placed in a seeded random order; "
                                             "a component without `radii` draws from `packing.radii`. A packing "
                                             "file gives its species in a fifth column instead."),
    "radii": ("`[packing.radii]`", "Radii drawn by number from a distribution (seeded by `seed`)."),
    "wall": ("`[[wall]]`", "Walls: a plane (give `face`, or `normal` and `point`) or a cylinder (`shape = \"cylinder\"` with `axis`, `point`, `radius`)."),
    "motion": ("Wall motion (`motion = {kind = ...}`)", "Keys marked with a condition belong only to that kind."),
    "stage": ("`[[stage]]`", "Stages run in order. The changes (dt, growth_rate, gravity, strain_rate, shear_rate, "
                             "box_servo, walls, materials, unfreeze, freeze, load, heal) "
                             "apply at the stage start; then the stage runs `steps` steps, or until `stop` is met "
                             "(checked every `stop.check_every` steps) or `max_steps` have passed."),
    "stop": ("Stop criterion (`stop = {quantity = ..., below = ...}`)", "Give `below` or `above`."),
    "stage_wall": ("Stage wall changes (`[stage.walls.<name>]`)", "Applied at the stage start; `*` means every wall."),
    "heal": ("Self-healing (`heal = {...}`)", "Sets the adhesion stiffness kc of existing contacts "
                                              "(history kept), at the stage start and optionally every N steps."),
    "box_servo": ("Periodic box servo (`box_servo = {...}`)", "From the stage start, every `every` steps, each "
                                                              "servoed axis gets the strain rate gain (sigma_kk - "
                                                              "target), clipped to +-max_rate; the last rate stays "
                                                              "after the stage (a later stage's strain_rate = "
                                                              "[0, 0, 0] holds the box). The box's work is W_ext."),
    "region": ("Stage unfreezing (`[[stage.unfreeze]]`)", "The frozen particles whose centres lie in the box at "
                                                          "the stage start move again, from the velocity and spin "
                                                          "they had. A box with no particle centre in it warns."),
    "freeze": ("Stage freezing (`[[stage.freeze]]`)", "The particles whose centres lie in the box at the stage "
                                                      "start are frozen (`Simulation.freeze`): at rest, or moving "
                                                      "at `velocity` and `spin`, whatever acts on them; the "
                                                      "drive's work enters the energy ledger (W_ext). A box with "
                                                      "no particle centre in it warns."),
    "load": ("Stage loads (`[[stage.load]]`)", "The particles whose centres lie in the box at the stage start "
                                               "carry a constant external force and torque from then on "
                                               "(`Simulation.set_external_force`; zero removes them); their "
                                               "work enters the energy ledger (W_ext). A box with no particle "
                                               "centre in it warns."),
    "output": ("`[output]`", ""),
}

_NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]*\Z")
_MISSING = object()

# ----------------------------------------------------------------------------- describing


def _range_text(key: Key) -> str:
    r = key.range
    if r is None:
        return ""
    if key.type == "str":
        return "one of " + ", ".join(repr(c) for c in r)
    return " and ".join(f"{op} {b:g}" if isinstance(b, float) else f"{op} {b}" for op, b in r)


_TYPE_TEXT = {
    "int": "an integer (a whole float such as 3e5 too)", "float": "a finite number", "bool": "true or false", "str": "a string",
    "path": "a file path (string)", "float[3]": "a list of 3 finite numbers", "int[3]": "a list of 3 integers",
    "bool|bool[3]": "true/false or a list of 3 of them", "material": "a material table or the name of a material",
}


def _type_text(t: str) -> str:
    if t in _TYPE_TEXT:
        return _TYPE_TEXT[t]
    kind, _, sec = t.partition(":")
    return {"table": "a table", "table[]": "an array of tables", "map": "a table of named tables"}[kind]


def _allowed(key: Key) -> str:
    """'a finite number > 0 (N/m)': what the key allows."""
    s = _type_text(key.type)
    rt = _range_text(key)
    if rt:
        s += (", " if key.type == "str" else " ") + rt
    if key.unit and key.unit != "-":
        s += f" ({key.unit})"
    return s


def _short(v: Any) -> str:
    r = repr(v)
    return r if len(r) <= 60 else r[:57] + "..."


def _join(path: str, key: Any) -> str:
    k = str(key)
    if not re.fullmatch(r"[A-Za-z0-9_*+-]+", k):
        k = json.dumps(k)
    return f"{path}.{k}" if path else k


# ----------------------------------------------------------------------------- structure


class _Checker:
    def __init__(self, source: str):
        self.source = source
        self.errors: List[str] = []

    def err(self, path: str, msg: str) -> None:
        self.errors.append(f"{path}: {msg}" if path else msg)

    def bad(self, path: str, value: Any, key: Key) -> Any:
        self.err(path, f"{_short(value)} is invalid: allowed {_allowed(key)}")
        return _MISSING

    def raise_if_any(self) -> None:
        if self.errors:
            if len(self.errors) == 1:
                raise ConfigError(f"{self.source}: {self.errors[0]}")
            raise ConfigError(f"{self.source}: {len(self.errors)} problems:\n  " + "\n  ".join(self.errors))

    # -- values
    def number(self, key: Key, v: Any, path: str, integer: bool) -> Any:
        # a whole float where an integer is asked (max_steps = 3e5, TOML's float literal) is that
        # integer, as Simulation.run(1e5) takes it; a fraction is refused
        if integer and isinstance(v, float) and v.is_integer() and abs(v) <= 2.0**53:
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            return self.bad(path, v, key)
        if not integer:
            try:
                v = float(v)
            except OverflowError:
                return self.bad(path, v, key)
            if not math.isfinite(v):
                return self.bad(path, v, key)
        for op, b in key.range or ():
            ok = {">": v > b, ">=": v >= b, "<": v < b, "<=": v <= b}[op]
            if not ok:
                return self.bad(path, v, key)
        return v

    def value(self, key: Key, v: Any, path: str) -> Any:
        t = key.type
        if t in ("int", "float"):
            return self.number(key, v, path, t == "int")
        if t == "bool":
            return v if isinstance(v, bool) else self.bad(path, v, key)
        if t in ("str", "path"):
            if not isinstance(v, str) or not v or (key.range is not None and v not in key.range):
                if isinstance(v, str) and key.range is not None:
                    m = difflib.get_close_matches(v, key.range, n=1)
                    if m:
                        self.err(path, f"{v!r} is invalid: allowed {_allowed(key)}; did you mean {m[0]!r}?")
                        return _MISSING
                return self.bad(path, v, key)
            return v
        if t in ("float[3]", "int[3]"):
            if not isinstance(v, (list, tuple)) or len(v) != 3:
                return self.bad(path, v, key)
            out = [self.number(key, x, f"{path}[{i}]", t == "int[3]") for i, x in enumerate(v)]
            return _MISSING if any(x is _MISSING for x in out) else out
        if t == "bool|bool[3]":
            if isinstance(v, bool):
                return v
            if isinstance(v, (list, tuple)) and len(v) == 3 and all(isinstance(x, bool) for x in v):
                return list(v)
            return self.bad(path, v, key)
        if t == "material":
            if isinstance(v, str) and v:
                return v
            if isinstance(v, dict):
                return self.table("material", v, path)
            return self.bad(path, v, key)
        kind, _, sec = t.partition(":")
        if kind == "table":
            return self.table(sec, v, path) if isinstance(v, dict) else self.bad(path, v, key)
        if kind == "table[]":
            if not isinstance(v, (list, tuple)) or not all(isinstance(x, dict) for x in v):
                return self.bad(path, v, key)
            out = [self.table(sec, x, f"{path}[{i}]") for i, x in enumerate(v)]
            return _MISSING if any(x is _MISSING for x in out) else out
        if kind == "map":
            if not isinstance(v, dict):
                return self.bad(path, v, key)
            out = {}
            for name, x in v.items():
                p = _join(path, name)
                if not isinstance(name, str) or not name:
                    self.err(p, "names must be non-empty strings")
                    continue
                out[name] = self.value(Key("material" if sec == "material" else f"table:{sec}"), x, p)
            return _MISSING if any(x is _MISSING for x in out.values()) else out
        raise AssertionError(f"schema type {t!r}")  # pragma: no cover

    def table(self, section: str, value: Dict[str, Any], path: str) -> Any:
        schema = SCHEMA[section]
        out: Dict[str, Any] = {}
        failed = False
        for name, key in schema.items():  # schema order: discriminators (kind, ...) come first
            p = _join(path, name)
            present = name in value
            if key.when is not None:
                sib, allowed = key.when
                if sib not in out:  # the discriminator is missing or invalid: reported already
                    continue
                applies = out[sib] in allowed
                if present and not applies:
                    self.err(p, f"not used when {sib} = {_short(out[sib])} (only when {sib} is "
                                + " or ".join(repr(a) for a in allowed) + ")")
                    failed = True
                    continue
                if not applies:
                    continue
            if present:
                r = self.value(key, value[name], p)
                if r is _MISSING:
                    failed = True
                else:
                    out[name] = r
            elif key.required:
                self.err(p, f"missing required value ({_allowed(key)})")
                failed = True
            elif key.default is not None:
                d = copy.deepcopy(key.default)
                out[name] = self.value(key, d, p) if isinstance(d, dict) else d
        for name in value:
            if name not in schema:
                p = _join(path, name)
                if not isinstance(name, str):
                    self.err(p, "keys must be strings")
                else:
                    m = difflib.get_close_matches(name, list(schema), n=1, cutoff=0.6)
                    hint = f"; did you mean '{m[0]}'?" if m else ""
                    self.err(p, f"unknown key{hint} (allowed here: {', '.join(schema)})")
                failed = True
        return _MISSING if failed else out


# ----------------------------------------------------------------------------- materials

_RATIO_TO_SI = {"k1_k2": ("k1", "k2"), "kc_k2": ("kc", "k2"), "ks_k2": ("k_s", "k2"), "kr_k2": ("k_r", "k2"),
                "ko_k2": ("k_o", "k2"), "gt_gn": ("gamma_t", "gamma_n"), "gr_gn": ("gamma_r", "gamma_n"),
                "go_gn": ("gamma_o", "gamma_n"), "gb_gn": ("gamma_b", "gamma_n"), "gbr_gn": ("gamma_br", "gamma_n")}


class _Materials:
    """Resolves material specs (tables or names) of one config to Material objects."""

    def __init__(self, cfg: Dict[str, Any]):
        self.named = dict(cfg.get("materials") or {})
        self.species = {s["name"]: s["material"] for s in cfg.get("species", [])}
        self.cache: Dict[str, Material] = {}

    def by_name(self, name: str, path: str, stack: Tuple[str, ...] = ()) -> Material:
        if name in self.cache:
            return self.cache[name]
        if name in stack:
            raise ConfigError(f"{path}: material references form a cycle: {' -> '.join(stack + (name,))}")
        if name in self.named:
            spec, where = self.named[name], _join("materials", name)
        elif name in self.species:
            spec, where = self.species[name], f"species[{list(self.species).index(name)}].material"
        else:
            # a species' name also names its material; list each name once
            known = list(dict.fromkeys(list(self.named) + list(self.species)))
            m = difflib.get_close_matches(name, known, n=1)
            raise ConfigError(f"{path}: unknown material {name!r}" + (f"; did you mean {m[0]!r}?" if m else "")
                              + f" (known: {', '.join(known) or 'none'})")
        mat = self.get(spec, where, stack + (name,))
        self.cache[name] = mat
        return mat

    def get(self, spec: Union[str, Dict[str, Any]], path: str, stack: Tuple[str, ...] = ()) -> Material:
        if isinstance(spec, str):
            return self.by_name(spec, path, stack)
        si = {k: v for k, v in spec.items() if k in _MATERIAL_SI}
        ratios = dict(spec.get("ratios") or {})
        try:
            if "base" in spec:
                m = self.by_name(spec["base"], _join(path, "base"), stack)
                if ratios:
                    k2 = ratios.get("k2", m.k2)
                    gn = ratios.get("gamma_n", m.gamma_n)
                    ch: Dict[str, Any] = {"k2": k2, "gamma_n": gn}
                    for r, v in ratios.items():
                        if r in _RATIO_TO_SI:
                            name, ref = _RATIO_TO_SI[r]
                            ch[name] = v * (k2 if ref == "k2" else gn)
                        elif r == "mu":
                            ch["mu_s"] = ch["mu_d"] = v
                        elif r not in ("k2", "gamma_n"):
                            ch[r] = v
                    m = m.replace(**ch)
            elif ratios:
                for req in ("k2", "k1_k2"):
                    if req not in ratios:
                        raise ConfigError(f"{_join(_join(path, 'ratios'), req)}: missing required value without "
                                          f"base ({_allowed(SCHEMA['ratios'][req])})")
                m = Material.from_ratios(**ratios)
            else:
                for req in ("k1", "k2"):
                    if req not in si:
                        raise ConfigError(f"{_join(path, req)}: missing required value (a finite number > 0 (N/m); "
                                          "or give ratios or base)")
                m, si = Material(**si), {}
            if si:
                m = m.replace(**si)
        except ConfigError:
            raise
        except ParameterError as e:
            raise ConfigError(f"{path}: {e}") from None
        return m


# ----------------------------------------------------------------------------- validation

# the run-start limit dt <= t_c/10 (Simulation.check_time_step), as a fraction of t_c
DT_FACTOR_LIMIT = 0.1


def _semantics(c: _Checker, cfg: Dict[str, Any], base_dir: Path, files: bool = True) -> None:
    err = c.err
    if ("dt" in cfg) == ("dt_factor" in cfg):
        err("dt", "give exactly one of dt (s) or dt_factor (fraction of t_c)")
    # dt_factor is dt/t_c itself: above the run-start limit it can never run, so say so now
    if not cfg.get("allow_large_dt"):
        stages = [s for s in cfg.get("stage") or [] if isinstance(s, dict)]
        for p, st in [("", cfg)] + [(f"stage[{i}].", s) for i, s in enumerate(stages)]:
            f = st.get("dt_factor")
            if isinstance(f, float) and f > DT_FACTOR_LIMIT:
                err(f"{p}dt_factor", f"{f!r} is invalid: allowed <= {DT_FACTOR_LIMIT} (dt <= t_c/10; "
                                     f"0.02 = t_c/50 is a safe choice), or set allow_large_dt = true")
    pk = cfg["packing"]
    if "box" in cfg:
        b = cfg["box"]
        for a in range(3):
            if not b["hi"][a] > b["lo"][a]:
                err(f"box.hi[{a}]", f"{b['hi'][a]!r} is invalid: allowed > box.lo[{a}] = {b['lo'][a]!r} (m)")
    elif pk["kind"] != "file":
        err("box", "missing required value (a table; only packing.kind = 'file' may omit it)")
    if not cfg["species"]:
        err("species", "at least one [[species]] is required")
    if not cfg["stage"]:
        err("stage", "at least one [[stage]] is required")
    names = [s["name"] for s in cfg["species"]]
    for i, n in enumerate(names):
        if n in names[:i]:
            err(f"species[{i}].name", f"{n!r} is used twice; names must be unique")
    mats = _Materials(cfg)

    def material(spec, path):
        try:
            mats.get(spec, path)
        except ConfigError as e:
            err("", str(e))

    for n, spec in (cfg.get("materials") or {}).items():
        material(spec, _join("materials", n))
    for i, s in enumerate(cfg["species"]):
        material(s["material"], f"species[{i}].material")

    def pairs(lst, path):
        for i, p in enumerate(lst or []):
            for ab in ("a", "b"):
                if p[ab] not in names:
                    err(f"{path}[{i}].{ab}", f"unknown species {p[ab]!r} (known: {', '.join(names)})")
            material(p["material"], f"{path}[{i}].material")

    pairs(cfg.get("pair_material"), "pair_material")
    # packing
    if "species" in pk and pk["species"] not in names:
        err("packing.species", f"unknown species {pk['species']!r} (known: {', '.join(names)})")
    if pk["kind"] == "random_loose" and ("count" in pk) == ("volume_fraction" in pk):
        err("packing.count", "give exactly one of count or volume_fraction for kind 'random_loose'")
    if pk["kind"] == "cubic_lattice":
        if ("count" in pk) == ("lattice" in pk):
            err("packing.count", "give exactly one of count (a cube number) or lattice for kind 'cubic_lattice'")
        elif "lattice" in pk and math.prod(pk["lattice"]) > 10**8:
            err("packing.lattice", f"{pk['lattice']} has {math.prod(pk['lattice']):.3g} sites: allowed at most 1e8")
        elif "count" in pk and round(pk["count"] ** (1 / 3)) ** 3 != pk["count"]:
            err("packing.count", f"{pk['count']} is invalid: allowed a cube number (n^3) for kind 'cubic_lattice'")
    if ("lo" in pk) != ("hi" in pk):
        err("packing.lo" if "hi" in pk else "packing.hi", "give both lo and hi (the region to fill), or neither")
    elif "lo" in pk and cfg.get("box"):
        blo, bhi = cfg["box"]["lo"], cfg["box"]["hi"]
        for k in range(3):
            if not blo[k] <= pk["lo"][k] < pk["hi"][k] <= bhi[k]:
                err("packing.lo", f"[{pk['lo']}, {pk['hi']}] is invalid along {'xyz'[k]}: allowed box.lo <= lo < "
                    f"hi <= box.hi ({blo[k]:g} to {bhi[k]:g})")
    def radii(r, path):
        kind = r["distribution"]
        a, b, cc = {"monodisperse": (r.get("radius"), 0.0, 3.0), "gaussian": (r.get("mean"), r.get("std"), r.get("cut")),
                    "uniform": (r.get("min"), r.get("max"), 3.0)}[kind]
        try:
            _core.sample_radii(kind, 0, float(a), float(b), float(cc), 0)
        except ParameterError as e:
            err(path, str(e))

    if "radii" in pk:
        radii(pk["radii"], "packing.radii")
    comps = pk.get("component") or []
    if comps and "species" in pk:
        err("packing.species", "give packing.species or [[packing.component]], not both")
    for i, c in enumerate(comps):
        if c["species"] not in names:
            err(f"packing.component[{i}].species", f"unknown species {c['species']!r} (known: {', '.join(names)})")
        if "radii" in c:
            radii(c["radii"], f"packing.component[{i}].radii")
        elif "radii" not in pk:
            err(f"packing.component[{i}].radii", "missing required value (a table; or give packing.radii)")
    if comps and abs(sum(c["fraction"] for c in comps) - 1.0) > 1e-6:
        err("packing.component", f"the fractions sum to {sum(c['fraction'] for c in comps):.12g}: allowed 1 "
                                 "(within 1e-6)")
    if pk["kind"] in ("random_loose", "cubic_lattice") and not comps and "radii" not in pk:
        err("packing.radii", "missing required value (a table; or one in every [[packing.component]])")
    if pk["kind"] == "file":
        f = _resolve(pk["file"], base_dir)
        if f is None or (files and not os.path.isfile(f)):
            err("packing.file", f"{pk['file']!r}: no such file" + (f" ({f})" if f and f != pk["file"] else ""))
        else:
            pk["file"] = f
    # walls
    wnames, wshape = [], {}
    for i, w in enumerate(cfg.get("wall") or []):
        p = f"wall[{i}]"
        if not _NAME_RE.match(w["name"]):
            err(f"{p}.name", f"{w['name']!r} is invalid: allowed letters, digits, _ . + - (not first . + -)")
        if w["name"] in wnames:
            err(f"{p}.name", f"{w['name']!r} is used twice; names must be unique")
        wnames.append(w["name"])
        wshape[w["name"]] = w["shape"]
        if w["shape"] == "cylinder":
            if "point" not in w:
                err(f"{p}.point", "missing required value (a point of the cylinder's axis: a list of 3 finite "
                    "numbers)")
        elif "face" in w:
            for k in ("normal", "point"):
                if k in w:
                    err(f"{p}.{k}", "not used with face (give face, or normal and point)")
        else:
            for k in ("normal", "point"):
                if k not in w:
                    err(f"{p}.{k}", "missing required value (a list of 3 finite numbers; or give face)")
            if "normal" in w and not any(x != 0 for x in w["normal"]):
                err(f"{p}.normal", f"{w['normal']!r} is invalid: allowed a non-zero vector")
        if "material" in w:
            material(w["material"], f"{p}.material")
    # stages
    snames = []
    for i, st in enumerate(cfg["stage"]):
        p = f"stage[{i}]"
        nm = st.setdefault("name", f"stage{i + 1}")
        if not _NAME_RE.match(nm):
            err(f"{p}.name", f"{nm!r} is invalid: allowed letters, digits, _ . + - (not first . + -)")
        if nm in snames:
            err(f"{p}.name", f"{nm!r} is used twice; names must be unique")
        snames.append(nm)
        if ("steps" in st) == ("max_steps" in st):
            err(f"{p}.steps", "give exactly one of steps or max_steps")
        if "stop" in st:
            s = st["stop"]
            if "steps" in st:
                err(f"{p}.stop", "a stop criterion needs max_steps (a step budget), not steps")
            if ("below" in s) == ("above" in s):
                err(f"{p}.stop.below", "give exactly one of below or above")
            if s["quantity"] == "strain" and "axis" not in s:
                err(f"{p}.stop.axis", "missing required value for quantity 'strain' (one of 'x', 'y', 'z')")
            if s["quantity"] == "stress" and "component" not in s:
                err(f"{p}.stop.component", "missing required value for quantity 'stress' (one of 'xx', 'yy', ...)")
            if s["quantity"] == "wall_stress" and s["wall"] not in wnames:
                err(f"{p}.stop.wall", f"unknown wall {s['wall']!r} (known: {', '.join(wnames) or 'none'})")
        if "dt" in st and "dt_factor" in st:
            err(f"{p}.dt", "give at most one of dt or dt_factor")
        for wn, ch in (st.get("walls") or {}).items():
            wp = _join(f"{p}.walls", wn)
            if wn != "*" and wn not in wnames:
                m = difflib.get_close_matches(wn, wnames, n=1)
                err(wp, f"unknown wall {wn!r}" + (f"; did you mean {m[0]!r}?" if m else "")
                    + f" (known: {', '.join(wnames) or 'none'}, or '*')")
            if "material" in ch:
                material(ch["material"], _join(wp, "material"))
            planes = [n for n in (wnames if wn == "*" else [wn]) if wshape.get(n) == "plane"]
            if "spin" in ch and planes:
                err(_join(wp, "spin"), f"only a cylinder spins: {planes[0]!r} is a plane")
        for sn, spec in (st.get("species_material") or {}).items():
            sp = _join(f"{p}.species_material", sn)
            if sn not in names:
                err(sp, f"unknown species {sn!r} (known: {', '.join(names)})")
            material(spec, sp)
        pairs(st.get("pair_material"), f"{p}.pair_material")
        if "heal" in st and ("kc" in st["heal"]) == ("kc_k2" in st["heal"]):
            err(f"{p}.heal.kc", "give exactly one of kc (N/m) or kc_k2")
        per3 = None
        if "box" in cfg:
            per = cfg["box"]["periodic"]
            per3 = [per] * 3 if isinstance(per, bool) else per
        if "strain_rate" in st and per3 is not None:
            for a in range(3):
                if st["strain_rate"][a] != 0.0 and not per3[a]:
                    err(f"{p}.strain_rate[{a}]", f"{st['strain_rate'][a]!r} is invalid: allowed 0 (axis {'xyz'[a]} "
                        "is bounded: move a wall instead)")
        if "shear_rate" in st and per3 is not None:
            for c, (a, b) in enumerate(((0, 1), (0, 2), (1, 2))):
                if st["shear_rate"][c] != 0.0 and not (per3[a] and per3[b]):
                    name = ("xy", "xz", "yz")[c]
                    err(f"{p}.shear_rate[{c}]", f"{st['shear_rate'][c]!r} is invalid: allowed 0 (the {name} shear "
                        f"needs axes {name[0]} and {name[1]} periodic)")
        if "box_servo" in st:
            bs = st["box_servo"]
            if "strain_rate" in st:
                err(f"{p}.box_servo", "give strain_rate or box_servo, not both")
            ax = bs["axes"]
            if not ax or any(a not in "xyz" for a in ax) or len(set(ax)) != len(ax):
                err(f"{p}.box_servo.axes", f"{ax!r} is invalid: allowed distinct letters of 'xyz'")
            elif per3 is not None:
                for a in ax:
                    if not per3["xyz".index(a)]:
                        err(f"{p}.box_servo.axes", f"{ax!r} is invalid: axis {a} is bounded (servo a wall instead)")
        for kind in ("unfreeze", "freeze", "load"):
            for j, reg in enumerate(st.get(kind) or []):
                for a in range(3):
                    if not reg["hi"][a] > reg["lo"][a]:
                        err(f"{p}.{kind}[{j}].hi[{a}]", f"{reg['hi'][a]!r} is invalid: allowed > "
                            f"{p}.{kind}[{j}].lo[{a}] = {reg['lo'][a]!r} (m)")
    if "directory" in cfg["output"]:
        d = _resolve(cfg["output"]["directory"], base_dir)
        if d is None:
            err("output.directory", f"{cfg['output']['directory']!r} is not a usable path")
        else:
            cfg["output"]["directory"] = d


def _resolve(path: str, base_dir: Path) -> Optional[str]:
    """An absolute path (relative ones against base_dir); None for an unusable one."""
    try:
        return os.path.abspath(os.path.join(base_dir, os.path.expanduser(path)))
    except (ValueError, OSError):
        return None


class Config(dict):
    """A validated config: a plain dict that remembers the file it came from (`source`)."""

    source = "<dict>"


def validate(config: Dict[str, Any], source: Optional[str] = None, base_dir: Union[str, os.PathLike, None] = None,
             files: bool = True) -> Dict[str, Any]:
    """Checks a config (a dict as read from TOML) against SCHEMA and returns a copy with the
    defaults filled in and relative paths resolved against `base_dir` (default: the current
    directory). Raises ConfigError listing every problem (file, dotted key, allowed values).
    Validating a validated config returns an equal dict. files=False leaves out the check
    that the files it names exist (a sweep's points checked on a machine other than the
    workers')."""
    if source is None:
        source = getattr(config, "source", "<dict>")
    c = _Checker(source)
    if not isinstance(config, dict):
        raise ConfigError(f"{source}: a config must be a table (dict), got {type(config).__name__}")
    cfg = c.table("", config, "")
    c.raise_if_any()
    _semantics(c, cfg, Path(base_dir) if base_dir is not None else Path.cwd(), files)
    c.raise_if_any()
    out = Config(cfg)
    out.source = source
    return out


def load_config(path: Union[str, os.PathLike]) -> Dict[str, Any]:
    """Reads and validates a TOML config (see docs/config.md). Relative paths in it are
    relative to the file; the default output directory is runs/<file stem>."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            raw = tomllib.load(f)
    except OSError as e:
        raise ConfigError(f"{p}: cannot read the config file: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, ValueError) as e:
        raise ConfigError(f"{p}: not valid TOML: {e}") from None
    from .sweep import is_sweep_spec

    if is_sweep_spec(raw):
        raise ConfigError(f"{p}: this is a sweep spec ([sweep] and/or [base]), not a run config: "
                          f"check it with `sinterdem sweep {p} --dry-run`, run it with `sinterdem sweep`")
    cfg = validate(raw, source=str(p), base_dir=p.resolve().parent)
    cfg.setdefault("name", p.stem)
    cfg["output"].setdefault("directory", str(Path("runs", p.stem).resolve()))
    return cfg


def _as_config(config: Union[Dict[str, Any], str, os.PathLike], source: Optional[str] = None
               ) -> Tuple[Dict[str, Any], str]:
    cfg = load_config(config) if isinstance(config, (str, os.PathLike)) else validate(config, source=source)
    return cfg, cfg.source


# ----------------------------------------------------------------------------- building


def _read_packing_file(path: str, scale: float, species_names: Optional[Sequence[str]] = None
                       ) -> Tuple[np.ndarray, np.ndarray, float, Optional[np.ndarray]]:
    """Positions, radii (times `scale`), the box edge and the species column (or None) of an
    `x y z r [species]` file; a bad value is named by its line in the file and its range."""
    where = f"packing.file {path!r}"
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{where}: cannot read it: {e}") from None
    head = lines[1].split() if len(lines) > 1 else []
    try:
        n_s, l_s = head  # exactly two: a row of numbers there means line 1's comment is missing
        n, box = int(n_s), float(l_s)
    except ValueError:
        raise ConfigError(f"{where}: line 2 must be 'N L' (particle count, box edge), found "
                          f"{' '.join(head)!r}; line 1 is a comment (is it missing?)") from None
    # rows with their line numbers in the file (blank lines are skipped, not counted as rows)
    rows = [(k + 3, ln) for k, ln in enumerate(lines[2:]) if ln.strip()]
    if len(rows) != n:
        raise ConfigError(f"{where}: line 2 says N = {n} but {len(rows)} rows follow")
    tok = [ln.split() for _, ln in rows]
    cols = len(tok[0]) if tok else 4
    if cols not in (4, 5):
        raise ConfigError(f"{where}: line {rows[0][0]} has {cols} columns: allowed 'x y z radius' (4) or "
                          "'x y z radius species' (5; species: an index into [[species]], from 0)")
    data = np.empty((n, 4))
    species = np.empty(n, dtype=np.int64) if cols == 5 else None
    def at(k: int) -> str:
        return f"{where}: line {rows[k][0]} ({rows[k][1].strip()!r})"

    for k, t in enumerate(tok):
        if len(t) != cols:
            raise ConfigError(f"{at(k)} has {len(t)} columns, line {rows[0][0]} has {cols}: every row must be "
                              "'x y z radius' or every row 'x y z radius species'")
        try:
            data[k] = [float(x) for x in t[:4]]
        except ValueError:
            raise ConfigError(f"{at(k)}: x y z radius must be numbers") from None
        if species is not None:
            try:
                species[k] = int(t[4])
            except ValueError:
                species[k] = -1
    # the ranges checked over all rows at once (a million-particle file), the first bad one named
    bad = np.flatnonzero(~np.all(np.isfinite(data[:, :3]), axis=1))
    if bad.size:
        raise ConfigError(f"{at(int(bad[0]))}: the position is invalid: allowed finite numbers")
    bad = np.flatnonzero(~(np.isfinite(data[:, 3]) & (data[:, 3] > 0)))
    if bad.size:
        k = int(bad[0])
        raise ConfigError(f"{at(k)}: radius {tok[k][3]} is invalid: allowed a finite number > 0"
                          + (f" ({bad.size} rows like it)" if bad.size > 1 else ""))
    if species is not None:
        bad = species < 0
        if species_names is not None:
            bad |= species >= len(species_names)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            allowed = (f"0..{len(species_names) - 1} (an index into [[species]]: {', '.join(species_names)})"
                       if species_names is not None else "an integer index >= 0 into [[species]]")
            raise ConfigError(f"{at(k)}: species {tok[k][4]} is invalid: allowed {allowed}")
    if not (math.isfinite(box) and box > 0):
        raise ConfigError(f"{where}: line 2: L = {l_s} is invalid: allowed a finite number > 0 (box edge)")
    return data[:, :3] * scale, data[:, 3] * scale, box * scale, species


def _largest_remainder(fractions: Sequence[float], n: int) -> List[int]:
    """Whole counts with the given shares of n, summing to n (Hamilton's rule)."""
    f = np.asarray(fractions, dtype=float)
    exact = f / f.sum() * n
    counts = np.floor(exact).astype(int)
    rest = n - int(counts.sum())
    counts[np.argsort(-(exact - counts), kind="stable")[:rest]] += 1
    return [int(c) for c in counts]


def _draw(pk: Dict[str, Any], n: int, seed: int, cfg: Dict[str, Any]) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """n radii, and a species index each for a mixture (None for one species)."""
    comps = pk.get("component")
    if not comps:
        return _radii(pk["radii"], n, _seed(seed, 1)), None
    names = [s["name"] for s in cfg["species"]]
    rad, sp = [], []
    for k, (c, m) in enumerate(zip(comps, _largest_remainder([c["fraction"] for c in comps], n))):
        rad.append(_radii(c.get("radii", pk.get("radii")), m, _seed(seed, 10 + k)))
        sp.append(np.full(m, names.index(c["species"]), dtype=np.int64))
    order = np.random.default_rng(_seed(seed, 5)).permutation(n)
    return np.concatenate(rad)[order], np.concatenate(sp)[order]


def _radii(r: Dict[str, Any], n: int, seed: int) -> np.ndarray:
    kind = r["distribution"]
    a, b, c = {"monodisperse": (r.get("radius"), 0.0, 3.0), "gaussian": (r.get("mean"), r.get("std"), r.get("cut")),
               "uniform": (r.get("min"), r.get("max"), 3.0)}[kind]
    return np.frombuffer(_core.sample_radii(kind, int(n), float(a), float(b), float(c), int(seed)), dtype=np.float64)


def _seed(seed: int, k: int) -> int:
    """Independent sub-seeds for radii, placement and velocities."""
    return int(np.random.SeedSequence([seed, k]).generate_state(1, np.uint64)[0])


def _motion(m: Dict[str, Any]):
    from .simulation import CosineRamp, Fixed, Linear, Servo

    k = m["kind"]
    if k == "fixed":
        return Fixed()
    if k == "linear":
        return Linear(m["velocity"])
    if k == "cosine":
        return CosineRamp(m["amplitude"], m["period"])
    return Servo(target=m["target"], gain=m["gain"], max_speed=m["max_speed"], ramp_time=m["ramp_time"],
                 start=m["start"])


_FACES = {"x-": (0, 1), "x+": (0, -1), "y-": (1, 1), "y+": (1, -1), "z-": (2, 1), "z+": (2, -1)}


def build_simulation(config: Union[Dict[str, Any], str, os.PathLike]):
    """A Simulation as the config describes it before its first stage: box, species, pair
    materials, particles, walls, gravity, growth rate and dt (dt_factor: from t_c of the
    particles and walls). Stage changes are not applied. Packing problems raise ConfigError."""
    from .simulation import Simulation

    cfg, source = _as_config(config)
    mats = _Materials(cfg)
    pk = cfg["packing"]
    seed = cfg["seed"]
    box = cfg.get("box")
    file_data = None
    if pk["kind"] == "file":
        try:
            file_data = _read_packing_file(pk["file"], pk["scale"], [sp["name"] for sp in cfg["species"]])
        except ConfigError as e:
            raise ConfigError(f"{source}: {e}") from None  # which config named the file
        if box is None:
            box = {"lo": [0.0] * 3, "hi": [file_data[2]] * 3, "periodic": True}
    lo, hi = np.array(box["lo"], dtype=float), np.array(box["hi"], dtype=float)
    per = box["periodic"]
    per3 = tuple(per) if isinstance(per, list) else (per,) * 3
    sim = Simulation(box=(tuple(lo), tuple(hi)), dt=cfg.get("dt", 1.0), periodic=per3, seed=seed,
                     threads=cfg["threads"], skin=cfg.get("skin"), allow_large_dt=cfg["allow_large_dt"],
                     gravity=cfg["gravity"], prune_skin=cfg["prune_skin"],
                     track_losses=cfg["track_losses"])
    for i, s in enumerate(cfg["species"]):
        sim.add_species(s["name"], mats.get(s["material"], f"species[{i}].material"))
    for i, p in enumerate(cfg.get("pair_material") or []):
        sim.set_pair_material(p["a"], p["b"], mats.get(p["material"], f"pair_material[{i}].material"))
    species = None  # an index per particle where the packing is a mixture
    # the region to fill: the box, or packing.lo..hi (bounded along every axis it narrows)
    box_lo, box_hi, box_per = lo, hi, per3
    if "lo" in pk:
        lo, hi = np.array(pk["lo"], dtype=float), np.array(pk["hi"], dtype=float)
        per3 = tuple(bool(per3[k] and lo[k] == box_lo[k] and hi[k] == box_hi[k]) for k in range(3))
    try:
        if pk["kind"] == "file":
            pos, rad, _, sp_col = file_data
            if sp_col is not None:
                if "species" in pk:
                    raise ConfigError(f"{source}: packing.species: the file {pk['file']!r} has a species "
                                      "column; give one or the other")
                species = sp_col  # each an index of [[species]] (_read_packing_file)
        elif pk["kind"] == "cubic_lattice":
            n = pk["lattice"] if "lattice" in pk else [round(pk["count"] ** (1 / 3))] * 3
            spacing = pk.get("spacing", float(np.min((hi - lo) / np.array(n))))
            rad, species = _draw(pk, int(np.prod(n)), seed, cfg)
            if spacing < 2 * rad.max():
                raise ConfigError(f"{source}: packing.spacing: {spacing:g} m is smaller than the largest "
                                  f"diameter {2 * rad.max():g} m")
            pos = np.frombuffer(_core.cubic_lattice(tuple(lo), tuple(int(x) for x in n), spacing),
                                dtype=np.float64).reshape(-1, 3)
            if "lo" in pk and len(pos) and (np.any(pos.min(axis=0) - rad.max() < lo - 1e-12 * np.abs(lo))
                                            or np.any(pos.max(axis=0) + rad.max() > hi + 1e-12 * np.abs(hi))):
                raise ConfigError(f"{source}: packing.spacing: {n} sites {spacing:g} m apart reach past the region "
                                  f"packing.lo..hi ({list(lo)} to {list(hi)}): allowed spacing <= "
                                  f"{float(np.min((hi - lo) / np.array(n))):g} m")
        else:
            if "count" in pk:
                rad, species = _draw(pk, pk["count"], seed, cfg)
            else:
                target = pk["volume_fraction"] * float(np.prod(hi - lo))
                vol = lambda r: 4.0 / 3.0 * math.pi * r**3  # noqa: E731
                comps = pk.get("component")
                if comps:
                    mean_v = sum(c["fraction"] * float(np.mean(vol(_radii(c.get("radii", pk.get("radii")), 1000,
                                                                             _seed(seed, 30 + k)))))
                                 for k, c in enumerate(comps))
                else:
                    mean_v = float(np.mean(vol(_radii(pk["radii"], 1000, _seed(seed, 3)))))
                n_est = int(1.2 * target / mean_v) + 20
                if n_est > 10**8:
                    raise ConfigError(f"{source}: packing.volume_fraction: needs about {n_est:.3g} particles; "
                                      "allowed at most 1e8")
                rad, species = _draw(pk, n_est, seed, cfg)
                if comps:
                    # a prefix of the shuffled draw would miss the proportions: the count from the
                    # mixture's mean volume, then that many in the exact proportions
                    n = max(1, round(target / float(np.mean(vol(rad)))))
                    rad, species = _draw(pk, n, seed, cfg)
                else:
                    cum = np.cumsum(vol(rad))
                    n = max(1, int(np.argmin(np.abs(cum - target))) + 1)
                    rad = rad[:n]
            pos = np.frombuffer(_core.random_loose(tuple(lo), tuple(hi), per3, rad.tobytes(), _seed(seed, 2),
                                                   pk["max_tries"]), dtype=np.float64).reshape(-1, 3)
    except ConfigError:
        raise
    except (ParameterError, StateError) as e:
        raise ConfigError(f"{source}: packing: {e}") from None
    lo, hi, per3 = box_lo, box_hi, box_per
    vel = None
    if pk["velocity_std"] > 0:
        rng = np.random.default_rng(_seed(seed, 4))
        vel = rng.normal(0.0, pk["velocity_std"], size=(len(pos), 3))
        vel -= vel.mean(axis=0)
    try:
        sim.add_particles(pos, rad, species=pk.get("species", cfg["species"][0]["name"]) if species is None
                          else species, velocities=vel)
    except (ParameterError, StateError) as e:
        raise ConfigError(f"{source}: packing: {e}") from None
    for i, w in enumerate(cfg.get("wall") or []):
        if "face" in w:
            ax, sign = _FACES[w["face"]]
            normal = [0.0, 0.0, 0.0]
            normal[ax] = float(sign)
            point = list(lo if sign > 0 else hi)
        else:
            normal, point = w.get("normal"), w["point"]
        m = mats.get(w.get("material", cfg["species"][0]["material"]), f"wall[{i}].material")
        try:
            if w["shape"] == "cylinder":
                sim.add_cylinder(w["axis"], w["point"], w["radius"], m, inside=w["inside"],
                                 motion=_motion(w["motion"]), spin=w["spin"], name=w["name"], area=w.get("area"))
            else:
                sim.add_wall(normal, point, m, motion=_motion(w["motion"]), name=w["name"], area=w.get("area"))
        except ParameterError as e:
            raise ConfigError(f"{source}: wall[{i}] ({w['name']!r}): {e}") from None
        if w["shape"] == "cylinder":
            # a packing that reaches into the cylinder would be fired out by its first step
            ax = "xyz".index(w["axis"])
            d = np.delete(pos - np.asarray(w["point"], dtype=float), ax, axis=1)
            rho = np.hypot(d[:, 0], d[:, 1])
            into = rho + rad > w["radius"] if w["inside"] else rho - rad < w["radius"]
            if np.any(into):
                raise ConfigError(
                    f"{source}: packing: {int(into.sum())} of {len(pos)} particles reach into wall[{i}] "
                    f"({w['name']!r}, a cylinder of radius {w['radius']:g} m, particles "
                    f"{'inside' if w['inside'] else 'outside'}): fill a region clear of it with "
                    "packing.lo and packing.hi")
    sim.growth_rate = cfg["growth_rate"]
    if "dt_factor" in cfg:
        t_c = sim.contact_duration()
        if not math.isfinite(t_c):
            raise ConfigError(f"{source}: dt_factor: there is no contact duration t_c to scale ({sim.n} "
                              f"particle(s), {len(sim.walls)} wall(s): no contact can form); give dt (s)")
        sim.dt = cfg["dt_factor"] * t_c
    return sim


def check_setup(config: Union[Dict[str, Any], str, os.PathLike], source: Optional[str] = None):
    """What `sinterdem validate` checks beyond the file itself: builds the simulation as a run
    starts it (the packing, its file, the walls and cylinders in the box, dt against t_c)
    and its first neighbour list (a periodic box long enough for the particles), without a
    step; raises what the run would. Returns the simulation."""
    cfg, source = _as_config(config, source)
    sim = build_simulation(cfg)
    _check_dt(sim, source, "dt" if "dt" in cfg else "dt_factor")
    _prepare(sim, source)
    # each stage's dt and materials as the run applies them, on a copy at the initial radii
    # and positions (a stage's material that its dt cannot carry stopped a run after the
    # stages before it had run)
    probe = build_simulation(cfg)
    mats = _Materials(cfg)
    for i, st in enumerate(cfg["stage"]):
        try:
            _stage_rates_and_materials(probe, st, i, mats)
        except ConfigError:
            raise
        except ParameterError as e:
            raise ConfigError(f"{source}: stage[{i}] ({st['name']!r}): {e}") from None
        _check_dt(probe, source, _stage_dt_key(probe, st, i))
    return sim


# ----------------------------------------------------------------------------- running

RESTART = "restart.restart"
SUMMARY = "summary.json"
THERMO = "thermo.csv"
LOCK = ".sinterdem.lock"
_HASH_EXCLUDE = {("threads",), ("name",), ("description",), ("output", "directory"),
                 ("output", "restart_every_s"), ("output", "restart_at_stage_end"), ("packing", "file")}


def config_hash(cfg: Dict[str, Any]) -> str:
    """A hash of what determines the results (not threads, names, paths, restart policy): a
    packing file counts by its contents, not its path."""
    def strip(d, path=()):
        if isinstance(d, dict):
            return {k: strip(v, path + (k,)) for k, v in sorted(d.items()) if path + (k,) not in _HASH_EXCLUDE}
        if isinstance(d, list):
            return [strip(v, path) for v in d]
        return d
    what = strip(cfg)
    pk = cfg.get("packing") or {}
    if pk.get("kind") == "file" and isinstance(pk.get("file"), str):
        try:
            with open(pk["file"], "rb") as f:
                what["packing_file_sha256"] = hashlib.sha256(f.read()).hexdigest()
        except OSError:
            pass  # reading it for the run reports the problem
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


def stage_prefix_hashes(cfg: Dict[str, Any]) -> List[str]:
    """config_hash of the config with its first k stages only, for k = 0 .. len(stages): a run
    may go on with a config whose stages from some k on changed (or were added) if the hash
    of its first k stages is the one the run started with."""
    stages = cfg.get("stage") or []
    return [config_hash({**cfg, "stage": stages[:k]}) for k in range(len(stages) + 1)]


def _atomic_json(path: Path, data: Any) -> None:
    # (standard JSON: a value that is not finite, such as a stop criterion's on a gas with
    # no contacts, is written as null; keys in the order they were made, so that a finished
    # run read back prints its walls in the config's order, as the run itself did)
    atomic_write(path, json.dumps(json_safe(data), indent=2, allow_nan=False) + "\n")


class _CaseOps:
    """The run's periodic operations, in one fixed order at each step: a stage's repeated
    healing, then the thermo row, then the VTK frame. One updater, so an interrupted run
    can redo exactly what was due at its restart step."""

    def __init__(self, sim, cfg: Dict[str, Any], out: Path, resume_time: Optional[float],
                 keep_resume_step: bool = False):
        from .io.timeseries import CSVWriter, read_csv
        from .simulation import Periodic
        from .writers import Thermo, VTKSeries, standard_columns

        o = cfg["output"]
        self.case = sim.meta["case"]
        self.heal: Optional[Tuple[Any, Dict[str, Any]]] = None
        self.servo: Optional[Tuple[Any, Any]] = None
        self.thermo = self.vtk = None
        self.last_row = self.last_frame = -1
        # on resume, drop what was written at or after the restart time: it is written again;
        # at a stage end (or the start) the restart was written after that step's row and
        # frame, which stay as they are (rewritten, they would take the next stage's number)
        before = None if resume_time is None else \
            resume_time if keep_resume_step else float(np.nextafter(resume_time, -np.inf))
        if o["thermo"] > 0:
            path = out / THERMO
            case = self.case
            extra = [(f"strain_{a}", "-", (lambda s, k=k: (case["L0"][k] - s.extent(k)) / case["L0"][k]))
                     for k, a in enumerate("xyz")]
            if _shear_columns(cfg):
                extra += [(f"gamma_{n}", "-", (lambda s, k=k: float(s.shear_strain[k])))
                          for k, n in enumerate(("xy", "xz", "yz"))]
            extra += [("stage", "-", lambda s: case["stage"])]
            if before is not None and path.exists():
                cols = [(n, u) for n, u, _ in standard_columns(sim) + extra]
                CSVWriter(path, cols, append=True, drop_after=before).close()
                data, _ = read_csv(path)
                if len(data["step"]):
                    self.last_row = int(data["step"][-1])
            self.thermo = (Periodic(o["thermo"]), Thermo(path, sim, extra=extra, append=before is not None))
        if o["vtk"] > 0:
            try:
                v = VTKSeries(out / "vtk", encoding=o["encoding"], contacts=o["vtk_contacts"],
                              append=before is not None, time=before if before is not None else 0.0)
            except BaseException:
                self.close()  # the thermo file opened above
                raise
            self.vtk = (Periodic(o["vtk"]), v)
        self._triggers = [t for t in (self.thermo, self.vtk) if t]

    # a trigger for Simulation.add_updater
    def next_step(self, step: int) -> Optional[int]:
        nxt = [t.next_step(step) for t, _ in self._all()]
        return min(nxt) if nxt else None

    def __call__(self, sim) -> Any:  # as a trigger: due at this step?
        return any(t(sim) for t, _ in self._all())

    def _all(self):
        return ([self.heal] if self.heal else []) + ([self.servo] if self.servo else []) + self._triggers

    def update(self, sim) -> None:
        """The updater: what is due at this step, in order."""
        with defer_signals():
            if self.heal and self.heal[0](sim) and self.case.get("healed_at") != sim.step:
                _heal(sim, self.heal[1])
                self.case["healed_at"] = sim.step
            if self.servo and self.servo[0](sim) and self.case.get("servo_at") != sim.step:
                # once per step: a resumed run must not set it again from the stress its new rate
                # changed (the restart step's update came before the restart was written)
                sim._box_servo_step(self.servo[1])
                self.case["servo_at"] = sim.step
            if self.thermo and self.thermo[0](sim):
                self._row(sim)
            if self.vtk and self.vtk[0](sim):
                self._frame(sim)

    def write_all(self, sim) -> None:
        with defer_signals():
            if self.thermo:
                self._row(sim)
            if self.vtk:
                self._frame(sim)

    def _row(self, sim):
        if sim.step != self.last_row:
            self.thermo[1].write(sim)
            self.last_row = sim.step

    def _frame(self, sim):
        if sim.step != self.last_frame:
            self.vtk[1].write(sim)
            self.last_frame = sim.step

    def close(self):
        if self.thermo:
            self.thermo[1].close()


def _heal(sim, h: Dict[str, Any]) -> int:
    kc = h["kc"] if "kc" in h else h["kc_k2"] * sim.pair_material(0, 0).k2
    return sim.heal(kc, where=h["where"], fraction=h["fraction"], walls=h["walls"], new_contacts=h["new_contacts"])


def _set_dt(sim, st: Dict[str, Any]) -> None:
    if "dt" in st:
        sim.dt = st["dt"]
    elif "dt_factor" in st:
        sim.dt = st["dt_factor"] * sim.contact_duration()


def _prepare(sim, source: str) -> None:
    """The first neighbour list; what it refuses (a periodic box too short for the particles)
    named in the config's terms."""
    try:
        sim.prepare()
    except ParameterError as e:
        if type(e) is not ParameterError:  # a TimeStepError, a ConfigError: as they are
            raise
        where = "box.hi - box.lo: " if "along periodic axis" in str(e) else ""
        raise ConfigError(f"{source}: {where}{e}") from None


def _check_dt(sim, source: str, key: str) -> None:
    try:
        sim.check_time_step()
    except TimeStepError as e:
        # in a config the override is a key, not the Python keyword
        msg = str(e).replace("pass allow_large_dt=True to override", "set allow_large_dt = true to override")
        raise TimeStepError(f"{source}: {key}: {msg}") from None


def _stage_dt_key(sim, st: Dict[str, Any], i: int) -> str:
    """What a stage's time-step error names: its dt, or its changes against the dt it keeps."""
    if "dt" in st or "dt_factor" in st:
        return f"stage[{i}]." + ("dt" if "dt" in st else "dt_factor")
    return f"stage[{i}] (its changes, at dt = {sim.dt:g} s)"


def _walls_of(sim, walls: Dict[str, Any]):
    """A stage's wall changes in the order they apply ('*' first), each with its walls."""
    for wn in (["*"] if "*" in walls else []) + [w for w in walls if w != "*"]:
        yield wn, walls[wn], (sim.walls if wn == "*" else [sim.wall(wn)])


def _stage_rates_and_materials(sim, st: Dict[str, Any], i: int, mats: _Materials) -> None:
    """The changes of a stage's start that the time-step check sees: dt, the rates, gravity
    and the materials (the run applies them, and `check_setup` replays them stage by stage)."""
    p = f"stage[{i}]"
    if "growth_rate" in st:
        sim.growth_rate = st["growth_rate"]
    if "gravity" in st:
        sim.gravity = st["gravity"]
    if "strain_rate" in st:
        sim.strain_rate = st["strain_rate"]
    if "shear_rate" in st:
        sim.shear_rate = st["shear_rate"]
    for sn, spec in (st.get("species_material") or {}).items():
        m = mats.get(spec, _join(f"{p}.species_material", sn))
        k = sim._species_index(sn)
        sim.set_species_material(k, m)
        sim.set_pair_material(k, k, m)
    for j, pm in enumerate(st.get("pair_material") or []):
        sim.set_pair_material(pm["a"], pm["b"], mats.get(pm["material"], f"{p}.pair_material[{j}].material"))
    for wn, ch, ws in _walls_of(sim, st.get("walls") or {}):
        if "material" in ch:
            for w in ws:
                w.set_material(mats.get(ch["material"], _join(_join(f"{p}.walls", wn), "material")))
    _set_dt(sim, st)  # last: a stage's dt_factor is of t_c with the stage's materials


def _apply_stage(sim, cfg: Dict[str, Any], st: Dict[str, Any], i: int, mats: _Materials) -> None:
    """The changes a stage makes at its start."""
    case = sim.meta["case"]
    p = f"stage[{i}]"
    if "box_servo" in st:  # (from the stress before the stage's materials, as before)
        sim._box_servo_step(_servo(sim, st["box_servo"]))
        case["servo_at"] = sim.step
    _stage_rates_and_materials(sim, st, i, mats)
    for wn, ch, ws in _walls_of(sim, st.get("walls") or {}):
        for w in ws:
            if "motion" in ch:
                w.set_motion(_motion(ch["motion"]))
            if "area" in ch:
                w.area = ch["area"]
            if "spin" in ch:
                w.spin = ch["spin"]
    for kind in ("unfreeze", "freeze", "load"):
        for j, reg in enumerate(st.get(kind) or []):
            pos = sim.positions
            inside = np.all((pos >= reg["lo"]) & (pos < reg["hi"]), axis=1)
            ids = sim.ids[inside]
            if not len(ids):
                warnings.warn(f"{p}.{kind}[{j}]: no particle centre in the box {reg['lo']} - {reg['hi']}",
                              stacklevel=2)
            if kind == "unfreeze":
                sim.unfreeze(ids)
            elif kind == "freeze":
                sim.freeze(ids, velocity=reg["velocity"], spin=reg["spin"])
            else:
                sim.set_external_force(ids, force=reg["force"], torque=reg["torque"])
    if st.get("strain_reference"):
        case["L0"] = [sim.extent(a) for a in range(3)]
    if "heal" in st:
        _heal(sim, st["heal"])
        case["healed_at"] = sim.step


def _servo(sim, bs: Dict[str, Any]):
    """A stage's box servo as `Simulation._box_servo_setup` takes it."""
    target = [bs["target"] if a in bs["axes"] else None for a in "xyz"]
    return sim._box_servo_setup(target, bs["max_rate"], bs.get("gain"))


def _criterion(sim, stop: Dict[str, Any]):
    from .runner import energy_ratio

    q = stop["quantity"]
    case = sim.meta["case"]
    if q == "energy_ratio":
        f = energy_ratio
    elif q == "kinetic_energy":
        f = lambda s: s.kinetic_energy()  # noqa: E731
    elif q == "volume_fraction":
        f = lambda s: s.volume_fraction()  # noqa: E731
    elif q == "pressure":
        f = lambda s: s.pressure()  # noqa: E731
    elif q == "coordination":
        f = lambda s: s.coordination()["C"]  # noqa: E731
    elif q == "strain":
        k = "xyz".index(stop["axis"])
        f = lambda s: (case["L0"][k] - s.extent(k)) / case["L0"][k]  # noqa: E731
    elif q == "stress":
        a, b = ("xyz".index(c) for c in stop["component"])
        f = lambda s: float(s.stress()[a, b])  # noqa: E731
    elif q == "wall_stress":
        wall = sim.wall(stop["wall"])
        f = lambda s: wall.stress  # noqa: E731
    else:
        f = lambda s: s.time  # noqa: E731
    if "below" in stop:
        target = stop["below"]
        done = lambda v: v <= target  # noqa: E731
    else:
        target = stop["above"]
        done = lambda v: v >= target  # noqa: E731
    name = q + (f"_{stop.get('axis') or stop.get('component') or stop.get('wall')}"
                if q in ("strain", "stress", "wall_stress") else "")
    return f, done, target, name


def _run_stage(sim, st: Dict[str, Any], progress, restart: Path, every_s: float) -> Tuple[bool, Optional[float]]:
    """Runs the rest of a stage from the current step, with its checks at the same steps as
    an uninterrupted run (stage start + k check_every). A restart written in it carries the
    stage's wall time so far (`stage_wall_s`), so that a resumed run counts it."""
    from .runner import run_stage

    case = sim.meta["case"]
    name = st["name"]
    budget = st.get("steps", st.get("max_steps"))
    elapsed = sim.step - case["start"]
    stop = st.get("stop")
    before, t0 = case.get("stage_wall_s", 0.0), time.monotonic()

    def book(s) -> None:
        case["stage_wall_s"] = before + time.monotonic() - t0

    kw = dict(progress=progress, checkpoint=restart, checkpoint_every_s=every_s, on_checkpoint=book)
    if stop is None:
        if elapsed < budget:
            run_stage(sim, name, budget - elapsed, check_every=1000, **kw)
        return True, None
    f, done, target, cname = _criterion(sim, stop)
    ce, min_steps = stop["check_every"], stop["min_steps"]
    kw.update(criterion=f, done=done, target=target, criterion_name=cname)
    value = None
    if elapsed > 0 and (elapsed % ce == 0 or elapsed >= budget):
        value = float(f(sim))
        if elapsed >= min_steps and done(value):
            return True, value
    while elapsed < budget:
        chunk = ce - elapsed % ce  # the first call realigns a resumed stage with its checks
        n = budget - elapsed if chunk == ce else min(chunk, budget - elapsed)
        r = run_stage(sim, name, n, check_every=min(ce, n), min_steps=max(0, min_steps - elapsed), **kw)
        elapsed = sim.step - case["start"]
        value = r.value
        if r.met:
            return True, value
    return False, value


def _clean(out: Path, cfg: Dict[str, Any]) -> None:
    """Removes what an earlier run of a config would have written here, by the names a run
    writes (restart.restart, <k>_<stage>.restart, thermo.csv, summary.json, vtk/particles_*,
    contacts_*, walls_*, cell_*): a file of another name in the directory is not touched."""
    names = [RESTART, RESTART + ".tmp", SUMMARY, THERMO]
    # the stage restarts of this config and of the one run here before (its config.json): a
    # renamed stage left the old run's <k>_<stage>.restart behind (a review)
    runs = [cfg["stage"]]
    with contextlib.suppress(OSError, ValueError, TypeError, AttributeError):
        runs.append(json.loads((out / "config.json").read_text(encoding="utf-8")).get("stage", []))
    for stages in runs:
        for k, st in enumerate(stages, 1):
            name = st.get("name") if isinstance(st, dict) else None
            if isinstance(name, str) and name:
                names += [f"{k}_{name}.restart", f"{k}_{name}.restart.tmp"]
    from .writers import KINDS

    pats = [f"vtk/{kind}_[0-9]*.vtu" for kind in KINDS]
    pats += [f"vtk/{kind}.pvd" for kind in KINDS]
    for f in [out / n for n in names] + [f for pat in pats for f in out.glob(pat)]:
        with contextlib.suppress(FileNotFoundError):
            f.unlink()


def _flat_diff(a: Any, b: Any, path: str = "") -> List[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: List[str] = []
        for k in sorted(set(a) | set(b)):
            out += _flat_diff(a.get(k, _MISSING), b.get(k, _MISSING), _join(path, k))
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _flat_diff(x, y, f"{path}[{i}]")]
    return [] if a == b else [path]


def _dt_ratio(sim) -> Tuple[Optional[float], Optional[float]]:
    """t_c (s) and dt/t_c of the current state; None where no pair can form (t_c infinite)."""
    t_c = sim.contact_duration()
    return (t_c, sim.dt / t_c) if math.isfinite(t_c) else (None, None)


def _summary(sim, cfg, out: Path, stages: List[Dict[str, Any]], wall_s: float, resumed: bool) -> Dict[str, Any]:
    e = sim.energies()
    s = sim.stress()
    co = sim.coordination()
    return {
        "name": cfg.get("name", "case"),
        "outdir": str(out),
        "n": sim.n,
        "steps": sim.step,
        "time": sim.time,
        "dt": sim.dt,
        # the spec's report of the time step against the shortest contact duration
        "t_c": _dt_ratio(sim)[0],
        "dt_over_t_c": _dt_ratio(sim)[1],
        "volume_fraction": sim.volume_fraction(),
        "pressure": sim.pressure(),
        "stress": {f"sigma_{'xyz'[a]}{'xyz'[b]}": float(s[a, b]) for a in range(3) for b in range(a, 3)},
        "coordination": co["C"],
        "coordination_no_rattlers": co["C_no_rattlers"],
        "rattlers": int(co["rattlers"]),
        "energies": {k: float(v) for k, v in e.items()},
        "wall_stress": {w.name: float(w.stress) for w in sim.walls},
        "wall_offset": {w.name: float(w.offset) for w in sim.walls},
        "stages": stages,
        "all_stops_met": all(r["met"] for r in stages),
        "wall_s": wall_s,
        "wall_s_total": sim.meta["case"]["wall_s"],
        "resumed": resumed,
        "restart": str(out / RESTART),
    }


def run_case(config: Union[Dict[str, Any], str, os.PathLike], outdir: Union[str, os.PathLike, None] = None,
             progress: Optional[bool] = None, resume: bool = True, threads: Optional[int] = None,
             source: Optional[str] = None) -> Dict[str, Any]:
    """Runs a config (a path or a dict) stage by stage, writing into `outdir` (default
    output.directory): thermo.csv, vtk/, restart.restart (at stage ends, every
    output.restart_every_s seconds and on SIGINT/SIGTERM), <k>_<stage>.restart, config.json
    and summary.json. With resume=True an existing restart of the same config is continued,
    and the result equals an uninterrupted run's bit for bit; a finished run returns its
    summary. progress: None = on a terminal only. Returns the JSON-able summary (final volume
    fraction, pressure, coordination, wall stresses, steps, wall time, per-stage results).
    Also the sweep runner contract: run_case(config: dict, outdir: str) -> dict. `source` names
    a dict config in error messages (a sweep passes the point's config.toml)."""
    t0 = time.monotonic()
    cfg, source = _as_config(config, source)
    if threads is not None:
        cfg["threads"] = int(threads)
    if outdir is not None and not os.fspath(outdir).strip():
        raise ConfigError(f"{source}: the output directory is an empty name: allowed a directory path "
                          "(the current one is '.')")
    out = Path(outdir if outdir is not None else cfg["output"].get("directory", Path("runs", "case"))).resolve()
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock_output(out, source)
    try:
        return _run_case_locked(cfg, source, out, progress, resume, t0)
    finally:
        lock.close()  # closing the file releases the lock


def _lock_output(out: Path, source: str):
    """An exclusive lock on the output directory for the run's lifetime (a second run into it,
    a resubmitted batch job, would interleave the same files): refused while another holds it."""
    import fcntl

    import socket

    from .sweep import lock_is_held, no_flock_error

    f = open(out / LOCK, "a+", encoding="utf-8")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        if not lock_is_held(e):
            raise no_flock_error(out / LOCK, e) from None
        raise ConfigError(f"{source}: {out} is in use by another run ({holder}); wait for it or use another "
                          "output directory") from None
    f.seek(0)
    f.truncate()
    f.write(f"pid {os.getpid()} on host {socket.gethostname()}\n")
    f.flush()
    return f


def _shear_columns(cfg: Dict[str, Any]) -> bool:
    """Whether thermo.csv has the shear strains (gamma_xy, _xz, _yz): any stage shears the box."""
    return any("shear_rate" in st for st in cfg.get("stage") or [])


def _later_stages_changed(case: Dict[str, Any], cfg: Dict[str, Any], before: Optional[Dict[str, Any]]) -> bool:
    """Whether a restart's run (its `case`) may go on under `cfg`: everything but the stages it
    has not begun is as it was (the stages run and the one in progress, the packing, the
    materials, the output), and the later stages leave thermo.csv's columns as they were
    (`before`: the config the run was started with, its config.json)."""
    if not isinstance(before, dict) or _shear_columns(before) != _shear_columns(cfg):
        return False
    old = case.get("prefix_hashes")
    begun = int(case.get("stage", 0)) + (1 if case.get("started") else 0)
    stages = cfg.get("stage") or []
    if not isinstance(old, list) or begun >= len(old) or begun > len(stages) or len(stages) <= case.get("stage", 0):
        return False  # (a run from before these hashes, or nothing left to run)
    return old[begun] == config_hash({**cfg, "stage": stages[:begun]})


def _run_case_locked(cfg, source, out: Path, progress, resume: bool, t0: float) -> Dict[str, Any]:
    from .runner import Interrupted, sigterm_as_interrupt
    from .simulation import Simulation

    restart = out / RESTART
    h = config_hash(cfg)
    o = cfg["output"]
    mats = _Materials(cfg)
    ops: Optional[_CaseOps] = None
    with sigterm_as_interrupt():
        try:
            resumed = resume and restart.exists()
            if resumed:
                sim = Simulation.load(restart, threads=cfg["threads"])
                case = sim.meta.get("case")
                before = None
                with contextlib.suppress(OSError, ValueError):
                    before = json.loads((out / "config.json").read_text(encoding="utf-8"))
                if isinstance(case, dict) and case.get("hash") != h and _later_stages_changed(case, cfg, before):
                    # only stages the run has not begun changed (or were added): it goes on
                    # with them (a finished run too); the stages run so far are as they were
                    case.update(hash=h, prefix_hashes=stage_prefix_hashes(cfg), done=False)
                if not isinstance(case, dict) or case.get("hash") != h:
                    diff = []
                    with contextlib.suppress(OSError, ValueError):
                        old = json.loads((out / "config.json").read_text(encoding="utf-8"))
                        diff = [d for d in _flat_diff(old, cfg) if tuple(d.split(".")) not in _HASH_EXCLUDE]
                    raise ConfigError(
                        f"{source}: {out} holds a run of a different configuration"
                        + (f" (changed: {', '.join(diff[:6])})" if diff else "")
                        + "; start over with --no-resume (resume=False) or use another output directory")
                if case.get("done") and (out / SUMMARY).exists():
                    with contextlib.suppress(OSError, ValueError):
                        return json.loads((out / SUMMARY).read_text(encoding="utf-8"))
            else:
                _clean(out, cfg)
                sim = build_simulation(cfg)
                _check_dt(sim, source, "dt" if "dt" in cfg else "dt_factor")
                _prepare(sim, source)
                sim.energies()  # the energy ledger starts here
                sim.meta["case"] = case = {"hash": h, "stage": 0, "started": False, "start": 0, "results": [],
                                           "stage_ends": [], "L0": [sim.extent(a) for a in range(3)],
                                           "wall_s": 0.0, "prefix_hashes": stage_prefix_hashes(cfg)}
            at_boundary = resumed and (sim.step == 0 or sim.step in case["stage_ends"])
            try:
                ops = _CaseOps(sim, cfg, out, sim.time if resumed else None, keep_resume_step=at_boundary)
            except (SinterdemError, ValueError, ET.ParseError) as e:
                # thermo.csv or a .pvd of the run to be continued is damaged or not ours (a
                # writer's own refusal of another file says so by `output_mismatch`)
                if isinstance(e, SinterdemError) and not getattr(e, "output_mismatch", False):
                    raise
                raise ConfigError(f"{source}: cannot continue the output in {out}: {e}; start over with "
                                  "--no-resume (resume=False) or use another output directory") from None
            _atomic_json(out / "config.json", cfg)  # (once the output is known to continue)
            sim.add_updater(ops.update, ops)
            catch_up = resumed and not at_boundary
            if not resumed:
                ops.write_all(sim)
            if not resumed:
                sim.save(restart)
            stages = cfg["stage"]
            while case["stage"] < len(stages):
                i = case["stage"]
                st = stages[i]
                if not case["started"]:
                    with defer_signals():
                        try:
                            _apply_stage(sim, cfg, st, i, mats)
                        except ConfigError:
                            raise
                        except ParameterError as e:  # the core's, in the config's terms
                            raise ConfigError(f"{source}: stage[{i}] ({st['name']!r}): {e}") from None
                        case.update(started=True, start=sim.step)
                    # a stage's dt, or its materials against the dt it keeps: named in the config's terms
                    _check_dt(sim, source, _stage_dt_key(sim, st, i))
                he = st.get("heal", {})
                if "every" in he:
                    from .simulation import Periodic

                    ops.heal = (Periodic(he["every"], phase=case["start"]), he)
                if "box_servo" in st:
                    from .simulation import Periodic

                    bs = st["box_servo"]
                    ops.servo = (Periodic(bs["every"], phase=case["start"]), _servo(sim, bs))
                if catch_up:  # redo what was due at the restart step (mid-stage)
                    ops.update(sim)
                    catch_up = False
                ts, before = time.monotonic(), case.get("stage_wall_s", 0.0)
                met, value = _run_stage(sim, st, progress, restart, o["restart_every_s"])
                ops.heal = ops.servo = None
                with defer_signals():
                    ops.write_all(sim)
                    t_c, ratio = _dt_ratio(sim)
                    # the stage's wall time, its segments before a restart included
                    stage_s = before + time.monotonic() - ts
                    case.pop("stage_wall_s", None)
                    case["results"].append({"name": st["name"], "steps": sim.step - case["start"], "met": met,
                                            "value": value, "end_step": sim.step, "end_time": sim.time,
                                            "dt": sim.dt, "t_c": t_c, "dt_over_t_c": ratio,
                                            "wall_s": stage_s})
                    case["stage_ends"].append(sim.step)
                    case["wall_s"] += stage_s
                    case.update(stage=i + 1, started=False)
                    sim.save(restart)
                    if o["restart_at_stage_end"]:
                        sim.save(out / f"{i + 1}_{st['name']}.restart")
            case["done"] = True
            sim.save(restart)
            summary = _summary(sim, cfg, out, case["results"], time.monotonic() - t0, resumed)
            _atomic_json(out / SUMMARY, summary)
            return summary
        except Interrupted:
            raise
        except KeyboardInterrupt as e:
            path = str(restart) if restart.exists() else None
            raise Interrupted(f"run interrupted ({str(e) or 'SIGINT'})" + (f"; last restart: {path}" if path else ""),
                              restart=path) from None
        finally:
            if ops is not None:
                ops.close()


# ----------------------------------------------------------------------------- docs


def _default_text(key: Key) -> str:
    if key.required:
        return "required"
    if key.default is None or key.default == {}:
        return ""
    d = key.default
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, str):
        return f'"{d}"'
    if isinstance(d, dict):
        return "{" + ", ".join(f'{k} = "{v}"' for k, v in d.items()) + "}"
    return json.dumps(d)


_INTRO = """\
# Run configuration files

A run is described by one TOML file: the box, the species and their materials, the initial
packing, the walls, and a list of stages, each with the changes it makes at its start and its
stop criterion. `sinterdem validate case.toml` checks a file without running anything;
`sinterdem run case.toml` runs it (see [cli.md](cli.md)); from Python:

```python
from sinterdem.config import load_config, build_simulation, run_case
cfg = load_config("case.toml")      # validated, defaults filled in
sim = build_simulation(cfg)         # the Simulation before its first stage
summary = run_case("case.toml", outdir="runs/case")
```

**Units.** SI throughout: lengths in m, times in s, masses in kg, forces in N, stiffnesses in
N/m, stresses in Pa, energies in J, viscosities in kg/s; `-` marks a dimensionless key. Each
key's unit is in the tables below.

**Checks.** Every file is checked before anything runs: unknown keys (with a "did you mean"),
wrong types, missing required values, numbers out of range (NaN and infinities are refused),
names that refer to nothing. Each problem is reported as `file: dotted.key: what is wrong`,
for example `case.toml: species[0].material.k1: -1.0 is invalid: allowed a finite number > 0
(N/m)`. A time step above t_c/10 is refused when the run starts (TimeStepError, naming dt and
t_c), and so is one above half the integrator's stability limit of a stiffly or strongly
damped pair (sqrt(k2/m_red) dt < 2, gamma_n dt/m_red < 2: damping ratios above about 0.85
make t_c/10 too long; the tangential, rolling and torsion springs and dashpots likewise, with
their modes' masses), or of a particle's background damping (gamma_b dt/m < 2,
gamma_br a^2 dt/I < 2), unless `allow_large_dt = true`; a `dt_factor` above 0.1 is refused by
the check itself.

**Paths.** Relative paths in a file are relative to that file's directory.

**Output and restarts.** The output directory gets `config.json` (the validated config),
`thermo.csv` (time, step, stress tensor, pressure, volume fraction, coordination, energies,
each wall's offset/force/stress, strains from the reference extents, stage index),
`vtk/*.pvd` + `.vtu` (ParaView), `restart.restart` (written at each stage end, every
`output.restart_every_s` seconds, and when the run is stopped by Ctrl-C or SIGTERM),
`<k>_<stage>.restart` after each stage, and `summary.json`. Running the same file again
resumes from `restart.restart`; the result is identical, bit for bit, to an uninterrupted run.
A run of a changed config in the same directory is refused (use `--no-resume`); a packing file
counts by its contents, so a file changed under the same path is a changed config. Starting
over removes only the files a run writes, by their names (`restart.restart`,
`<k>_<stage>.restart`, `thermo.csv`, `summary.json`, `vtk/particles_*`, `contacts_*`,
`walls_*`, `cell_*` and their `.pvd`): other files in the directory are left alone. A run holds a lock
on its directory (`.sinterdem.lock`), and a second run into it is refused while the first
is running.

**Example.**

```toml
seed = 1
dt_factor = 0.02                  # dt = t_c/50

[box]
lo = [0.0, 0.0, 0.0]
hi = [6e-5, 6e-5, 1e-4]           # m
periodic = [true, true, false]

[materials.grain]
ratios = { k2 = 5e4, k1_k2 = 0.5, kc_k2 = 0.2, ks_k2 = 0.2, gamma_n = 5e-6, gb_gn = 4, mu = 1.0 }

[[species]]
name = "grain"
material = "grain"

[packing]
kind = "random_loose"
count = 150
radii = { distribution = "gaussian", mean = 5e-6, std = 2.5e-7 }

[[wall]]
name = "bottom"
face = "z-"
material = { base = "grain", kc = 0.0, mu_s = 0.01 }

[[wall]]
name = "top"
face = "z+"
material = { base = "grain", kc = 0.0, mu_s = 0.01 }

[[stage]]
name = "grow"
max_steps = 300000
growth_rate = 1e5                 # 1/s: da/dt = g_r a
stop = { quantity = "volume_fraction", above = 0.55, check_every = 500 }

[[stage]]
name = "press"                    # the top wall's servo brings the 2e7 Pa the growth left to 1e6
steps = 60000
growth_rate = 0.0
walls.top.motion = { kind = "servo", target = 1e6, gain = 1e-6, max_speed = 1.0 }

[output]
thermo = 1000
```

This page is generated from the schema in `python/sinterdem/config.py`
(`sinterdem schema > docs/config.md`); a test keeps the two in sync.
"""


def schema_markdown() -> str:
    """The config reference (docs/config.md) generated from SCHEMA."""
    parts = [_INTRO]
    order = ["", "box", "species", "material", "ratios", "pair_material", "packing", "component", "radii", "wall",
             "motion", "stage", "stop", "stage_wall", "heal", "box_servo", "region", "freeze", "load", "output"]
    assert set(order) == set(SCHEMA)
    for sec in order:
        title, text = SECTION_DOCS[sec]
        parts.append(f"\n## {title}\n")
        if text:
            parts.append(f"\n{text}\n")
        parts.append("\n| key | type | default | allowed | unit | description |\n|---|---|---|---|---|---|\n")
        for name, key in SCHEMA[sec].items():
            desc = key.description
            if key.when is not None:
                desc += f" (only when {key.when[0]} = " + " or ".join(f"`{v}`" for v in key.when[1]) + ")"
            t = key.type.replace("table[]:", "array of ").replace("table:", "table ").replace("map:", "names to ")
            unit = key.unit if key.type in ("int", "float", "int[3]", "float[3]") else ""
            cells = [f"`{name}`", t.replace("|", " or "), _default_text(key), _range_text(key).replace("|", "\\|"),
                     unit, desc.replace("|", "\\|")]
            parts.append("| " + " | ".join(cells) + " |\n")
    return "".join(parts)


if __name__ == "__main__":  # pragma: no cover
    print(schema_markdown(), end="")
