"""The one interface between a discretised clamped rod and the path follower.

Both the 3D finite-element rod (solver/hyperelastic.py) and the Kirchhoff rod
(kirchhoff/rod.py) are a ``ClampedModel``: a vector of dofs x, a stored energy E(x)
with its gradient and Hessian, and a set of clamped dofs whose values the two
mandrels prescribe as functions of the loading state (n, z) of docs/outputs.md.
The path follower (solver/path.py) only ever talks to this interface.

Units: x in mm (and rad for rotational dofs), E in N·mm, gradient in N (N·mm for
rotational dofs), Hessian in N/mm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp

# Chirality is computed by mesh/rodgeometry.py (the lowest stage that needs it) and
# re-exported here as part of the model interface.
from mesh.rodgeometry import Chirality


@dataclass(frozen=True)
class Loads:
    """Axial loads of docs/outputs.md, from the consistent reactions at the clamps.

    torque, tension: what the top mandrel exerts on the rod (N·mm about +z, N along +z).
    torque_bottom, tension_bottom: the same for the bottom mandrel (≈ −torque, −tension).
    """

    torque: float
    tension: float
    torque_bottom: float
    tension_bottom: float


@runtime_checkable
class ClampedModel(Protocol):
    """A discretised elastic rod held by two clamps driven by (n, z).

    n_dofs    total number of dofs.
    clamped   int array of the dofs whose values the clamps prescribe (both ends).
    """

    n_dofs: int
    clamped: np.ndarray

    def natural_state(self) -> np.ndarray:
        """The dof vector of the stress-free natural helix, at (n0, z0). E = 0 there."""
        ...

    def clamp_values(self, n: float, z: float) -> np.ndarray:
        """Values of x[clamped] at winding n (turns) and height z (mm): the exact rigid
        motions of docs/outputs.md (bottom fixed; top turned by 2π(n − n0), lifted z − z0)."""
        ...

    def energy(self, x: np.ndarray) -> float:
        """Stored energy, N·mm; ``math.inf`` where x is inadmissible (an inverted element)."""
        ...

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """dE/dx, shape (n_dofs,)."""
        ...

    def hessian(self, x: np.ndarray) -> sp.csr_matrix:
        """d²E/dx², symmetric, shape (n_dofs, n_dofs), with a fixed sparsity pattern."""
        ...

    def loads(self, x: np.ndarray, gradient: np.ndarray) -> Loads:
        """Axial torque and tension at both mandrels from the reactions gradient[clamped]."""
        ...

    def chirality(self, x: np.ndarray) -> Chirality:
        """Local handedness along the rod in state x (used to classify snaps)."""
        ...


# Optional: a model may also define a chart in which the path follower's predictor
# extrapolates (solver/predictor.py, _predict), three methods on dof vectors:
#   chart_increment(x, dx) -> dq      linearised chart increment of dx at x
#   chart_difference(xa, xb) -> dq    chart coordinates of xb minus those of xa
#   chart_move(x, dq) -> x'           x moved by dq in the chart (inverse of the above)
# The FE rod uses cylindrical coordinates about the helix axis (solver/chart.py).
#
# Optional too: diagnose(x) -> str, a sentence on why a state is a dead end for the
# solvers ('' if nothing is known); the path follower adds it to the message of a snap
# that found no stable state (solver/snaps.py, snap_failure).
#
# Optional too: retract(x, dx) -> x', the state the nonlinear solvers (solver/nonlinear.py)
# move to for a step dx (zero at the clamps); to first order x + dx, which is what they
# use without it. The FE rod turns each cross-section rigidly by its fitted rotation.


def free_dofs(model: ClampedModel) -> np.ndarray:
    """The dofs that the clamps leave free, sorted."""
    mask = np.ones(model.n_dofs, dtype=bool)
    mask[model.clamped] = False
    return np.flatnonzero(mask)
