"""The mapping type of :data:`fabricfit.fabric.FAMILIES`: a dict whose docstring is written from the families
it holds, so that ``help(FAMILIES)`` and ``FAMILIES.__doc__`` list them and stay true."""

from __future__ import annotations


class Families(dict):
    """The fabric families by name (a dict; its docstring is replaced by one written from the families)."""

    def __init__(self, families=()):
        super().__init__((f.name, f) for f in families)
        type(self).__doc__ = describe(self)


def describe(families) -> str:
    """The docstring of a mapping of families: each family's free parameters, neutral start and what it imposes.

    Parameters
    ----------
    families : Mapping
        name -> Family (a family's ``params``, ``neutral``, ``can_fix``, ``axis_symmetric`` and, for the
        orthotropic ones, ``imposed`` are read).

    Returns
    -------
    str
    """
    lines = [
        "The fabric families a fit, the sampler and the designer work in, by name (:func:`family` looks one up).",
        "",
        "Every family holds kb0 = 1 (responses do not depend on the overall stiffness scale). Each item: the",
        "name, its free parameters (in vector order) at their neutral start, and what the family imposes.",
        "",
    ]
    for name, f in families.items():
        held = []
        if hasattr(f, "imposed"):  # the orthotropic families
            held.append("kb2 = kb4 = 0" + ("" if f.axis_symmetric else " in the frame turned by phi"))
            held.append(f.imposed or "k_i = r/(1 - r) kb_i")
        held += [] if f.can_fix else ["no single parameter held fixed"]
        start = ", ".join(f"{p} = {v:g}" for p, v in f.neutral.items())
        lines.append(f"* ``{name}`` ({type(f).__name__}): {start}; {'; '.join(held) or 'every moment free'}.")
    return "\n".join(lines) + "\n"
