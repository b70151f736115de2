"""The ``absorber_run`` record's content: how a run was made, so that the recording alone says it."""

from __future__ import annotations

import functools
import hashlib
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from . import __version__
from .params import Scenario, to_dict


@functools.cache
def numerics_identity() -> str:
    """The interpreter and the libraries a run's arithmetic goes through, by version: Python, NumPy, and numba
    with llvmlite for the compiled kernels (``numba off`` where they run as Python: not installed, or
    ``ABSORBER_JIT=0``; `physics.kernel.jit_unavailable`)."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    from .physics.kernel import jit_unavailable

    def of(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "absent"

    parts = [f"python {platform.python_version()}", f"numpy {of('numpy')}"]
    parts += ["numba off"] if jit_unavailable() else [f"numba {of('numba')}", f"llvmlite {of('llvmlite')}"]
    return ", ".join(parts)


@functools.cache
def code_identity() -> str:
    """What computes a run's numbers: the package version, a digest of every module's source, and the numerical
    stack (`numerics_identity`): ``0.1.0+3f9a2c1d8e07 (python 3.11.2, numpy 2.1.3, numba 0.60.0, llvmlite
    0.43.0)``. Two installs with one identity give the same numbers; a Dask worker with another one is refused,
    and so is a resume by another (a campaign would mix two codes' results in one table)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py"), key=lambda q: q.relative_to(root).as_posix()):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return f"{__version__}+{h.hexdigest()[:12]} ({numerics_identity()})"


def run_metadata(s: Scenario, controller: str, **extra: Any) -> dict[str, Any]:
    """Scenario (full dict), controller name and settings, seed, package version, creation time, extras,
    and the scenario's feasible optimum (`oracle.feasible_optimum`, so that analysis need not redo it).

    The launcher writes this as JSON and passes it to the recorder (``--metadata-json``).
    """
    from .control import ControllerConfig
    from .oracle import feasible_optimum

    cfg = ControllerConfig.from_scenario(s)
    settings = {k: v for k, v in asdict(cfg).items() if k != "gas"}
    return {
        "scenario": s.to_dict(),
        "scenario_name": s.name,
        "controller": controller,
        "controller_settings": {"scenario.controller": to_dict(s.controller), "config": settings},
        "seed": s.control.seed,
        "version": __version__,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "oracle": asdict(feasible_optimum(s)),
        **extra,
    }
