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
from ..response import Points, component_of, stress_points
from ..scenes import Resolution, Scene, kinds_in_words
from .params import DEFAULT_NUISANCES, Layout, check_nuisances, neutral_of, template


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["scene", "fixed", "resolution"],
    meta_fields=["family", "free", "nuisances", "n_depths", "route", "component"],
)
@dataclasses.dataclass(frozen=True)
class Model:
    """What is fitted: the scene, the family, which parameters are free, the nuisances, the resolution.

    A pytree (the scene's leaves, the fixed values and the resolution's tail are leaves, the rest static), so
    the jitted solvers compile once per problem shape and are reused for every dataset of that shape.
    ``resolution`` is the scene's own (:meth:`~fabricfit.scenes.Scene.fit_resolution`), ``route`` the one it
    chooses for the family (:meth:`~fabricfit.scenes.Scene.route_for`). :func:`build_model` builds one.

    Attributes
    ----------
    family : Family
        The fabric family (:data:`fabricfit.FAMILIES`).
    scene : Scene
        The scene the model's stress is computed in (a pytree leaf).
    free : tuple of str
        The family parameters that are optimised, in vector order.
    fixed : dict
        The family parameters held at given values (name -> array leaf).
    nuisances : tuple of str
        Of ``"force_scale"``, ``"offset"``, ``"baseline"`` (:mod:`fabricfit.inverse.params`).
    n_depths : int
        The number of distinct depths (one baseline each, when ``"baseline"`` is a nuisance).
    resolution : Resolution
        The spectral resolution the model is evaluated at.
    route : str
        The response route (``method`` of :func:`~fabricfit.response.stress_points`).
    component : str
        The measured stress component the model computes (:data:`fabricfit.response.COMPONENTS`).
    """

    family: Family
    scene: Any
    free: tuple[str, ...]
    fixed: dict
    nuisances: tuple[str, ...]
    n_depths: int
    resolution: Resolution = Resolution()
    route: str = "closed"
    component: str = "sigma_yy"  # the measured stress (fabricfit.response.COMPONENTS): the one the model computes

    @property
    def layout(self) -> Layout:
        """The parameter vector's layout (:mod:`fabricfit.inverse.params`): the family's free parameters, then the
        nuisances, from the pytree ``{"family": ..., "nuisance": ...}``."""
        return _layout(self.free, self.nuisances, self.n_depths)

    @property
    def names(self) -> tuple[str, ...]:
        """Free parameter names in vector order (from the layout's tree paths)."""
        return self.layout.names

    def unpack(self, p):
        """Physical vector -> (family dict incl. fixed values, scale, offset, baselines)."""
        tree = self.layout.unravel(p)
        nu = tree["nuisance"]
        base = nu["baseline"] if "baseline" in nu else np.zeros(self.n_depths)
        return {**self.fixed, **tree["family"]}, nu.get("force_scale", 1.0), nu.get("offset", 0.0), base

    def _family_map(self, fn, v):
        """``v`` with its family entries mapped by ``fn`` (a dict of the free values -> a dict) and the rest as they
        are: the family entries lead every layout's vector (a single or a joint fit's, :mod:`.params`)."""
        nf = len(self.free)
        out = fn({n: v[i] for i, n in enumerate(self.free)})
        head = jnp.stack([out[n] for n in self.free]) if nf else jnp.zeros(0, jnp.result_type(v))
        return jnp.concatenate([head.astype(jnp.result_type(head, v)), v[nf:]])

    def physical(self, z):
        """Unconstrained vector -> physical vector (family transform; nuisances are unconstrained)."""
        # fixed family parameters enter the transform at their own unconstrained values
        zfix = self.family.from_physical({**self.family.neutral, **self.fixed})

        def transform(zf):
            return self.family.to_physical({n: zf.get(n, zfix[n]) for n in self.family.params}, self.fixed)

        return self._family_map(transform, z)

    def unconstrained(self, p):
        """Inverse of :meth:`physical` for a vector strictly inside the admissible set."""
        p = jnp.asarray(p, dtype=float)
        return self._family_map(
            lambda pf: self.family.from_physical({**self.family.neutral, **self.fixed, **pf}, self.fixed), p
        )

    def project(self, p):
        """Euclidean projection of a physical vector onto the admissible set (the family's
        :meth:`~fabricfit.fabric.Family.project`; nuisances unchanged)."""
        return self._family_map(lambda pf: self.family.project(pf, self.fixed), p)

    def fabric(self, p) -> Fabric:
        """The fabric of physical vector ``p``."""
        vals, _, _, _ = self.unpack(p)
        return self.family.fabric(vals)

    def predict(self, p, points: Points):
        """The model's measured component (sigma_yy, ...) at the data points (:class:`~fabricfit.response.Points`),
        shape (N,)."""
        vals, scale, offset, base = self.unpack(p)
        f = self.family.fabric(vals)
        scene, at = self.scene.offset(points, offset)
        s = component_of(stress_points(f, scene, at, method=self.route, resolution=self.resolution), self.component)
        return scale * s + jnp.asarray(base)[points.i_depth]

    def neutral_vector(self):
        """The physical vector of the neutral start: the family's neutral values, s = 1, x0 = b = 0."""
        return neutral_of(self.layout, self.family)


