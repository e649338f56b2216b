"""Command-line subcommands of the protocols: demo, paper, swelling, prepare, uniaxial, heal.

`add_commands(subparsers)` registers them on an argparse sub-parser set (sinterdem.cli calls
it); each sets `func`, a callable taking the parsed arguments and returning an exit code
(0 ok, 130 interrupted: the message says where the restart is; rerun with --resume).
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Callable, Dict, List, Optional, Sequence


def _floats(text: str) -> List[float]:
    return [float(x) for x in text.replace(",", " ").split()] if text.strip() else []


def _common(p: argparse.ArgumentParser, out: str, quick: bool = True, resume_default: bool = True) -> None:
    p.add_argument("--out", default=out, metavar="DIR", help=f"output folder (default: {out})")
    if quick:
        p.add_argument("--quick", action="store_true", help="reduced scale (fewer particles, coarser rates)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--threads", type=int, default=1, help="worker threads per simulation (default 1)")
    p.add_argument("--resume", action=argparse.BooleanOptionalAction, default=resume_default,
                   help="reuse finished stages and continue interrupted ones "
                        f"(default: {'on' if resume_default else 'off'})")


def _guard(fn: Callable[[argparse.Namespace], Any]) -> Callable[[argparse.Namespace], int]:
    """Runs a command: prints its JSON-able result (when not quiet), turns an interrupt into
    exit code 130 with the restart's location."""
    from ..runner import Interrupted

    def run(args: argparse.Namespace) -> int:
        try:
            res = fn(args)
        except Interrupted as e:
            where = f" The restart is {e.restart}; run the same command again (with --resume) to continue." \
                if e.restart else " No restart was written for this stage; finished stages are kept."
            print(f"sinterdem: interrupted: {e}.{where}", file=sys.stderr)
            return 130
        except KeyboardInterrupt:
            print("sinterdem: interrupted; finished stages are kept, rerun with --resume.", file=sys.stderr)
            return 130
        if res is not None and not args.quiet and getattr(args, "print_json", True):
            from .common import _clean

            print(json.dumps(_clean(res), indent=1, default=str)[:20000])
        return 0

    run.__name__ = getattr(fn, "__name__", "run")
    return run


def _scale(args) -> str:
    return "quick" if getattr(args, "quick", False) else "paper"


# ----------------------------------------------------------------------------- commands

def cmd_demo(args):
    from .demo import demo

    args.print_json = False
    return demo(args.out, progress=not args.quiet, threads=args.threads, resume=args.resume)


def cmd_paper(args):
    from .paper import paper

    sched: Any = args.scheduler
    if sched == "local":
        sched = None
    parts = tuple(args.parts.split(",")) if args.parts else ("prep", "fig2", "fig3", "fig4", "failure")
    args.print_json = False
    res = paper(args.out, scale=_scale(args), resume=args.resume, progress=not args.quiet, scheduler=sched,
                workers=args.workers, threads=args.threads, parts=parts)
    if not args.quiet:
        print(f"report: {res['report']}")
    return res


def cmd_swelling(args):
    from . import swelling as sw

    over: Dict[str, Any] = {}
    for k in ("mu", "mu_r", "g_r"):
        if getattr(args, k) is not None:
            over[k] = getattr(args, k)
    if args.convergence:
        return sw.convergence(args.out, _scale(args), progress=not args.quiet, resume=args.resume,
                              threads=args.threads, **over)
    r = sw.swelling(args.out, _scale(args), progress=not args.quiet, resume=args.resume, threads=args.threads, **over)
    return {k: v for k, v in r.items() if k != "config"}


def cmd_prepare(args):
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
    r = prep.prepare(args.out, scale=_scale(args), progress=not args.quiet, resume=args.resume,
                     threads=args.threads, **over)
    return {"restart": r["restart"], "N": r["N"], "stage1": r["stage1"], "stage2": r["stage2"], "wall_s": r["wall_s"]}


def cmd_uniaxial(args):
    from . import uniaxial as ux

    if args.convergence:
        return ux.convergence(args.sample, args.out, mode=args.mode, rate=args.rate, scale=_scale(args),
                              kc_k2=args.kc, progress=not args.quiet, resume=args.resume, threads=args.threads)
    r = ux.uniaxial(args.sample, args.out, mode=args.mode, kc_k2=args.kc, eps_max=args.eps_max, rate=args.rate,
                    scale=_scale(args), save_at=_floats(args.save_at), progress=not args.quiet,
                    resume=args.resume, threads=args.threads, vtk=args.vtk)
    return {k: v for k, v in r.items() if k != "restarts"}


def cmd_heal(args):
    from . import healing as hl

    sched: Any = args.scheduler
    if sched == "local":
        sched = None
    r = hl.self_healing(args.sample, args.out, mode=args.mode, healed_kc_k2=args.kc_heal,
                        strains=None if args.strains is None else _floats(args.strains),
                        e_values=_floats(args.e_values), where=args.where, fraction=args.fraction,
                        repeat_every=args.repeat_every, scale=_scale(args), eps_max=args.eps_max,
                        rate=args.rate, scheduler=sched, workers=args.workers, progress=not args.quiet,
                        resume=args.resume, threads=args.threads)
    return {"efficiency": r["efficiency"], "unhealed_peak": r["unhealed"]["peak_sigma0"],
            "strong_peak": r["strong"]["peak_sigma0"], "figure": r.get("figure")}


