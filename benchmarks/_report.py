"""Output helper shared by the benchmark scripts."""

import json


def emit(out: dict, path: str | None) -> None:
    """Print a script's results as JSON and, given ``path``, write them there atomically."""
    print(json.dumps(out, indent=1))
    if path:
        from fabricfit.io import atomic_path

        with atomic_path(path) as tmp, open(tmp, "w") as fh:
            json.dump(out, fh, indent=1)
