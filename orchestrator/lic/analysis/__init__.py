"""Linear-analysis checks of the learning impedance controller (python-control).

For a :class:`~lic.scenario.Scenario` every joint of the closed loop -- SCARA plant, law (13)
with the gains (22), compensator (16) -- is linearised about the reference and discretised
exactly as the FMUs run it:

* the controller samples ``X(t_j), Ẋ(t_j), F(t_j)`` and holds ``T_j = k1 z_j + m_k[j]`` over
  ``[t_j, t_{j+1})`` (zero-order hold; the Jacobi master delays the torque one more sample);
* the compensator is the core's exact ZOH step (:func:`lic_controller.law.compensator_discretization`);
* learning (14) uses the core's lead indices (:func:`lic_controller.learning.lead_indices`).

Per joint (the diagonal SISO loops, ``J = I``) and per mode (free motion; contact with the
scenario's ``K_s`` and with any further stiffness) the checks are:

1. compensator (16): positive-real (passivity) condition of its core ``1/(s+α)`` and of the
   whole feedback (13)+(16) seen from the velocity error;
2. indirect impedance error map (21): poles, stability, strict properness;
3. target impedance with the environment (28): ``ζ``, ``ω_n``, the ``γ`` bound of Remark 5;
4. closed-loop stability of a trial without learning: poles, gain/phase/stability margins;
5. learning convergence of the lifted trial-to-trial map ``z_{k+1} = G z_k``: spectral radius,
   2-norm, the long-trial bound ``sup_ω |1 + βk1 e^{jωhL} P(e^{jωh})|``, the transient growth
   ``max_k ||G^k||`` and a verdict;
6. the theorem's sufficient condition (23): ``l1, l2, l3`` for given or estimated bounds.

Besides the diagonal SISO loops: the coupled θ2-θ3 loop (2x2, the plant core's inertia
matrix with the diagonal controller; :func:`coupled_learning`), and on request a linear
time-varying lifted model along the reference (:func:`time_varying_model`,
:func:`time_varying_learning`) that keeps the change of ``M(θ3)``, of the Coulomb slope and
of the contact along the trial; its :meth:`~TimeVaryingLearning.predict` gives the next
trial's ``z``.

With the scenario's sensors and Q-filter (:mod:`~lic.analysis.noise`): each joint group's
loop with the sensor chain in it (:func:`sampled_loop`), the learning map with Q
``sup_ω σ_max(Q(I + e^{jωhλ}ΛP))`` (:func:`monotonic_bound_q`), the converged error with Q
on the lifted model (:func:`converged_error`; of the repeating part of trial 0 along the
trial, :func:`converged_repeating_error`), the stationary covariance that measurement
noise drives into ``m_k`` and the floor of the true impedance error it and the other
non-repeating parts leave (:func:`predicted_floor`), and a suggested cut-off. "monotonic" is
decided from a certified upper bound of ``||G||`` (:func:`toeplitz_norm_bound`).

All functions return data (python-control systems, arrays, dicts); :func:`analyze` assembles
the whole report, :func:`format_table` and :func:`plot_loop_gain` present it.

Modules, in the order a check uses them
---------------------------------------
* :mod:`~lic.analysis.linearize` -- modes, and the plant core linearised (SISO at ``t*``,
  coupled θ2-θ3, time-varying along the reference);
* :mod:`~lic.analysis.systems` -- the sampled loops as python-control systems (``P``, ``L``);
* :mod:`~lic.analysis.passivity` -- check 1;
* :mod:`~lic.analysis.impedance` -- checks 2, 3 and 6: (21), (28), the bounds and (23);
* :mod:`~lic.analysis.frequency` -- check 4's margins and the learning loop gain ``|g(ω)|``;
* :mod:`~lic.analysis.lifted` -- the lifted maps ``G`` (SISO, MIMO, time-varying), ``ρ(G)``
  and ``||G^k||``;
* :mod:`~lic.analysis.verdict` -- check 5's verdict and suggestions;
* :mod:`~lic.analysis.convergence` -- check 5 per loop (SISO, coupled, time-varying);
* :mod:`~lic.analysis.repeating` -- the repeating error of trial 0 and what learning with
  the Q-filter leaves of it (the converged error along the trial);
* :mod:`~lic.analysis.noise` -- learning with the Q-filter and the sensors: the noise floor,
  the predicted floor, the suggested cut-off;
* :mod:`~lic.analysis.report` -- :func:`analyze`, the table, the JSON copy, the plot.
"""
import importlib

