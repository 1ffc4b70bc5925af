"""A griffe extension for the site: the Sphinx roles of fabricfit's docstrings as Markdown code spans.

``:func:`~fabricfit.fit``` -> `fit`; ``:meth:`FitResult.predict <fabricfit.FitResult.predict>``` ->
`FitResult.predict`; ``:mod:`fabricfit.scenes``` -> `fabricfit.scenes`; a double-backtick literal -> a single one.
"""

import re

from griffe import Extension

ROLE = re.compile(r":(?:func|meth|class|mod|data|attr|obj|exc|const):`(~?)([^`<]*?)\s*(?:<[^>`]+>)?`")
LITERAL = re.compile(r"``([^`]+?)``")


def markdown(text: str) -> str:
    """``text`` with every Sphinx cross-reference role and double-backtick literal as a Markdown code span."""
    text = ROLE.sub(lambda m: f"`{m.group(2).rsplit('.', 1)[-1] if m.group(1) else m.group(2)}`", text)
    return LITERAL.sub(r"`\1`", text)


class SphinxRoles(Extension):
    """Rewrites each object's docstring as it is loaded (the package's source is untouched)."""

    def on_instance(self, *, obj, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown(obj.docstring.value)
