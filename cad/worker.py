"""Child-process entry point of `cad.sandbox`: a pickled request on stdin, a pickled answer on stdout.

The kernel writes progress messages to stdout; they are sent to stderr so that stdout carries only
the answer.
"""

from __future__ import annotations

import os
import pickle
import sys


def main() -> int:
    answer_fd = os.dup(1)
    os.dup2(2, 1)
    request = pickle.loads(sys.stdin.buffer.read())
    from .errors import CadError
    from .features import extract_step_bytes

    result: tuple[str, object]
    try:
        if request.get("task") == "cranfield":
            from .cranfield import _cranfield_task

            result = ("ok", _cranfield_task(request["dims"]))
        elif request.get("task") == "cranfield_files":
            from .cranfield import _cranfield_files_task

            result = ("ok", _cranfield_files_task(request["dims"]))
        else:
            result = ("ok", extract_step_bytes(request["data"], request["source"], request["options"]))
    except CadError as exc:
        result = ("error", (type(exc).__name__, exc.detail))
    except MemoryError:
        result = ("error", ("MemoryError", "out of memory"))
    with os.fdopen(answer_fd, "wb") as out:
        pickle.dump(result, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
