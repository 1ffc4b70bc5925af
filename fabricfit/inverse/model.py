"""What is fitted: the model of the data, its parameter vector, and its weighted residuals.

sigma_model(x_i, y_i) = s * sigma_yy(fabric(p), scene, x_i - x0, y_i) + b_{d(i)}, with p the
family's parameters (:mod:`fabricfit.fabric.families`), s the force scale, x0 the load offset and
b_d optional per-depth baselines; residuals r_i = (sigma_model - sigma_i) / err_i. The solvers work
in the family's unconstrained coordinates z, so every iterate is an admissible fabric.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import Fabric, Family, family
from ..guards import is_concrete
from ..response import Points, spectral_resolution, stress_points
from ..scenes import Scene

NUISANCES = ("force_scale", "offset", "baseline")
MIN_LAYER_N_K = 256  # the fewest wavenumber nodes a layer fit starts from


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["scene", "fixed"],
    meta_fields=["family", "free", "nuisances", "n_depths", "n_k", "tail", "method"],
)
@dataclasses.dataclass(frozen=True)
class Model:
    """What is fitted: the scene, the family, which parameters are free, the nuisances, the resolution.

    A pytree (scene and fixed values are leaves, the rest static), so the jitted solvers compile
    once per problem shape and are reused for every dataset of that shape.
    """

    family: Family
    scene: Any
    free: tuple[str, ...]
    fixed: dict
    nuisances: tuple[str, ...]
    n_depths: int
    n_k: int = 0
    tail: float = 0.0
    method: str = "closed"  # the half-plane route (see fast_route)

    @property
    def names(self) -> tuple[str, ...]:
        """Free parameter names in vector order: family parameters, then nuisances."""
        out = list(self.free)
        if "force_scale" in self.nuisances:
            out.append("force_scale")
        if "offset" in self.nuisances:
            out.append("offset")
        if "baseline" in self.nuisances:
            out += [f"baseline[{d}]" for d in range(self.n_depths)]
        return tuple(out)

    def unpack(self, p):
        """Physical vector -> (family dict incl. fixed values, scale, offset, baselines)."""
        vals = dict(self.fixed)
        i = 0
        for n in self.free:
            vals[n] = p[i]
            i += 1
        scale, offset = 1.0, 0.0
        if "force_scale" in self.nuisances:
            scale = p[i]
            i += 1
        if "offset" in self.nuisances:
            offset = p[i]
            i += 1
        base = p[i : i + self.n_depths] if "baseline" in self.nuisances else jnp.zeros(self.n_depths)
        return vals, scale, offset, base

    def _stack_free(self, d):
        return jnp.stack([d[n] for n in self.free]) if self.free else jnp.zeros(0)

    def physical(self, z):
        """Unconstrained vector -> physical vector (family transform; nuisances are unconstrained)."""
        nf = len(self.free)
        zf = {n: z[i] for i, n in enumerate(self.free)}
        # fixed family parameters enter the transform at their own unconstrained values
        zfix = self.family.from_physical({**self.family.neutral, **self.fixed})
        full = {n: zf.get(n, zfix[n]) for n in self.family.params}
        p = self.family.to_physical(full, self.fixed)
        return jnp.concatenate([self._stack_free(p), z[nf:]])

    def unconstrained(self, p):
        """Inverse of :meth:`physical` for a vector strictly inside the admissible set."""
        nf = len(self.free)
        vals = {**self.family.neutral, **self.fixed, **{n: p[i] for i, n in enumerate(self.free)}}
        z = self.family.from_physical(vals, self.fixed)
        return jnp.concatenate([self._stack_free(z), jnp.asarray(p[nf:], dtype=float)])

    def project(self, p):
        """Euclidean projection of a physical vector onto the admissible set (the family's
        :meth:`~fabricfit.fabric.Family.project`; nuisances unchanged)."""
        nf = len(self.free)
        q = self.family.project({n: p[i] for i, n in enumerate(self.free)}, self.fixed)
        return jnp.concatenate([self._stack_free(q), p[nf:]])

    def fabric(self, p) -> Fabric:
        """The fabric of physical vector ``p``."""
        vals, _, _, _ = self.unpack(p)
        return self.family.fabric(vals)

    def predict(self, p, points: Points):
        """Model sigma_yy at the data points (:class:`~fabricfit.response.Points`), shape (N,)."""
        vals, scale, offset, base = self.unpack(p)
        f = self.family.fabric(vals)
        at = points._replace(x=points.x - offset)
        s = stress_points(f, self.scene, at, method=self.method, n_k=self.n_k, tail=self.tail).yy
        return scale * s + base[points.i_depth]

    def neutral_vector(self):
        """The physical vector of the neutral start: the family's neutral values, s = 1, x0 = b = 0."""
        p = [self.family.neutral[n] for n in self.free]
        if "force_scale" in self.nuisances:
            p.append(1.0)
        if "offset" in self.nuisances:
            p.append(0.0)
        if "baseline" in self.nuisances:
            p += [0.0] * self.n_depths
        return jnp.asarray(p, dtype=float)


