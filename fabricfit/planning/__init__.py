"""Stage 6, experiment design: which experiment would determine the fabric best.

``information`` (the Fisher information of an experiment, the D-optimal criterion, the depth search) ->
``plan`` (:func:`design` and its :class:`Design`, from a prior fabric and the candidate experiments).
"""

from .plan import NOISE, Design, design

__all__ = ["NOISE", "Design", "design"]
