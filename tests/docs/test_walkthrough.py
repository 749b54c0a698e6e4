"""docs/walkthrough.md, run verbatim: its `sh` blocks in order, in one shell, in an empty directory."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DOC = Path(__file__).resolve().parents[2] / "docs" / "walkthrough.md"


def blocks(text: str) -> list[str]:
    """The page's `sh` code blocks, in order."""
    return re.findall(r"^```sh\n(.*?)^```$", text, flags=re.S | re.M)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_the_page_has_the_steps_it_promises():
    got = blocks(DOC.read_text())
    assert len(got) == 6
    script = "\n".join(got)
    for command in ("cadloc cranfield", "cadloc features", "cadloc assembly", "cadloc correct", "cadloc serve"):
        assert command in script
    assert "/v1/assemblies/$ASSEMBLY/corrections" in script


@pytest.mark.slow
@pytest.mark.skipif(not (shutil.which("curl") and shutil.which("jq")), reason="the page needs curl and jq")
def test_walkthrough_runs_verbatim(tmp_path):
    script = "set -euo pipefail\n" + "\n".join(blocks(DOC.read_text()))
    env = dict(
        os.environ, PORT=str(_free_port()), PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"
    )
    env.pop("CADLOC_DATABASE_URL", None)
    # Output to files, not pipes: the server the page starts in the background has children (its pools)
    # that would hold a pipe open after the page's `kill %1`, and a read to EOF would wait for them.
    out_path, err_path = tmp_path / "stdout.txt", tmp_path / "stderr.txt"
    with open(out_path, "w") as out_f, open(err_path, "w") as err_f:
        proc = subprocess.Popen(
            ["bash", "-c", script], cwd=tmp_path, env=env, stdout=out_f, stderr=err_f, start_new_session=True
        )
        try:
            proc.wait(timeout=600)
        except subprocess.TimeoutExpired:
            pytest.fail("the walkthrough did not finish in 600 s: " + err_path.read_text()[-3000:])
        finally:
            try:  # whatever the page left running (the server, if it failed before `kill %1`; its pools)
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    out, err = out_path.read_text(), err_path.read_text()
    assert proc.returncode == 0, err[-3000:]

    assembly = json.loads((tmp_path / "assembly.json").read_text())
    cli = json.loads((tmp_path / "correction.json").read_text())
    http = json.loads((tmp_path / "http-correction.json").read_text())
    names = set(assembly["parts"])
    assert set(cli["parts"]) == names == set(http["parts"])
    # The table and the jq listings the page prints name every instance.
    for name in names:
        assert re.search(rf"^{name}\s+(corrected|low_confidence|infeasible|unobserved)", out, flags=re.M), name
    # The CLI and the service give the same correction.
    for name in names:
        a, b = cli["parts"][name], http["parts"][name]
        assert a["status"] == b["status"], name
        assert np.allclose(a["pose"]["position"], b["pose"]["position"], atol=1e-9), name
        assert np.allclose(a["pose"]["orientation"], b["pose"]["orientation"], atol=1e-9), name
        assert abs(a["confidence"] - b["confidence"]) < 1e-9, name
    # The base stays where its fixture holds it; every other part was moved onto its targets.
    assert np.allclose(cli["parts"][assembly["base"]]["pose"]["position"], [0.0, 0.0, 0.0], atol=1e-12)
    # As the page says: every part comes out corrected on this draw.
    assert all(p["status"] == "corrected" for p in cli["parts"].values()), cli["parts"]
