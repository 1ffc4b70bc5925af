"""The public API's docstrings, in one style (NumPy, parsed by numpydoc): every object in the ``__all__`` of the
public namespaces has a one-line summary; a callable documents every parameter of its signature under
``Parameters``, and what it returns under ``Returns`` (or ``Yields``); a dataclass, a named tuple or an enum
lists every field (member) under ``Attributes``; a warning class needs its summary only. FAMILIES, a dict,
documents each family."""

import ast
import dataclasses
import enum
import importlib
import inspect
import textwrap
import warnings

import pytest

docscrape = pytest.importorskip("numpydoc.docscrape")  # the test extra installs it (pyproject.toml)

NAMESPACES = (
    "fabricfit",
    "fabricfit.fabric",
    "fabricfit.response",
    "fabricfit.inverse",
    "fabricfit.planning",
    "fabricfit.io",
)
SUMMARY_CHARS = 120
#: names whose docstrings are not yet in the style, and what they lack (issue 29): the test says so, and fails
#: (XPASS strict) once one of them is fixed, so the list only shrinks
LEFT: dict[str, str] = {}


def _public():
    """(qualified name, object) of each public object once (re-exports share the first name they are met by)."""
    seen, out = set(), []
    for ns in NAMESPACES:
        module = importlib.import_module(ns)
        for name in module.__all__:
            obj = getattr(module, name)
            if id(obj) in seen or not (callable(obj) or name == "FAMILIES"):
                continue  # plain constants (tuples, SOLVERS) document themselves where they are defined
            seen.add(id(obj))
            out.append((f"{ns}.{name}", obj))
    return out


PUBLIC = _public()


def _parse(obj, where: str):
    doc = inspect.getdoc(obj)
    assert doc and doc.strip(), f"{where}: no docstring"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an unknown or misspelt section heading is a failure, not a warning
        return docscrape.NumpyDocString(doc)


def _names(section) -> set[str]:
    """The names a Parameters / Attributes section documents (``a, b : float`` documents both)."""
    return {n.strip().lstrip("*") for p in section for n in p.name.split(",") if n.strip()}


def _returns_value(func) -> bool | str:
    """``"yield"`` for a generator, True when the function's own body returns a value, else False."""
    func = inspect.unwrap(func)
    if inspect.isgeneratorfunction(func):
        return "yield"
    ann = inspect.signature(func).return_annotation
    if ann is None or ann == "None":
        return False
    tree = ast.parse(textwrap.dedent(inspect.getsource(func))).body[0]

    def walk(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                continue  # a nested function's returns are its own
            if isinstance(child, ast.Return) and child.value is not None:
                if not (isinstance(child.value, ast.Constant) and child.value.value is None):
                    return True
            if walk(child):
                return True
        return False

    return walk(tree)


def _fields(cls) -> list[str]:
    if dataclasses.is_dataclass(cls):
        return [f.name for f in dataclasses.fields(cls)]
    if issubclass(cls, tuple) and hasattr(cls, "_fields"):
        return list(cls._fields)
    if issubclass(cls, enum.Enum):
        return list(cls.__members__)
    return []


def _documenting(cls):
    """The class whose Attributes section lists ``cls``'s fields: itself, or for a dataclass that declares no field
    of its own (a subclass that adds behaviour), its nearest dataclass base."""
    if dataclasses.is_dataclass(cls) and not cls.__dict__.get("__annotations__"):
        return next((b for b in cls.__mro__[1:] if dataclasses.is_dataclass(b)), cls)
    return cls


def _parameters(obj) -> list[str]:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    skip = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return [p.name for p in sig.parameters.values() if p.name not in ("self", "cls") and p.kind not in skip]


def _problems(where: str, obj) -> list[str]:
    doc = _parse(obj, where)
    out = []
    summary = doc["Summary"]
    if len(summary) != 1 or not summary[0].strip():
        out.append(f"the summary is not one line: {summary!r}")
    elif len(summary[0]) > SUMMARY_CHARS:
        out.append(f"the summary is longer than {SUMMARY_CHARS} characters")
    if not callable(obj) or (inspect.isclass(obj) and issubclass(obj, Warning)):
        return out  # FAMILIES (a mapping, checked below) and warnings: the summary
    if inspect.isclass(obj):
        fields = _fields(obj)
        attributes = _names(_parse(_documenting(obj), where)["Attributes"])
        missing = [f for f in fields if f not in attributes]
        if missing:
            out.append(f"Attributes does not name {', '.join(missing)}")
        # the constructor's parameters: the fields are documented as attributes
        params = [] if issubclass(obj, enum.Enum) else [p for p in _parameters(obj) if p not in fields]
    else:
        params = _parameters(obj)
        kind = _returns_value(obj)
        if kind and not (doc["Returns"] or doc["Yields"]):
            out.append("no Returns section" if kind is True else "no Yields section (a generator)")
    missing = [p for p in params if p not in _names(doc["Parameters"])]
    if missing:
        out.append(f"Parameters does not name {', '.join(missing)}")
    return out


def _cases():
    for where, obj in PUBLIC:
        marks = [pytest.mark.xfail(reason=LEFT[where], strict=True)] if where in LEFT else []
        yield pytest.param(where, obj, id=where, marks=marks)


def test_every_namespace_is_covered():
    names = {w for w, _ in PUBLIC}
    assert "fabricfit.fit" in names and "fabricfit.io.read_grains" in names
    assert set(LEFT) <= names, f"LEFT names what is not public: {sorted(set(LEFT) - names)}"


@pytest.mark.parametrize(("where", "obj"), list(_cases()))
def test_docstring_is_numpy_style(where, obj):
    problems = _problems(where, obj)
    assert not problems, f"{where}: " + "; ".join(problems)


def test_families_document_themselves():
    from fabricfit import FAMILIES

    doc = inspect.getdoc(FAMILIES)
    assert doc == inspect.getdoc(type(FAMILIES)) and doc != inspect.getdoc(dict)
    for name, fam in FAMILIES.items():
        assert f"``{name}``" in doc, f"FAMILIES.__doc__ does not describe {name}"
        line = next(ln for ln in doc.splitlines() if f"``{name}``" in ln)
        for p in fam.params:
            assert p in line, f"FAMILIES.__doc__: {name}'s line does not name its parameter {p}"
    assert dict(FAMILIES) == FAMILIES and list(FAMILIES) == [f.name for f in FAMILIES.values()]
