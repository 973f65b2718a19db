"""PX4 as the SITL's autopilot: the shipped HeLion SITL airframe and PX4 parameter files.

``airframes/22001_none_helion`` is a PX4 posix SITL airframe script (``param set-default`` lines
after the helicopter defaults), installed into a PX4 tree as docs/px4.md explains. The SITL reads
the same file for the parameters its input map needs (``PWM_MAIN_FUNCn``, ``CA_AIRFRAME``,
``CA_SP0_*``, ``CA_SV_CSn_TRIM``, ``CA_MAX_SVO_THROW``): one file says how PX4 mixes and how the
SITL inverts it. :func:`read_params` also reads a parameter file saved by QGroundControl.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from heli_sitl.inputmap import InputMap

AUTOSTART = 22001  # SYS_AUTOSTART of the shipped airframe
NAME = "none_helion"  # PX4_SIM_MODEL
AIRFRAME = Path(__file__).resolve().parent / "airframes" / f"{AUTOSTART}_{NAME}"

_SET = re.compile(r"^\s*param\s+(set-default|set)\s+([A-Z0-9_]+)\s+(\S+)\s*(#.*)?$")


# PX4's defaults (control_allocator/module.yaml) of the swashplate parameters the input map reads,
# for an airframe script that leaves them as they are
GEOMETRY_DEFAULTS: dict[str, float] = {
    "CA_SP0_COUNT": 3,
    **{f"CA_SP0_ANG{i}": a for i, a in enumerate((0.0, 140.0, 220.0, 0.0))},
    **{f"CA_SP0_ARM_L{i}": 1.0 for i in range(4)},
    **{f"CA_SV_CS{i}_TRIM": 0.0 for i in range(4)},
    "CA_MAX_SVO_THROW": 0.0,
}


class Px4ParamsError(ValueError):
    """A PX4 parameter file that cannot be read; the message names the file and line."""


def _value(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise Px4ParamsError(f"{where}: value {text!r} is not a number") from None


def read_params(path: str | Path | None = None) -> dict[str, float]:
    """PX4 parameters from an airframe script (``param set-default NAME VALUE`` and ``param set``
    lines; default: the shipped HeLion airframe) or a QGroundControl parameter file (tab-separated
    ``vehicle component NAME VALUE type`` lines). A script's swashplate parameters default to PX4's
    (:data:`GEOMETRY_DEFAULTS`)."""
    path = Path(path) if path is not None else AIRFRAME
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise Px4ParamsError(f"{path}: no such PX4 parameter file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise Px4ParamsError(f"{path}: cannot read ({exc})") from None
    out: dict[str, float] = {}
    script = False
    for n, line in enumerate(text.splitlines(), 1):
        where = f"{path}:{n}"
        body = line.strip()
        if not body or body.startswith("#"):
            continue
        m = _SET.match(line)
        if m:
            out[m.group(2)] = _value(m.group(3), where)
            script = True
            continue
        cells = body.split("\t")
        if len(cells) >= 4 and re.fullmatch(r"[A-Z0-9_]+", cells[2]):
            out[cells[2]] = _value(cells[3], where)
    if not out:
        raise Px4ParamsError(f"{path}: no PX4 parameters (param set-default lines or a QGC .params file)")
    if script:  # a script sets what differs from PX4's defaults; a .params file lists them all
        out = {**GEOMETRY_DEFAULTS, **out}
    return out


def live_map(name: str, params_path: str | Path | None = None) -> tuple[InputMap, Callable[[str], int]]:
    """The input map ``name`` (shipped name or TOML file) made ready for HIL_ACTUATOR_CONTROLS, and
    each source's channel: through the PX4 parameters of ``params_path`` (default: the shipped
    airframe) when the map needs them (its geometry from them, PX4 actuator names) or a file is
    given. Raises :class:`heli_sitl.inputmap.InputMapError` or :class:`Px4ParamsError`."""
    from heli_sitl import inputmap as im

    imap = im.load(name)
    if im.needs_px4(imap) or params_path is not None:
        return im.px4_live(imap, read_params(params_path))
    return imap, im.control_channel
