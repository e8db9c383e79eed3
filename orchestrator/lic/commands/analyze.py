"""``lic analyze``: the linear-analysis checks of :mod:`lic.analysis` for a scenario."""
from __future__ import annotations

import argparse
import json
import sys

from lic_controller.parameters import ParameterError

from ..analysis.impedance import BOUND_NAMES
from . import deprecated_option


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "analyze", help="linear-analysis checks: will the gains learn, how fast, monotonically?",
        description="Linearise each joint of the sampled closed loop about the reference (free "
                    "motion and contact) and report: compensator passivity, the impedance error "
                    "map (21), the target impedance (28), feedback stability, learning "
                    "convergence of the lifted trial map, and the theorem's condition (23). "
                    "A URDF robot's scenario: the learning map linearised along the reference "
                    "with pinocchio's derivatives, per axis and for all axes, in every mode.")
    p.add_argument("--config", metavar="FILE", help="scenario TOML (default: the paper's experiment)")
    p.add_argument("--json", action="store_true", help="print a machine-readable JSON document")
    p.add_argument("--stiffness", metavar="K_S", type=float, nargs="+", default=[],
                   help="further environment stiffnesses K_s [N/m] to analyse in contact")
    p.add_argument("--horizon", metavar="K", type=int, default=10,
                   help="transient horizon: the trials k <= K over which the growth "
                        "max ||G^k|| is taken (default 10)")
    deprecated_option(p, "--trials", "--horizon", dest="horizon", metavar="K", type=int)
    p.add_argument("--at-time", metavar="T", type=float, default=None,
                   help="linearisation instant on the reference, 0 <= T <= N h [s] "
                        "(default: mid-trial)")
    p.add_argument("--coulomb", choices=("ignore", "slope"), default=None,
                   help="smooth Coulomb friction: leave out or use its slope (default: leave "
                        "out for the SCARA, its slope for a robot)")
    p.add_argument("--bound", metavar="NAME=VALUE", action="append", default=[],
                   help=f"a bound of the theorem (23), one of {', '.join(BOUND_NAMES)}; "
                        "missing ones are estimated from the plant")
    p.add_argument("--time-varying", action="store_true",
                   help="also the lifted model linearised along the reference at every sample "
                        "(coupled joints, Coulomb slope and contact as they change; seconds "
                        "per mode for 3600 samples)")
    p.add_argument("--stride", metavar="S", type=int, default=1,
                   help="with --time-varying: linearise every S-th sample (default 1)")
    p.add_argument("--plot", metavar="FILE",
                   help="write |1 + βk1 e^{jωhL} P| per joint against frequency to FILE")
    p.set_defaults(func=run)


def _bounds(items) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in BOUND_NAMES:
            raise ParameterError("--bound", item, f"NAME=VALUE with NAME one of {', '.join(BOUND_NAMES)}")
        try:
            out[name] = float(value)
        except ValueError:
            raise ParameterError("--bound", item, "a number after '='") from None
    return out


def run(args: argparse.Namespace) -> int:
    # here, not at the top: the analysis needs scipy and python-control, which every other
    # command (and ``lic --help``) would pay for at start-up
    from ..analysis import analyze, format_table, plot_loop_gain, strip_responses
    from ..analysis.report import check_at_time
    from ..scenario import load_scenario

    if args.horizon < 1:
        raise ParameterError("--horizon", args.horizon, "an integer >= 1 (trials)")
    if args.stride < 1:
        raise ParameterError("--stride", args.stride, "an integer >= 1 (samples)")
    scenario = load_scenario(args.config)
    check_at_time(scenario, args.at_time, "--at-time")
    report = analyze(scenario, stiffnesses=args.stiffness, trials=args.horizon,
                     at_time=args.at_time, coulomb=args.coulomb, bounds=_bounds(args.bound),
                     with_response=bool(args.plot), time_varying=args.time_varying,
                     stride=args.stride)
    if args.plot:
        plot_loop_gain(report, args.plot)
    report = strip_responses(report)
    if args.json:
        json.dump(report, sys.stdout, indent=2, default=_jsonable)
        sys.stdout.write("\n")
    else:
        print(format_table(report))
        if args.plot:
            print(f"plot: {args.plot}")
    return 0


def _jsonable(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return str(value)
