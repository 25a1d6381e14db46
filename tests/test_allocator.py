"""glibc's allocator as ``import enoto`` sets it (enoto.machine.allocator): a large buffer freed by a worker
thread is reused without new page faults, ``ENOTO_MALLOC=system`` opts out, and a run computes
the same numbers either way."""

import json
import os
import platform
import subprocess
import sys

import pytest

from enoto.run.logger import read_metrics

pytestmark = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")

_FAULTS = """
import ctypes, json, resource, threading
import enoto, enoto.machine.allocator
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, (ctypes.c_size_t,)
libc.free.argtypes = (ctypes.c_void_p,)
size, faults = 256 << 20, []
def rounds():  # as XLA's scratch buffer: allocated, written, freed, once per call, by a worker thread
    for _ in range(4):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        p = libc.malloc(size)
        ctypes.memset(p, 1, size)
        libc.free(p)
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
t = threading.Thread(target=rounds)
t.start(); t.join()
applied = enoto.machine.allocator.reuse_freed_memory()
print(json.dumps({"applied": applied, "faults": faults[1:], "pages": size // 4096}))
"""


def _python(code: str, malloc: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "ENOTO_MALLOC"}
    if malloc is not None:
        env["ENOTO_MALLOC"] = malloc
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_worker_threads_freed_buffer_is_reused_without_page_faults():
    tuned, system = _python(_FAULTS, None), _python(_FAULTS, "system")
    assert tuned["applied"] is True and system["applied"] is False
    # tuned: the second and later rounds find the 256 MiB already mapped (a few faults at most);
    # glibc's default maps it anew every round (one fault per 4 KiB page, fewer with huge pages)
    assert max(tuned["faults"]) < tuned["pages"] // 50, tuned
    assert min(system["faults"]) > max(tuned["faults"]), (tuned, system)


def test_runs_compute_the_same_with_and_without_it(tmp_path, hopper_file):
    """Cal-QL's online phase (one jitted call per step, the path the setting speeds up), two
    processes that differ only in ENOTO_MALLOC: every logged loss and score is the same."""
    records = {}
    for malloc in ("", "system"):
        out = tmp_path / (malloc or "tuned")
        env = {**os.environ, "ENOTO_MALLOC": malloc}
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "enoto.cli",
                "run",
                "--method",
                "calql",
                "--dataset",
                str(hopper_file),
                "--env",
                "Hopper-v5",
                "--out",
                str(out),
                "--preset",
                "smoke",
                "--no-progress",
                "--online-steps",
                "200",
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert proc.returncode == 0, proc.stderr
        drop = {"time", "updates_per_sec", "env_steps_per_sec"}  # the clock's, not the computation's
        records[malloc] = [{k: v for k, v in r.items() if k not in drop} for r in read_metrics(out / "metrics.jsonl")]
    assert any(r["kind"] == "train" and r["phase"] == "online" for r in records[""])
    assert records[""] == records["system"]
