"""Learning with the Q-filter and the scenario's sensors: the floor that learning leaves.

Per joint group (:data:`~lic.analysis.linearize.GROUPS`: ``z1``; ``θ2+θ3`` coupled through
``M(q)``) the loop is linearised about the reference at instants along the trial and
sampled with the scenario's sensor chain in it (:func:`~lic.analysis.systems.sampled_loop`).
With ``P = ∂z/∂m``, ``W = ∂w/∂m``, the noise maps ``N_z = ∂z/∂n``, ``N_w = ∂w/∂n`` (transfer
matrices at ``e^{jωh}``), and ``A = Q(I + e^{jωhλ}ΛP)``, ``E = Q e^{jωhλ}Λ``
(:func:`~lic.analysis.frequency.learning_map`), the update ``m_{k+1} = Q(m_k + Λ z_k[· + λ])``
is per frequency ``m_{k+1} = A m_k + E (d + N_z n_k)``, so

* noise independent from trial to trial settles in ``m`` with the stationary covariance
  ``S_m = A S_m Aᴴ + E N_z S_n N_zᴴ Eᴴ`` (a Lyapunov equation per frequency), and the true
  impedance error (36) has the spectrum ``S_w = W S_m Wᴴ + N_w S_n N_wᴴ`` (the second term
  alone: learning off); its band average is the noise floor's mean square
  (:func:`noise_floor`);
* a force-sensor bias repeats, so learning cancels it in the *measured* ``z`` and leaves a
  constant true error (:func:`bias_error`);
* the plane's height changes from trial to trial (``contact_height_variation``): a
  non-repeating disturbance like the noise, from the sensitivity of ``z`` and ``w`` to
  ``X_s`` over the contact (:func:`contact_variation_response`, :func:`disturbance_floor`).

:func:`predicted_floor` puts them together per joint, averaged over the instants;
:func:`learning_with_q` is the report block of ``lic analyze`` (``q_cutoff_hz``,
``monotonic_bound_q``, ``predicted_floor``, a suggested cut-off, and the repeating part's
``converged_error`` of :mod:`~lic.analysis.repeating`).

The model is frozen-time. Encoder quantisation is modelled as white position noise of
variance ``min(r²/12, r |Ẋ_d| h / 2)`` (:func:`noise_variances`); a loop that limit-cycles
between counts (coarse encoders at rest) is outside it.
"""
from __future__ import annotations

import math

import numpy as np

from lic_controller.qfilter import QFilter

from ..scenario import Scenario
from .frequency import frequency_grid, learning_map, monotonic_bound_q
from .lifted import LiftedTrial
from .linearize import (CONTACT_JOINT, GROUPS, JOINTS, contact_height_sensitivity,
                        coupled_linearization, mode_at)
from .repeating import converged_repeating_error
from .systems import NOISES, sampled_loop

DEFAULT_INSTANTS = 36
"""Instants of the frozen-time models, spread over the trial."""

Q_CANDIDATES_HZ = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)
"""Cut-offs :func:`suggest_q_cutoff` tries (those below Nyquist), after no Q-filter."""

FREQUENCIES = 1024
"""Frequencies of the band averages and the sups (:func:`~lic.analysis.frequency.frequency_grid`;
the floors of examples/paper-hardware.toml change by 1e-4 relative from 1024 to 2048)."""

NOISE_GROWTH = 1.05
"""The most learning may add to the noise floor of feedback alone (a suggested cut-off)."""


