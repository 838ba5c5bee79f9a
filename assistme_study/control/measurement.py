r"""What the chair measures and how late its commands arrive: sensor and timing models.

The controllers (:mod:`.controllers`) consume measurements, not the true state. These models
turn a true state into what the chair's sensors would report, for any simulation that runs
the controllers as on the chair (the 1-D closed loop, the circuit simulator). Every model is
vectorised over arrays and draws from a ``numpy.random.Generator`` given by the caller, so
that the caller owns the seeding.

Defaults, and why they are plausible:

- **Wheel-encoder speed** (:class:`SpeedSensor`): the speed is the count difference of the
  drive-wheel encoders over one control period. A 1024-line quadrature encoder on a
  0.1651 m wheel gives 4096 counts per 1.037 m, so at 10 Hz one count is
  :math:`2\pi r / 4096 \cdot 10 \approx 2.5` mm/s: the quantisation step. Wheel slip,
  castor shimmy and the count jitter add noise, taken Gaussian with 5 mm/s standard
  deviation.
- **Ultrasonic range** (:class:`RangeSensor`): valid readings lie in
  ``[range_min, range_max]`` = [0.040, 2.838] m (:class:`~assistme_study.solver.params.
  WheelchairParams`); noise 1 cm standard deviation, reported to 1 mm; 2 % of the samples
  are lost (no new message: ``NaN``) and 1 % are invalid echoes (reported as 0, which is
  below ``range_min`` and so rejected by the controller's last-valid hold). A target beyond
  ``range_max`` gives no echo and is reported as 0 as well.
- **Timing** (:class:`ControlTiming`): the controller runs at 10 Hz; its command reaches the
  power module 0.1 s later (joystick bus and the single-board computer's scheduling).

``SpeedSensor.ideal()``, ``RangeSensor.ideal()`` and ``ControlTiming(latency_s=0)`` give
perfect sensing, for comparison with the model's own idealisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..solver.params import WheelchairParams

__all__ = ["SpeedSensor", "RangeSensor", "ControlTiming", "quantise", "MAX_RATE_HZ",
           "MAX_LATENCY_S"]

_P = WheelchairParams()
#: Largest control rate accepted (Hz): beyond any wheelchair controller, and a simulation
#: step below a millisecond only costs memory.
MAX_RATE_HZ = 1000.0
#: Largest command latency accepted (s): a chair whose commands arrive later is not driven.
MAX_LATENCY_S = 10.0


def _nonneg(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
            or value < 0:
        raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _probability(name: str, value) -> float:
    v = _nonneg(name, value)
    if v >= 1:
        raise ParameterError(f"{name} must be in [0, 1), got {value!r}")
    return v


def quantise(values, step: float) -> np.ndarray:
    """Round to the nearest multiple of ``step`` (``step = 0``: unchanged).

    Examples
    --------
    >>> quantise([0.0012, -0.0037, 0.01], 0.0025).tolist()
    [0.0, -0.0025, 0.01]
    """
    v = np.asarray(values, dtype=float)
    if step == 0:
        return v.copy()
    return np.round(v / step) * step


@dataclass(frozen=True)
class SpeedSensor:
    """Measured speed = quantise(v + N(0, noise_sd²), resolution), in m/s.

    Parameters
    ----------
    noise_sd : float
        Standard deviation of the additive Gaussian noise (m/s), >= 0.
    resolution : float
        Quantisation step (m/s), >= 0; 0 = continuous.
    bound_sd : float
        The noise is taken to stay within ``bound_sd * noise_sd`` (default 4): the bound the
        certificate (:func:`~assistme_study.control.certificate.certify`) allows for, see
        :attr:`error_bound`.
    truncate : bool
        Clip the simulated noise at that bound (a sensor that never exceeds it); default False
        (Gaussian tails, exceeding 4 sd with probability 6.3e-5 per sample).
    """

    noise_sd: float = 0.005
    resolution: float = 2 * math.pi * _P.r / 4096 * 10.0
    bound_sd: float = 4.0
    truncate: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "noise_sd", _nonneg("noise_sd", self.noise_sd))
        object.__setattr__(self, "resolution", _nonneg("resolution", self.resolution))
        object.__setattr__(self, "bound_sd", _nonneg("bound_sd", self.bound_sd))
        if not isinstance(self.truncate, bool):
            raise ParameterError(f"truncate must be True or False, got {self.truncate!r}")

    @property
    def error_bound(self) -> float:
        """Largest measurement error (m/s) the certificate allows for:
        ``resolution / 2 + bound_sd * noise_sd``.

        Examples
        --------
        >>> SpeedSensor(noise_sd=0.005, resolution=0.002).error_bound
        0.021
        """
        return 0.5 * self.resolution + self.bound_sd * self.noise_sd

    @property
    def tolerance(self) -> float:
        """Decision tolerance (m/s) for the control law: ``resolution / 2 + 2 * noise_sd``.

        Half a quantisation step (the largest rounding error) plus two noise standard
        deviations (about 98 % one-sided coverage); the value for
        :attr:`~assistme_study.control.controllers.LimiterParams.speed_tol`.

        Examples
        --------
        >>> SpeedSensor(noise_sd=0.0, resolution=0.002).tolerance
        0.001
        """
        return 0.5 * self.resolution + 2.0 * self.noise_sd

    @classmethod
    def ideal(cls) -> SpeedSensor:
        """No noise, no quantisation."""
        return cls(noise_sd=0.0, resolution=0.0)

    @classmethod
    def from_encoder(cls, counts_per_rev: float, rate_hz: float, *,
                     wheel_radius: float = _P.r, noise_sd: float = 0.005) -> SpeedSensor:
        """The quantisation of a count-difference estimate: one count per control period."""
        if not (counts_per_rev > 0 and rate_hz > 0 and wheel_radius > 0):
            raise ParameterError("counts_per_rev, rate_hz and wheel_radius must be > 0")
        return cls(noise_sd=noise_sd, resolution=2 * math.pi * wheel_radius / counts_per_rev
                   * rate_hz)

    def measure(self, v, rng: np.random.Generator) -> np.ndarray:
        """Measured speeds for true speeds ``v`` (any shape)."""
        v = np.asarray(v, dtype=float)
        if self.noise_sd > 0:
            z = rng.normal(0.0, self.noise_sd, size=v.shape)
            if self.truncate:
                z = np.clip(z, -self.bound_sd * self.noise_sd, self.bound_sd * self.noise_sd)
            v = v + z
        return quantise(v, self.resolution)


@dataclass(frozen=True)
class RangeSensor:
    """An ultrasonic range reading of a true distance, with noise, losses and bad echoes.

    Parameters
    ----------
    noise_sd : float
        Standard deviation of the Gaussian range noise (m).
    resolution : float
        Reported resolution (m); 0 = continuous.
    dropout : float
        Probability that a sample is lost (reported as ``NaN``: no new reading).
    invalid : float
        Probability that a sample is a bad echo (reported as 0.0, outside the valid range).
    r_min, r_max : float
        Valid range (m). A true distance beyond ``r_max`` gives no echo (0.0); one below
        ``r_min`` is reported as measured (and rejected by the controller as invalid).
    bound_sd, truncate : float, bool
        As for :class:`SpeedSensor`: the noise bound (in standard deviations) the certificate
        allows for, and whether the simulated noise is clipped at it.
    max_loss_run : int or None
        Longest run of lost samples (dropouts and bad echoes) of one sensor; None (default):
        independent losses, runs of any length. The chair loop
        (:func:`~assistme_study.control.closedloop.simulate_chair`) enforces it by giving a
        fresh reading after that many losses; the certificate uses it as the hold length.
    """

    noise_sd: float = 0.01
    resolution: float = 0.001
    dropout: float = 0.02
    invalid: float = 0.01
    r_min: float = _P.range_min
    r_max: float = _P.range_max
    bound_sd: float = 4.0
    truncate: bool = False
    max_loss_run: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "bound_sd", _nonneg("bound_sd", self.bound_sd))
        if not isinstance(self.truncate, bool):
            raise ParameterError(f"truncate must be True or False, got {self.truncate!r}")
        if self.max_loss_run is not None:
            m = self.max_loss_run
            if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 0:
                raise ParameterError(f"max_loss_run must be None or an integer >= 0, got {m!r}")
            object.__setattr__(self, "max_loss_run", int(m))
        for name in ("noise_sd", "resolution", "r_min", "r_max"):
            object.__setattr__(self, name, _nonneg(name, getattr(self, name)))
        for name in ("dropout", "invalid"):
            object.__setattr__(self, name, _probability(name, getattr(self, name)))
        if self.dropout + self.invalid >= 1:
            raise ParameterError("dropout + invalid must be < 1")
        if self.r_min >= self.r_max:
            raise ParameterError(f"need r_min < r_max, got {self.r_min!r}, {self.r_max!r}")

    @classmethod
    def ideal(cls) -> RangeSensor:
        """Exact readings, never lost (still limited to the valid range)."""
        return cls(noise_sd=0.0, resolution=0.0, dropout=0.0, invalid=0.0)

    @property
    def error_bound(self) -> float:
        """Largest error (m) of a valid reading the certificate allows for:
        ``resolution / 2 + bound_sd * noise_sd``."""
        return 0.5 * self.resolution + self.bound_sd * self.noise_sd

    def measure(self, distance, rng: np.random.Generator) -> np.ndarray:
        """Readings for true distances ``distance`` (any shape; ``inf`` = nothing in view)."""
        r, lost = self.measure_parts(distance, rng)
        return np.where(lost == 1, 0.0, np.where(lost == 2, np.nan, r))

    def measure_parts(self, distance, rng: np.random.Generator):
        """``(reading, lost)``: the reading before any loss and the loss code per sample
        (0 none, 1 bad echo, 2 dropout); :meth:`measure` combines them (same draws)."""
        d = np.asarray(distance, dtype=float)
        if self.noise_sd > 0:
            z = rng.normal(0.0, self.noise_sd, size=d.shape)
            if self.truncate:
                z = np.clip(z, -self.bound_sd * self.noise_sd, self.bound_sd * self.noise_sd)
            r = d + z
        else:
            r = d.copy()
        r = quantise(np.where(np.isfinite(r), r, 0.0), self.resolution)
        r = np.where(np.isfinite(d) & (d <= self.r_max), np.maximum(r, 0.0), 0.0)
        lost = np.zeros(d.shape, dtype=np.int8)
        if self.dropout > 0 or self.invalid > 0:
            u = rng.random(size=d.shape)
            lost = np.where(u < self.invalid, 1,
                            np.where(u < self.invalid + self.dropout, 2, 0)).astype(np.int8)
        return r, lost


@dataclass(frozen=True)
class ControlTiming:
    """The controller's rate and the latency of its commands.

    Parameters
    ----------
    rate_hz : float
        Control rate (Hz), > 0; the simulation step is ``1 / rate_hz``.
    latency_s : float
        Delay (s) between the measurement a command is computed from and the moment the power
        module applies it, >= 0; simulated as a whole number of control periods
        (:attr:`latency_steps`, rounded).
    """

    rate_hz: float = 10.0
    latency_s: float = 0.1

    def __post_init__(self) -> None:
        rate = _nonneg("rate_hz", self.rate_hz)
        if not 0 < rate <= MAX_RATE_HZ:
            raise ParameterError(f"rate_hz must be in (0, {MAX_RATE_HZ:g}] Hz, got "
                                 f"{self.rate_hz!r}")
        object.__setattr__(self, "rate_hz", rate)
        latency = _nonneg("latency_s", self.latency_s)
        if latency > MAX_LATENCY_S:
            raise ParameterError(f"latency_s must be in [0, {MAX_LATENCY_S:g}] s, got "
                                 f"{self.latency_s!r}")
        object.__setattr__(self, "latency_s", latency)

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return 1.0 / self.rate_hz

    @property
    def latency_steps(self) -> int:
        """Latency in whole control periods."""
        return int(round(self.latency_s * self.rate_hz))

    def plant(self, params: WheelchairParams | None = None) -> WheelchairParams:
        """The wheelchair's parameters at this control period: σ1, σ2 re-derived for
        ``dt = 1 / rate_hz`` from the same physical parameters (one derivation, the solver's).

        Examples
        --------
        >>> p = ControlTiming(rate_hz=2.0).plant()
        >>> round(p.sigma1, 6), round(p.sigma2, 6)
        (0.543546, 0.43556)
        """
        from dataclasses import replace

        return replace(params or WheelchairParams(), dt=self.dt)
