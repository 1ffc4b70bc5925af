"""The package layout: imports flow one way through the stages, no import cycle, no module reaches
into another's private names, modules stay short, the top-level namespace is curated, ruff is clean."""

import ast
import pathlib
import shutil
import subprocess
import sys

import pytest

import fabricfit as ff

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "fabricfit"
#: stage of each top-level part of the package: a module may import its own part and lower stages only
STAGES = {
    "cache": 0,
    "dispatch": 0,
    "guards": 0,
    "kernels": 0,
    "version": 0,
    "fabric": 1,
    "scenes": 2,
    "response": 3,
    "inverse": 4,
    "io": 5,
    "validation": 5,
    "planning": 6,
    "plot": 6,
    "cli": 7,
    "__main__": 8,  # python -m fabricfit: the command line's entry
}
MAX_LINES = 400
REASON = "Longer than 400 lines"


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _package_of(path: pathlib.Path, name: str) -> str:
    return name if path.name == "__init__.py" else name.rsplit(".", 1)[0]


def _imports(path: pathlib.Path):
    """(line, absolute module, imported names) of every import in ``path`` (function-level ones too)."""
    name = _module_name(path)
    package = _package_of(path, name)
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            yield node.lineno, mod, [a.name for a in node.names]


def _sources(*folders):
    for folder in folders:
        yield from sorted((ROOT / folder).rglob("*.py"))


def _is_module(name: str) -> bool:
    path = ROOT / pathlib.Path(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _targets(mod: str, names):
    """The fabricfit modules an import statement loads (``from pkg import mod`` names a module)."""
    out = [mod]
    for n in names:
        if _is_module(f"{mod}.{n}"):
            out.append(f"{mod}.{n}")
    return out


def test_imports_flow_one_way_through_the_stages():
    bad = []
    for path in _sources("fabricfit"):
        own = _module_name(path).split(".")
        if len(own) == 1:  # fabricfit/__init__.py gathers every stage
            continue
        for line, mod, names in _imports(path):
            if not mod or not mod.startswith("fabricfit"):
                continue
            for target in _targets(mod, names):
                parts = target.split(".")
                if len(parts) == 1:
                    bad.append(f"{path.relative_to(ROOT)}:{line} imports the top-level package")
                    continue
                a, b = own[1], parts[1]
                if a != b and not STAGES[b] < STAGES[a]:
                    bad.append(
                        f"{path.relative_to(ROOT)}:{line}: {a} (stage {STAGES[a]}) imports {b} (stage {STAGES[b]})"
                    )
    assert not bad, "\n".join(bad)


def test_every_import_of_the_package_names_a_module_that_exists():
    """Function-level imports run only when called: a moved module must not leave one behind."""
    bad = []
    for path in _sources("fabricfit", "tests", "benchmarks", "scripts"):
        for line, mod, _ in _imports(path):
            if mod and mod.startswith("fabricfit") and not _is_module(mod):
                bad.append(f"{path.relative_to(ROOT)}:{line}: no module {mod}")
    assert not bad, "\n".join(bad)


def test_every_package_part_has_a_stage():
    parts = {p.stem for p in PACKAGE.iterdir() if (p.suffix == ".py" or (p / "__init__.py").is_file())}
    assert parts - {"__init__"} == set(STAGES)


def test_no_import_cycle():
    graph = {}
    for path in _sources("fabricfit"):
        name = _module_name(path)
        graph[name] = set()
        for _, mod, names in _imports(path):
            if mod and mod.startswith("fabricfit"):
                graph[name].update(t for t in _targets(mod, names) if t != name)
    graph["fabricfit"] = set()  # the root gathers everything; nothing below may import it (checked above)
    state, stack = {}, []

    def visit(n):
        state[n] = "open"
        stack.append(n)
        for m in graph.get(n, ()):
            # a module importing its own package's __init__ is how Python loads it: not a cycle
            if n.startswith(m + "."):
                continue
            if state.get(m) == "open":
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(m) :] + [m]))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = "done"

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_no_module_reaches_into_private_names():
    """No ``from fabricfit.x import _name`` and no ``x._name`` on an imported fabricfit module, in the
    package, the tests, the benchmarks and the scripts."""
    bad = []
    for path in _sources("fabricfit", "tests", "benchmarks", "scripts"):
        tree = ast.parse(path.read_text())
        aliases = {}
        for line, mod, names in _imports(path):
            if not mod or not mod.startswith("fabricfit"):
                continue
            for n in names:
                if n.startswith("_") and not n.startswith("__"):
                    bad.append(f"{path.relative_to(ROOT)}:{line}: imports {mod}.{n}")
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("fabricfit"):
                        aliases[a.asname or a.name.split(".")[0]] = a.name
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("fabricfit"):
                for a in node.names:
                    if _is_module(f"{node.module}.{a.name}"):
                        aliases[a.asname or a.name] = f"{node.module}.{a.name}"
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
                chain, v = [], node.value
                while isinstance(v, ast.Attribute):
                    chain.append(v.attr)
                    v = v.value
                if isinstance(v, ast.Name) and v.id in aliases:
                    target = ".".join([aliases[v.id]] + chain[::-1])
                    if _is_module(target):
                        bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {target}.{node.attr}")
    assert not bad, "\n".join(bad)


