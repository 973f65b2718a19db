"""A small TOML writer for the files a run hands to the project's commands (scenario, vehicle)."""

from __future__ import annotations

import json
import math
from typing import Any


def value(v: Any) -> str:
    """``v`` as a TOML value (tables inline)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{key(k)} = {value(x)}" for k, x in v.items()) + " }" if v else "{}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def dumps(doc: dict[str, Any], header: str = "") -> str:
    """A TOML document: top-level scalars first, then one ``[table]`` per table (nested ones inline)."""
    lines = [f"# {line}" for line in header.splitlines()]
    scalars = {k: v for k, v in doc.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in doc.items() if isinstance(v, dict)}
    lines += [f"{key(k)} = {value(v)}" for k, v in scalars.items()]
    for name, t in tables.items():
        lines += ["", f"[{key(name)}]", *(f"{key(k)} = {value(v)}" for k, v in t.items())]
    return "\n".join(lines) + "\n"
