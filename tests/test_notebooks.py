"""Every tutorial notebook runs top to bottom on the installed package (nbclient, a fresh kernel each).

A failing cell fails the test; each notebook ends with a cell that checks a number, and is stored
without outputs (so the repository holds no stale results).
"""

import pathlib
import time

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = sorted((pathlib.Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_the_eight_tutorials_are_there():
    assert [p.stem[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06", "07", "08"]


def test_notebook_02s_recovery_check_can_fail():
    """The closing check of 02 compares the fitted value with the known one (``compare`` returns (known, fitted,
    standard error)): its loop passes for a fit within 3 sigma and fails for one 5 sigma off (issue 29: it once
    compared the error bar with three times itself)."""
    nb = nbformat.read(NOTEBOOKS[1], as_version=4)
    cell = next(c.source for c in nb.cells if c.cell_type == "code" and "known_v, fit_v, err = cmp[name]" in c.source)
    loop = "\n".join(cell.splitlines()[:3])
    assert loop.startswith("for name in") and "fit_v - known_v" in loop
    exec(loop, {"cmp": {n: (0.1, 0.1 + 0.02, 0.01) for n in ("kb1", "kb3", "r")}})
    with pytest.raises(AssertionError):
        exec(loop, {"cmp": {**{n: (0.1, 0.1, 0.01) for n in ("kb1", "kb3")}, "r": (0.5, 0.5 + 0.05, 0.01)}})


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_stored_clean_and_ends_with_a_check(path):
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(not c.outputs and c.execution_count is None for c in code), "store notebooks without outputs"
    assert "assert" in code[-1].source, "the last cell must check a number"
    assert path.stat().st_size < 100_000


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(path):
    nb = nbformat.read(path, as_version=4)
    t = time.perf_counter()
    nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    ).execute()
    print(f"{path.name}: {time.perf_counter() - t:.1f} s")
