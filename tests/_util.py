"""Shared test helpers: random admissible fabrics built from genuine non-negative densities; the programs XLA
compiles while a block runs."""

import logging

import jax
import numpy as np

import fabricfit as ff


def random_density(rng, orthotropic=False, n_harm=3, strength=1.0):
    """Callables (mu, k_par, k_perp, D) of alpha: positive, pi-periodic, k_perp < k_par."""
    a_mu = strength * rng.normal(size=(n_harm, 2))
    a_r = rng.normal(size=(2, 2))
    a_k = 0.3 * rng.normal(size=(2, 2))
    a_d = 0.2 * rng.normal(size=(2, 2))
    if orthotropic:
        for arr in (a_mu, a_r, a_k, a_d):
            arr[:, 1] = 0.0

    def series(coef, a):
        out = 0.0
        for n, (c, s) in enumerate(coef, start=1):
            out = out + c * np.cos(2 * n * a) + s * np.sin(2 * n * a)
        return out

    mu = lambda a: np.exp(series(a_mu, a))
    k_par = lambda a: np.exp(series(a_k, a))
    ratio = lambda a: 1.0 / (1.0 + np.exp(-series(a_r, a)))  # in (0, 1)
    k_perp = lambda a: ratio(a) * k_par(a)
    D = lambda a: np.exp(series(a_d, a))
    return mu, k_par, k_perp, D


def random_fabric(rng, orthotropic=False, strength=1.0):
    mu, kp, kt, d = random_density(rng, orthotropic, strength=strength)
    f = ff.Fabric.from_density(mu, kp, kt, d, n=1024)
    return f.scale(1.0 / f.kb0)  # kb0 = 1


def fd_grad(fun, x, h=1e-6):
    """Central finite differences of a scalar function of a 1-D array (relative step)."""
    x = np.asarray(x, dtype=float)
    g = np.zeros_like(x)
    for i in range(x.size):
        step = h * max(1.0, abs(x[i]))
        e = np.zeros_like(x)
        e[i] = step
        g[i] = (fun(x + e) - fun(x - e)) / (2 * step)
    return g


def assert_grad_close(g, g_fd, rtol):
    g, g_fd = np.asarray(g), np.asarray(g_fd)
    assert np.all(np.isfinite(g)), g
    scale = max(np.max(np.abs(g_fd)), 1e-300)
    err = np.max(np.abs(g - g_fd)) / scale
    assert err <= rtol, (err, g, g_fd)


class Compiles(logging.Handler):
    """The names of the programs XLA compiles while it is attached (``jax_log_compiles``)."""

    def __init__(self):
        super().__init__()
        self.names = []

    def emit(self, record):
        msg = record.getMessage()
        if msg.startswith("Finished XLA compilation of jit("):
            self.names.append(msg.split("jit(")[1].split(")")[0])

    def __enter__(self):
        jax.config.update("jax_log_compiles", True)
        for name in ("jax._src.interpreters.pxla", "jax._src.dispatch"):
            lg = logging.getLogger(name)
            lg.addHandler(self)
            lg.setLevel(logging.WARNING)
        return self

    def __exit__(self, *exc):
        jax.config.update("jax_log_compiles", False)
        for name in ("jax._src.interpreters.pxla", "jax._src.dispatch"):
            logging.getLogger(name).removeHandler(self)