def test_modules_are_short_or_say_why():
    long = []
    for path in _sources("fabricfit"):
        text = path.read_text()
        n = text.count("\n")
        doc = ast.get_docstring(ast.parse(text)) or ""
        if n > MAX_LINES and REASON not in doc:
            long.append(f"{path.relative_to(ROOT)}: {n} lines")
    assert not long, "\n".join(long)


def test_top_level_namespace_is_curated_and_documented():
    assert len(ff.__all__) <= 25
    assert sorted(ff.__all__) == ff.__all__
    for name in ff.__all__:
        obj = getattr(ff, name)
        if not isinstance(obj, dict):
            assert (obj.__doc__ or "").strip(), f"fabricfit.{name} has no docstring"
    for sub in (ff.fabric, ff.response, ff.inverse, ff.io):
        for name in sub.__all__:
            assert hasattr(sub, name), f"{sub.__name__}.__all__ names a missing {name}"
            obj = getattr(sub, name)
            if callable(obj):
                assert (obj.__doc__ or "").strip(), f"{sub.__name__}.{name} has no docstring"


def _ruff():
    exe = shutil.which("ruff", path=str(pathlib.Path(sys.executable).parent)) or shutil.which("ruff")
    if exe is None:
        pytest.skip("ruff is not installed (pip install -e '.[test]')")
    return exe


@pytest.mark.parametrize("args", [["check", "."], ["format", "--check", "."]], ids=["lint", "format"])
def test_ruff(args):
    out = subprocess.run([_ruff(), *args], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


SCENE_MODULES = {"fabricfit/scenes.py", "fabricfit/response/halfplane.py", "fabricfit/response/layer.py",
                 "fabricfit/response/box.py"}  # fmt: skip
KINDS = {"HalfPlane", "Layer", "Box"}


def test_no_module_outside_the_scenes_asks_which_scene_or_base_it_holds():
    """Scenes answer for themselves (issue 25): outside a scene's own module (and the independent solvers of
    fabricfit.validation) no ``has_base``-style flag, no ``isinstance(scene, Layer)``, no switch on a scene kind
    or a base name."""
    bad = []
    for path in _sources("fabricfit"):
        rel = str(path.relative_to(ROOT))
        if rel in SCENE_MODULES or rel.startswith("fabricfit/validation/"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("has_base", "kind") and isinstance(node.ctx, ast.Load):
                if node.attr == "has_base":
                    bad.append(f"{rel}:{node.lineno}: .has_base")
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "isinstance" and len(node.args) == 2:
                names = [getattr(e, "id", getattr(e, "attr", None)) for e in ast.walk(node.args[1])]
                if KINDS & set(names):
                    bad.append(f"{rel}:{node.lineno}: isinstance against a scene kind")
            if isinstance(node, ast.Compare):  # scene.kind == "layer", d["type"] == "layer", base == "no-slip"
                sides = [node.left, *node.comparators]
                consts = [c.value for c in sides if isinstance(c, ast.Constant)]
                asks = any(
                    (isinstance(c, ast.Attribute) and c.attr in ("kind", "base"))
                    or (isinstance(c, ast.Subscript) and getattr(c.slice, "value", None) in ("type", "base"))
                    for c in sides
                )
                if asks and any(c in ("no-slip", "frictionless", "layer", "halfplane", "box") for c in consts):
                    bad.append(f"{rel}:{node.lineno}: compares with a scene kind or base name")
    assert not bad, "\n".join(bad)


def test_parameter_names_are_never_parsed_back():
    """Names come from the parameter pytree's paths (fabricfit.inverse.params); no code splits or prefix-matches
    one to learn what it is."""
    bad = []
    for path in _sources("fabricfit"):
        rel = str(path.relative_to(ROOT))
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                if node.func.attr in ("split", "startswith", "partition") and node.args:
                    arg = node.args[0]
                    if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and "[" in arg.value:
                        bad.append(f"{rel}:{node.lineno}: .{node.func.attr}({arg.value!r})")
    assert not bad, "\n".join(bad)


def test_import_fabricfit_leaves_the_heavy_libraries_unloaded():
    """`import fabricfit` is what every command and notebook pays first (goal <= 1 s): the plotting, sampling,
    statistics and optimisation libraries load where they are used (scipy.stats and scipy.fft alone cost ~1 s)."""
    heavy = ("matplotlib", "blackjax", "scipy.stats", "scipy.fft", "scipy.linalg", "scipy.optimize", "arviz",
             "optimistix", "optax", "pandas")  # fmt: skip
    code = f"import sys, fabricfit; print(','.join(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"import fabricfit loads {out}"