@functools.lru_cache(maxsize=256)
def _layout(free, nuisances, n_depths) -> Layout:
    return Layout.of(template(free, nuisances, n_depths))


def build_model(
    data, family_name="incompressible-orthotropic", *, fixed=None, nuisances=DEFAULT_NUISANCES, scene=None, rtol=1e-8
) -> Model:
    """The smallest model for ``data``: only free parameters are optimised; a half-plane runs no layer solver.

    Parameters
    ----------
    data : Measurements
        A dataset (:class:`fabricfit.Profiles`, or any :class:`~fabricfit.inverse.measurements.Measurements`):
        its ``x``, ``depths``, ``component`` and, unless ``scene`` is given, its ``scene``.
    family_name : str
        A family of :data:`fabricfit.FAMILIES`.
    fixed : dict, optional
        Family parameters held at given values (the rest are free).
    nuisances : tuple of str
        Of ``"force_scale"``, ``"offset"``, ``"baseline"``.
    scene : Scene, optional
        Replaces the data's scene.
    rtol : float
        The accuracy the scene's spectral part is resolved to, at the neutral fabric
        (:meth:`~fabricfit.scenes.Scene.fit_resolution`).

    Returns
    -------
    Model
        The model, its route chosen by the scene for the family and its resolution fixed.

    Raises
    ------
    ValueError
        One line, for bad fixed values or nuisances, no scene, or a family the scene cannot fit.
    """
    fam = family(family_name)
    fixed = dict(fixed or {})
    fam.check_fixed(fixed)
    nuisances = check_nuisances(nuisances)
    scene = scene if scene is not None else data.scene
    if not isinstance(scene, Scene):
        raise ValueError(f"data have no scene: give scene= ({kinds_in_words()})")
    scene.check_family(fam)
    free = tuple(n for n in fam.params if n not in fixed)
    fixed = {k: jax.device_put(np.asarray(float(v), dtype=jnp.result_type(float))) for k, v in fixed.items()}
    model = Model(fam, scene, free, fixed, tuple(nuisances), len(data.depths), route=scene.route_for(fam),
                  component=getattr(data, "component", "sigma_yy"))  # fmt: skip
    neutral = model.fabric(model.neutral_vector())
    return dataclasses.replace(model, resolution=scene.fit_resolution(neutral, data.x, data.depths, rtol))


@functools.partial(jax.jit, static_argnames=("family", "free", "n_starts"))
def family_starts(family, free, fixed, n_starts):
    """The unconstrained free values of the family's ``n_starts`` deterministic starts: (n_starts, nf); a fixed
    parameter a start names is left at its fixed value."""
    zfix = family.from_physical({**family.neutral, **fixed})
    rows = [jnp.stack([jnp.asarray(z.get(n, zfix[n]), float) for n in free]) if free else jnp.zeros(0)
            for z in family.starts(n_starts)]  # fmt: skip
    return jnp.stack(rows)


@functools.partial(jax.jit, static_argnums=1)
def start_vectors(model, n_starts):
    """The unconstrained start vectors (n_starts, n): the family's deterministic starts for the free
    parameters (:func:`family_starts`), the neutral nuisances (unconstrained = physical for nuisances)."""
    zf = family_starts(model.family, tuple(model.free), model.fixed, n_starts)
    nuisances = model.neutral_vector()[len(model.free) :]
    return jnp.concatenate([zf, jnp.broadcast_to(nuisances, (zf.shape[0], nuisances.size))], axis=1)


def forward_jacobian(f):
    """``f(v, *args)`` with a JVP that materialises J = df/dv by forward mode (one column per entry of
    v; no derivative in ``args``), so the solvers' linearisation and transpose reduce to products
    with J (docs/performance.md gives the measured compile and run times)."""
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
