"""Stage 6, independent checks of the continuum model: a finite-element layer solver (``fem``,
needs scikit-fem), a discrete grain network (``network``), and the measured accuracy of the forward
model (``accuracy``). Imported as namespaces: ``from fabricfit.validation import fem``."""
