"""The NIST MBE PMI test models (../shared/data/nist): real CAD from real exporters.

These files have no machine-readable ground truth. The table below is a *regression record* of what
our extraction finds (holes grouped by diameter in mm, through holes, polygonal holes, pegs, plane
groups), taken when the extraction was written and checked by eye against the parts' visible design
(for example CTC 01's pattern of 4 x D35, 4 x D25 and 2 x D20 holes, CTC 03 and FTC 06-09 in inches):
a change in these figures is a change in behaviour to look at, not necessarily a bug. The invariants
(every file imports, units, plausible sizes, openings consistent with through or blind) hold always.
"""

import collections
import hashlib
from pathlib import Path

import numpy as np
import pytest

from cadloc.cad.features import PART_ID_PATTERN, ExtractOptions, extract_step_bytes

NIST = Path(__file__).resolve().parents[3] / "shared" / "data" / "nist"

RECORDED = {
    "nist_ctc_01_asme1_rd.stp": {
        "units": "mm",
        "holes": {"20.00": 2, "25.00": 4, "35.00": 4},
        "through": 8,
        "poly": 1,
        "pegs": 1,
        "planes": 60,
    },
    "nist_ctc_02_asme1_rc.stp": {
        "units": "mm",
        "holes": {"10.10": 30, "12.00": 2, "22.00": 6, "40.00": 2, "52.00": 2, "8.38": 42},
        "through": 10,
        "poly": 2,
        "pegs": 1,
        "planes": 109,
    },
    "nist_ctc_03_asme1_rc.stp": {
        "units": "inch",
        "holes": {"11.13": 4, "15.88": 4, "27.05": 1, "38.10": 1, "4.78": 4, "50.80": 1},
        "through": 15,
        "poly": 0,
        "pegs": 0,
        "planes": 63,
    },
    "nist_ctc_04_asme1_rd.stp": {
        "units": "mm",
        "holes": {"10.00": 4, "10.11": 4, "12.00": 4, "12.10": 2, "14.00": 30, "6.65": 12},
        "through": 34,
        "poly": 4,
        "pegs": 0,
        "planes": 84,
    },
    "nist_ctc_05_asme1_rd.stp": {
        "units": "inch",
        "holes": {"10.72": 6, "19.05": 10, "254.00": 1, "7.94": 4},
        "through": 10,
        "poly": 0,
        "pegs": 2,
        "planes": 39,
    },
    "nist_ftc_06_asme1_rd.stp": {
        "units": "inch",
        "holes": {"10.54": 4, "14.29": 2, "6.35": 2, "7.14": 4},
        "through": 10,
        "poly": 0,
        "pegs": 8,
        "planes": 46,
    },
    "nist_ftc_07_asme1_rd.stp": {
        "units": "inch",
        "holes": {"15.08": 4, "22.23": 3, "4.39": 4, "6.35": 8, "7.14": 4},
        "through": 15,
        "poly": 0,
        "pegs": 0,
        "planes": 51,
    },
    "nist_ftc_08_asme1_rc.stp": {
        "units": "inch",
        "holes": {"5.41": 10, "5.79": 2, "6.03": 4, "6.15": 2, "6.35": 2},
        "through": 20,
        "poly": 4,
        "pegs": 1,
        "planes": 60,
    },
    "nist_ftc_09_asme1_rd.stp": {
        "units": "inch",
        "holes": {"19.05": 1, "3.97": 7, "5.61": 2, "5.94": 4, "6.35": 10, "7.14": 3, "8.00": 2},
        "through": 29,
        "poly": 1,
        "pegs": 0,
        "planes": 48,
    },
    "nist_ftc_10_asme1_rb.stp": {
        "units": "mm",
        "holes": {"2.46": 6, "2.50": 8, "3.50": 6, "5.50": 2, "6.00": 4, "7.00": 4},
        "through": 22,
        "poly": 1,
        "pegs": 0,
        "planes": 36,
    },
    "nist_ftc_11_asme1_rb.stp": {"units": "mm", "holes": {"32.00": 1}, "through": 1, "poly": 0, "pegs": 1, "planes": 2},
}

pytestmark = pytest.mark.skipif(not NIST.is_dir(), reason=f"the NIST corpus is not at {NIST}")


def test_corpus_is_the_pinned_one():
    sums = dict(line.split()[::-1] for line in (NIST / "SHA256SUMS").read_text().splitlines() if line.strip())
    for name in RECORDED:
        assert hashlib.sha256((NIST / name).read_bytes()).hexdigest() == sums[name]


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_nist_file(name):
    data = (NIST / name).read_bytes()
    (pf,) = extract_step_bytes(data, name, ExtractOptions(mesh=False))
    # invariants
    size = float(np.linalg.norm(np.ptp(np.vstack([np.vstack(p.outline) for p in pf.planes]), axis=0)))
    assert 0.01 < size < 2.0  # metres: these are parts of a few cm to a few dm
    assert pf.mass.volume > 0
    # no kernel auto-names (`=>[0:1:1:2]`, `SOLID`): the unnamed instance takes its product's name
    assert pf.name == pf.product and pf.product not in ("", "SOLID") and "=>" not in pf.name
    assert PART_ID_PATTERN.match(pf.id) and "/" not in pf.id
    for h in pf.holes:
        assert 0 < h.radius < size and 0 < h.depth <= size
        assert len(h.openings) == (2 if h.through else 1)
        for o in h.openings:
            assert np.linalg.norm(o.direction) == pytest.approx(1.0)
    # regression record
    got = {
        "units": pf.source_units,
        "holes": dict(sorted(collections.Counter(f"{h.radius * 2e3:.2f}" for h in pf.holes).items())),
        "through": sum(h.through for h in pf.holes),
        "poly": len(pf.polygonal_holes),
        "pegs": len(pf.pegs),
        "planes": len(pf.planes),
    }
    assert got == RECORDED[name]