def lyapunov(a: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """``S = a S aᴴ + q0`` for a stack of small square ``a`` (spectral radius < 1), (F, p, p)."""
    f, p, _ = a.shape
    if p == 1:
        return q0 / (1.0 - np.abs(a) ** 2)
    lhs = np.eye(p * p)[None] - np.einsum("fij,fkl->fikjl", np.conj(a), a).reshape(f, p * p, p * p)
    rhs = np.swapaxes(q0, 1, 2).reshape(f, p * p)       # vec(a S aᴴ) = (conj(a) ⊗ a) vec(S)
    sol = np.linalg.solve(lhs, rhs[..., None])[..., 0]
    return np.swapaxes(sol.reshape(f, p, p), 1, 2)


def noise_variances(scenario: Scenario, joints, t: float, sensors=None) -> np.ndarray:
    """Per-sample variances of ``n_x, n_v, n_s, n_f`` of ``joints`` at ``t``, shape (4, p).

    Gaussian noise: its variance (the ``[noise]`` section, ``force_noise_std``). Encoder
    quantisation (resolution ``r``): white, of variance ``min(r²/12, r |Ẋ_d| h / 2)`` --
    uniform in a count while the axis moves several counts per sample; slower, the reading
    changes by one count every ``r / (|Ẋ_d| h)`` samples, whose difference has the variance
    ``r |Ẋ_d| h`` per sample. While the reference holds still the loop hunts over a count:
    ``r²/12`` again.
    """
    sensors = scenario.sensors if sensors is None else sensors
    h = scenario.grid.step_size
    _, vd, _ = scenario.trajectory.at(float(t))
    out = np.zeros((4, len(joints)))
    for k, i in enumerate(joints):
        r, quant = sensors.position_resolution[i], 0.0
        if r > 0.0:
            step = abs(vd[i]) * h
            quant = r * r / 12.0 if step < 1e-3 * r else min(r * r / 12.0, r * step / 2.0)
        out[0, k] = sensors.position_std[i] ** 2 + quant
        out[1, k] = sensors.velocity_std[i] ** 2
        if sensors.force_measured[i]:
            out[2, k] = sensors.force_noise_std[i] ** 2
            out[3, k] = sensors.force_std[i] ** 2
    return out


def noise_floor(loop, variances: np.ndarray, learning_gain, lead: int, q_filter,
                learning: bool = True, omega=None) -> dict:
    """Mean square of the true impedance error's noise per joint of ``loop``.

    Parameters
    ----------
    loop : SampledLoop
    variances : ndarray, shape (4, p)
        Per-sample variances of the white noises ``n_x, n_v, n_s, n_f`` (:func:`noise_variances`).
    learning_gain, lead, q_filter
        ``βk1`` (all joints), ``λ``, the Q-filter (or None).
    learning : bool
        Also the level with learning (else only ``feedback``).

    Returns
    -------
    dict
        ``feedback`` (p,): learning off, ``(1/π) ∫_0^π (N_w S_n N_wᴴ)_ii dθ``; ``learning``
        (p,): with the stationary ``S_m`` of learning added, ``inf`` where ``A(ω)`` does not
        contract at some frequency (no stationary level).
    """
    omega = frequency_grid(loop.step_size) if omega is None else np.asarray(omega)
    sn = np.diag(variances.reshape(-1))
    Nw = np.concatenate([loop.response(omega, "w", k) for k in NOISES], axis=2)
    fb = np.einsum("fik,kl,fjl->fij", Nw, sn, np.conj(Nw)).real
    out = {"feedback": np.mean(np.diagonal(fb, axis1=1, axis2=2), axis=0)}
    if learning:
        Nz = np.concatenate([loop.response(omega, "z", k) for k in NOISES], axis=2)
        W = loop.response(omega, "w", "m")
        amap, E = learning_map(loop, learning_gain, lead, q_filter, omega)
        b = E @ Nz
        radius = _spectral_radius(amap)
        sm = lyapunov(amap, b @ sn[None] @ np.conj(np.swapaxes(b, 1, 2)))
        sm[radius >= 1.0] = np.inf
        with np.errstate(invalid="ignore"):
            sw = np.real(np.diagonal(W @ sm @ np.conj(np.swapaxes(W, 1, 2)), axis1=1, axis2=2))
        level = np.mean(sw, axis=0) + out["feedback"]
        level[~np.isfinite(level)] = np.inf       # (inf · 0 where learning does not contract)
        out["learning"] = level
    return out


def bias_error(loop, bias) -> dict:
    """The constant true impedance error a constant force-sensor bias ``b`` leaves (at DC).

    The bias repeats, so learning treats it as part of the disturbance: where ``Q(1) = 1``
    the converged ``m`` cancels its effect on the measured ``z``, ``m_∞ = -P(1)⁻¹ N_z,f(1) b``,
    and the true error is ``(N_w,f(1) - W(1) P(1)⁻¹ N_z,f(1)) b`` -- the controller realises
    the target impedance for the force it measures. Learning off: ``N_w,f(1) b``.

    Returns ``{"learning": (p,), "feedback": (p,)}`` [N, N m].
    """
    dc = np.array([0.0])
    b = np.asarray(bias, dtype=float)
    P = loop.response(dc, "z", "m")[0].real
    W = loop.response(dc, "w", "m")[0].real
    nz = loop.response(dc, "z", "n_f")[0].real @ b
    nw = loop.response(dc, "w", "n_f")[0].real @ b
    return {"learning": nw - W @ np.linalg.solve(P, nz), "feedback": nw}


def disturbance_floor(loop, dz, dw, std: float, learning_gain, lead: int, q_filter,
                      omega=None) -> dict:
    """Mean square of the true impedance error a non-repeating disturbance leaves.

    A parameter that changes from trial to trial independently, with standard deviation
    ``std``, moves the trial's ``z`` and ``w`` by ``dz δ``, ``dw δ`` (the sensitivities,
    shape (N, p)). Per frequency, with the periodograms ``S_d = std² DFT(dz) DFT(dz)ᴴ / N``
    and ``S_dw`` of ``dw``: ``S_m = A S_m Aᴴ + E S_d Eᴴ``, ``S_w = W S_m Wᴴ + S_dw``.

    Returns ``{"learning": (p,), "feedback": (p,)}`` (band averages; ``feedback``: ``S_dw``).
    """
    omega = frequency_grid(loop.step_size) if omega is None else np.asarray(omega)
    sd, sdw = disturbance_spectra(dz, dw, std, omega, loop.step_size)
    return _disturbance_floor(loop, sd, sdw, learning_gain, lead, q_filter, omega)


def disturbance_spectra(dz, dw, std: float, omega, step_size: float):
    """``(S_d, S_dw)`` of :func:`disturbance_floor`: shapes (F, p, p) and (F, p)."""
    dz, dw = np.asarray(dz, dtype=float), np.asarray(dw, dtype=float)
    fz, fw = _dtft(dz, omega, step_size), _dtft(dw, omega, step_size)
    return (std ** 2 * fz[:, :, None] * np.conj(fz[:, None, :]),
            std ** 2 * np.real(fw * np.conj(fw)))


def _dtft(x: np.ndarray, omega, step_size: float) -> np.ndarray:
    """``Σ_n x[n] e^{-jωhn} / √N`` at the frequencies ``omega``, shape (F, p).

    On the :func:`~lic.analysis.frequency.frequency_grid` (``ωh = π (k + 1/2) / F``) by one
    FFT of length ``L = 2F``: ``e^{-jπ(k+1/2)n/F} = e^{-j2πkn/L} e^{-jπn/L}``, the samples
    beyond ``L`` folded with the sign ``(-1)^q`` of ``e^{-jπ(2k+1)q}``; elsewhere directly.
    """
    n = x.shape[0]
    omega = np.asarray(omega, dtype=float)
    f = omega.size
    if np.allclose(omega, frequency_grid(step_size, f), rtol=1e-12, atol=0.0):
        length = 2 * f
        folded = np.zeros((length,) + x.shape[1:])
        for q, start in enumerate(range(0, n, length)):
            chunk = x[start:start + length]
            folded[:chunk.shape[0]] += (-1.0) ** q * chunk
        twist = np.exp(-1j * math.pi * np.arange(length) / length)[:, None]
        return np.fft.fft(folded * twist, axis=0)[:f] / math.sqrt(n)
    basis = np.exp(-1j * np.outer(omega * step_size, np.arange(n)))
    return basis @ x / math.sqrt(n)


def _disturbance_floor(loop, sd, sdw, learning_gain, lead, q_filter, omega) -> dict:
    amap, E = learning_map(loop, learning_gain, lead, q_filter, omega)
    W = loop.response(omega, "w", "m")
    sm = lyapunov(amap, E @ sd @ np.conj(np.swapaxes(E, 1, 2)))
    sw = np.real(np.diagonal(W @ sm @ np.conj(np.swapaxes(W, 1, 2)), axis1=1, axis2=2)) + sdw
    level = np.mean(sw, axis=0)
    if np.any(_spectral_radius(amap) >= 1.0):   # no stationary level
        level = np.full_like(level, np.inf)
    return {"learning": level, "feedback": np.mean(sdw, axis=0)}


def _spectral_radius(amap: np.ndarray) -> np.ndarray:
    """``ρ(A(ω))`` per frequency."""
    if amap.shape[1] == 1:
        return np.abs(amap[:, 0, 0])
    return np.max(np.abs(np.linalg.eigvals(amap)), axis=1)


def contact_windows(scenario: Scenario) -> np.ndarray:
    """The probability that the reference is below the plane at each sample, shape (N,).

    With the plane's height uniform in ``X_s ± v`` (``contact_height_variation``):
    ``clip((X_s + v - X_d,1) / 2v, 0, 1)``; 1 or 0 by the nominal height when ``v = 0``. Its
    ramps are where the contact of one trial begins or ends and another's does not yet.
    """
    xd, _, _ = scenario.trajectory.sample(scenario.grid.times())
    env, v = scenario.environment, scenario.contact_height_variation
    z = xd[:, CONTACT_JOINT]
    if v <= 0.0:
        return (z < env.contact_height).astype(float)
    return np.clip((env.contact_height + v - z) / (2.0 * v), 0.0, 1.0)


def contact_variation_response(scenario: Scenario, coulomb: str = "ignore"):
    """``(dz, dw)``: the sensitivity of z1's ``z`` and ``w`` over one trial to the plane's
    height ``X_s`` [per m], shape (N, 1) each, or ``None`` without contact.

    The contact-mode loop of z1 (the instant of the reference's lowest point) driven by a
    change of ``X_s`` weighted by the probability of contact at each sample
    (:func:`contact_windows`: a change of the height acts only in contact, and moves the
    instants where the contact begins and ends), as a lifted response (a convolution with
    the loop's pulse response).
    """
    env = scenario.environment
    window = contact_windows(scenario)
    if env.contact_stiffness <= 0.0 or not window.any():
        return None
    n, h = scenario.grid.samples, scenario.grid.step_size
    xd, _, _ = scenario.trajectory.sample(scenario.grid.times())
    t = float(np.argmin(xd[:, CONTACT_JOINT]) * h)
    mode = mode_at(scenario, t)
    lin = coupled_linearization(scenario, mode, (CONTACT_JOINT,), t, coulomb)
    loop = sampled_loop(scenario, lin, contact_height=contact_height_sensitivity(
        scenario, mode, (CONTACT_JOINT,), t, coulomb))
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    u = np.fft.rfft(window, nfft)
    out = []
    for kind in ("z", "w"):
        pulse = loop.markov(n, kind, "x_s")[:, :, 0]                  # (N, 1)
        out.append(np.fft.irfft(np.fft.rfft(pulse, nfft, axis=0) * u[:, None], nfft, axis=0)[:n])
    return out[0], out[1]


class _FrozenLoops:
    """The frozen-time loops of a scenario with its sensors (made once, reused for every Q)."""

    def __init__(self, scenario: Scenario, times=None):
        g = scenario.grid
        times = np.linspace(0.5, g.duration - 0.5, DEFAULT_INSTANTS) if times is None else times
        self.scenario, self.times = scenario, [float(t) for t in times]
        self._loops: dict = {}
        self.omega = frequency_grid(scenario.grid.step_size, FREQUENCIES)

    def every(self, step: int) -> "_FrozenLoops":
        """The same loops (shared, made once) at every ``step``-th instant."""
        out = _FrozenLoops(self.scenario, self.times[::step])
        out._loops, out.omega = self._loops, self.omega
        return out

    def variation_spectra(self):
        """``(S_d, S_dw)`` of the plane height's variation for z1 (:func:`disturbance_spectra`
        of :func:`contact_variation_response`), or ``None`` without variation."""
        if "_spectra" not in self.__dict__:
            s = self.scenario
            response = contact_variation_response(s) if s.contact_height_variation > 0 else None
            # the height is uniform in ± variation: its standard deviation is variation/√3
            self._spectra = None if response is None else disturbance_spectra(
                *response, s.contact_height_variation / math.sqrt(3.0), self.omega,
                s.grid.step_size)
        return self._spectra

    def loop(self, t: float, group: str, coulomb: str):
        key = (t, group, coulomb)
        if key not in self._loops:
            s = self.scenario
            lin = coupled_linearization(s, mode_at(s, t), GROUPS[group], t, coulomb)
            self._loops[key] = sampled_loop(s, lin)
        return self._loops[key]


def predicted_floor(scenario: Scenario, q_filter=None, times=None, coulomb: str = "auto",
                    loops: _FrozenLoops | None = None) -> dict:
    """The level of the true RMS impedance error (36) that learning leaves, per joint.

    The root of the mean square, averaged over the frozen-time instants, of what does not
    repeat from trial to trial or is not seen by the sensors: the measurement noise
    (:func:`noise_floor`), the constant error of a force-sensor bias (:func:`bias_error`)
    and the plane height's variation (:func:`disturbance_floor` with
    :func:`contact_variation_response`). The repeating part of the error is taken as
    learned away.

    Parameters
    ----------
    scenario : Scenario
        Its sensors (``[sensors]``, ``[noise]``), gains and ``contact_height_variation``.
    q_filter : QFilter, optional
        Default: the scenario's (``controller.q_cutoff``, ``q_order``).
    times : array_like, optional
        Instants [s] (default :data:`DEFAULT_INSTANTS` spread over the trial).
    coulomb : {"auto", "slope", "ignore"}
        The smooth Coulomb friction's slope in the linearisation; ``"auto"``: with it,
        except at an instant where learning then does not contract (near rest, where the
        slope is steepest), which is taken without it (listed in ``fallback``).

    Returns
    -------
    dict
        ``learning`` [z1, θ2, θ3] [N, N m] (inf where learning does not contract),
        ``feedback`` (the noise and bias parts with learning off), and its parts ``noise``,
        ``force_bias``, ``contact_variation``; ``fallback``; ``instants``.
    """
    s = scenario
    q_filter = scenario_q_filter(s) if q_filter is None else q_filter
    loops = _FrozenLoops(s, times) if loops is None else loops
    parts = {k: np.zeros(3) for k in _PARTS}
    fallback = []
    for name, idx in GROUPS.items():
        group = _group_floor(loops, name, q_filter, coulomb)
        for key in _PARTS:
            parts[key][list(idx)] = group[key]
        fallback += group["fallback"]
    return _floor_document(parts, fallback, len(loops.times))


_PARTS = ("noise", "noise_feedback", "force_bias", "force_bias_feedback", "contact_variation")


def _group_floor(loops: _FrozenLoops, name: str, q_filter, coulomb: str = "auto") -> dict:
    """Sums over the instants of the mean squares of :data:`_PARTS` for one joint group."""
    s = loops.scenario
    idx = GROUPS[name]
    modes = ("slope", "ignore") if coulomb == "auto" else (coulomb,)
    lg, lead, sens = s.gains.learning_gain, s.gains.lead, s.sensors
    out = {k: np.zeros(len(idx)) for k in _PARTS}
    out["fallback"] = []
    bias = np.array([sens.force_bias[i] if sens.force_measured[i] else 0.0 for i in idx])
    spectra = loops.variation_spectra() if idx == (CONTACT_JOINT,) else None
    for t in loops.times:
        var = noise_variances(s, idx, t)
        for cm in modes:
            loop = loops.loop(t, name, cm)
            nf = noise_floor(loop, var, lg, lead, q_filter, omega=loops.omega)
            if np.all(np.isfinite(nf["learning"])) or cm == modes[-1]:
                break
        if cm != modes[0]:
            out["fallback"].append([t, name])
        out["noise"] += nf["learning"]
        out["noise_feedback"] += nf["feedback"]
        if np.any(bias):
            be = bias_error(loop, bias)
            out["force_bias"] += be["learning"] ** 2
            out["force_bias_feedback"] += be["feedback"] ** 2
        if spectra is not None:
            out["contact_variation"] += _disturbance_floor(loop, *spectra, lg, lead, q_filter,
                                                           loops.omega)["learning"]
    return out


def _floor_document(parts: dict, fallback: list, count: int) -> dict:
    rms = {k: np.sqrt(v / count) for k, v in parts.items()}
    total = np.sqrt(rms["noise"] ** 2 + rms["force_bias"] ** 2 + rms["contact_variation"] ** 2)
    feedback = np.sqrt(rms["noise_feedback"] ** 2 + rms["force_bias_feedback"] ** 2)
    return {"learning": total.tolist(), "feedback": feedback.tolist(),
            "noise": rms["noise"].tolist(), "force_bias": rms["force_bias"].tolist(),
            "contact_variation": rms["contact_variation"].tolist(),
            "fallback": fallback, "instants": count}


def scenario_q_filter(scenario: Scenario):
    """The scenario's Q-filter (the controller core's), or None when ``q_cutoff`` is 0."""
    g = scenario.gains
    return QFilter(g.q_cutoff, g.q_order, scenario.grid.step_size) if g.filters_update else None


def _with_group_cutoff(scenario: Scenario, joints, cutoff: float):
    q = scenario.gains.q_cutoff.copy()
    q[list(joints)] = cutoff
    return QFilter(q, scenario.gains.q_order, scenario.grid.step_size) if np.any(q > 0) else None


def suggest_q_cutoff(scenario: Scenario, loops: _FrozenLoops, coulomb: str = "ignore") -> dict:
    """A Q-filter cut-off per joint group (with the scenario's ``q_order``).

    No Q-filter when learning contracts without one (at every instant and frequency,
    :func:`~lic.analysis.frequency.monotonic_bound_q` < 1) and adds at most
    :data:`NOISE_GROWTH` (5 %) to the noise floor of feedback alone. Otherwise, of the
    cut-offs of :data:`Q_CANDIDATES_HZ` with which learning contracts, the one with the
    lowest :func:`predicted_floor` (the group's largest ratio to its lowest), and among those
    within 1 % of it the lowest cut-off: the floor does not count what a lower cut-off also
    filters out and the linear model does not see (an encoder's error that repeats with the
    position, the hunting between counts at rest, the Q-filter's gain at the trial's edges).
    ``None`` for a group where none contracts.

    Returns
    -------
    dict
        ``q_cutoff_hz`` [z1, θ2, θ3] (None where none was found), ``reason`` per group,
        ``floors`` per group: cut-off -> the group's predicted floor.
    """
    s = scenario
    nyquist = 0.5 / s.grid.step_size
    lg, lead = s.gains.learning_gain, s.gains.lead
    suggested, reason, floors = [None] * 3, {}, {}

    def contracts(name, q):
        return all(monotonic_bound_q(loops.loop(t, name, coulomb), lg, lead, q, loops.omega)
                   ["bound"] < 1.0 for t in loops.times)

    for name, idx in GROUPS.items():
        if contracts(name, _with_group_cutoff(s, idx, 0.0)):
            f = _group_floor(loops, name, _with_group_cutoff(s, idx, 0.0))
            if np.all(f["noise"] <= NOISE_GROWTH ** 2 * f["noise_feedback"] + 1e-30):
                for i in idx:
                    suggested[i] = 0.0
                reason[name] = ("no Q-filter needed: learning contracts and adds at most "
                                f"{(NOISE_GROWTH - 1) * 100:.0f} % to the noise floor")
                continue
        levels = {}
        for cut in (c for c in Q_CANDIDATES_HZ if c < 0.8 * nyquist):
            q = _with_group_cutoff(s, idx, cut)
            if contracts(name, q):
                f = _group_floor(loops, name, q, "ignore")
                levels[cut] = np.sqrt(f["noise"] + f["force_bias"] + f["contact_variation"])
        floors[name] = {f"{c:g}": (v / math.sqrt(len(loops.times))).tolist() for c, v in levels.items()}
        if not levels:
            reason[name] = "none of the cut-offs tried contracts: lower beta or filter the sensors"
            continue
        low = np.min(np.array(list(levels.values())), axis=0)
        ratio = {c: float(np.max(v / np.where(low > 0, low, 1.0))) for c, v in levels.items()}
        best = min(ratio.values())
        choice = min(c for c, r in ratio.items() if r <= best * 1.01)
        for i in idx:
            suggested[i] = choice
        reason[name] = (f"{choice:g} Hz: the lowest predicted floor of the cut-offs tried "
                        f"(the lowest cut-off within 1 % of it)")
    return {"q_cutoff_hz": suggested, "reason": reason, "floors": floors}


def learning_with_q(scenario: Scenario, coulomb: str = "ignore", times=None,
                    converged: bool = True) -> dict:
    """The analysis with the scenario's Q-filter and sensors (``lic analyze``).

    Returns
    -------
    dict
        ``q_cutoff_hz``, ``q_order``, ``sensors`` (their parameters); ``monotonic_bound_q``
        per group (the largest over the instants of ``sup_ω σ_max(Q(I + e^{jωhλ}ΛP))`` with
        the sensor chain in the loop and the Coulomb friction as ``coulomb``), with the
        instant and frequency of the peak and ``contracts``; ``predicted_floor``
        (:func:`predicted_floor`); ``suggested_q_cutoff_hz`` and ``suggestion``
        (:func:`suggest_q_cutoff`); with ``converged``, ``converged_error``: the ``z`` and
        true impedance error that learning leaves of the repeating part of trial 0
        (:func:`~lic.analysis.repeating.converged_repeating_error`, the Coulomb friction's
        slope whatever ``coulomb`` says); ``method``.
    """
    s = scenario
    q_filter = scenario_q_filter(s)
    loops = _FrozenLoops(s, times)
    bounds = {}
    for name in GROUPS:
        best = None
        for t in loops.times:
            b = monotonic_bound_q(loops.loop(t, name, coulomb), s.gains.learning_gain,
                                  s.gains.lead, q_filter, loops.omega)
            if best is None or b["bound"] > best["bound"]:
                best = {"bound": b["bound"], "peak_frequency_hz": b["peak_frequency_hz"],
                        "at_time_s": t}
        best["contracts"] = best["bound"] < 1.0
        bounds[name] = best
    floor = predicted_floor(s, q_filter, loops=loops)
    suggestion = suggest_q_cutoff(s, loops.every(3), coulomb)
    out = {"q_cutoff_hz": s.gains.q_cutoff.tolist(), "q_order": int(s.gains.q_order),
           "sensors": s.sensors.record(), "monotonic_bound_q": bounds,
           "predicted_floor": floor, "suggested_q_cutoff_hz": suggestion["q_cutoff_hz"],
           "suggestion": suggestion["reason"],
           "method": (f"frozen-time loops at {len(loops.times)} instants with the sensor chain; "
                      f"sup over {loops.omega.size} frequencies to Nyquist (long-trial); "
                      f"predicted floor: noise, force-sensor bias and contact-height "
                      f"variation, Coulomb slope auto")}
    if converged:
        out["converged_error"] = converged_repeating_error(
            s, contracts={name: b["contracts"] for name, b in bounds.items()})
    return out


__all__ = ["DEFAULT_INSTANTS", "Q_CANDIDATES_HZ", "NOISE_GROWTH", "lyapunov", "noise_variances",
           "noise_floor", "bias_error", "disturbance_floor", "contact_windows",
           "contact_variation_response", "predicted_floor", "scenario_q_filter",
           "suggest_q_cutoff", "learning_with_q", "JOINTS"]
