"""``lic plot``: draw the plots of a results folder again (other trials, another folder)."""
from __future__ import annotations

from lic_controller.parameters import ParameterError


def register(sub):
    p = sub.add_parser("plot", help="draw the plots of a results folder again",
                       description="Draw the plots of a `lic run` results folder (finished, "
                                   "running or copied from elsewhere) from its summary.json and "
                                   "trials.h5: impedance error, trajectory error, X against "
                                   "X_d, the learned feedforward, the contact, the RMS per trial.")
    p.add_argument("dir", metavar="DIR", help="the results folder")
    p.add_argument("--trials", metavar="LIST",
                   help="trials to draw, comma-separated numbers or 'last', e.g. 0,1,5,last "
                        "(default: 0, 1, every 5th/10th/... and the last, at most 8)")
    p.add_argument("--out", metavar="DIR", help="where to write the PNGs (default: DIR)")
    p.set_defaults(func=run)


def parse_trials(text: str | None):
    """``"0,1,5,last"`` -> ``[0, 1, 5, "last"]``; ``None`` stays ``None`` (the default set)."""
    if text is None:
        return None
    items = []
    for part in text.split(","):
        part = part.strip()
        if part.lower() == "last":
            items.append("last")
        elif part.lstrip("+").isdigit():
            items.append(int(part))
        else:
            raise ParameterError("--trials", text, "comma-separated trial numbers >= 0 or "
                                                   "'last', e.g. 0,1,5,last")
    return items


def run(args) -> int:
    from lic.plots import plot_results, select_trials
    from lic.results import read_summary, recorded_trials

    trials = select_trials(recorded_trials(read_summary(args.dir)), parse_trials(args.trials),
                           name="--trials")
    paths = plot_results(args.dir, trials=trials, out=args.out)
    print(f"plotted trial(s) {', '.join(map(str, trials))} of {args.dir}:")
    for path in paths:
        print(f"  {path}")
    return 0
