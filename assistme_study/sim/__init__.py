"""Simulated participants driving a circuit under NA, RB and ASC (issue 13).

- :mod:`.circuit` -- circuit files (TOML/JSON): arena, obstacles, route; shipped ``study``
  and ``corridor``;
- :mod:`.pool` -- participant pools: driver kinds and trait distributions; shipped
  ``experienced`` and ``impaired``;
- :mod:`.geometry` -- the chair's footprint and sensor mounting, rays cast against
  rectangles, footprints overlapping them;
- :mod:`.engine` -- the vectorised runner: unicycle chair with the model's speed response,
  ray-cast ultrasonic sensors through the sensor models, the driver, the controllers as on
  the chair, contacts;
- :mod:`.contacts` -- what each contact was (which part met what, sensed or not);
- :mod:`.controllers` -- the controller sets ``paper`` (the authors' node) and ``toolkit``;
- :mod:`.study` -- :func:`simulate_study` and its :class:`SimulationResult`;
- :mod:`.calibrate` -- fitting a pool to a real study (simulated moments on response
  surfaces), pool files, pools drawn from a calibration's uncertainty.
"""

from .circuit import SHIPPED_CIRCUITS, Circuit, load_circuit
from .controllers import default_controllers
from .geometry import Chair
from .pool import SHIPPED_POOLS, TRAITS, Pool, load_pool
from .study import CONDITIONS, SimulationResult, simulate_study

__all__ = [
    "CONDITIONS",
    "SHIPPED_CIRCUITS",
    "SHIPPED_POOLS",
    "TRAITS",
    "Chair",
    "Circuit",
    "Pool",
    "SimulationResult",
    "default_controllers",
    "load_circuit",
    "load_pool",
    "simulate_study",
]
