"""The `sinterdem` command line (see docs/cli.md).

    sinterdem run case.toml [--out DIR] [--quiet] [--no-resume] [--threads N]
    sinterdem validate case.toml
    sinterdem schema
    sinterdem contact-figures [--out DIR]
    sinterdem plot thermo.csv --x time --y sigma_zz pressure --out fig.png
    sinterdem sweep spec.toml --out DIR ...          (sinterdem.sweep)
    sinterdem demo | paper | swelling | prepare | uniaxial | heal ...   (sinterdem.protocols)

Exit status: 0 success; 1 a sweep point failed; 2 a usage or input error
(`sinterdem: error: ...`, no traceback); 130 interrupted (the restart to resume from is named).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import List, Optional, Sequence

PROTOCOL_COMMANDS = ("demo", "paper", "swelling", "prepare", "uniaxial", "heal")


def _version() -> str:
    try:
        from . import __version__

        return __version__
    except ImportError:  # pragma: no cover - core not built
        from importlib.metadata import version

        return version("sinterdem")


def _option(flag: str, value, ok: bool, allowed: str) -> None:
    """An option's value outside its range, named as the user wrote it."""
    if not ok:
        from .errors import ParameterError

        raise ParameterError(f"{flag} = {value!r} is invalid: allowed {allowed}")


def _cmd_run(args) -> int:
    from .config import load_config, run_case
    from .simulation import MAX_THREADS

    if args.threads is not None:
        _option("--threads", args.threads, 1 <= args.threads <= MAX_THREADS, f"an integer 1-{MAX_THREADS}")
    cfg = load_config(args.config)
    s = run_case(cfg, outdir=args.out, progress=False if args.quiet else None, resume=not args.no_resume,
                 threads=args.threads)
    for st in s["stages"]:
        if not st["met"]:
            print(f"sinterdem: warning: stage '{st['name']}' used its whole step budget ({st['steps']} steps) "
                  f"without meeting its stop criterion (last value {st['value']})", file=sys.stderr)
    if not args.quiet:
        walls = "  ".join(f"{k} {v + 0.0:.4g}" for k, v in s["wall_stress"].items())  # (+ 0.0: no "-0")
        print(f"{s['name']}: {len(s['stages'])} stage(s), {s['steps']} steps, t = {s['time']:.6g} s, "
              f"{s['wall_s_total']:.1f} s wall time")
        print(f"  volume fraction {s['volume_fraction']:.4f}  pressure {s['pressure']:.4g} Pa  "
              f"coordination {s['coordination']:.3f}")
        if walls:
            print(f"  wall stresses [Pa]: {walls}")
        vtk = ", vtk/" if (Path(s["outdir"]) / "vtk").is_dir() else ""
        print(f"  output: {s['outdir']} (thermo.csv, summary.json, restart.restart{vtk})")
    return 0


def _cmd_validate(args) -> int:
    from .config import check_setup, load_config

    cfg = load_config(args.config)
    sim = check_setup(cfg, args.config)
    print(f"{args.config}: OK ({len(cfg['species'])} species, packing '{cfg['packing']['kind']}', "
          f"{len(cfg.get('wall') or [])} wall(s), {len(cfg['stage'])} stage(s); {sim.n} particles, "
          f"dt = {sim.dt:.4g} s)")
    return 0


def _cmd_schema(args) -> int:
    from .config import schema_markdown

    sys.stdout.write(schema_markdown())
    return 0


def _cmd_contact_figures(args) -> int:
    from .figures import default_material, force_overlap_figure, healing_potential_figure

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.config:
        from .config import _Materials, load_config

        cfg = load_config(args.config)
        name = args.species or cfg["species"][0]["name"]
        specs = {s["name"]: s["material"] for s in cfg["species"]}
        if name not in specs:
            from .errors import ConfigError

            raise ConfigError(f"--species {name!r}: not a species of {args.config} (known: {', '.join(specs)})")
        material = _Materials(cfg).get(specs[name], name)
    else:
        material = default_material()
    import math

    _option("--radius", args.radius, math.isfinite(args.radius) and args.radius > 0, "a finite number > 0 (m)")
    _option("--kappa-1", args.kappa_1, math.isfinite(args.kappa_1) and 0 < args.kappa_1 <= 1,
            "a number with 0 < kappa_1 = k1/k2 <= 1")
    a = force_overlap_figure(material, args.radius, path=out / "force_overlap.png")
    b = healing_potential_figure(out / "healing_potential.png", kappa_1=args.kappa_1)
    print(a)
    print(b)
    return 0


def _cmd_plot(args) -> int:
    from .figures import plot_timeseries

    print(plot_timeseries(args.csv, args.x, args.y, args.out, logx=args.logx, logy=args.logy, stage=args.stage))
    return 0


def _add_protocols(sub) -> None:
    """The paper's protocols register their own subcommands, if that package is there."""
    try:
        from .protocols import cli as pcli
    except ImportError as e:
        if getattr(e, "name", None) in ("sinterdem.protocols", "sinterdem.protocols.cli"):
            return  # not installed: no protocol commands
        _PROTOCOL_ERROR.append(f"{type(e).__name__}: {e}")
        return
    except Exception as e:  # noqa: BLE001 - a broken optional module must not break the CLI
        _PROTOCOL_ERROR.append(f"{type(e).__name__}: {e}")
        return
    try:
        pcli.add_commands(sub)
    except Exception as e:  # noqa: BLE001
        _PROTOCOL_ERROR.append(f"add_commands failed: {type(e).__name__}: {e}")


