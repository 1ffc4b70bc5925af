"""The package's version: one place, read by ``fabricfit.__version__``, ``fabricfit --version`` and pyproject.toml."""

__version__ = "0.1.0"
