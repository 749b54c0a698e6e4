"""Feature extraction time against the bare kernel read of the same STEP file.

For every NIST file (tests/data/nist), in this one process and run, each the best of --repeat runs
(wall-clock, `time.perf_counter`; the bare read and ours run in turn, so that a changing load on a
shared machine falls on both):

- bare: the kernel's XDE read of the file with the same reader, settings and document our import uses
  (length unit, modes, auto-naming off): `ReadFile` and `Transfer`, nothing else;
- ours: `extract_step_bytes` on the file's bytes, i.e. everything a caller gets: the checks of the
  bytes, the same read and transfer, the assembly walk and names, and the feature extraction of every
  part (mesh excluded: no figure comes from it; areas, volume and inertia are integrated from the
  faces' boundaries, see cad/integrals.py);
- mesh: the tessellation alone, for reference.

The target (issue 10, item 5): extraction at most 1.25x the bare read on the two largest files, i.e.
bare / ours >= 0.8 in the last JSON line.

    .venv/bin/python benchmarks/features.py [--repeat 3] [--dir tests/data/nist]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from cadloc.cad.features import ExtractOptions, extract_step_bytes
from cadloc.cad.mesh import tessellate
from cadloc.cad.step_import import _init_kernel_units, _transfer_without_auto_names, quiet_stdout, read_step_bytes

TARGET = 1 / 1.25


def bare_read(path: Path) -> None:
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDocStd import TDocStd_Document
    from OCP.UnitsMethods import UnitsMethods_LengthUnit
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    _init_kernel_units()
    doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
    XCAFDoc_DocumentTool.SetLengthUnit_s(doc, 1.0, UnitsMethods_LengthUnit.UnitsMethods_LengthUnit_Millimeter)
    reader = STEPCAFControl_Reader()
    reader.SetNameMode(True)
    for off in (
        reader.SetColorMode,
        reader.SetLayerMode,
        reader.SetPropsMode,
        reader.SetGDTMode,
        reader.SetMatMode,
        reader.SetViewMode,
    ):
        off(False)
    reader.ReadFile(str(path))
    _transfer_without_auto_names(reader, doc)


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def best(fn, repeat: int) -> float:
    return min(timed(fn) for _ in range(repeat))


def best_interleaved(a, b, repeat: int) -> tuple[float, float]:
    """The best of `repeat` runs of a and of b, run in turn (a, b, a, b, ...): a load that changes on a
    shared machine falls on both alike."""
    ta, tb = [], []
    for _ in range(repeat):
        ta.append(timed(a))
        tb.append(timed(b))
    return min(ta), min(tb)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=str(Path(__file__).resolve().parents[1] / "tests" / "data" / "nist"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    files = sorted(Path(args.dir).glob("*.stp"))
    rows = []
    with quiet_stdout():
        for f in files:
            data = f.read_bytes()
            bare, ours = best_interleaved(
                lambda f=f: bare_read(f),
                lambda f=f, data=data: extract_step_bytes(data, f.name, ExtractOptions(mesh=False)),
                args.repeat,
            )
            shape = read_step_bytes(data, f.name).instances[0].shape
            mesh = best(lambda shape=shape: tessellate(shape), 1)
            rows.append((f.name, len(data), bare, ours, mesh))
    print(f"{'file':<28}{'bytes':>9}{'bare s':>9}{'ours s':>9}{'added':>8}{'mesh s':>9}")
    for name, size, bare, ours, mesh in rows:
        print(f"{name:<28}{size:>9}{bare:>9.3f}{ours:>9.3f}{(ours - bare) / bare:>8.0%}{mesh:>9.3f}")
    largest = sorted(rows, key=lambda r: -r[1])[:2]
    bare = sum(r[2] for r in largest)
    ours = sum(r[3] for r in largest)
    print(
        f"largest two files ({', '.join(r[0] for r in largest)}): bare {bare:.3f} s, ours {ours:.3f} s, "
        f"extraction adds {(ours - bare) / bare:.0%} (target at most 25%)"
    )
    print(
        json.dumps(
            {
                "benchmark": "features",
                "ours": round(ours, 4),
                "baseline": round(bare, 4),
                "baseline_name": "bare XDE read and transfer (STEPCAFControl_Reader), same files",
                "unit": "s",
                "ratio": round(bare / ours, 4),
                "target": TARGET,
            }
        )
    )


if __name__ == "__main__":
    main()
