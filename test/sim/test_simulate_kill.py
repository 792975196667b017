"""``eva_ros simulate --jobs 2`` killed with SIGKILL takes its workers with it (issue 14,
defect 12): a real process tree, its parent killed, its workers gone within seconds."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow,  # a few seconds of simulation before the kill
              pytest.mark.skipif(not Path('/proc/self/stat').is_file(),
                                 reason='reads the process table from /proc')]


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process, or None when it is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(')') + 2:].split()  # the name may hold spaces
    return fields[0], int(fields[1])


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes()
    except (FileNotFoundError, ProcessLookupError):
        return b''


def children(pid: int) -> list[int]:
    """The live processes whose parent is ``pid``."""
    out = []
    for entry in Path('/proc').iterdir():
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None and st[1] == pid and st[0] != 'Z':
                out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] != 'Z'  # a zombie has died (its new parent reaps it)


def wait_for(condition, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            pytest.fail(f'timed out after {timeout_s} s waiting for {what}')
        time.sleep(0.05)


def completed(out: Path) -> set[str]:
    """The bags of ``out`` written to the end (renamed into place)."""
    return {p.parent.name for p in out.glob('throw_*/metadata.yaml')}


def test_sigkill_of_simulate_ends_its_workers(tmp_path):
    # Full-length recordings (a few seconds each): the kill comes while a worker is
    # writing a bag (its hidden .partial folder exists), the other one simulating.
    out = tmp_path / 'sim'
    cmd = [sys.executable, '-m', 'eva_ros.cli', 'simulate', '--out', str(out), '-n', '8',
           '--jobs', '2', '--no-progress']
    with open(tmp_path / 'stderr.txt', 'wb') as err:
        parent = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
    workers: list[int] = []

    def two_workers() -> list[int] | None:
        found = children(parent.pid)
        return found if len(found) >= 2 else None

    try:
        workers = wait_for(two_workers, 60, 'two worker processes')
        wait_for(lambda: list(out.glob('.*.partial')), 120, 'a bag being written')
        assert parent.poll() is None, 'simulate ended before it could be killed'
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)
        at_kill = completed(out)
        deadline = time.monotonic() + 5
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = [w for w in workers if alive(w)]
        assert left == [], f'workers {left} outlived their killed parent by 5 s'
        # Gone at once, not after finishing their bags.
        assert completed(out) == at_kill
        assert not (out / 'manifest.json').exists()
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(10)
        for w in workers:  # the test's own processes, by pid (if the pid is still theirs)
            if alive(w) and b'eva_ros.cli' in _cmdline(w):
                os.kill(w, signal.SIGKILL)
