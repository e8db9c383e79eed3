"""The measurement chain of one trial, sample by sample.

:class:`SensorModel` turns the plant's true ``X, Ẋ, F`` at the sample instants
``t_j = j h`` into what the controller measures (the chain of
:mod:`sensor_models.parameters`). It keeps the state of the velocity estimator and of the
force sensor's low-pass between samples, so it is called once per sample, in order; its
draws come from ``(seed, trial)`` (:mod:`sensor_models.draws`), so a trial measures the same
on every engine that calls it -- the plant FMU for its measured outputs, the master or the
in-process engine around an exact plant.

With every part off (:attr:`SensorParameters.active` false) :meth:`SensorModel.measure`
returns its arguments themselves: the measured signals are the true ones, bit for bit.
"""
from __future__ import annotations

import numpy as np

from .draws import additive_noise, force_sensor_noise
from .lowpass import lowpass_coefficient
from .parameters import SensorParameters
from .quantization import quantize


class SensorModel:
    """The sensors of one trial.

    Parameters
    ----------
    params : SensorParameters
    step_size : float
        Sample period ``h`` [s] of the measurements (the controller's).
    seed : int
        Scenario seed (>= 0).
    trial : int
        Trial index (>= 0); every trial has its own draws.
    samples : int
        Samples per trial ``N``: the draws come in blocks of ``N`` (the first block is the
        one of the ``[noise]`` section before this package; a longer run draws further
        blocks from ``(seed, trial, stream, block)``).
    """

    def __init__(self, params: SensorParameters, step_size: float, seed: int = 0,
                 trial: int = 0, samples: int = 3600):
        params.check_step_size(step_size)
        self.params = params
        self.step_size = float(step_size)
        self.seed, self.trial, self.samples = int(seed), int(trial), int(samples)
        self.n = params.joints
        self.active = params.active
        p = params
        self._quantize = p.quantizes
        self._resolution = list(p.position_resolution)
        self._measured = list(p.force_measured)
        self._force_model = p.has_force_sensor_model
        self._bias = [b if m else 0.0 for b, m in zip(p.force_bias, p.force_measured)]
        self._cv = [None if f <= 0.0 else lowpass_coefficient(f, step_size) for f in p.velocity_cutoff]
        self._cf = [None if f <= 0.0 or not m else lowpass_coefficient(f, step_size)
                    for f, m in zip(p.force_cutoff, p.force_measured)]
        self._blocks: dict = {}
        self.reset()

    # -- draws -------------------------------------------------------------------------------
    def _block(self, b: int):
        """Scaled noise of block ``b``: ``(position, velocity, force, force_sensor)``, None if off."""
        if b not in self._blocks:
            p, n, N = self.params, self.n, self.samples
            measured = np.asarray(p.force_measured)
            pos = vel = frc = sensor = None
            if p.has_additive_noise:
                n_p, n_v, n_f = additive_noise(self.seed, self.trial, N, n, b)
                pos = n_p * np.asarray(p.position_std)
                vel = n_v * np.asarray(p.velocity_std)
                frc = n_f * np.asarray(p.force_std)
                frc[:, ~measured] = 0.0                   # only where the sensor is
            if np.any((np.asarray(p.force_noise_std) > 0.0) & measured):
                sensor = force_sensor_noise(self.seed, self.trial, N, n, b) * \
                    np.where(measured, np.asarray(p.force_noise_std), 0.0)
            self._blocks = {b: (pos, vel, frc, sensor)}     # one block at a time
        return self._blocks[b]

    # -- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the start of the trial (sample 0, filters not yet started)."""
        self.sample = 0
        self._x_prev = None
        self._v = None
        self._f = None

    def get_state(self) -> dict:
        """A JSON-ready snapshot (the draws follow from ``seed``, ``trial``)."""
        copy = lambda v: None if v is None else [float(x) for x in v]  # noqa: E731
        return {"sample": self.sample, "x_prev": copy(self._x_prev), "v": copy(self._v),
                "f": copy(self._f)}

    def set_state(self, state: dict) -> None:
        """Restore a snapshot of :meth:`get_state` (of a model with the same parameters)."""
        self.sample = int(state["sample"])
        self._x_prev = None if state["x_prev"] is None else [float(v) for v in state["x_prev"]]
        self._v = None if state["v"] is None else [float(v) for v in state["v"]]
        self._f = None if state["f"] is None else [float(v) for v in state["f"]]

    # -- one sample --------------------------------------------------------------------------
    def measure(self, j: int, x, x_dot, force):
        """What the controller measures at sample ``j`` of the true ``X, Ẋ, F``.

        Parameters
        ----------
        j : int
            Sample index; the calls of a trial go ``0, 1, 2, ...`` in order.
        x, x_dot, force : sequence of n float
            True position [m, rad], velocity [m/s, rad/s] and force [N, N m] at ``t_j``.

        Returns
        -------
        (X_m, Xdot_m, F_m)
            Lists of n float; the arguments themselves when no sensor model is on.
        """
        if not self.active:
            return x, x_dot, force
        if j != self.sample:
            raise ValueError(f"sensor model: sample {j} measured, sample {self.sample} expected "
                             f"(the samples of a trial are measured once each, in order)")
        n, p = self.n, self.params
        pos, vel, frc, sensor = self._block(j // self.samples)
        r = j % self.samples
        # position: encoder, then the additive noise
        xm = [quantize(x[i], self._resolution[i]) for i in range(n)] if self._quantize else list(x)
        if pos is not None:
            xm = [xm[i] + pos[r, i] for i in range(n)]
        # velocity: measured, or the backward difference of the measured position, low-passed
        if p.differentiate_position:
            if self._x_prev is None:      # the estimator starts settled on the initial state
                v = [float(v) for v in x_dot]
            else:
                h = self.step_size
                v = list(self._v)
                for i in range(n):
                    raw = (xm[i] - self._x_prev[i]) / h
                    c = self._cv[i]
                    v[i] = raw if c is None else v[i] + c * (raw - v[i])
            self._x_prev = [float(value) for value in xm]
            self._v = v
            vm = list(v)
        else:
            vm = list(x_dot)
        if vel is not None:
            vm = [vm[i] + vel[r, i] for i in range(n)]
        # force: bias and sensor noise, the sensor's low-pass, then the additive noise
        if self._force_model:
            fm = list(force)
            if self._f is None:           # the sensor starts settled on F(0) + b
                self._f = [float(force[i]) + self._bias[i] for i in range(n)]
            for i in range(n):
                if not self._measured[i]:
                    continue
                u = force[i] + self._bias[i]
                if sensor is not None:
                    u = u + sensor[r, i]
                c = self._cf[i]
                self._f[i] = u if c is None else self._f[i] + c * (u - self._f[i])
                fm[i] = self._f[i]
        else:
            fm = list(force)
        if frc is not None:
            fm = [fm[i] + frc[r, i] for i in range(n)]
        self.sample = j + 1
        return xm, vm, fm

    def measure_trial(self, X, Xdot, F):
        """:meth:`measure` over a whole trial (from sample 0, on a fresh state).

        Parameters
        ----------
        X, Xdot, F : array_like, shape (N, n)

        Returns
        -------
        (X_m, Xdot_m, F_m) : ndarrays, shape (N, n)
        """
        X, Xdot, F = (np.asarray(a, dtype=float) for a in (X, Xdot, F))
        saved = self.get_state()
        self.reset()
        out = [np.empty_like(X), np.empty_like(Xdot), np.empty_like(F)]
        try:
            for j in range(X.shape[0]):
                xm, vm, fm = self.measure(j, X[j].tolist(), Xdot[j].tolist(), F[j].tolist())
                out[0][j], out[1][j], out[2][j] = xm, vm, fm
        finally:
            self.set_state(saved)
        return tuple(out)


__all__ = ["SensorModel"]
