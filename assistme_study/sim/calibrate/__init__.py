r"""Calibrating a participant pool to a real study: simulated moments on response surfaces.

:func:`calibrate_pool` fits three parameters of a one-kind pool to the per-participant times
and collisions of a study in the *calibration conditions* (default ``NA``: the unassisted
behaviour), and treats the other conditions as predictions to check.

**Moments** (per calibration condition, over participants): the mean completion time, the
between-participant standard deviation of the time (ddof 1) and the collision rate (mean
collisions per trial).

**Parameters and identifiability** (:data:`PARAMETERS`): the location and the spread of the
preferred speed (``v_pref`` mean and sd of its normal distribution) and the median of the
steering noise -- the trait that drives collisions: on the study circuit the simulated
collision rate rises steeply and monotonically with it (0.17, 0.75, 3.3 per trial at medians
0.04, 0.08, 0.16 rad/s, the shipped pool's other traits, 100 participants each), while the
driver's own slowing barely moves it (0.71 and 0.74 at ``caution`` 0.8 and 3 per second). With
one calibration condition these are three parameters for three moments: the mean time fixes
the speed's location, the spread of times its spread, the collision rate the steering noise
(the rate also depends on the speed, and the times on the collisions' back-offs: the fit is
joint). The other traits stay at the base pool's distributions (``fixed`` in ``pool.toml``):
dwell and turn speed shift the mean time as the speed does, and reaction time and lapses
raise the collision rate as the steering noise does, so times and collision counts cannot
tell them apart from the fitted three -- fitting them too would leave the moments' equations
underdetermined.

**Method.** Simulated method of moments on quadratic response surfaces (*metamodels*). A
face-centred central composite design of 15 candidates around a fixed start
(:data:`_START`; half-widths :data:`_HALF_WIDTH` on the fitting scale: m/s, m/s, log) is simulated
with ``simulated`` participants each, all candidates with the same participants' seeds
(*common random numbers*: only the distributions' location and scale move a participant's
draws), in one vectorised batch. Quadratic surfaces of the moments over the box are fitted by
least squares -- the mean time directly, the SD of times on the log scale, and the collision
moment *smoothed* as an empirical log rate (weighted least squares on
:math:`\log((C + \tfrac12)/m)` of each candidate's total count :math:`C` of :math:`m` trials):
the simulated count is a step function of the parameters (a contact appears or not), the
surface is smooth. :func:`scipy.optimize.least_squares` (``trf``, bounded, the surfaces'
exact Jacobian, residuals in units of the observed moments' standard errors) solves the
surfaces for the observed moments; a solution outside the middle of the box recentres the
box there (at most ``budget`` rounds; the search converges when the solution lies inside
the box, a quarter half-width from each side that is not a parameter bound).

**Correction and uncertainty.** ``bootstrap`` studies of the observed size, simulated on
their own seeds at the search's fit, give the sampling distribution of the moments. Their
mean also shows where the surfaces are off the model's expectation at the observed size --
the design participants' own chance deviation (shared by every candidate under common random
numbers) and the small-sample bias of the SD of a few times -- and that offset corrects the
fit, repeated at the corrected fit (at most :data:`_CORRECTIONS` rounds, the studies' seeds
kept) until the studies' mean moments are the observed ones: the model's expected moments at
the observed size then match the study, the surfaces serving only as the Jacobian (the
remaining gap, if any, is in the notes).
Each bootstrap study's moments, matched again on the corrected surfaces, give a draw of the
parameters (centred on the fit): their 2.5-97.5 % percentiles are the reported intervals,
their covariance (fitting scale: log for the steering noise) is stored for :func:`draw_pool`. When
the fit's linearised standard errors exceed what the search's box spans (a small study pins
little down) the search goes on in a box wide enough for the draws; a draw stopped at the
box's reach counts as reaching the parameter's bound (the interval extends to it; counted in
the notes). A study of four participants pins little down: the intervals say how little.

**Predictions.** Each draw of the parameters drives a simulated study of the observed size in
*every* condition; the 2.5-97.5 % range of its moments is the range a study like the
observed one should fall in. ``calibration.csv`` lists each moment with the observed value
and the study's own 95 % interval, the simulated value at the fit (``simulated``
participants on their own seeds) and that range; for the non-calibration conditions these
are out-of-sample predictions (``role = prediction``).

Why not ABC (pyabc's ABC-SMC, ELFI): the simulator advances all trials of a batch together,
so one study of four participants costs nearly what a batch of hundreds does (about 0.3 s on
two cores); ABC-SMC evaluates one candidate study at a time and needs 10^4-10^5 of them for
three parameters (hours), and a prior for four lab members' traits would be ours, not the
data's. The response surfaces need about 3,000 simulated trials in a few batches, are
deterministic under a seed, and need no new dependency (NumPy's least squares, SciPy's
optimiser).
"""
from ..pool import check_calibration_table
from .fit import calibrate_pool
from .moments import MOMENTS
from .params import PARAMETERS
from .poolfile import draw_pool, pool_toml
from .result import CalibrationResult

__all__ = ["calibrate_pool", "CalibrationResult", "PARAMETERS", "MOMENTS", "pool_toml",
           "draw_pool", "check_calibration_table"]

