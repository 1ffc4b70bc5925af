"""The documentation: the site builds with warnings as errors, its API pages hold every public name, every page
is in the navigation, and the README is a landing page whose own example runs as written."""

import importlib
import json
import os
import pathlib
import re
import subprocess
import sys

import pytest

import fabricfit as ff

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
NAMESPACES = ("fabricfit", "fabricfit.fabric", "fabricfit.response", "fabricfit.inverse", "fabricfit.planning",
              "fabricfit.io")  # fmt: skip


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (pip install -e '.[docs]')")
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "FABRICFIT_DOCS_EXECUTE": "false"}
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(out)], cwd=ROOT, env=env,
                         capture_output=True, text=True)  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    return out


def test_the_site_builds_strictly_with_every_public_name_in_the_api_pages(site):
    for name in NAMESPACES:
        mod = importlib.import_module(name)
        page = site / "api" / (name.split(".")[1] if "." in name else "fabricfit") / "index.html"
        text = page.read_text()
        ids = set(re.findall(r'id="([^"]+)"', text))
        assert not re.search(r":(func|meth|class|mod|data|attr):`", text), f"a Sphinx role left on {page}"
        for n in mod.__all__:
            obj = getattr(mod, n)
            own = f"{getattr(obj, '__module__', '')}.{getattr(obj, '__qualname__', '')}"
            assert f"{name}.{n}" in ids or own in ids, f"{name}.{n} has no entry in {page.relative_to(site)}"
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        assert (site / "notebooks" / nb.stem / "index.html").exists(), nb.name


def test_every_page_is_in_the_navigation_and_every_link_resolves():
    nav = set(re.findall(r":\s+(\S+\.(?:md|ipynb))\s*$|^\s+-\s+(\S+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(), re.M))
    listed = {a or b for a, b in nav}
    pages = {str(p.relative_to(ROOT / "docs")) for p in (ROOT / "docs").rglob("*.md")}
    assert pages <= listed, f"pages not in mkdocs.yml's nav: {sorted(pages - listed)}"
    for target in re.findall(r"\]\((docs/[^)#]+)", README):
        assert (ROOT / target).exists(), target


def test_the_readme_is_a_landing_page_with_the_ci_command():
    assert len(README.encode()) <= 15_000
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci.split(" && ", 1)[1] in README  # the README's test command is exactly what CI runs
    for heading in ("## Set-up: two commands", "## Fitting your own CSV", "## Tutorials", "## Documentation",
                    "## Citing"):  # fmt: skip
        assert heading in README


def test_the_readmes_csv_sidecar_and_python_run_as_written(tmp_path, monkeypatch):
    blocks = dict(
        re.findall(r"```(text|json|python|bash)\n(.*?)```", README[README.index("## Fitting your own") :], re.S)
    )
    (tmp_path / "data.csv").write_text(blocks["text"])
    side = json.loads(blocks["json"])
    (tmp_path / "data.json").write_text(json.dumps(side))
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(blocks["python"], namespace)
    result = namespace["result"]
    assert result.status == "converged" and result.family == "incompressible-orthotropic"
    assert ff.Profiles.from_csv(tmp_path / "data.csv").scene == ff.scenes.scene_from_dict(side["scene"])
    first, flags = blocks["bash"].splitlines()[:2]
    assert first.split()[:3] == ["fabricfit", "fit", "data.csv"] and "--scene" not in first  # the sidecar's scene
    assert "--scene halfplane" in flags


def test_the_command_lines_of_the_readme_and_getting_started_parse():
    """Every ``fabricfit …`` line in their bash blocks is a valid command for the parser (its flags exist)."""
    import shlex

    from fabricfit import cli

    parser = cli.build_parser()
    texts = [README, (ROOT / "docs" / "getting-started.md").read_text()]
    lines = [ln for t in texts for b in re.findall(r"```bash\n(.*?)```", t, re.S) for ln in b.splitlines()]
    commands = [ln[ln.index("fabricfit ") :] for ln in lines if "fabricfit " in ln and not ln.lstrip().startswith("#")]
    assert len(commands) >= 3
    for command in commands:
        parser.parse_args(shlex.split(command)[1:])


def test_every_sidecar_on_the_data_format_page_reads(tmp_path):
    """The page's JSON examples are valid sidecars for its CSV example (a half-plane and a layer)."""
    page = (ROOT / "docs" / "data-format.md").read_text()
    csv_text = re.search(r"```text\n(.*?)```", page, re.S).group(1)
    kinds = []
    for i, side in enumerate(re.findall(r"```json\n(.*?)```", page, re.S)):
        (tmp_path / f"d{i}.csv").write_text(csv_text)
        (tmp_path / f"d{i}.json").write_text(side)
        kinds.append(ff.Profiles.from_csv(tmp_path / f"d{i}.csv").scene.kind)
    assert {"halfplane", "layer"} <= set(kinds)


def test_the_documented_switch_that_executes_the_notebooks_is_a_yaml_boolean():
    """mkdocs-jupyter's ``execute`` takes a boolean: ``FABRICFIT_DOCS_EXECUTE=1`` (an int) aborts the build."""
    import yaml

    for page in (README, (ROOT / "docs" / "tutorials.md").read_text()):
        (value,) = set(re.findall(r"FABRICFIT_DOCS_EXECUTE=(\w+)", page))
        assert yaml.safe_load(value) is True
