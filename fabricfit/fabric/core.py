"""Fabric moments: the Fourier moments of the contact distributions mu_Q and mu_P.

Conventions (da Silveira, Vidalenc & Gay, eq. "fourier"), alpha measured from +x::

    2 pi mu_Q(alpha) = 2 k0  + 4 k1  cos 2a + 4 k2  sin 2a + ...
    2 pi mu_P(alpha) = 2 kb0 + 4 kb1 cos 2a + 4 kb2 sin 2a + 16 kb3 cos 4a + 16 kb4 sin 4a + ...

with mu_Q = k_perp D^2 mu and mu_P = (k_par - k_perp) D^2 mu, integrated over 0 <= alpha < 2 pi.
Hence k0 = 1/2 int mu_Q, k1 = 1/2 int mu_Q cos 2a, kb3 = 1/8 int mu_P cos 4a, and so on.

Contact lists are normalised per unit area with each contact counted **once** (at either of its
two orientations; only even harmonics enter): mu(alpha) = (1/A) sum_c delta(alpha - alpha_c).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..guards import check_positive, check_range, is_concrete, shown

FIELDS = ("k0", "k1", "k2", "kb0", "kb1", "kb2", "kb3", "kb4")

#: The eager check of the named constructors and of ``stiffness``: finite and admissible moments
#: (``fabricfit.fabric.admissible.check_moments``, which registers itself here when the package is
#: imported: the admissible set is defined in terms of Fabric, so this module cannot import it).
CHECKS = []


def validate(fabric: "Fabric", where: str, check: bool = True) -> "Fabric":
    """``fabric`` itself, after the registered eager checks (one-line ValueError) when ``check`` is set and
    every moment is concrete; traced fabrics pass unchecked (they follow the NaN policy)."""
    if check and is_concrete(fabric):
        with jax.ensure_compile_time_eval():  # a concrete fabric captured by a jitted function is still checked
            for c in CHECKS:
                c(fabric, where)
    return fabric


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Fabric:
    """Fourier moments of a 2D contact fabric (a JAX pytree; every field is an array leaf).

    Fields ``k0 k1 k2`` are kappa_0..2 of mu_Q (tangential contact stiffness) and
    ``kb0 .. kb4`` are kappa-bar_0..4 of mu_P (normal minus tangential stiffness).
    Leaves may be scalars or arrays of one common shape (a batch of fabrics).
    The plain constructor does not validate (grids over the inadmissible region are built with it);
    the named constructors refuse NaN or inadmissible moments when called eagerly (``check=False``
    skips that; traced calls keep the NaN policy), through :func:`validate`.

    Attributes
    ----------
    k0, k1, k2 : jax.Array
        kappa_0, kappa_1, kappa_2: the isotropic, cos 2a and sin 2a moments of mu_Q.
    kb0, kb1, kb2 : jax.Array
        kappa-bar_0, kappa-bar_1, kappa-bar_2: the isotropic, cos 2a and sin 2a moments of mu_P.
    kb3, kb4 : jax.Array
        kappa-bar_3, kappa-bar_4: the cos 4a and sin 4a moments of mu_P.
    """

    k0: jax.Array
    k1: jax.Array
    k2: jax.Array
    kb0: jax.Array
    kb1: jax.Array
    kb2: jax.Array
    kb3: jax.Array
    kb4: jax.Array

    # ----------------------------------------------------------------- conversions
    def to_array(self) -> jax.Array:
        """The moments as an array ``[..., 8]`` in the order ``k0 k1 k2 kb0 kb1 kb2 kb3 kb4``."""
        return jnp.stack(jnp.broadcast_arrays(*[jnp.asarray(getattr(self, f)) for f in FIELDS]), axis=-1)

    def host_array(self) -> np.ndarray:
        """:meth:`to_array` of a concrete fabric as a NumPy array (same values and dtype), without running a JAX
        program: for host-side checks and resolution choices, which would otherwise compile a few tiny ones in
        every process."""
        leaves = [getattr(self, f) for f in FIELDS]
        out = np.stack(np.broadcast_arrays(*[np.asarray(v) for v in leaves]), axis=-1)
        return out.astype(jnp.result_type(*leaves), copy=False)

    @classmethod
    def from_array(cls, a) -> "Fabric":
        """Inverse of :meth:`to_array`: ``a[..., 8]`` -> Fabric."""
        a = jnp.asarray(a)
        if a.shape[-1:] != (8,):
            raise ValueError(f"Fabric.from_array needs a trailing axis of length 8, got shape {a.shape}")
        return cls(*[a[..., i] for i in range(8)])

    def to_dict(self) -> dict:
        """{name: float} of the eight moments (one fabric, not a batch: one-line ValueError otherwise)."""
        out = {}
        for k in FIELDS:
            a = np.asarray(getattr(self, k), dtype=float)
            if a.shape != ():
                raise ValueError(f"fabric: {k} must be a scalar (one fabric, not a batch), got shape {a.shape}")
            out[k] = float(a)
        return out

    @classmethod
    def from_dict(cls, d, where: str = "fabric") -> "Fabric":
        """The fabric of a dict with exactly the eight keys, each a finite number (one-line ValueError
        starting with ``where`` otherwise). Not validated for admissibility."""
        if not isinstance(d, Mapping):
            raise ValueError(f"{where}: must be an object with keys {' '.join(FIELDS)}, got {type(d).__name__}")
        missing = [k for k in FIELDS if k not in d]
        if missing:
            raise ValueError(f"{where}: missing {', '.join(missing)} (needs all of {' '.join(FIELDS)})")
        extra = [k for k in d if k not in FIELDS]
        if extra:
            raise ValueError(f"{where}: unknown key {extra[0]!r} (allowed: {' '.join(FIELDS)})")
        vals = {}
        for k in FIELDS:
            v = d[k]
            number = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
            if not number or not math.isfinite(float(v)):
                raise ValueError(f"{where}: {k} must be a finite number, got {shown(v)}")
            vals[k] = float(v)
        return cls(**vals)

    def replace(self, **changes) -> "Fabric":
        """A copy with some moments replaced."""
        return dataclasses.replace(self, **changes)

    def scale(self, c) -> "Fabric":
        """Every moment multiplied by ``c`` (M scales by c; stress responses do not change)."""
        return jax.tree_util.tree_map(lambda v: c * v, self)

    def rotate(self, phi) -> "Fabric":
        """The fabric turned by ``phi`` (radians): mu'(alpha) = mu(alpha - phi).

        Harmonic m turns by m*phi: (k1 + i k2) -> (k1 + i k2) e^{2i phi},
        (kb1 + i kb2) -> (kb1 + i kb2) e^{2i phi}, (kb3 + i kb4) -> (kb3 + i kb4) e^{4i phi};
        k0 and kb0 are invariant.
        """
        c2, s2 = jnp.cos(2 * phi), jnp.sin(2 * phi)
        c4, s4 = jnp.cos(4 * phi), jnp.sin(4 * phi)
        return Fabric(
            k0=self.k0,
            k1=c2 * self.k1 - s2 * self.k2,
            k2=s2 * self.k1 + c2 * self.k2,
            kb0=self.kb0,
            kb1=c2 * self.kb1 - s2 * self.kb2,
            kb2=s2 * self.kb1 + c2 * self.kb2,
            kb3=c4 * self.kb3 - s4 * self.kb4,
            kb4=s4 * self.kb3 + c4 * self.kb4,
        )

    # ---------------------------------------------------------------- constructors
    @classmethod
    def isotropic(cls, kb0=1.0, k0=2.0, *, check: bool = True) -> "Fabric":
        """Isotropic fabric: only k0 and kb0 (defaults: incompressible grains, k0 = 2 kb0)."""
        z = jnp.zeros_like(jnp.asarray(kb0, dtype=float))
        f = cls(jnp.asarray(k0, dtype=float) + z, z, z, jnp.asarray(kb0, dtype=float), z, z, z, z)
        return validate(f, "Fabric.isotropic", check)

    @classmethod
    def with_ratio(cls, r, kb0=1.0, kb1=0.0, kb2=0.0, kb3=0.0, kb4=0.0, *, check: bool = True) -> "Fabric":
        """Uniform contact-stiffness ratio r = k_perp/k_par in [0, 1): k_i = r/(1-r) kb_i (i=0,1,2).

        r = 2/3 (Hertz-Mindlin, incompressible grains) gives k = 2 kb; r -> 0 is low friction.
        """
        check_range("r", r, 0.0, 1.0, closed_high=False)
        xp = np if is_concrete(r, kb0, kb1, kb2, kb3, kb4) else jnp  # concrete: NumPy, no JAX program to compile
        dtype = jnp.result_type(float)
        r = xp.asarray(r, dtype=dtype)
        f = r / (1.0 - r)
        kb = [xp.asarray(v, dtype=dtype) for v in (kb0, kb1, kb2, kb3, kb4)]
        kb = xp.broadcast_arrays(*kb, f)
        f = kb[-1]
        leaves = (f * kb[0], f * kb[1], f * kb[2], *kb[:5])
        if xp is np:
            leaves = jax.device_put(leaves)
        return validate(cls(*leaves), "Fabric.with_ratio", check)

    @classmethod
    def incompressible(cls, kb1=0.0, kb3=0.0, kb0=1.0, kb2=0.0, kb4=0.0, *, check: bool = True) -> "Fabric":
        """Incompressible grains (Hertz-Mindlin with nu = 1/2, r = 2/3): k = 2 kb. Fig. 1's family."""
        f = cls.with_ratio(2.0 / 3.0, kb0=kb0, kb1=kb1, kb2=kb2, kb3=kb3, kb4=kb4, check=False)
        return validate(f, "Fabric.incompressible", check)

    @classmethod
    def from_density(
        cls,
        mu: Callable,
        k_par: Callable | float = 1.0,
        k_perp: Callable | float = 2.0 / 3.0,
        branch: Callable | float = 1.0,
        n: int = 2048,
        *,
        check: bool = True,
    ) -> "Fabric":
        """Moments of a contact density given as functions of alpha, by periodic trapezoid quadrature.

        mu_Q = k_perp D^2 mu, mu_P = (k_par - k_perp) D^2 mu on alpha in [0, 2 pi); each argument is
        a callable of alpha (vectorised) or a constant. Exact (to rounding) for trigonometric
        integrands of degree < n - 4; exponentially accurate for smooth ones.
        """
        if int(n) < 8:
            raise ValueError(f"from_density needs n >= 8 quadrature points, got n={n}")
        a = jnp.arange(int(n)) * (2 * jnp.pi / int(n))
        ev = lambda f: f(a) if callable(f) else jnp.asarray(f, dtype=float) * jnp.ones_like(a)
        m, kp, kt, d = ev(mu), ev(k_par), ev(k_perp), ev(branch)
        w = 2 * jnp.pi / int(n)
        return validate(cls._from_weights(a, w * kt * d**2 * m, w * (kp - kt) * d**2 * m), "Fabric.from_density", check)

    @classmethod
    def from_contacts(cls, angles, k_par, k_perp, lengths, area, *, check: bool = True) -> "Fabric":
        """Moments of a list of contacts, each counted once, per unit area.

        mu_Q(alpha) = (1/A) sum_c k_perp,c |D_c|^2 delta(alpha - alpha_c) and
        mu_P(alpha) = (1/A) sum_c (k_par,c - k_perp,c) |D_c|^2 delta(alpha - alpha_c).
        With this normalisation sigma = (1/A) sum_c f_c (x) D_c reproduces stiffness(fabric) exactly.
        """
        angles = jnp.asarray(angles, dtype=float)
        k_par, k_perp, lengths = (
            jnp.broadcast_to(jnp.asarray(v, dtype=float), angles.shape) for v in (k_par, k_perp, lengths)
        )
        check_positive("area", area)
        w = lengths**2 / area
        return validate(cls._from_weights(angles, k_perp * w, (k_par - k_perp) * w), "Fabric.from_contacts", check)

    @classmethod
    def lattice(cls, angles, weights=None, r=2.0 / 3.0, *, check: bool = True) -> "Fabric":
        """Delta-pair fabric: mu_P = sum_i w_i [delta(a - a_i) + delta(a - a_i - pi)], mu_Q = r/(1-r) mu_P.

        Each pair contributes kb0 = w_i (weights default to 1/n, so kb0 = 1). n = 1 is a columnar
        packing, n = 2 (e.g. the square lattice) lies on the admissible boundary, n = 3 at 60 deg is
        isotropic.
        """
        angles = jnp.atleast_1d(jnp.asarray(angles, dtype=float))
        if weights is None:
            weights = jnp.full(angles.shape, 1.0 / angles.shape[0])
        weights = jnp.broadcast_to(jnp.asarray(weights, dtype=float), angles.shape)
        check_range("r", r, 0.0, 1.0, closed_high=False)
        # a pair is two deltas a pi apart; only even harmonics enter, so it is twice one delta
        wp = 2.0 * weights
        return validate(cls._from_weights(angles, r / (1.0 - r) * wp, wp), "Fabric.lattice", check)

    @classmethod
    def _from_weights(cls, angles, wq, wp) -> "Fabric":
        """Moments of discrete measures sum wq delta(a - a_c) (mu_Q) and sum wp delta(a - a_c) (mu_P)."""
        c2, s2, c4, s4 = jnp.cos(2 * angles), jnp.sin(2 * angles), jnp.cos(4 * angles), jnp.sin(4 * angles)
        sm = lambda v: jnp.sum(v, axis=-1)
        return cls(
            k0=0.5 * sm(wq),
            k1=0.5 * sm(wq * c2),
            k2=0.5 * sm(wq * s2),
            kb0=0.5 * sm(wp),
            kb1=0.5 * sm(wp * c2),
            kb2=0.5 * sm(wp * s2),
            kb3=0.125 * sm(wp * c4),
            kb4=0.125 * sm(wp * s4),
        )


def axis_asymmetry(fabric: Fabric, xp=np):
    """max(|k2|, |kb2|, |kb4|) / (|k0| + |kb0|): 0 exactly when the fabric is symmetric about the x and y axes.

    Parameters
    ----------
    fabric : Fabric
        The moments (x -> -x is a mirror of the fabric exactly when the result is 0).
    xp : module, optional
        numpy (default) for an eager check of concrete moments, jax.numpy under a trace.

    Returns
    -------
    array
        The asymmetry, of the fabric's batch shape.
    """
    a = lambda v: xp.abs(xp.asarray(v))  # noqa: E731
    return xp.maximum(xp.maximum(a(fabric.k2), a(fabric.kb2)), a(fabric.kb4)) / (a(fabric.k0) + a(fabric.kb0))


def rotate(fabric: Fabric, phi) -> Fabric:
    """Rotate a fabric by ``phi`` radians (see :meth:`Fabric.rotate`).

    Parameters
    ----------
    fabric : Fabric
        The moments to turn.
    phi : float or array
        The angle, radians, counter-clockwise: mu'(alpha) = mu(alpha - phi).

    Returns
    -------
    Fabric
        The turned fabric.
    """
    return fabric.rotate(phi)
