"""Feature extraction in a child process with a time and memory limit.

The OpenCascade kernel can crash or hang on hostile files; run here, that fails one file with a
`KernelCrash`, `KernelTimeout` or `KernelMemoryError` and leaves the caller alive. The child is a
fresh interpreter started with `subprocess` (not `multiprocessing`), so this also works from daemonic
processes such as Dask's nanny workers.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .errors import ERROR_TYPES, FeatureExtractionError, KernelCrash, KernelMemoryError, KernelTimeout, StepFileNotFound
from .features import ExtractOptions
from .model import PartFeatures

DEFAULT_TIMEOUT = 120.0
DEFAULT_MEMORY_MB = 4096

DEFAULT_OPTIONS = ExtractOptions()


def _limit_memory(memory_mb: int) -> Callable[[], None]:
    def apply() -> None:
        import resource

        limit = memory_mb * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        os.setsid()

    return apply


def extract_sandboxed(
    data: bytes,
    source: str = "<bytes>",
    options: ExtractOptions = DEFAULT_OPTIONS,
    timeout: float = DEFAULT_TIMEOUT,
    memory_mb: int = DEFAULT_MEMORY_MB,
) -> list[PartFeatures]:
    """`features.extract_step_bytes` in a child process; the same result or the same `CadError`."""
    request = {"data": data, "source": source, "options": options}
    parts = run_in_child(request, source, timeout, memory_mb)
    assert isinstance(parts, list)
    return parts


def run_in_child(
    request: dict[str, Any], source: str, timeout: float = DEFAULT_TIMEOUT, memory_mb: int = DEFAULT_MEMORY_MB
) -> Any:
    """Run one worker request (see `worker.main`) in a fresh, limited child process; its answer (what
    the task returns: the parts, or the Cranfield task's dict)."""
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "cadloc.cad.worker"],
            input=pickle.dumps(request),
            capture_output=True,
            timeout=timeout,
            preexec_fn=_limit_memory(memory_mb),
        )
    except subprocess.TimeoutExpired:
        raise KernelTimeout(source, f"the CAD kernel did not finish reading the file within {timeout:g} s") from None
    if proc.returncode != 0:
        if proc.returncode < 0:
            sig = signal.Signals(-proc.returncode).name
            raise KernelCrash(source, f"the CAD kernel crashed ({sig}) while reading the file")
        if b"MemoryError" in proc.stderr or b"std::bad_alloc" in proc.stderr:
            raise KernelMemoryError(source, f"reading the file needed more than {memory_mb} MB")
        raise KernelCrash(source, f"the CAD kernel's process failed (exit {proc.returncode})")
    try:
        kind, payload = pickle.loads(proc.stdout)
    except Exception:
        raise KernelCrash(source, "the CAD kernel's process returned no result") from None
    if kind == "ok":
        return payload
    name, detail = payload
    if name == "MemoryError":
        raise KernelMemoryError(source, f"reading the file needed more than {memory_mb} MB")
    raise ERROR_TYPES.get(name, FeatureExtractionError)(source, detail)


def extract_file(
    path: str | Path,
    options: ExtractOptions = DEFAULT_OPTIONS,
    timeout: float = DEFAULT_TIMEOUT,
    memory_mb: int = DEFAULT_MEMORY_MB,
) -> list[PartFeatures]:
    """Read a STEP file from disk and extract it in a child process."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except (FileNotFoundError, IsADirectoryError, PermissionError, NotADirectoryError):
        raise StepFileNotFound(str(path), "no such readable file") from None
    return extract_sandboxed(data, str(path), options, timeout, memory_mb)
