"""The design of candidates and the quadratic response surfaces of the moments over it."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _ccd(k: int) -> np.ndarray:
    """Face-centred central composite design on ``[-1, 1]^k``: the centre, the ``2k`` face
    centres and the ``2^k`` corners (15 points for ``k = 3``), enough for a full quadratic."""
    pts = [np.zeros(k)]
    for i in range(k):
        for sgn in (-1.0, 1.0):
            e = np.zeros(k)
            e[i] = sgn
            pts.append(e)
    grid = np.array(np.meshgrid(*[[-1.0, 1.0]] * k, indexing="ij")).reshape(k, -1).T
    return np.vstack([np.array(pts), grid])


def _quad(x, centre, width) -> np.ndarray:
    """Quadratic design matrix (1, z, z_i z_j) of points ``x`` scaled to the design box."""
    z = (np.atleast_2d(x) - centre) / width
    cols = [np.ones(len(z))] + [z[:, i] for i in range(z.shape[1])]
    cols += [z[:, i] * z[:, j] for i in range(z.shape[1]) for j in range(i, z.shape[1])]
    return np.column_stack(cols)


def _design_arrays(sims, conds) -> tuple[np.ndarray, np.ndarray]:
    """Times and collision counts ``(points, conditions, participants)`` of the design."""
    t = np.array([[f.time_s[f.condition == c] for c in conds] for f in sims])
    k = np.array([[f.collisions[f.condition == c] for c in conds] for f in sims])
    return t, k


def _point_stats(arrays, index=None) -> np.ndarray:
    """Per design point and condition: mean time, SD of times (ddof 1), total collisions
    and the number of trials; ``index`` resamples the participants (the same ones at every
    point: common random numbers)."""
    t, k = arrays
    if index is not None:
        t, k = t[:, :, index], k[:, :, index]
    m = np.full(t.shape[:2], float(t.shape[2]))
    return np.stack([t.mean(axis=2), t.std(axis=2, ddof=1), k.sum(axis=2), m], axis=2)


def _features(z, centre, width) -> tuple[np.ndarray, np.ndarray]:
    """The quadratic features of one point (as :func:`_quad`) and their Jacobian ``(10, k)``."""
    u = (np.asarray(z, float) - centre) / width
    k = u.size
    f = [1.0, *u]
    jac = [np.zeros(k)] + [np.eye(k)[i] / width for i in range(k)]
    for i in range(k):
        for j in range(i, k):
            f.append(u[i] * u[j])
            d = np.zeros(k)
            d[i] += u[j] / width[i]
            d[j] += u[i] / width[j]
            jac.append(d)
    return np.array(f), np.array(jac)


@dataclass(frozen=True)
class _Surface:
    """Quadratic response surfaces of the moments over a design box (fitting scale).

    Mean time: least squares on the points' mean times. SD of times: on their logarithm.
    Collision rate: weighted least squares on the empirical log rate
    ``log((C + 1/2) / m)`` of the points' total counts ``C`` over ``m`` trials, weights
    ``C + 1/2`` (the inverse of its delta-method variance; the half keeps a point without
    contacts finite): a smoothed collision moment, so that the solve sees a smooth function
    where the simulated count is a step function of the parameters.
    """

    centre: np.ndarray
    width: np.ndarray
    coef: np.ndarray  # (10, 3 * conditions): mean, log sd, log rate per condition
    logged: np.ndarray  # which outputs are exponentiated

    @classmethod
    def fit(cls, z, stats, centre, width):
        x = _quad(z, centre, width)
        cols = []
        for ci in range(stats.shape[1]):
            mean, sd, cnt, m = (stats[:, ci, j] for j in range(4))
            cols.append(np.linalg.lstsq(x, mean, rcond=None)[0])
            cols.append(np.linalg.lstsq(x, np.log(np.maximum(sd, 1e-3)), rcond=None)[0])
            w = np.sqrt(cnt + 0.5)
            cols.append(np.linalg.lstsq(x * w[:, None], np.log((cnt + 0.5) / m) * w,
                                        rcond=None)[0])
        logged = np.tile([False, True, True], stats.shape[1])
        return cls(np.asarray(centre, float), np.asarray(width, float),
                   np.column_stack(cols), logged)

    def predict(self, z) -> np.ndarray:
        f, _ = _features(z, self.centre, self.width)
        y = f @ self.coef
        y[self.logged] = np.exp(np.minimum(y[self.logged], 50.0))
        return y

    def jacobian(self, z) -> np.ndarray:
        """Derivatives of the predicted moments with respect to the parameters at ``z``."""
        f, df = _features(z, self.centre, self.width)
        y = f @ self.coef
        j = self.coef.T @ df
        j[self.logged] *= np.exp(np.minimum(y[self.logged], 50.0))[:, None]
        return j

    def solve(self, target, scale, z0, lo, hi):
        """The parameters whose predicted moments are nearest ``target`` (in ``scale`` units),
        within ``[lo, hi]`` (bounded least squares with the surfaces' exact Jacobian)."""
        from scipy.optimize import least_squares

        z0 = np.clip(z0, lo + 1e-12, hi - 1e-12)
        return least_squares(lambda z: (self.predict(z) - target) / scale, z0,
                             jac=lambda z: self.jacobian(z) / scale[:, None], bounds=(lo, hi),
                             method="trf", xtol=1e-9, ftol=1e-10, gtol=1e-10).x


def _linear_se(surf: _Surface, z, scale) -> np.ndarray:
    """Linearised standard errors of the parameters at ``z`` (fitting scale) from the
    surfaces' Jacobian, the moments' standard errors ``scale`` as unit; inf where the
    moments do not determine a parameter."""
    js = surf.jacobian(z) / scale[:, None]
    info = js.T @ js
    if not np.all(np.isfinite(info)) or np.linalg.matrix_rank(info) < info.shape[0]:
        return np.full(info.shape[0], np.inf)
    return np.sqrt(np.clip(np.diag(np.linalg.inv(info)), 0.0, np.inf))
