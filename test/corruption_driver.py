"""Runs the commands of the corruption campaign, each in a child forked from this process.

    python test/corruption_driver.py JOBS.json RESULTS.json

JOBS.json: {"jobs": a list of {"cmd": "inspect" | "replayer" | "dataset", "argv": [...],
"stdout": path, "stderr": path}, "warm": a list of [cmd, argv] run here first}. Each job
runs as its console script would (``eva_ros inspect``, ``replayer``, ``eva_ros
dataset``): its ``main()`` in a child process with stdout and stderr in the given files,
an uncaught exception printed as a traceback with exit status 1, as the interpreter
does. Forking from one process that has imported the
commands (and run the numba kernels once) costs ~10 ms a job instead of the 1.5-2 s of a
fresh interpreter, so the campaign can try many inputs. ``rclpy.init`` only happens in
the children: nothing of DDS exists here when they fork.

RESULTS.json: per job, {"rc": exit status (negative: killed by that signal), "hang":
true when it ran past TIMEOUT_S and was killed, "seconds": wall time}.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import sys
import time
import traceback
from pathlib import Path

TIMEOUT_S = 30.0
"""A job still running after this long is killed and counted as a hang."""

JOBS_AT_ONCE = 2


def _mains():
    from eva_ros import cli
    from eva_ros.nodes import replayer

    return {'inspect': lambda argv: cli.main(['inspect', *argv]),
            'dataset': lambda argv: cli.main(['dataset', *argv]),
            'replayer': replayer.main}


def _child(main, job) -> None:
    """In the forked child: run ``main(argv)`` as a console script; never returns."""
    code = 1
    try:
        out = os.open(job['stdout'], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        err = os.open(job['stderr'], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(out, 1)
        os.dup2(err, 2)
        try:
            result = main(job['argv'])
            code = 0 if result is None else int(result)
        except SystemExit as exc:  # argparse, sys.exit()
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:
            traceback.print_exc()
            code = 1
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)


def warm_up(main, argv: list[str]) -> None:
    """Run a command once here (numba kernels loaded, lazy imports done), output dropped."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        main(argv)


def run(jobs: list[dict], warm: list[tuple[str, list[str]]]) -> list[dict]:
    mains = _mains()
    for cmd, argv in warm:
        warm_up(mains[cmd], argv)
    results: list[dict] = [{} for _ in jobs]
    running: dict[int, tuple[int, float]] = {}  # pid -> (job index, start)
    pending = list(range(len(jobs)))
    while pending or running:
        while pending and len(running) < JOBS_AT_ONCE:
            i = pending.pop(0)
            pid = os.fork()
            if pid == 0:
                _child(mains[jobs[i]['cmd']], jobs[i])
            running[pid] = (i, time.monotonic())
        for pid, (i, start) in list(running.items()):
            done, status = os.waitpid(pid, os.WNOHANG)
            elapsed = time.monotonic() - start
            if done:
                results[i] = {'rc': os.waitstatus_to_exitcode(status), 'hang': False,
                              'seconds': round(elapsed, 3)}
                del running[pid]
            elif elapsed > TIMEOUT_S:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                results[i] = {'rc': -signal.SIGKILL, 'hang': True, 'seconds': round(elapsed, 3)}
                del running[pid]
        time.sleep(0.005)
    return results


def main() -> int:
    spec = json.loads(Path(sys.argv[1]).read_text())
    results = run(spec['jobs'], [(cmd, argv) for cmd, argv in spec.get('warm', [])])
    Path(sys.argv[2]).write_text(json.dumps(results))
    return 0


if __name__ == '__main__':
    sys.exit(main())