_PROTOCOL_ERROR: List[str] = []


OWN_COMMANDS = ("run", "validate", "schema", "contact-figures", "plot", "sweep")


def build_parser(protocols: bool = True) -> argparse.ArgumentParser:
    """The parser; with `protocols`, also the subcommands of sinterdem.protocols.cli."""
    _PROTOCOL_ERROR.clear()
    ap = argparse.ArgumentParser(
        prog="sinterdem",
        description="DEM for cohesive, sintering and self-healing particulate solids (Luding's contact law). "
                    "SI units throughout.",
        epilog="exit status: 0 ok, 1 a sweep point failed, 2 input error, 130 interrupted (rerun to resume)",
    )
    ap.add_argument("--version", action="version", version=f"sinterdem {_version()}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("run", help="run a config file (resumes from its last restart)",
                       description="Run every stage of a TOML config, writing thermo.csv, VTK files, restarts and "
                                   "summary.json. Rerunning an interrupted run resumes it with nothing lost.")
    p.add_argument("config", help="TOML config file (docs/config.md)")
    p.add_argument("--out", "-o", default=None, help="output directory (default: output.directory, else "
                                                      "runs/<config name>)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress or summary output")
    p.add_argument("--no-resume", action="store_true", help="start over even if the output directory has a restart")
    p.add_argument("--threads", "-j", type=int, default=None, help="worker threads (results do not depend on it)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("validate", help="check a config file without running it")
    p.add_argument("config", help="TOML config file")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("schema", help="print the config reference (Markdown, as docs/config.md)")
    p.set_defaults(func=_cmd_schema)

    p = sub.add_parser("contact-figures", help="force-overlap cycle (review Fig. 1) and healing potential (eq. 1)")
    p.add_argument("--out", "-o", default="figures", help="output directory (default: figures)")
    p.add_argument("--config", default=None, help="take the material from this config file's species")
    p.add_argument("--species", default=None, help="species of --config (default: the first)")
    p.add_argument("--radius", type=float, default=5e-6, help="particle radius in m (default 5e-6; equal spheres)")
    p.add_argument("--kappa-1", type=float, default=0.2, help="k1/k2 of the healing-potential curves (default 0.2)")
    p.set_defaults(func=_cmd_contact_figures)

    p = sub.add_parser("plot", help="plot columns of a CSV time series (thermo.csv)")
    p.add_argument("csv", help="CSV file (a sinterdem time series, or any CSV with a header row)")
    p.add_argument("--x", required=True, help="column for the x axis, e.g. time")
    p.add_argument("--y", required=True, nargs="+", help="one or more columns for the y axis")
    p.add_argument("--out", "-o", required=True, help="image file to write: .png, .pdf or .svg (by its suffix)")
    p.add_argument("--logx", action="store_true", help="logarithmic x axis")
    p.add_argument("--logy", action="store_true", help="logarithmic y axis")
    p.add_argument("--stage", help="only this stage of a run's thermo.csv: its number (0 first) or its name; "
                                   "a comma list for several, e.g. load,healed")
    p.set_defaults(func=_cmd_plot)

    # delegated: parsed by sinterdem.sweep.main (see main below)
    sub.add_parser("sweep", help="run a parameter sweep (sinterdem sweep --help)", add_help=False)

    if protocols:
        _add_protocols(sub)
    return ap


def _error(msg: str) -> int:
    print(f"sinterdem: error: {msg}", file=sys.stderr)
    return 2


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as the command's other messages read (not Python's file:line and source)."""
    print(f"sinterdem: warning: {message}", file=sys.stderr if file is None else file)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """The `sinterdem` entry point; returns the exit status."""
    import warnings

    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        return _main(argv)


def _main(argv: Optional[Sequence[str]]) -> int:
    from .errors import SinterdemError

    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] == "sweep":
            from . import sweep

            try:
                return sweep.main(argv[1:])
            except SystemExit as e:  # its argparse: --help or a usage error
                return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        ap = build_parser(protocols=not argv or argv[0] not in OWN_COMMANDS)  # imported only when needed
        if argv and argv[0] in PROTOCOL_COMMANDS and _PROTOCOL_ERROR:
            return _error(f"the '{argv[0]}' command is unavailable: {_PROTOCOL_ERROR[0]}")
        try:
            args = ap.parse_args(argv)
        except SystemExit as e:  # --help, --version, usage errors (argparse printed why)
            return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        if getattr(args, "func", None) is None:
            ap.print_help(sys.stderr)
            return 2
        rc = args.func(args)
        return 0 if rc is None else int(rc)
    except KeyboardInterrupt as e:
        from .runner import Interrupted

        if isinstance(e, Interrupted):
            print(f"sinterdem: interrupted: {e}", file=sys.stderr)
            if e.restart:
                print(f"sinterdem: the same command resumes from {e.restart}", file=sys.stderr)
        else:
            print("sinterdem: interrupted", file=sys.stderr)
        return 130
    except SinterdemError as e:
        return _error(str(e))
    except BrokenPipeError:  # pragma: no cover - e.g. `sinterdem schema | head`
        return 0
    except OSError as e:
        return _error(f"{str(e.filename) + ': ' if getattr(e, 'filename', None) else ''}{e.strerror or e}")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
