"""Q-filter cut-offs and orders on a noisy scenario (item 2), in-process.

    python research/q_sweep.py noise TRIALS Z,T:ORDER ...     # the [noise] section
    python research/q_sweep.py hardware TRIALS Z,T:ORDER ...  # examples/paper-hardware.toml
    python research/q_sweep.py hardware-gear1 TRIALS ...      # its θ encoders joint-side

``Z,T:ORDER``: q_cutoff of z1 and of θ2, θ3 [Hz] and q_order (``off`` for no Q-filter);
``learning-off`` for a run without learning. Prints trial 0, the mean of trials 50-100 and
of the last 50 (true RMS impedance error (36), z1/θ2/θ3).
"""
import sys

from common import fmt, hardware_scenario, noise_scenario, run, save

base = {"noise": noise_scenario, "hardware": hardware_scenario,
        "hardware-gear1": lambda: hardware_scenario(sensors={"encoder_gear_ratio": 1.0})}[sys.argv[1]]()
trials = int(sys.argv[2])
for case in sys.argv[3:]:
    if case == "learning-off":
        scenario = base.with_overrides({"controller": {"learning": False}})
    elif case == "off":
        scenario = base.with_overrides({"controller": {"q_cutoff": 0.0}})
    else:
        cuts, order = case.split(":")
        z, t = (float(v) for v in cuts.split(","))
        scenario = base.with_overrides({"controller": {"q_cutoff": [z, t, t], "q_order": int(order)}})
    out = run(scenario, trials)
    save(f"q_sweep-{sys.argv[1]}-{case.replace(':', '_').replace(',', '_')}-{trials}", out,
         {"trials": trials, "case": case})
    w = out["rms_w"]
    stopped = "" if out["failure"] is None else f" (stopped at trial {out['failure']['trial']})"
    print(f"{case}: trial 0 {fmt(w[0])}  50-100 {fmt(w[50:100].mean(0)) if len(w) > 100 else '-'}  "
          f"last 50 {fmt(w[-50:].mean(0))}{stopped}", flush=True)
