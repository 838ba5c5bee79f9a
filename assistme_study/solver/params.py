"""Wheelchair parameters of the longitudinal model (spec §1) and the derived σ1, σ2."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..errors import ParameterError

__all__ = ["WheelchairParams", "MPH"]

#: One mile per hour in m/s.
MPH = 0.44704


@dataclass(frozen=True)
class WheelchairParams:
    """Physical parameters of the instrumented wheelchair (SI units).

    The defaults are the parameters its authors published with their MATLAB/ROS
    implementation ("the paper's setting"). ``sigma1`` and ``sigma2`` of the paper's
    eq. (2) are derived from the wheel–body dynamics, never typed in.

    Parameters
    ----------
    g : float
        Gravity (m/s²).
    m_w : float
        Mass of one drive wheel (kg).
    r : float
        Drive-wheel radius (m); 13 in / 2.
    l_w : float
        Distance between the drive wheels (m).
    m_b : float
        Body + driver mass (kg).
    r_G, eta_G : float
        Gearbox ratio and efficiency.
    J_g, B_g : float
        Gear inertia (kg·m²) and damping (N·m·s/rad).
    J_a, B_a : float
        Motor inertia (kg·m²) and damping (N·m·s/rad).
    k_p : float
        Low-level proportional gain.
    dt : float
        Sampling time Δt (s).
    v_max, v_min : float
        Profile's maximum forward / backward speed (m/s); 1.2 mph and −0.8 mph.
    range_max, range_min : float
        Ultrasonic range limits (m).
    bumper_lo : float
        Position of the rear "damper wall" (m).
    bumper_margin : float
        Distance of the front damper wall beyond ``range_max`` (m).
    du : float
        Control and driver-demand grid step Δu = Δw at refinement 1 (m/s).

    Notes
    -----
    .. math::

        a = (m_w + m_b/4 + I_{zz}/l_w^2) r^2 + I_w + \\eta_G J_m r_G^2,\\quad
        b = (m_b/4) r^2 - I_{zz} (r/l_w)^2,

        c = \\eta_G B_m r_G^2,\\quad e = \\eta_G r_G,\\quad \\xi_0 = b^2 - a^2,

        \\sigma_1 = 1 + \\Delta t(\\xi_1 + \\xi_2 - k_p(\\xi_4 + \\xi_5)),\\quad
        \\sigma_2 = \\Delta t\\, k_p (\\xi_4 + \\xi_5).

    Examples
    --------
    >>> p = WheelchairParams()
    >>> round(p.sigma1, 6), round(p.sigma2, 6)
    (0.543546, 0.43556)
    """

    g: float = 9.81
    m_w: float = 2.6
    r: float = 13 * 0.0254 / 2
    l_w: float = 0.55
    m_b: float = 200.0
    r_G: float = 26.0
    eta_G: float = 0.97
    J_g: float = 1.3e-5
    B_g: float = 7.383476741376615e-05
    J_a: float = 8.31e-5
    B_a: float = 1.106646108604682e-04
    k_p: float = 0.1
    dt: float = 0.5
    v_max: float = 1.2 * MPH
    v_min: float = -0.8 * MPH
    range_max: float = 2.838
    range_min: float = 0.040
    bumper_lo: float = -0.001
    bumper_margin: float = 0.1
    du: float = 0.15

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ParameterError(f"{f.name} must be a finite number, got {value!r}")
        positive = ("m_w", "r", "l_w", "m_b", "r_G", "eta_G", "k_p", "dt", "v_max", "du")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.v_min >= 0:
            raise ParameterError(f"v_min must be < 0, got {self.v_min!r}")
        if self.range_max + self.bumper_margin <= self.bumper_lo:
            raise ParameterError("range_max + bumper_margin must exceed bumper_lo")

    # -- derived quantities -------------------------------------------------------------
    @property
    def I_w(self) -> float:
        """Wheel inertia ½ m_w r² (kg·m²)."""
        return 0.5 * self.m_w * self.r**2

    @property
    def I_zz(self) -> float:
        """Body yaw inertia m_b/12 · (0.45² + 0.25²) (kg·m²)."""
        return self.m_b / 12 * (0.45**2 + 0.25**2)

    @property
    def J_m(self) -> float:
        """Motor + gear inertia (kg·m²)."""
        return self.J_a + self.J_g

    @property
    def B_m(self) -> float:
        """Motor + gear damping (N·m·s/rad)."""
        return self.B_a + self.B_g

    @property
    def omega_max(self) -> float:
        """Profile's maximum turn rate 2·(0.8 mph)/l_w (rad/s)."""
        return 2 * 0.8 * MPH / self.l_w

    def _xi(self) -> tuple[float, float, float, float]:
        a = (self.m_w + self.m_b / 4 + self.I_zz / self.l_w**2) * self.r**2 + self.I_w
        a += self.eta_G * self.J_m * self.r_G**2
        b = (self.m_b / 4) * self.r**2 - self.I_zz * (self.r / self.l_w) ** 2
        c = self.eta_G * self.B_m * self.r_G**2
        e = self.eta_G * self.r_G
        xi0 = b**2 - a**2
        return a * c / xi0, -b * c / xi0, -a * e / xi0, b * e / xi0

    @property
    def sigma1(self) -> float:
        """σ1 = 1 + Δt·(ξ1 + ξ2 − k_p·(ξ4 + ξ5)) (≈ 0.543546 at the paper's setting)."""
        xi1, xi2, xi4, xi5 = self._xi()
        return 1 + self.dt * (xi1 + xi2 - self.k_p * (xi4 + xi5))

    @property
    def sigma2(self) -> float:
        """σ2 = Δt·k_p·(ξ4 + ξ5) (≈ 0.435560 at the paper's setting)."""
        _, _, xi4, xi5 = self._xi()
        return self.dt * self.k_p * (xi4 + xi5)

    @property
    def x_bumper_hi(self) -> float:
        """Front damper wall range_max + bumper_margin (m)."""
        return self.range_max + self.bumper_margin
