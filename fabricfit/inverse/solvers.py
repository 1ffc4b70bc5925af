"""Solvers: parts driven by one loop (:func:`iterative_solve`), each carrying its own settings.

A solver implements, over a pytree state batched over (dataset, start) pairs (the shape optimistix gives its
solvers, ``_iterate.py``):

* ``init(lsq, z0) -> state`` for the start rows ``z0`` (pairs, n) of a :class:`LeastSquares` problem;
* ``step(lsq, state) -> state``: one iteration of every pair (the driver keeps the finished pairs as they were);
* ``terminate(lsq, state) -> (done, result)``: per pair, whether it has stopped and why (:class:`RESULTS`);
* ``postprocess(lsq, state, result, steps) -> Solution``: the optimum and what the analysis needs there.

:func:`iterative_solve` runs any of them under ``jax.lax.while_loop`` (traced: it runs inside the jitted batch
solve; the solver itself is a static, hashable value):

* :class:`LevenbergMarquardt` (the default): one model evaluation (r and J together) per iteration, the
  Jacobian at the optimum handed to the analysis;
* in :mod:`.borrowed`, other libraries' solvers behind the same four methods: ``OptimistixLM`` (optimistix's own,
  driven through its ``init/step/terminate``, for comparison: docs/performance.md measures both),
  ``LBFGS`` (optax, with its zoom line search) and ``Adam`` (cosine schedule), both in the admissibility
  bijection's unconstrained coordinates, and ``ProjectedAdam`` (Adam in the physical parameters, projected onto the
  admissible set after every step; orthotropic families only).

Strings are still accepted wherever a solver is: ``"lm"``, ``"lbfgs"``, ``"adam"``, ``"projected-adam"`` and
``"optimistix-lm"`` (:func:`as_solver`). To add a solver: subclass :class:`Solver` with a ``name`` and the four
methods, and add it to :data:`SOLVERS` (the conformance test runs every entry on the same problems).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .model import residual_and_jacobian

SOLVERS: dict[str, type] = {}  # name -> class, filled by subclassing Solver (here and in .borrowed)


class RESULTS(enum.IntEnum):
    """Why a (dataset, start) pair stopped; the best pair's is a fit's ``status`` (its ``name``).

    Attributes
    ----------
    converged
        The step and the change of chi^2 fell below the tolerances (0).
    max_steps
        The solver used every step it was given without converging (1).
    nonfinite
        The residuals are not finite at the start, or at every point tried (2).
    stalled
        No step lowers chi^2: the damping grew without bound, a flat or non-smooth chi^2 (3).
    """

    converged = 0
    max_steps = 1
    nonfinite = 2
    stalled = 3

    @property
    def message(self) -> str:
        return {
            0: "converged: the step and the change of chi^2 fell below the tolerances",
            1: "max_steps: the solver used every step it was given without converging",
            2: "nonfinite: the residuals are not finite at the start (or at every point tried)",
            3: "stalled: no step lowers chi^2 (the damping grew without bound: a flat or non-smooth chi^2)",
        }[int(self)]


class LeastSquares(NamedTuple):
    """A batched least-squares problem: the model, its points, and per pair the target and weights (pairs, m)."""

    model: object
    points: object
    target: jax.Array
    weights: jax.Array


TAU = 1e-3  # the start's damping, relative to the largest diagonal entry of J^T J (Nielsen)
MAX_STEP = 0.5  # the longest LM step in a family coordinate (radians, logits): bounded maps saturate beyond


class Solution(NamedTuple):
    """What a solve returns per pair: the optimum z (unconstrained), whether it converged, the iterations (model
    evaluations), chi^2 there, the weighted residuals r and their Jacobian J = dr/dp in the physical parameters
    there, and the :class:`RESULTS` code."""

    z: jax.Array
    converged: jax.Array
    steps: jax.Array
    chi2: jax.Array
    jacobian: jax.Array
    residuals: jax.Array
    result: jax.Array


def finish(lsq: LeastSquares, z, result, steps) -> Solution:
    """The :class:`Solution` of a solver that does not carry (r, J): one evaluation at each pair's optimum (a
    non-finite one is a nonfinite result)."""
    r, Jp, _ = jax.vmap(residual_and_jacobian, in_axes=(None, 0, None, 0, 0))(
        lsq.model, z, lsq.points, lsq.target, lsq.weights
    )
    chi2 = jnp.sum(r * r, axis=-1)
    result = jnp.where(jnp.isfinite(chi2), result, int(RESULTS.nonfinite))
    return Solution(z, result == int(RESULTS.converged), steps, chi2, Jp, r, result)


def iterative_solve(solver, model, z0, points, target, weights) -> Solution:
    """Run ``solver`` from every row of ``z0`` (pairs, n), each pair with its row of ``target`` and ``weights``:
    ``init``, then ``step`` while any pair runs (a pair stops when ``terminate`` says so or after
    ``solver.max_steps`` steps; a stopped pair's state is kept as it was), then ``postprocess``. The loop runs
    over the batched state (not vmapped: vmap's while-loop rule re-batches the body, model included); the
    state's non-array parts (an optimistix state's jaxprs) are held out of the loop's carry."""
    import equinox as eqx  # here: equinox (and what it imports) costs 0.2 s of `import fabricfit`

    lsq = LeastSquares(model, points, target, weights)
    dyn0, static = eqx.partition(solver.init(lsq, z0), eqx.is_array)
    P = z0.shape[0]

    def running(dyn, i):
        done, _ = solver.terminate(lsq, eqx.combine(dyn, static))
        return ~done & (i < solver.max_steps)

    def body(carry):
        dyn, i = carry
        on = running(dyn, i)
        new, _ = eqx.partition(solver.step(lsq, eqx.combine(dyn, static)), eqx.is_array)
        keep = lambda a, b: jnp.where(on.reshape((P,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
        return jax.tree_util.tree_map(keep, new, dyn), i + on.astype(i.dtype)

    dyn, i = jax.lax.while_loop(lambda c: jnp.any(running(*c)), body, (dyn0, jnp.zeros(P, jnp.int32)))
    state = eqx.combine(dyn, static)
    done, result = solver.terminate(lsq, state)
    result = jnp.where(done, result, int(RESULTS.max_steps))
    return solver.postprocess(lsq, state, result, i)


@dataclasses.dataclass(frozen=True)
class Solver:
    """A solver: ``rtol`` (relative tolerance) and ``max_steps``; subclasses add their own settings.

    To add one: subclass as a frozen dataclass (a hashable, static value of the jitted batch solve) with a
    ``name`` (subclassing registers it in :data:`SOLVERS`; ``as_solver(name)`` and ``fit(solver=name)`` take it)
    and implement :meth:`init`, :meth:`step`, :meth:`terminate` and :meth:`postprocess`.

    Attributes
    ----------
    rtol : float
        Relative tolerance of the convergence test.
    max_steps : int
        The most iterations a (dataset, start) pair may take.
    restartable : bool (class)
        Whether a run may be split into passes and resumed from its state's ``z`` (no schedule or memory to
        restart): the batching then compacts the unconverged pairs between passes.
    projected : bool (class)
        Whether it needs the family's Euclidean projection (:meth:`Family.project`).
    """

    name: ClassVar[str]
    restartable: ClassVar[bool] = False  # whether a run may be split into passes (no schedule to restart)

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "name" in cls.__dict__:
            SOLVERS[cls.name] = cls

    projected: ClassVar[bool] = False  # whether it needs the family's projection

    rtol: float = 1e-10
    max_steps: int = 200

    def init(self, lsq: LeastSquares, z0):  # pragma: no cover - abstract
        """The state to start from.

        Parameters
        ----------
        lsq : LeastSquares
            The model, its points, and per pair the target and weights (pairs, m).
        z0 : array (pairs, n)
            The start of every (dataset, start) pair, in the family's unconstrained coordinates.

        Returns
        -------
        pytree
            The state, every array with a leading pairs axis (non-array parts are kept static by the driver).
        """
        raise NotImplementedError

    def step(self, lsq: LeastSquares, state):  # pragma: no cover - abstract
        """One iteration of every pair: the new state (the driver keeps a stopped pair's old one)."""
        raise NotImplementedError

    def terminate(self, lsq: LeastSquares, state):  # pragma: no cover - abstract
        """Whether each pair has stopped, and why.

        Returns
        -------
        done : bool array (pairs,)
        result : int array (pairs,)
            A :class:`RESULTS` code (what a pair that has not stopped would be: ``max_steps`` if it runs out).
        """
        raise NotImplementedError

    def postprocess(self, lsq: LeastSquares, state, result, steps) -> Solution:  # pragma: no cover - abstract
        """The :class:`Solution` of the final state (``result`` and ``steps`` per pair from the driver): the
        optimum and, there, chi^2, the residuals and their Jacobian in the physical parameters."""
        raise NotImplementedError

    def run(self, model, z0, points, target, weights) -> Solution:
        """Minimise chi^2 from every row of ``z0`` (:func:`iterative_solve`)."""
        return iterative_solve(self, model, z0, points, target, weights)


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt(Solver):
    """Levenberg-Marquardt on the weighted residuals (the default, ``"lm"``), one model evaluation per iteration.

    From each row of z0 (vmapped), each iteration evaluates (r, J) once, at the trial point z + dz
    (:func:`~fabricfit.inverse.model.residual_and_jacobian`; the first trial is the start itself), and
    keeps it if chi^2 fell. The step solves (J^T J + mu I) dz = -J^T r by QR of [J; sqrt(mu) I], its
    family coordinates capped at MAX_STEP; mu starts at TAU max diag(J^T J) and follows Nielsen's rule
    (x max(1/3, 1 - (2 rho - 1)^3) on a gain ratio rho > 0, else x 2, 4, 8 ...). The damping is the
    identity in z, whose family coordinates are dimensionless: it leaves a direction the data cannot see
    where it is (Marquardt's diag(J^T J) scaling lets such a direction drift into a saturated bijection;
    measured, with the cap, in docs/performance.md).
    Converged when an accepted step changes every z_i (or every physical p_i: on the admissible
    boundary z runs off along a saturated bijection while p has stopped) and chi^2 by less than
    ``atol + rtol`` times their size (the Cauchy test optimistix uses), when the gradient vanishes, or
    when the next step is that small;
    a trial tied with the current chi^2 to rounding is accepted (near the optimum chi^2 cannot rank them).
    The Jacobian of the accepted point comes back with the optimum, so the analysis evaluates nothing.
    ``steps`` counts model evaluations, the start's included (a restarted pass re-evaluates its start).

    Attributes
    ----------
    rtol : float
        Relative tolerance of the Cauchy test (on the step and on the change of chi^2).
    max_steps : int
        The most model evaluations a (dataset, start) pair may take.
    atol : float
        Absolute tolerance of the Cauchy test, and of the gradient's vanishing.
    """

    name: ClassVar[str] = "lm"
    restartable: ClassVar[bool] = True

    atol: float = 1e-12

    def init(self, lsq, z0):
        (P, n), m = z0.shape, lsq.target.shape[-1]
        dtype = jnp.result_type(z0, lsq.target, lsq.weights)
        return dict(
            z=z0.astype(dtype), p=jnp.zeros((P, n), dtype), r=jnp.zeros((P, m), dtype), Jp=jnp.zeros((P, m, n), dtype),
            Jz=jnp.zeros((P, m, n), dtype), chi=jnp.full(P, jnp.inf, dtype), mu=jnp.ones(P, dtype),
            nu=jnp.full(P, 2.0, dtype), dz=jnp.zeros((P, n), dtype), i=jnp.zeros(P, jnp.int32),
            done=jnp.zeros(P, bool), result=jnp.full(P, int(RESULTS.max_steps), jnp.int32),
        )  # fmt: skip

    def step(self, lsq, c):
        """Evaluate (r, J) at every pair's trial point z + dz (one batched model evaluation), then each pair's
        bookkeeping: accept or reject, the new damping and the next step."""
        model = lsq.model
        n, nf = c["z"].shape[1], len(model.free)
        dtype = c["z"].dtype

        def next_step(r, J, mu):
            A = jnp.concatenate([J, jnp.sqrt(mu) * jnp.eye(n, dtype=dtype)])
            b = jnp.concatenate([-r, jnp.zeros(n, dtype=r.dtype)])
            Q, R = jnp.linalg.qr(A)
            dz = jax.scipy.linalg.solve_triangular(R, Q.T @ b)
            big = jnp.max(jnp.abs(dz[:nf])) if nf else jnp.asarray(0.0, dtype)
            return dz * jnp.minimum(1.0, MAX_STEP / jnp.maximum(big, jnp.finfo(dtype).tiny))

        def small(dz, z):  # every coordinate's change within atol + rtol |z_i| (optimistix's Cauchy test)
            return jnp.all(jnp.abs(dz) <= self.atol + self.rtol * jnp.abs(z))

        def update(c, pt, rt, Jpt, Jzt):
            """One pair's LM bookkeeping after the evaluation (rt, Jpt, Jzt) at its trial point z + dz, whose
            physical vector is pt."""
            zt, chit = c["z"] + c["dz"], jnp.sum(rt * rt)
            first = ~jnp.isfinite(c["chi"])
            jd = c["Jz"] @ c["dz"]
            pred = -(2 * jnp.sum(c["r"] * jd) + jnp.sum(jd * jd))  # the reduction the linear model promised
            rho = (c["chi"] - chit) / jnp.where(pred > 0, pred, jnp.inf)
            # a trial whose chi^2 equals the current one to rounding is kept too: near the optimum chi^2 cannot
            # rank such points, and rejecting them would inflate mu on noise and stop short of it
            tie = jnp.abs(chit - c["chi"]) <= 16 * jnp.finfo(dtype).eps * c["chi"]
            accept = jnp.isfinite(chit) & jnp.all(jnp.isfinite(Jzt)) & (first | (chit < c["chi"]) | tie)
            # the Cauchy test in z, or in the physical p: on the admissible boundary z runs off to infinity
            # along a saturated bijection while p (what the user reads) has stopped moving
            step_small = small(c["dz"], c["z"]) | small(pt - c["p"], c["p"])
            new, chi_before = dict(z=zt, p=pt, r=rt, Jp=Jpt, Jz=Jzt, chi=chit), c["chi"]
            c = {**c, **{k: jnp.where(accept, v, c[k]) for k, v in new.items()}}
            shrink = jnp.where(rho > 0, jnp.maximum(1 / 3, 1 - (2 * rho - 1) ** 3), 1.0)  # a tie keeps mu
            mu = jnp.where(accept, c["mu"] * shrink, c["mu"] * c["nu"])
            # Nielsen's start: mu = tau max diag(J^T J) at the start point
            mu0 = jnp.maximum(TAU * jnp.max(jnp.sum(c["Jz"] ** 2, axis=0)), jnp.finfo(dtype).tiny)
            mu = jnp.where(first, mu0, mu)
            nu = jnp.where(accept, 2.0, 2.0 * c["nu"])
            dz = next_step(c["r"], c["Jz"], mu)
            g = c["Jz"].T @ c["r"]
            tiny_change = jnp.abs(chi_before - chit) <= self.atol + self.rtol * c["chi"]
            cauchy = accept & ~first & step_small & tiny_change
            # a tiny next step counts only after an accepted trial: after rejections it is mu that made it tiny
            ok = jnp.isfinite(c["chi"]) & (cauchy | (jnp.max(jnp.abs(g)) <= self.atol) | (accept & small(dz, c["z"])))
            failed = first & ~accept  # the start itself has no finite residuals
            stalled = ~ok & ~failed & ~(mu < MU_MAX)  # rejections have grown mu beyond any useful step
            result = jnp.where(ok, int(RESULTS.converged), jnp.where(failed, int(RESULTS.nonfinite),
                               jnp.where(stalled, int(RESULTS.stalled), int(RESULTS.max_steps))))  # fmt: skip
            return {**c, "mu": mu, "nu": nu, "dz": dz, "i": c["i"] + 1, "done": ok | failed | stalled, "result": result}

        zt = c["z"] + c["dz"]
        evaluate = jax.vmap(residual_and_jacobian, in_axes=(None, 0, None, 0, 0))
        return jax.vmap(update)(c, jax.vmap(model.physical)(zt), *evaluate(model, zt, lsq.points, lsq.target,
                                                                          lsq.weights))  # fmt: skip

    def terminate(self, lsq, c):
        return c["done"], c["result"]

    def postprocess(self, lsq, c, result, steps):
        """The accepted point's own (r, J): the analysis evaluates nothing more."""
        return Solution(c["z"], result == int(RESULTS.converged), c["i"], c["chi"], c["Jp"], c["r"], result)


MU_MAX = 1e250  # LM's damping beyond which no step can lower chi^2 (stalled)


def as_solver(solver, **settings) -> Solver:
    """``solver`` itself if it is a :class:`Solver`, else the solver named by the string, built from ``settings``.

    Parameters
    ----------
    solver : str or Solver
        A solver, or the ``name`` of one in :data:`SOLVERS` (``"lm"``, ``"lbfgs"``, ``"adam"``,
        ``"projected-adam"``, ``"optimistix-lm"``).
    **settings
        Fields of the named solver (``rtol``, ``atol``, ``max_steps``, ``learning_rate``); those it does not take
        are ignored, and None leaves the solver's own default (the one owner of every default). Ignored when
        ``solver`` is a :class:`Solver`.

    Returns
    -------
    Solver
        The solver.

    Raises
    ------
    ValueError
        One line, for an unknown name.
    """
    if isinstance(solver, Solver):
        return solver
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}: choose one of {', '.join(SOLVERS)}")
    cls = SOLVERS[solver]
    fields = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in settings.items() if k in fields and v is not None})


def check_solver(solver: Solver, family, n_starts: int) -> None:
    """One-line ValueError for a solver that cannot fit ``family``, or a start count below 1."""
    if solver.projected and not family.can_project:
        raise ValueError(
            f"the projected solver needs an orthotropic family (the {family.name} family's admissible set is a "
            "Toeplitz cone with no cheap projection): use solver='lm', 'lbfgs' or 'adam'"
        )
    for name, v in (("n_starts", n_starts), ("max_steps", solver.max_steps)):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