def build_model(
    data, family_name="incompressible-orthotropic", *, fixed=None, nuisances=("force_scale",), scene=None, rtol=1e-8
) -> Model:
    """The smallest model for ``data``: only free parameters are optimised; a half-plane runs no layer solver."""
    fam = family(family_name)
    fixed = dict(fixed or {})
    fam.check_fixed(fixed)
    for n in nuisances:
        if n not in NUISANCES:
            raise ValueError(f"unknown nuisance {n!r}: choose from {', '.join(NUISANCES)}")
    scene = scene if scene is not None else data.scene
    if not isinstance(scene, Scene):
        raise ValueError("data have no scene: give scene=HalfPlane(...) or Layer(...)")
    free = tuple(n for n in fam.params if n not in fixed)
    fixed = {k: jax.device_put(np.asarray(float(v), dtype=jnp.result_type(float))) for k, v in fixed.items()}
    model = Model(fam, scene, free, fixed, tuple(nuisances), len(data.depths), method=fast_route(fam, scene))
    if scene.has_base:
        n_k, tail = spectral_resolution(model.fabric(model.neutral_vector()), scene, data.x, data.depths, rtol)
        model = dataclasses.replace(model, n_k=max(n_k, MIN_LAYER_N_K), tail=tail)
    return model


def fast_route(fam: Family, scene) -> str:
    """The cheapest exact route for every fabric of ``fam`` in ``scene``: the real orthotropic closed
    form (:func:`fabricfit.response.halfplane.stress_orthotropic`) for a family symmetric about the
    axes on a half-plane under a vertical point load with point sensors, else the general route."""
    vertical = is_concrete(scene.angle) and bool(np.all(np.asarray(scene.angle) == 0))
    if fam.axis_symmetric and not scene.has_base and not scene.widths and vertical:
        return "orthotropic"
    return "closed"


@functools.partial(jax.jit, static_argnums=1)
def start_vectors(model, n_starts):
    """The unconstrained start vectors (n_starts, n): the family's deterministic starts for the free
    parameters, the neutral nuisances."""
    out = []
    nz = model.neutral_vector()
    nf = len(model.free)
    zfix = model.family.from_physical({**model.family.neutral, **model.fixed})
    for z in model.family.starts(n_starts):
        zf = [z.get(n, zfix[n]) for n in model.free]
        out.append(jnp.concatenate([jnp.asarray(zf, dtype=float).reshape(nf), model.unconstrained(nz)[nf:]]))
    return jnp.stack(out)


def forward_jacobian(f):
    """``f(v, *args)`` with a JVP that materialises J = df/dv by forward mode (one column per entry of
    v; no derivative in ``args``), so the solvers' linearisation and transpose reduce to products
    with J (the README's Performance section gives the measured compile and run times)."""
    g = jax.custom_jvp(f)

    @g.defjvp
    def _jvp(primals, tangents):
        v, *args = primals
        J, out = jax.jacfwd(lambda u: (f(u, *args),) * 2, has_aux=True)(v)  # one evaluation: output and aux
        return out, J @ tangents[0]

    return g


@forward_jacobian
def residual(z, model, points, target, weights):
    """Weighted residuals r(z) = (model - data) / err in the unconstrained coordinates z."""
    return (model.predict(model.physical(z), points) - target) * weights


def weighted_residual(p, model, points, target, weights):
    """Weighted residuals (model - data) / err in the physical parameters p, differentiated as written (the
    sampler's reverse-mode gradient of chi^2: one backward pass, against forward mode's one pass per parameter)."""
    return (model.predict(p, points) - target) * weights


residual_physical = forward_jacobian(weighted_residual)
residual_physical.__doc__ = "Weighted residuals in the physical parameters p (the projected solver's coordinates)."


def residual_and_jacobian(model, z, points, target, weights):
    """(r, J_p, J_z) at z: the weighted residuals, their Jacobian in the physical parameters p = physical(z)
    (one forward-mode pass of the model, which appears once), and J_z = J_p dp/dz (the bijection's Jacobian:
    no model evaluation). J_p is what the analysis needs at the optimum; J_z what the solver steps with."""
    p, dp = physical_jacobian(model, z)
    f = lambda u: ((model.predict(u, points) - target) * weights,) * 2  # noqa: E731
    Jp, r = jax.jacfwd(f, has_aux=True)(p)
    return r, Jp, Jp @ dp


def physical_jacobian(model, z):
    """(p, dp/dz): the physical vector of z and the bijection's Jacobian (forward mode)."""
    return jax.jacfwd(lambda u: (model.physical(u),) * 2, has_aux=True)(z)[::-1]
