"""The master algorithms as data (:data:`lic.master.ORDERINGS`) say what each algorithm is.

The one stepping loop runs these calls for every sample; that it reproduces the in-process
run for both is tests/test_master_paths.py. Here: the orderings themselves.
"""
from __future__ import annotations

import pytest

from lic.master import _COLUMNS, ORDERINGS, Call
from lic.trial import SIGNALS


def _index(ordering, fmu, action, signals=None):
    hits = [i for i, c in enumerate(ordering) if c.fmu == fmu and c.action == action
            and (signals is None or c.signals == signals)]
    assert len(hits) == 1, (fmu, action, signals)
    return hits[0]


@pytest.mark.parametrize("name", sorted(ORDERINGS))
def test_every_ordering_exchanges_each_value_once_in_a_causal_order(name):
    o = ORDERINGS[name]
    outputs = _index(o, "plant", "get", ("X", "Xdot", "F"))
    measure = _index(o, "sensors", "measure")
    inputs = _index(o, "controller", "set", ("X", "Xdot", "F"))
    controller_step = _index(o, "controller", "step")
    controls = _index(o, "controller", "get", ("T", "z", "m"))
    torque = _index(o, "plant", "set", ("T",))
    plant_step = _index(o, "plant", "step")
    # the controller measures this sample's plant outputs, then steps, then is read
    assert outputs < measure < inputs < controller_step < controls
    assert o[inputs].measured and o[inputs].sample == 0
    # the plant gets its torque and reports its acceleration before it steps
    assert torque < plant_step and _index(o, "plant", "get", ("Xddot",)) < plant_step
    assert outputs < plant_step
    for call in o:                # each call's signals are contiguous in the record row
        if call.signals:
            assert all(s in SIGNALS for s in call.signals)
            first = _COLUMNS[call.signals[0]]
            assert [_COLUMNS[s] for s in call.signals] == [first + 3 * i for i in
                                                          range(len(call.signals))]


def test_gauss_seidel_applies_this_samples_torque_and_jacobi_the_previous_one():
    gs, jacobi = ORDERINGS["gauss-seidel"], ORDERINGS["jacobi"]
    gs_torque = _index(gs, "plant", "set", ("T",))
    assert gs[gs_torque].sample == 0
    assert _index(gs, "controller", "get", ("T", "z", "m")) < gs_torque
    j_torque = _index(jacobi, "plant", "set", ("T",))
    assert jacobi[j_torque].sample == -1
    # Jacobi: both FMUs step on the values exchanged at t_j, before the controller is read
    controls = _index(jacobi, "controller", "get", ("T", "z", "m"))
    assert _index(jacobi, "plant", "step") < controls
    assert _index(jacobi, "controller", "step") < controls


def test_a_call_is_plain_data():
    call = Call("plant", "set", ("T",), sample=-1)
    assert call == Call("plant", "set", ("T",), sample=-1) and not call.measured
    with pytest.raises(AttributeError):
        call.sample = 0  # frozen: an ordering cannot be changed by accident
