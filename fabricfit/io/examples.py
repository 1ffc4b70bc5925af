"""The bundled example datasets (virtual experiments made by ``scripts/make_example_data.py``)."""

from __future__ import annotations

import importlib.resources

from .csv import decode, parse_json
from .profiles import Profiles, profiles_from_text


def _data_dir():
    return importlib.resources.files("fabricfit.io") / "data"


def example_names() -> list[str]:
    """Names of the bundled example datasets (``fabricfit/io/data/<name>.csv`` with its ``.json``).

    Returns
    -------
    list of str
        Sorted.
    """
    d = _data_dir()
    names = {p.name[:-4] for p in d.iterdir() if p.name.endswith(".csv")}
    return sorted(n for n in names if (d / f"{n}.json").is_file())


def load_example(name: str) -> Profiles:
    """A bundled example dataset by name (see :func:`example_names`).

    Parameters
    ----------
    name : str
        One of :func:`example_names`.

    Returns
    -------
    Profiles
        The dataset, its scene from the sidecar.

    Raises
    ------
    ValueError
        For an unknown name (the message lists the examples).
    """
    names = example_names()
    if name not in names:
        raise ValueError(f"unknown example {name!r}: available examples are {', '.join(names)}")
    d = _data_dir()
    csv_res, json_res = d / f"{name}.csv", d / f"{name}.json"
    text = decode(csv_res.read_bytes(), f"{name}.csv")
    side = parse_json(decode(json_res.read_bytes(), f"{name}.json"), f"{name}.json")
    return profiles_from_text(
        text,
        f"{name}.csv",
        side,
        f"{name}.json",
        None,
        source=str(csv_res),
        default_name=name,
        expected_sidecar=f"{name}.json",
    )
