"""Second-order forward-mode differentiation of small vectorised functions (jets).

A :class:`Jet` carries, for a batch of independent evaluations (one per rod stencil), the
value of a scalar quantity, its gradient and (optionally) its Hessian with respect to the
m inputs of its stencil that it depends on:

    idx  tuple of m input numbers (sorted): the inputs it depends on
    v    shape (N,)        value
    g    shape (N, m)      gradient with respect to those inputs
    h    shape (N, m, m)   Hessian, or None when only first derivatives are wanted

Tracking the dependence (``idx``) matters for speed: most intermediate quantities of a rod
stencil (a tangent, its frame, a cosine of one angle) depend on 1 to 3 of its 8 inputs, so
their Hessians are 1×1 to 3×3 blocks instead of 8×8.

The rod energies in :mod:`kirchhoff.rod` are written once, with the operators and the
functions of this module, and evaluated on plain arrays (energy), on first-order jets
(gradient) or on second-order jets (gradient and Hessian). So the three are consistent by
construction, exact to rounding, and there is no hand-derived Hessian to get wrong.
Every operation is vectorised over the N stencils; nothing loops over elements.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Jet", "seed", "sqrt", "sin", "cos", "atan2"]


def _outer(a, b):
    return a[..., :, None] * b[..., None, :]


# The stencils' dependence patterns are few and fixed, while the operations on them run
# hundreds of thousands of times per path (330 k products on the 3-coil rod): the unions
# of index sets and the positions of one set in another are computed once per pair.
_UNIONS: dict[tuple, tuple] = {}
_POSITIONS: dict[tuple, np.ndarray] = {}


def _union(a: tuple, b: tuple) -> tuple:
    key = (a, b)
    idx = _UNIONS.get(key)
    if idx is None:
        idx = _UNIONS[key] = tuple(sorted(set(a) | set(b)))
    return idx


def _positions(inner: tuple, outer: tuple) -> np.ndarray:
    key = (inner, outer)
    pos = _POSITIONS.get(key)
    if pos is None:
        pos = _POSITIONS[key] = np.searchsorted(outer, inner)
    return pos


def _common(a, b):
    """a and b embedded over the union of their inputs."""
    if a.idx == b.idx:
        return a, b
    idx = _union(a.idx, b.idx)
    return a.embed(idx), b.embed(idx)


class Jet:
    """Value, gradient and Hessian of one scalar per stencil (see the module docstring)."""

    __slots__ = ("v", "g", "h", "idx")
    __array_ufunc__ = None  # make ndarray ∘ Jet fall back to Jet's reflected operators

    def __init__(self, v, g, h=None, idx=None):
        self.v = v
        self.g = g
        self.h = h
        self.idx = tuple(range(g.shape[-1])) if idx is None else idx

    # -- helpers
    def _lift(self, other):
        """``other`` as a Jet with zero derivatives (scalars and (N,) arrays)."""
        if isinstance(other, Jet):
            return other
        v = np.broadcast_to(np.asarray(other, dtype=float), self.v.shape)
        return Jet(v, np.zeros_like(self.g), None if self.h is None else np.zeros_like(self.h),
                   self.idx)

    def embed(self, idx):
        """The same jet with derivatives over the inputs ``idx`` (a superset of self.idx)."""
        if idx == self.idx:
            return self
        pos = _positions(self.idx, idx)
        n, m = self.v.shape[0], len(idx)
        g = np.zeros((n, m))
        g[:, pos] = self.g
        h = None
        if self.h is not None:
            h = np.zeros((n, m, m))
            h[:, pos[:, None], pos[None, :]] = self.h
        return Jet(self.v, g, h, idx)

    def full(self, k):
        """(g, h) over all k inputs of the stencil."""
        j = self.embed(tuple(range(k)))
        return j.g, j.h


    def _unary(self, f0, f1, f2):
        """f(self) from the value f0 and the first and second derivatives f1, f2 of f."""
        g = f1[..., None] * self.g
        h = None
        if self.h is not None:
            h = f1[..., None, None] * self.h + f2[..., None, None] * _outer(self.g, self.g)
        return Jet(f0, g, h, self.idx)

    # -- arithmetic
    def __add__(self, other):
        if not isinstance(other, Jet):
            return Jet(self.v + other, self.g, self.h, self.idx)
        a, b = _common(self, other)
        h = None if a.h is None else a.h + b.h
        return Jet(a.v + b.v, a.g + b.g, h, a.idx)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.v, -self.g, None if self.h is None else -self.h, self.idx)

    def __sub__(self, other):
        return self + (-other)

    def __rsub__(self, other):
        return (-self) + other

    def __mul__(self, other):
        if not isinstance(other, Jet):
            c = np.asarray(other, dtype=float)
            h = None if self.h is None else self.h * c[..., None, None]
            return Jet(self.v * c, self.g * c[..., None], h, self.idx)
        a, b = _common(self, other)
        v = a.v * b.v
        g = a.g * b.v[..., None] + b.g * a.v[..., None]
        h = None
        if a.h is not None:
            cross = _outer(a.g, b.g)
            h = (a.h * b.v[..., None, None] + b.h * a.v[..., None, None]
                 + cross + np.swapaxes(cross, -1, -2))
        return Jet(v, g, h, a.idx)

    __rmul__ = __mul__

    def reciprocal(self):
        inv = 1.0 / self.v
        return self._unary(inv, -inv * inv, 2.0 * inv * inv * inv)

    def __truediv__(self, other):
        if not isinstance(other, Jet):
            return self * (1.0 / np.asarray(other, dtype=float))
        return self * other.reciprocal()

    def __rtruediv__(self, other):
        return self.reciprocal() * other


def seed(q: np.ndarray, order: int = 2) -> list[Jet]:
    """Independent variables: q (N, k) → k jets with unit gradients (order 1 or 2)."""
    n, k = q.shape
    ones = np.ones((n, 1))
    out = []
    for j in range(k):
        h = np.zeros((n, 1, 1)) if order == 2 else None
        out.append(Jet(q[:, j], ones, h, (j,)))
    return out


def sqrt(x):
    if not isinstance(x, Jet):
        return np.sqrt(x)
    r = np.sqrt(x.v)
    return x._unary(r, 0.5 / r, -0.25 / (r * x.v))


def sin(x):
    if not isinstance(x, Jet):
        return np.sin(x)
    s = np.sin(x.v)
    return x._unary(s, np.cos(x.v), -s)


def cos(x):
    if not isinstance(x, Jet):
        return np.cos(x)
    c = np.cos(x.v)
    return x._unary(c, -np.sin(x.v), -c)


def atan2(y, x):
    """atan2(y, x) with its derivatives; y and x may be jets or arrays."""
    if not isinstance(y, Jet) and not isinstance(x, Jet):
        return np.arctan2(y, x)
    y = y if isinstance(y, Jet) else x._lift(y)
    x = x if isinstance(x, Jet) else y._lift(x)
    y, x = _common(y, x)
    r2 = x.v * x.v + y.v * y.v
    fy, fx = x.v / r2, -y.v / r2
    g = fy[..., None] * y.g + fx[..., None] * x.g
    h = None
    if y.h is not None:
        r4 = r2 * r2
        fyy, fxx, fxy = -2 * x.v * y.v / r4, 2 * x.v * y.v / r4, (y.v**2 - x.v**2) / r4
        gy, gx = y.g, x.g
        mixed = _outer(gy, gx)
        h = (fy[..., None, None] * y.h + fx[..., None, None] * x.h
             + fyy[..., None, None] * _outer(gy, gy) + fxx[..., None, None] * _outer(gx, gx)
             + fxy[..., None, None] * (mixed + np.swapaxes(mixed, -1, -2)))
    return Jet(np.arctan2(y.v, x.v), g, h, x.idx)
