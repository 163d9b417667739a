"""One long-lived worker process of the local pool: ``python -m shadingrig.batch._pool_worker``.

It reads one JSON request per line on stdin (``{"id": ..., "spec": {...}}``;
``{"stop": true}`` or end of file ends it) and answers one JSON line per
request on its original stdout (``{"id": ..., "result": {...}}``); whatever
else is printed to stdout goes to stderr, which the pool sends to a log file.
The process imports JAX once, so each problem shape compiles once per worker
(and JAX's persistent compilation cache, ``SHADINGRIG_JAX_CACHE``, is shared
by all of them).

A module of its own, which the package's ``__init__`` does not import: run
with ``-m``, a module the package had already imported would run twice
(and ``runpy`` would warn on the worker's log).
"""

from __future__ import annotations

import json
import os
import sys

from ._runner import run_batch_job
from ._threads import limit_threads_in_process


def main() -> int:
    """The worker loop."""
    proto = os.fdopen(os.dup(1), "w", buffering=1, encoding="utf-8")
    os.dup2(2, 1)  # stray prints, C libraries included, go to the log, not the protocol
    sys.stdout = sys.stderr
    limit_threads_in_process()

    from shadingrig.fit import enable_compilation_cache  # JAX loads here, after the limits

    enable_compilation_cache()

    def send(msg: dict) -> None:
        proto.write(json.dumps(msg) + "\n")
        proto.flush()

    send({"event": "ready", "pid": os.getpid()})
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        msg = json.loads(line)
        if msg.get("stop"):
            break
        send({"id": msg["id"], "result": run_batch_job(msg["spec"])})
    return 0


if __name__ == "__main__":
    sys.exit(main())
