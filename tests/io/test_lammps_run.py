"""A real DEM engine end to end (issue 27): LAMMPS settles a small frictional packing, a point force loads it
(scripts/lammps_point_load.py --small), and its dumps go through ``fabricfit profiles --format lammps`` and
``fabricfit fabric``: the incremental response passes the applied force at every depth."""

import importlib.util
import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(importlib.util.find_spec("lammps") is None,
                                reason="LAMMPS's Python module is not installed (extra: lammps)")  # fmt: skip


def test_a_lammps_packing_to_profiles_and_fabric(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "lammps_point_load.py"), "--small", "--out",
                          str(tmp_path)], capture_output=True, text=True)  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    info = json.loads((tmp_path / "run.json").read_text())
    P = -info["applied_force"][1]
    files = [str(tmp_path / f) for f in ("atoms_loaded.dump", "pairs_loaded.dump")]
    out = tmp_path / "p.csv"
    cli = [sys.executable, "-m", "fabricfit"]
    r = subprocess.run([*cli, "profiles", *files, "--format", "lammps", "--y-up", "--reference",
                        str(tmp_path / "pairs_unloaded.dump"), "--load-grain", str(info["loaded_atom_id"]),
                        "--depths", "2,5,9", "--out", str(out)], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0, r.stderr
    side = json.loads(out.with_suffix(".json").read_text())
    passed = side["measurement"]["force_passed"]
    assert all(abs(f - P) < 1e-3 * P for f in passed), (passed, P)
    assert abs(side["scene"]["force"] - P) < 1e-3 * P and abs(side["scene"]["angle"]) < 1e-3
    assert "not the load" not in r.stdout
    r = subprocess.run([*cli, "profiles", *files, "--format", "lammps", "--y-up", "--load-grain",
                        str(info["loaded_atom_id"]), "--depths", "5"], capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0 and "not the load" in r.stdout  # gravity's stress without the reference: flagged
    r = subprocess.run([*cli, "fabric", *files, "--format", "lammps", "--y-up", "--ratio", str(info["kt_over_kn"])],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 0 and "kb1" in r.stdout, r.stderr