def add_commands(subparsers) -> None:
    """Registers demo, paper, swelling, prepare, uniaxial and heal on `subparsers` (the object
    argparse's add_subparsers() returns)."""
    p = subparsers.add_parser("demo", help="prepare a sample, pull it apart, heal it (a few minutes)",
                              description="The reduced experiment: pressure-sintered sample, tension unhealed, "
                                          "healed at two strains, strong envelope; writes demo.png and summary.json.")
    _common(p, "demo", quick=False, resume_default=False)
    p.set_defaults(func=_guard(cmd_demo))

    p = subparsers.add_parser("paper", help="all experiments of the review, figures and report.md",
                              description="Fig. 2, preparation, Fig. 3, Fig. 4, s(e), failure picture; resumable.")
    _common(p, "paper")
    p.add_argument("--scheduler", default="local",
                   help="'local' (Dask cluster on this machine, default), 'inline' (no Dask), 'sync', "
                        "or a Dask scheduler address")
    p.add_argument("--workers", type=int, default=None, help="Dask worker processes (default: CPU count)")
    p.add_argument("--parts", default="", help="comma list of prep,fig2,fig3,fig4,failure (default: all)")
    p.set_defaults(func=_guard(cmd_paper))

    p = subparsers.add_parser("swelling", help="swelling test: v against p d/k1 (review Fig. 2)")
    _common(p, "swelling")
    p.add_argument("--mu", type=float, default=None, help="sliding friction (default 1)")
    p.add_argument("--mu-r", dest="mu_r", type=float, default=None, help="rolling = torsion friction (default 0.1)")
    p.add_argument("--g-r", dest="g_r", type=float, default=None, help="growth rate 1/s (default 2e4; quick 1e5)")
    p.add_argument("--convergence", action="store_true", help="also at half the growth rate, compare v(p)")
    p.set_defaults(func=_guard(cmd_swelling))

    p = subparsers.add_parser("prepare", help="pressure-sintering preparation (two stages), saves the sample")
    _common(p, "prepared")
    p.add_argument("--n", type=int, default=None, help="number of particles (default 1000; quick 300)")
    p.add_argument("--width", type=float, default=None, help="Gaussian radius std / mean (default 0.05)")
    p.add_argument("--kc", type=float, default=None, help="kc/k2 set in stage 2 (default 0.2)")
    p.add_argument("--prep-mu", dest="prep_mu", type=float, default=None,
                   help="friction during stage 1 (default 0; negative: the material's, 1)")
    p.add_argument("--relax-mu", dest="relax_mu", type=float, default=None,
                   help="friction during the stage-2 relaxation only (default: the material's, 1); "
                        "the saved sample has the material's friction")
    p.add_argument("--seed", type=int, default=None)
    p.set_defaults(func=_guard(cmd_prepare))

    p = subparsers.add_parser("uniaxial", help="uniaxial compression or tension of a prepared sample")
    _common(p, "uniaxial")
    p.add_argument("--sample", required=True, help="the prepared restart (prepare's prepared.restart)")
    p.add_argument("--mode", choices=("compression", "tension"), default="compression")
    p.add_argument("--kc", type=float, default=None, help="set kc/k2 at all contacts before loading")
    p.add_argument("--eps-max", dest="eps_max", type=float, default=None, help="ramp amplitude (strain)")
    p.add_argument("--rate", type=float, default=None, help="largest strain rate 1/s (default 500; quick 2000)")
    p.add_argument("--save-at", dest="save_at", default="", help="strains at which to save restarts")
    p.add_argument("--vtk", action="store_true", help="ParaView files of the final state")
    p.add_argument("--convergence", action="store_true", help="also at half the rate, compare the peaks")
    p.set_defaults(func=_guard(cmd_uniaxial))

    p = subparsers.add_parser("heal", help="self-healing at a list of strains, efficiency s(e)")
    _common(p, "heal")
    p.add_argument("--sample", required=True, help="the prepared restart")
    p.add_argument("--mode", choices=("compression", "tension"), default="tension")
    p.add_argument("--kc-heal", dest="kc_heal", type=float, default=None,
                   help="healed kc/k2 (default: compression 1, tension 20)")
    p.add_argument("--strains", default=None, help="healing strains (default: the review's)")
    p.add_argument("--e-values", dest="e_values", default="",
                   help="healing strains as fractions of the unhealed peak strain, e.g. '0.5 1 1.5'")
    p.add_argument("--where", choices=("all", "near_tensile_limit"), default="all")
    p.add_argument("--fraction", type=float, default=0.0, help="local healing: f_hys <= fraction f_min")
    p.add_argument("--repeat-every", dest="repeat_every", type=int, default=0,
                   help="local healing: repeat every this many steps (0: once)")
    p.add_argument("--eps-max", dest="eps_max", type=float, default=None)
    p.add_argument("--rate", type=float, default=None)
    p.add_argument("--scheduler", default="inline", help="branches: 'inline' (default), 'local' (Dask), 'sync', address")
    p.add_argument("--workers", type=int, default=None)
    p.set_defaults(func=_guard(cmd_heal))


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Stand-alone entry (python -m sinterdem.protocols.cli ...)."""
    ap = argparse.ArgumentParser(prog="sinterdem")
    sub = ap.add_subparsers(dest="command", required=True)
    add_commands(sub)
    args = ap.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
