"""Command-line subcommands of the protocols: demo, paper, swelling, prepare, uniaxial, heal.

`add_commands(subparsers)` registers them on an argparse sub-parser set (sinterdem.cli calls
it); each sets `func`, a callable taking the parsed arguments and returning an exit code
(0 ok, 130 interrupted: the message says where the restart is; the same command continues
from it, since every command resumes by default).

Every option is checked before anything runs: a value outside its range raises
sinterdem.errors.ParameterError naming the option and the allowed range, which
sinterdem.cli.main prints as one `sinterdem: error: ...` line with exit status 2.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence

from ..errors import ParameterError

#: The parts of `sinterdem paper --parts` (paper.PARTS; repeated here so that the parser
#: does not import the protocols).
PARTS = ("prep", "fig2", "fig3", "fig4", "failure")
#: Named schedulers of `paper` and `heal` (anything else must be a Dask address, host:port).
SCHEDULERS = ("local", "inline", "sync")
MAX_THREADS = 4096  # as the config key `threads`
#: uniaxial.LATERAL_GAIN, without importing the simulation for a parser (a test keeps them equal)
LATERAL_GAIN = 30.0
MAX_SEED = 2**63 - 1  # as the config key `seed`


# ----------------------------------------------------------------------------- checks

def _invalid(option: str, value: Any, allowed: str) -> ParameterError:
    return ParameterError(f"{option} = {value!r} is invalid: allowed {allowed}")


def _dest(option: str) -> str:
    return option.lstrip("-").replace("-", "_")


def _check(args: argparse.Namespace, option: str, ok: Callable[[float], bool], allowed: str) -> None:
    """Refuses the option's value (unless None: not given) if it is not finite or `ok` is false."""
    v = getattr(args, _dest(option), None)
    if v is None:
        return
    if (isinstance(v, float) and not math.isfinite(v)) or not ok(v):
        raise _invalid(option, v, allowed)


def _floats(text: Optional[str], option: str = "list") -> List[float]:
    """Numbers separated by spaces or commas ('' gives none); each must be finite."""
    if text is None or not text.strip():
        return []
    out = []
    for x in text.replace(",", " ").split():
        try:
            f = float(x)
        except ValueError:
            raise _invalid(option, text, "numbers separated by spaces or commas, e.g. '0.5 1 1.5'") from None
        if not math.isfinite(f):
            raise _invalid(option, text, "finite numbers separated by spaces or commas")
        out.append(f)
    return out


def _check_common(args: argparse.Namespace) -> None:
    _check(args, "--threads", lambda t: 1 <= t <= MAX_THREADS, f"an integer from 1 to {MAX_THREADS}")


def _check_dask(args: argparse.Namespace) -> None:
    s = args.scheduler
    if s not in SCHEDULERS and ":" not in s:
        raise _invalid("--scheduler", s, "'local', 'inline', 'sync' or a Dask scheduler address "
                                         "(host:port, e.g. tcp://127.0.0.1:8786)")
    _check(args, "--workers", lambda w: w >= 1, "an integer >= 1 (Dask worker processes)")
    if s not in ("inline", "sync"):
        # a local cluster or an address needs Dask distributed: said now, not after the
        # first branch has been computed
        from ..sweep import _require_distributed

        _require_distributed()


def _eps_max(args: argparse.Namespace) -> float:
    """The ramp amplitude the run will use: --eps-max, else the default of the mode and scale."""
    from . import uniaxial as ux

    if args.eps_max is not None:
        return abs(args.eps_max)
    base = ux.QUICK if getattr(args, "quick", False) else ux.PAPER
    return base["eps_max"][args.mode]


def _check_loading(args: argparse.Namespace) -> None:
    _check(args, "--eps-max", lambda e: 0 < abs(e) < 1,
           "a strain with 0 < |eps_max| < 1 (its sign follows --mode)")
    _check(args, "--rate", lambda r: r > 0, "a finite number > 0 (largest strain rate, 1/s)")
    _check(args, "--lateral-gain", lambda g: g > 0,
           "a finite number > 0 (the lateral walls' servo gain over the preparation's)")


def _check_strains(option: str, text: Optional[str], strains: Sequence[float], eps_max: float,
                   mode: str = "") -> None:
    """Every strain within the ramp (|strain| <= eps_max); text None: the default strains."""
    for s in strains:
        if abs(s) > eps_max * (1 + 1e-12):
            if text is None:
                raise ParameterError(
                    f"--eps-max = {eps_max:g} is invalid with the default {option} (the review's for {mode}, "
                    f"up to {max(abs(x) for x in strains):g}): allowed |eps_max| >= "
                    f"{max(abs(x) for x in strains):g}, or give {option}")
            raise _invalid(option, text, f"strains with |strain| <= the ramp amplitude eps_max = {eps_max:g} "
                                         f"(--eps-max; {s:g} is beyond it)")


