"""The plots of a results folder: which trials they draw, the reference ``X_d`` they read
through :mod:`lic.results.reader`, trial 0's start kept off the scale, and ``lic plot``."""
from __future__ import annotations

import json

import matplotlib.image
import numpy as np
import pytest
from lic_controller.parameters import ParameterError

from lic.cli import main
from lic.experiment import run_scenario
from lic.plots import PLOTS, default_trials, plot_results, select_trials, start_transient
from lic.results import read_trial
from lic.results.reader import read_final_profile, read_reference
from lic.scenario import default_scenario


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """Three trials of the paper's experiment (full length), in-process, in a folder."""
    out = tmp_path_factory.mktemp("plots-run")
    result = run_scenario(default_scenario(), trials=3, engine="in-process", out_dir=out,
                          progress=False)
    return out, result


def test_default_trials_are_0_1_every_5th_and_the_last():
    assert default_trials(range(30)) == [0, 1, 5, 10, 15, 20, 25, 29]
    assert default_trials(range(3)) == [0, 1, 2]
    many = default_trials(range(1000))
    assert many[:2] == [0, 1] and many[-1] == 999 and len(many) <= 8
    assert all(k % 200 == 0 for k in many[2:-1])


def test_select_trials_takes_last_and_refuses_what_the_run_does_not_hold():
    assert select_trials(range(30), [0, 1, 5, "last"]) == [0, 1, 5, 29]
    assert select_trials(range(30), ["last", 0, 0]) == [0, 29]
    with pytest.raises(ParameterError, match=r"'--trials' = 30 .*0 \.\. 29"):
        select_trials(range(30), [0, 30], name="--trials")
    with pytest.raises(ParameterError, match="trials"):
        select_trials(range(30), [])


def test_read_reference_is_the_reference_the_run_followed(tmp_path):
    """X_d comes from the folder's own scenario (here a shallower stroke than the default),
    and X_d - X is what summary.json's trajectory error was computed from."""
    s = default_scenario().with_overrides({"trajectory": {"z_depth": 0.03},
                                           "trial": {"samples": 600}})
    run_scenario(s, trials=2, engine="in-process", out_dir=tmp_path, progress=False)
    xd = read_reference(tmp_path)
    assert xd.shape == (600, 3)
    np.testing.assert_array_equal(xd, s.trajectory.sample(s.grid.times())[0])
    assert not np.allclose(xd, read_reference_of_default(600))
    summary = json.loads((tmp_path / "summary.json").read_text())
    for m in summary["trials"]:
        e = np.max(np.abs(xd - read_trial(tmp_path, m["trial"])["X"]), axis=0)
        np.testing.assert_allclose(e, m["max_abs_trajectory_error"], rtol=1e-12)


def read_reference_of_default(samples):
    s = default_scenario().with_overrides({"trial": {"samples": samples}})
    return s.trajectory.sample(s.grid.times())[0]


def test_final_profile_is_the_learned_feedforward(run_dir):
    out, result = run_dir
    np.testing.assert_array_equal(read_final_profile(out), result.final_profile)
    assert read_final_profile(out / "no-such-folder") is None


def test_trial_zeros_start_is_found_and_the_rest_sets_the_scale(run_dir):
    """z1's impedance error starts at +490 N (the z axis released under gravity) and settles
    within the first 0.3 s; after that the trials span a fraction of that range, which is the
    scale the figure uses. θ2 has no such start."""
    out, _ = run_dir
    trials = {k: read_trial(out, k) for k in (0, 1, 2)}
    t = trials[0]["time"]
    z1 = {k: d["w"][:, 0] for k, d in trials.items()}
    start = start_transient(z1)
    assert 0 < start and t[start - 1] < 0.5
    whole = max(y.max() for y in z1.values()) - min(y.min() for y in z1.values())
    rest = max(y[start:].max() for y in z1.values()) - min(y[start:].min() for y in z1.values())
    assert rest < 0.3 * whole
    assert start_transient({k: d["w"][:, 1] for k, d in trials.items()}) == 0


def test_a_run_writes_every_plot_and_lists_them(run_dir):
    out, result = run_dir
    assert [p.name for p in result.extra["plots"]] == list(PLOTS)
    for name in PLOTS:
        assert (out / name).stat().st_size > 10_000, name


def test_lic_plot_redraws_a_folder_for_chosen_trials(run_dir, tmp_path, capsys):
    out, _ = run_dir
    target = tmp_path / "figures"
    assert main(["plot", str(out), "--trials", "0,last", "--out", str(target)]) == 0
    text = capsys.readouterr().out
    assert "trial(s) 0, 2" in text
    for name in PLOTS:
        assert str(target / name) in text
        height, width = matplotlib.image.imread(target / name).shape[:2]
        assert 400 <= height <= 900 and 800 <= width <= 1300, (name, width, height)
    paths = plot_results(out, trials=[1], out=tmp_path / "one")
    assert [p.name for p in paths] == list(PLOTS)


