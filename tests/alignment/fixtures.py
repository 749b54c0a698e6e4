"""JSON feature fixtures for the alignment tests, so that they run without the kernel.

`data/parts.json` holds the constructed parts of `builders.py` the correction tests use, and
`data/cranfield.json` the seven Cranfield products (`cadloc.cad.cranfield`), each as the contract's
PartFeatures document with its mesh, written by the builders through STEP and the extractor. Regenerate
them (with the kernel) after a change to the builders or to feature extraction:

    .venv/bin/python -m tests.alignment.fixtures

`test_fixtures.py` checks, where the kernel is available, that they still match what the builders give.
"""

from __future__ import annotations

import json
import tempfile
from functools import cache
from pathlib import Path
from typing import Any

from cadloc.cad.model import PartFeatures

DATA = Path(__file__).parent / "data"
FILES = {"parts": DATA / "parts.json", "cranfield": DATA / "cranfield.json"}


def part_shapes() -> dict[str, Any]:
    """The constructed test parts, by name (build123d shapes, mm)."""
    from build123d import Align, Box, BuildPart, Cylinder, Locations, Mode

    from .builders import base_plate, bracket, collared_pin, plain_pin, square_peg

    with BuildPart() as keyed:  # a block on two pegs of different sizes: fits one way only
        Box(60, 15, 5, align=(Align.CENTER, Align.CENTER, Align.MIN))
        with Locations((-20, 0, -10)):
            Cylinder(2.9, 10, align=(Align.CENTER, Align.CENTER, Align.MIN))
        with Locations((20, 0, -10)):
            Cylinder(4.9, 10, align=(Align.CENTER, Align.CENTER, Align.MIN))
    with BuildPart() as plate_keyed:  # the keyed block's plate: holes D6 and D10
        Box(100, 60, 10, align=(Align.CENTER, Align.CENTER, Align.MIN))
        for x, r in ((-20, 3.0), (20, 5.0)):
            with Locations((x, 0, 0)):
                Cylinder(r, 10, align=(Align.CENTER, Align.CENTER, Align.MIN), mode=Mode.SUBTRACT)
    return {
        "plate2": base_plate(round_holes=[(-30, 0), (30, 0)]),
        "plate_sq": base_plate(square_holes=[(20, 0)]),
        "plate_pair": base_plate(round_holes=[(-15, 0), (15, 0)]),
        "plate_near": base_plate(round_holes=[(0, 0), (30, 0)]),
        "plate_blind": base_plate(blind=[((0, 0), 8.0)], thickness=20.0),
        "plate_keyed": plate_keyed.part,
        "pin": collared_pin(),
        "plain_pin": plain_pin(),
        "bracket": bracket(),
        "square_peg": square_peg(),
        "keyed": keyed.part,
    }


def build(which: str) -> dict[str, PartFeatures]:
    """The fixture's features made afresh with the kernel."""
    if which == "cranfield":
        from cadloc.cad.cranfield import cranfield_features

        return cranfield_features()
    from .builders import features

    with tempfile.TemporaryDirectory() as tmp:
        return {name: features(shape, name, Path(tmp)) for name, shape in part_shapes().items()}


@cache
def load(which: str) -> dict[str, PartFeatures]:
    """The fixture's features, by name (no kernel)."""
    docs = json.loads(FILES[which].read_text())
    return {name: PartFeatures.from_dict(d) for name, d in docs.items()}


def regenerate() -> None:
    DATA.mkdir(exist_ok=True)
    for which, path in FILES.items():
        docs = {name: pf.to_dict(mesh=True) for name, pf in build(which).items()}
        path.write_text(json.dumps(docs, separators=(",", ":")) + "\n")
        print(f"wrote {path} ({path.stat().st_size // 1024} KiB, {len(docs)} parts)")


if __name__ == "__main__":
    regenerate()