_EXPORTS = {
    "convergence": ("coupled_learning", "learning_convergence", "time_varying_learning"),
    "frequency": ("feedback_stability", "frequency_grid", "learning_map", "loop_gain_response",
                  "loop_gain_response_mimo", "monotonic_bound_q"),
    "impedance": ("BOUND_NAMES", "estimate_bounds", "impedance_error_map", "sufficient_condition",
                  "target_impedance"),
    "lifted": ("LiftedLearning", "LiftedLearningMIMO", "LiftedTrial", "TimeVaryingLearning",
               "converged_error", "markov_blocks", "markov_parameters", "time_varying_model",
               "toeplitz_norm_bound"),
    "linearize": ("CONTACT_JOINT", "COUPLED_JOINTS", "GROUPS", "JOINTS", "Mode", "analysis_modes",
                  "contact_height_sensitivity", "coupled_linearization", "joint_linearization",
                  "linearization_time", "mode_at", "plant_jacobian", "reference_torque",
                  "time_varying_linearization"),
    "noise": ("bias_error", "contact_variation_response", "disturbance_floor", "learning_with_q",
              "noise_floor", "noise_variances", "predicted_floor", "suggest_q_cutoff"),
    "passivity": ("compensator_passivity",),
    "repeating": ("TrialModel", "converged_repeating_error", "ideal_feedforward",
                  "target_trajectory"),
    "report": ("analyze", "analyze_joint", "format_table", "plot_loop_gain", "strip_responses"),
    "systems": ("SampledLoop", "closed_loop", "compensator_system", "coupled_closed_loop",
                "plant_system", "sampled_loop"),
    "verdict": ("VERDICTS",),
}
"""The package's names by the module that defines them. They are imported on first use
(PEP 562 ``__getattr__``): the lifted models need scipy, which ``lic --help`` and ``lic run``
need not pay for; a module of the package (``lic.analysis.impedance``) imports alone."""
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_MODULE_OF))


__all__ = ["JOINTS", "Mode", "analysis_modes", "joint_linearization", "plant_system",
           "compensator_system", "closed_loop", "compensator_passivity", "impedance_error_map",
           "target_impedance", "feedback_stability", "markov_parameters", "LiftedLearning",
           "loop_gain_response", "learning_convergence", "estimate_bounds",
           "sufficient_condition", "analyze_joint", "analyze", "strip_responses",
           "format_table", "plot_loop_gain", "BOUND_NAMES", "VERDICTS", "COUPLED_JOINTS",
           "GROUPS", "reference_torque", "plant_jacobian", "coupled_linearization",
           "coupled_closed_loop", "markov_blocks", "LiftedLearningMIMO", "loop_gain_response_mimo",
           "coupled_learning", "time_varying_linearization", "TimeVaryingLearning",
           "time_varying_model", "time_varying_learning", "CONTACT_JOINT", "linearization_time",
           "frequency_grid", "learning_map", "monotonic_bound_q", "LiftedTrial", "converged_error",
           "toeplitz_norm_bound", "contact_height_sensitivity", "mode_at", "bias_error",
           "contact_variation_response", "disturbance_floor", "learning_with_q", "noise_floor",
           "noise_variances", "predicted_floor", "suggest_q_cutoff", "SampledLoop", "sampled_loop",
           "TrialModel", "converged_repeating_error", "ideal_feedforward", "target_trajectory"]