@pytest.mark.parametrize("args, words", [
    (["--trials", "0,7"], ["'--trials' = 7", "0 .. 2"]),
    (["--trials", "first"], ["'--trials'", "'last'"]),
    (["--trails", "0"], ["did you mean --trials?"]),
])
def test_lic_plot_refuses_bad_trials_in_one_line(run_dir, tmp_path, capsys, args, words):
    out, _ = run_dir
    assert main(["plot", str(out), *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and all(w in err for w in words), err
    assert not list(tmp_path.glob("*.png"))


def test_lic_plot_of_a_folder_without_a_run(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "not a results folder" in capsys.readouterr().err


def test_a_run_that_keeps_some_time_series_plots_only_those(tmp_path, capsys):
    # --series-every 3: the time series of trials 0, 1, 2, 3, 5, 6, 9, 10, 11 (every third,
    # the first ones and the last); the plots draw from those and refuse another by name
    s = default_scenario().with_overrides({"trial": {"samples": 60, "trials": 12}})
    out = tmp_path / "run"
    run_scenario(s, engine="in-process", out_dir=out, memory_file=str(out / "m.json"),
                 series_every=3, plots=False)
    from lic.results import series_trials
    kept = series_trials(out)
    assert len(kept) < 12 and 4 not in kept and kept[-1] == 11
    written = plot_results(out)
    assert [p.name for p in written] == list(PLOTS)
    assert main(["plot", str(out), "--trials", "4", "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "= 4 is invalid" in err and str(kept) in err


def test_a_figure_drawn_again_on_an_emptied_one_is_the_same_picture(run_dir, tmp_path):
    # plot_results draws figures of one shape on one set of axes, emptied in between
    # (impedance and trajectory error; trajectory and feedforward): each PNG is, pixel for
    # pixel, the one a figure of its own gives, for the default trials and for another set
    import dataclasses

    from lic import plots
    out, _ = run_dir
    figures = (plots._impedance_error, plots._trajectory_error, plots._trajectory,
               plots._feedforward, plots._contact_force, plots._rms_per_trial)
    for trials in (None, [2]):
        together = plot_results(out, trials=trials, out=tmp_path / "together")
        run = plots._read(out, trials)
        for path, draw in zip(together, figures):
            alone = draw(dataclasses.replace(run, figures={}), tmp_path / f"alone-{path.name}")
            same = matplotlib.image.imread(path) == matplotlib.image.imread(alone)
            assert same.all(), (trials, path.name)


def test_the_plot_helper_draws_the_pngs_this_process_draws_and_exits(run_dir, tmp_path):
    """The helper process (and its fork) writes, byte for byte, the PNGs plot_results writes
    here, lists them in the order of PLOTS, and is gone after close()."""
    from lic.plot_helpers import SHARES, PlotHelper
    out, _ = run_dir
    assert sorted(name for share in SHARES for name in share) == sorted(PLOTS)
    here = plot_results(out, out=tmp_path / "here")
    helper = PlotHelper()
    proc = helper.proc
    try:
        drawn = helper.draw(out, out=tmp_path / "helper")
    finally:
        helper.close()
    assert proc.returncode == 0
    assert [p.name for p in drawn] == list(PLOTS)
    for a, b in zip(here, drawn):
        assert b.parent == tmp_path / "helper" and a.read_bytes() == b.read_bytes(), b.name


def test_figures_a_gone_helper_cannot_draw_are_drawn_here(run_dir, tmp_path):
    from lic.plot_helpers import PlotHelper
    out, _ = run_dir
    helper = PlotHelper()
    helper.proc.kill()
    helper.proc.wait()
    try:
        drawn = helper.draw(out, trials=[2], out=tmp_path / "gone")
    finally:
        helper.close()
    assert [p.name for p in drawn] == list(PLOTS)
    here = plot_results(out, trials=[2], out=tmp_path / "here")
    assert [a.read_bytes() == b.read_bytes() for a, b in zip(here, drawn)] == [True] * len(PLOTS)


def test_a_run_with_the_plot_helper_lists_the_pngs_a_run_without_it_draws(run_dir, tmp_path):
    """``plot_helper=True`` (what ``lic run`` sets): the same PNGs, byte for byte, as the
    run of the fixture drew in its own process, and the helper is gone at the end."""
    import os
    import subprocess
    out, _ = run_dir
    result = run_scenario(default_scenario(), trials=3, engine="in-process", out_dir=tmp_path,
                          progress=False, plot_helper=True)
    assert [p.name for p in result.extra["plots"]] == list(PLOTS)
    for name in PLOTS:
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name
    children = subprocess.run(["pgrep", "-P", str(os.getpid()), "-f", "lic.plots import serve"],
                              capture_output=True, text=True)
    assert children.stdout == ""