def _check_sample(path: str) -> None:
    from . import uniaxial as ux

    ux.check_sample(path, name="--sample")


# ----------------------------------------------------------------------------- running

def _guard(fn: Callable[[argparse.Namespace], Any]) -> Callable[[argparse.Namespace], int]:
    """Runs a command: prints its JSON-able result (when not quiet), turns an interrupt into
    exit code 130 with the restart's location."""
    from ..runner import Interrupted

    def run(args: argparse.Namespace) -> int:
        again = "run the same command again to continue" + \
            (" (without --no-resume)" if getattr(args, "resume", True) is False else "")
        try:
            res = fn(args)
        except Interrupted as e:
            if not e.restart:
                where = f" No restart was written for this stage; finished stages are kept; {again}."
            elif str(e.restart) in str(e):  # the message names it already
                where = f" {again[0].upper()}{again[1:]}."
            else:
                where = f" The restart is {e.restart}; {again}."
            print(f"sinterdem: interrupted: {e}.{where}", file=sys.stderr)
            return 130
        except KeyboardInterrupt:
            print(f"sinterdem: interrupted; finished stages are kept; {again}.", file=sys.stderr)
            return 130
        if res is not None and not args.quiet and getattr(args, "print_json", True):
            from .common import _clean

            print(json.dumps(_clean(res), indent=1, default=str)[:20000])
        return 0

    run.__name__ = getattr(fn, "__name__", "run")
    return run


@contextlib.contextmanager
def _held(args: argparse.Namespace, command: str):
    """The output folder, locked for the command's lifetime (as `sinterdem run` locks its own:
    a second command into it, or a resubmitted batch job, would write the same files at once).
    Taken after the options are checked; the folders made here that the command left empty
    (it stopped on a bad input) are removed again, before the lock is let go."""
    from ..config import LOCK, _lock_output

    out = Path(args.out).resolve()
    made = [d for d in (out, *out.parents) if not d.exists()]  # leaf first
    out.mkdir(parents=True, exist_ok=True)
    try:
        lock = _lock_output(out, f"sinterdem {command}")
    except OSError:  # no flock on this file system: the lock file is this command's own
        _remove_empty(made, LOCK)
        raise
    try:
        yield
    finally:
        _remove_empty(made, LOCK)
        lock.close()


def _remove_empty(made: List[Path], lock_name: Optional[str]) -> None:
    """Removes the folders in `made` (leaf first) that hold nothing but the lock; while the
    lock is held, so no other command can have taken the folder meanwhile."""
    with contextlib.suppress(OSError):
        for d in made:
            names = [f.name for f in d.iterdir()]
            if lock_name is not None and names == [lock_name] and d == made[0]:
                (d / lock_name).unlink()
            elif names:
                return
            d.rmdir()


def _scale(args) -> str:
    return "quick" if getattr(args, "quick", False) else "paper"


def _sched(s: str) -> Any:
    return None if s == "local" else s


def parse_parts(text: str, option: str = "--parts") -> tuple:
    """The parts of `paper`: a comma (or space) list of PARTS; '' = all."""
    if not text.strip():
        return PARTS
    parts = [p for p in text.replace(",", " ").split()]
    bad = [p for p in parts if p not in PARTS]
    if bad:
        raise _invalid(option, text, f"a comma list of {', '.join(PARTS)} (unknown: {', '.join(bad)})")
    return tuple(dict.fromkeys(parts))


# ----------------------------------------------------------------------------- commands

def cmd_demo(args):
    _check_common(args)
    from .demo import demo

    args.print_json = False
    with _held(args, "demo"):
        return demo(args.out, progress=not args.quiet, threads=args.threads, resume=args.resume)


def cmd_paper(args):
    _check_common(args)
    _check_dask(args)
    parts = parse_parts(args.parts)
    from .paper import paper

    args.print_json = False
    with _held(args, "paper"):
        res = paper(args.out, scale=_scale(args), resume=args.resume, progress=not args.quiet,
                    scheduler=_sched(args.scheduler), workers=args.workers, threads=args.threads, parts=parts)
    if not args.quiet:
        print(f"report: {res['report']}")
    return res


