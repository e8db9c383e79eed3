"""SIGINT and SIGTERM during ``lic run`` through the FMUs, at random moments: always
``interrupted`` with exit status 130 / 143, the running trial not committed (the memory
file holds exactly the recorded trials), no lock left, and ``--resume`` goes on to the
uninterrupted run's profile (issue 11). Before the fix, a signal that landed inside an FMI
call became pythonfmu's ``fmi2Fatal`` ("plant: fmi2DoStep ... returned Fatal", reported as
a fault) and could crash the process.
"""
from __future__ import annotations

import json
from pathlib import Path
import random
import signal
import subprocess
import sys
import time

import numpy as np

from lic_controller.memory import read_profile_file

LIC = [sys.executable, "-m", "lic.cli"]
TRIALS = 8
CONFIG = f"[trial]\ntrials = {TRIALS}\nsamples = 1000\n"


def _lic(*args, **kw):
    return subprocess.Popen(LIC + list(args), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def test_sigint_and_sigterm_at_random_moments_through_the_fmus(fmus, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG)
    build = str(fmus["controller"].parent)
    common = ["--config", str(cfg), "--build-dir", build, "--no-progress", "--no-plots"]
    rng = random.Random(11)
    tries, last = 0, None
    for attempt in range(30):
        if tries >= 12:
            break
        out = tmp_path / f"run-{attempt}"
        proc = _lic("run", *common, "--out", str(out))
        for _ in range(3 + rng.randint(0, 3)):          # the header, then some trial rows
            if not proc.stdout.readline():
                break
        time.sleep(rng.uniform(0.0, 0.4))
        sig = (signal.SIGINT, signal.SIGTERM)[attempt % 2]
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=300)
        if proc.returncode == 0:
            continue                                     # the run ended before the signal
        tries += 1
        assert proc.returncode == 128 + sig, (proc.returncode, stderr)
        assert f"interrupted by {sig.name}" in stderr and "Traceback" not in stderr, stderr
        assert "fault" not in stderr and "Fatal" not in stderr, stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["status"] == "interrupted" and summary["interrupted"]["signal"] == sig.name
        records = (out / "trials.jsonl").read_text().count("\n") \
            if (out / "trials.jsonl").exists() else 0
        memory = read_profile_file(str(out / "memory.json")).trials \
            if (out / "memory.json").exists() else 0
        # the running trial was not committed: the memory has exactly the recorded trials
        assert memory == records == summary["interrupted"]["trial"], (memory, records, summary)
        assert not [p.name for p in Path(out).iterdir() if p.name.endswith(".lock")]
        last = out
    assert tries >= 10
    done = _lic("run", "--resume", str(last), "--build-dir", build, "--no-progress", "--no-plots")
    _, stderr = done.communicate(timeout=600)
    assert done.returncode == 0, stderr
    ref = _lic("run", *common, "--out", str(tmp_path / "ref"))
    _, stderr = ref.communicate(timeout=600)
    assert ref.returncode == 0, stderr
    final = read_profile_file(str(last / "memory.json"))
    assert final.trials == TRIALS
    np.testing.assert_array_equal(final.feedforward,
                                  read_profile_file(str(tmp_path / "ref" / "memory.json")).feedforward)
    assert json.loads((last / "summary.json").read_text())["status"] == "complete"