def cmd_swelling(args):
    _check_common(args)
    _check(args, "--mu", lambda m: m >= 0, "a finite number >= 0 (sliding friction)")
    _check(args, "--mu-r", lambda m: m >= 0, "a finite number >= 0 (rolling = torsion friction)")
    _check(args, "--g-r", lambda g: g > 0, "a finite number > 0 (growth rate, 1/s)")
    from . import swelling as sw

    over: Dict[str, Any] = {}
    for k in ("mu", "mu_r", "g_r"):
        if getattr(args, k) is not None:
            over[k] = getattr(args, k)
    with _held(args, "swelling"):
        if args.convergence:
            return sw.convergence(args.out, _scale(args), progress=not args.quiet, resume=args.resume,
                                  threads=args.threads, **over)
        r = sw.swelling(args.out, _scale(args), progress=not args.quiet, resume=args.resume, threads=args.threads,
                        **over)
    return {k: v for k, v in r.items() if k != "config"}


def cmd_prepare(args):
    _check_common(args)
    _check(args, "--n", lambda n: n >= 1, "an integer >= 1 (number of particles)")
    _check(args, "--width", lambda w: 0 <= w < 1 / 3,
           "a number with 0 <= width < 1/3 (radius std / mean; radii are cut at 3 std and must stay > 0)")
    _check(args, "--kc", lambda k: k >= 0, "a finite number >= 0 (kc/k2)")
    _check(args, "--prep-mu", lambda m: True, "a finite number (>= 0; negative: the material's friction)")
    _check(args, "--relax-mu", lambda m: True, "a finite number (>= 0; negative: the material's friction)")
    _check(args, "--seed", lambda s: 0 <= s <= MAX_SEED, f"an integer from 0 to {MAX_SEED}")
    from . import preparation as prep

    over: Dict[str, Any] = {}
    if args.n is not None:
        over["n"] = args.n
    if args.width is not None:
        over["width"] = args.width
    if args.kc is not None:
        over["kc_k2"] = args.kc
    if args.prep_mu is not None:
        over["prep_mu"] = None if args.prep_mu < 0 else args.prep_mu
    if getattr(args, "relax_mu", None) is not None:
        over["relax_mu"] = None if args.relax_mu < 0 else args.relax_mu
    if args.seed is not None:
        over["seed"] = args.seed
    with _held(args, "prepare"):
        r = prep.prepare(args.out, scale=_scale(args), progress=not args.quiet, resume=args.resume,
                         threads=args.threads, track_losses=args.track_losses, **over)
    return {"restart": r["restart"], "N": r["N"], "stage1": r["stage1"], "stage2": r["stage2"], "wall_s": r["wall_s"]}


def cmd_uniaxial(args):
    _check_common(args)
    _check(args, "--kc", lambda k: k >= 0, "a finite number >= 0 (kc/k2)")
    _check_loading(args)
    save_at = _floats(args.save_at, "--save-at")
    _check_strains("--save-at", args.save_at, save_at, _eps_max(args))
    _check_sample(args.sample)
    from . import uniaxial as ux

    with _held(args, "uniaxial"):
        if args.convergence:
            return ux.convergence(args.sample, args.out, mode=args.mode, rate=args.rate, scale=_scale(args),
                                  kc_k2=args.kc, eps_max=args.eps_max, save_at=save_at, vtk=args.vtk,
                                  progress=not args.quiet, resume=args.resume, threads=args.threads,
                                  relax=args.relax, track_losses=args.track_losses, lateral_gain=args.lateral_gain)
        r = ux.uniaxial(args.sample, args.out, mode=args.mode, kc_k2=args.kc, eps_max=args.eps_max, rate=args.rate,
                        scale=_scale(args), save_at=save_at, progress=not args.quiet,
                        resume=args.resume, threads=args.threads, vtk=args.vtk, relax=args.relax,
                        track_losses=args.track_losses, lateral_gain=args.lateral_gain)
    return {k: v for k, v in r.items() if k != "restarts"}


def cmd_heal(args):
    _check_common(args)
    _check_dask(args)
    _check(args, "--kc-heal", lambda k: k >= 0, "a finite number >= 0 (healed kc/k2)")
    _check_loading(args)
    _check(args, "--fraction", lambda q: 0 <= q <= 1, "a number with 0 <= fraction <= 1")
    _check(args, "--repeat-every", lambda n: n >= 0, "an integer >= 0 (steps; 0: heal once)")
    from . import healing as hl

    strains = None if args.strains is None else _floats(args.strains, "--strains")
    e_values = _floats(args.e_values, "--e-values")
    for e in e_values:
        if e <= 0:
            raise _invalid("--e-values", args.e_values, "numbers > 0 (fractions of the unhealed peak strain)")
    _check_strains("--strains", args.strains, hl.STRAINS[args.mode] if strains is None else strains,
                   _eps_max(args), args.mode)
    _check_sample(args.sample)
    with _held(args, "heal"):
        r = hl.self_healing(args.sample, args.out, mode=args.mode, healed_kc_k2=args.kc_heal, strains=strains,
                            e_values=e_values, where=args.where, fraction=args.fraction,
                            repeat_every=args.repeat_every, scale=_scale(args), eps_max=args.eps_max,
                            rate=args.rate, scheduler=_sched(args.scheduler), workers=args.workers,
                            progress=not args.quiet, resume=args.resume, threads=args.threads,
                            track_losses=args.track_losses, lateral_gain=args.lateral_gain)
    return {"efficiency": r["efficiency"], "unhealed_peak": r["unhealed"]["peak_sigma0"],
            "strong_peak": r["strong"]["peak_sigma0"], "figure": r.get("figure")}


# ----------------------------------------------------------------------------- parsers

def _common(p: argparse.ArgumentParser, out: str, quick: bool = True) -> None:
    p.add_argument("--out", default=out, metavar="DIR", help=f"output folder (default: {out})")
    if quick:
        p.add_argument("--quick", action="store_true", help="reduced scale (fewer particles, coarser rates)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--threads", type=int, default=1, metavar="N",
                   help=f"worker threads per simulation, 1-{MAX_THREADS} (default 1; results do not depend on it)")
    p.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="reuse finished stages and continue interrupted ones, so that rerunning the same "
                        "command continues (default: on; --no-resume recomputes everything)")


def add_commands(subparsers) -> None:
    """Registers demo, paper, swelling, prepare, uniaxial and heal on `subparsers` (the object
    argparse's add_subparsers() returns)."""
    p = subparsers.add_parser("demo", help="prepare a sample, pull it apart, heal it (a few minutes)",
                              description="The reduced experiment: pressure-sintered sample, tension unhealed, "
                                          "healed at two strains, strong envelope; writes demo.png and summary.json.")
    _common(p, "demo", quick=False)
    p.set_defaults(func=_guard(cmd_demo))

    p = subparsers.add_parser("paper", help="all experiments of the review, figures and report.md",
                              description="Fig. 2, preparation, Fig. 3, Fig. 4, s(e), failure picture; resumable.")
    _common(p, "paper")
    p.add_argument("--scheduler", default="local",
                   help="'local' (Dask cluster on this machine, default), 'inline' (no Dask), 'sync', "
                        "or a Dask scheduler address (host:port)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="Dask worker processes, >= 1 (default: CPU count / --threads)")
    p.add_argument("--parts", default="", metavar="LIST",
                   help=f"comma list of {','.join(PARTS)} (default: all; prep always runs, fig4 and failure "
                        "also run fig3)")
    p.set_defaults(func=_guard(cmd_paper))

    p = subparsers.add_parser("swelling", help="swelling test: v against p d/k1 (review Fig. 2)")
    _common(p, "swelling")
    p.add_argument("--mu", type=float, default=None, help="sliding friction, >= 0 (default 1)")
    p.add_argument("--mu-r", dest="mu_r", type=float, default=None,
                   help="rolling = torsion friction, >= 0 (default 0.1)")
    p.add_argument("--g-r", dest="g_r", type=float, default=None,
                   help="growth rate 1/s, > 0 (default 2e4; quick 1e5)")
    p.add_argument("--convergence", action="store_true", help="also at half the growth rate, compare v(p)")
    p.set_defaults(func=_guard(cmd_swelling))

    p = subparsers.add_parser("prepare", help="pressure-sintering preparation (two stages), saves the sample")
    _common(p, "prepared")
    p.add_argument("--n", type=int, default=None, help="number of particles, >= 1 (default 1000; quick 300)")
    p.add_argument("--width", type=float, default=None,
                   help="Gaussian radius std / mean, 0 <= W < 1/3 (default 0.05)")
    p.add_argument("--kc", type=float, default=None, help="kc/k2 set in stage 2, >= 0 (default 0.2)")
    p.add_argument("--prep-mu", dest="prep_mu", type=float, default=None,
                   help="friction during stage 1 (default 0; negative: the material's, 1)")
    p.add_argument("--relax-mu", dest="relax_mu", type=float, default=None,
                   help="friction during the stage-2 relaxation only (default: the material's, 1; negative: "
                        "the same); the saved sample has the material's friction")
    p.add_argument("--seed", type=int, default=None,
                   help=f"seed of the radii and the placement, 0-{MAX_SEED} (default 1)")
    p.add_argument("--track-losses", dest="track_losses", action="store_true",
                   help="each stage books its dissipation by mechanism (about 2.5x the time per step); "
                        "the saved sample does not track")
    p.set_defaults(func=_guard(cmd_prepare))

    p = subparsers.add_parser("uniaxial", help="uniaxial compression or tension of a prepared sample")
    _common(p, "uniaxial")
    p.add_argument("--sample", required=True, help="the prepared restart (prepare's prepared.restart)")
    p.add_argument("--mode", choices=("compression", "tension"), default="compression")
    p.add_argument("--kc", type=float, default=None, help="set kc/k2 (>= 0) at all contacts before loading "
                                                          "(default: keep the sample's, 0.2)")
    p.add_argument("--eps-max", dest="eps_max", type=float, default=None,
                   help="ramp amplitude (strain), 0 < |E| < 1, sign from --mode (default 0.08 compression, "
                        "0.04 tension)")
    p.add_argument("--rate", type=float, default=None, help="largest strain rate 1/s, > 0 (default 500; quick 2000)")
    p.add_argument("--save-at", dest="save_at", default="", metavar="LIST",
                   help="strains at which to save restarts, e.g. '0.01 0.02' (|strain| <= eps_max)")
    p.add_argument("--vtk", action="store_true", help="ParaView files of the final state")
    p.add_argument("--track-losses", dest="track_losses", action="store_true",
                   help="book the dissipation by mechanism (viscous, friction, plastic, background; "
                        "about 2.5x the time per step)")
    p.add_argument("--lateral-gain", dest="lateral_gain", type=float, default=LATERAL_GAIN,
                   help=f"the lateral walls' servo gain during the loading over the preparation's, > 0 "
                        f"(default {LATERAL_GAIN:g}: they hold p_s to about 1.5 p_s)")
    p.add_argument("--convergence", action="store_true", help="also at half the rate, compare the peaks")
    p.add_argument("--no-relax", dest="relax", action="store_const", const=False, default=None,
                   help="load at once after --kc lowers kc (default: relax at p_s first, as the preparation's "
                        "stage 2 ends)")
    p.set_defaults(func=_guard(cmd_uniaxial))

    p = subparsers.add_parser("heal", help="self-healing at a list of strains, efficiency s(e)")
    _common(p, "heal")
    p.add_argument("--sample", required=True, help="the prepared restart (prepare's prepared.restart)")
    p.add_argument("--mode", choices=("compression", "tension"), default="tension")
    p.add_argument("--kc-heal", dest="kc_heal", type=float, default=None,
                   help="healed kc/k2, >= 0 (default: compression 1, tension 20)")
    p.add_argument("--strains", default=None, metavar="LIST",
                   help="healing strains, |strain| <= eps_max (default: the review's; '' for none)")
    p.add_argument("--e-values", dest="e_values", default="", metavar="LIST",
                   help="healing strains as fractions (> 0) of the unhealed peak strain, e.g. '0.5 1 1.5'")
    p.add_argument("--where", choices=("all", "near_tensile_limit"), default="all")
    p.add_argument("--fraction", type=float, default=0.0,
                   help="local healing: f_hys <= fraction f_min, 0 <= fraction <= 1 (default 0)")
    p.add_argument("--repeat-every", dest="repeat_every", type=int, default=0,
                   help="local healing: repeat every this many steps, >= 0 (0: once)")
    p.add_argument("--eps-max", dest="eps_max", type=float, default=None,
                   help="ramp amplitude as in uniaxial (default 0.08 compression, 0.04 tension)")
    p.add_argument("--rate", type=float, default=None, help="largest strain rate 1/s, > 0 (default 500; quick 2000)")
    p.add_argument("--lateral-gain", dest="lateral_gain", type=float, default=LATERAL_GAIN,
                   help=f"the lateral walls' servo gain during the loading over the preparation's, > 0 "
                        f"(default {LATERAL_GAIN:g}: they hold p_s to about 1.5 p_s)")
    p.add_argument("--scheduler", default="inline",
                   help="branches: 'inline' (default), 'local' (Dask), 'sync', or a Dask address (host:port)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="Dask worker processes, >= 1 (default: CPU count / --threads)")
    p.add_argument("--track-losses", dest="track_losses", action="store_true",
                   help="every curve books the dissipation by mechanism; efficiency.csv gets each branch's "
                        "losses after healing (about 2.5x the time per step)")
    p.set_defaults(func=_guard(cmd_heal))


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Stand-alone entry (python -m sinterdem.protocols.cli ...): the same as `sinterdem`
    (error messages, exit status)."""
    from ..cli import main as sinterdem_main

    return sinterdem_main(argv)


if __name__ == "__main__":
    sys.exit(main())
