"""A study folder the user cannot write: ``verify`` checks and reports without repairing (exit as
the findings say: 0 sound, 3 broken), and ``run`` into it is one line and exit 3, nothing after.

Read-only for real: as root chmod does not stop a write, so each command runs in a private mount
namespace (``unshare -m``; ``unshare -r -m`` for another user) where the folder is bind-mounted
read-only.  A broken run is made by overwriting bytes of its row group (its page checksum fails);
"nothing repaired" is the folder's bytes before and after.
"""
from __future__ import annotations

import hashlib
import os
import shlex
import subprocess
import sys

import pytest

UNSHARE = ["unshare", "-m"] if os.geteuid() == 0 else ["unshare", "-r", "-m"]


@pytest.fixture(scope="module")
def namespaces():
    done = subprocess.run([*UNSHARE, "sh", "-c", "mount -t tmpfs none /mnt && true"], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"no private mount namespace here ({' '.join(UNSHARE)}: {done.stderr.strip()[:200]}), "
                    "so no read-only folder for root")


def read_only(doe, folder, *args: str) -> subprocess.CompletedProcess:
    """``vdop-doe ARGS`` with ``folder`` read-only (the command itself as ``python -m pipeline.cli``)."""
    d = shlex.quote(str(folder))
    command = " ".join(shlex.quote(a) for a in (sys.executable, "-m", "pipeline.cli", *map(str, args)))
    script = f"mount --bind {d} {d} && mount -o remount,bind,ro {d} && exec {command}"
    return subprocess.run([*UNSHARE, "sh", "-c", script], capture_output=True, text=True, timeout=120,
                          env=doe.cli_env(), cwd=doe.tmp_path)


def digest(folder) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def finished(doe):
    """A finished 3-run study (reference solver: one batch file a run) in results/small."""
    study = doe.write_study()
    doe.cli("run", study, "--no-rrd", "--out", "results", rc=0)
    return study, doe.tmp_path / "results" / "small"


def test_verify_reads_a_sound_read_only_folder(doe, namespaces, finished):
    _, folder = finished
    before = digest(folder)
    done = read_only(doe, folder, "verify", folder)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout == f"{folder}: 3 run(s) verified, every file sound\n"
    assert done.stderr.count("\n") == 1 and "checked without repairing" in done.stderr, done.stderr
    assert "Read-only file system" in done.stderr and "Traceback" not in done.stderr
    assert digest(folder) == before


def test_verify_reports_a_broken_run_of_a_read_only_folder_and_repairs_nothing(doe, namespaces, finished):
    _, folder = finished
    first = sorted((folder / "timeseries").glob("batch-*.parquet"))[0]
    data = bytearray(first.read_bytes())
    data[300:400] = b"\xff" * 100                   # inside the first row group's pages
    first.write_bytes(bytes(data))
    before = digest(folder)
    done = read_only(doe, folder, "verify", folder)
    assert done.returncode == 3, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 2 and lines[0].startswith("  broken: run ") and first.name in lines[0]
    assert lines[1].startswith(f"{folder}: 3 run(s) checked, 1 broken") and "nothing repaired" in lines[1]
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert digest(folder) == before                 # nothing written, nothing removed
    # where it can be written, verify takes the broken run out (as before)
    repaired = doe.cli("verify", folder, rc=3)
    assert "1 broken (taken out of the store)" in repaired.stdout
    assert doe.cli("verify", folder, rc=0).stdout == f"{folder}: 2 run(s) verified, every file sound\n"


# each starts two workers early, as any run that may have work does: flags that ask for work, or --set
FLAG_SETS = (("--rerun-all",), ("--set", "seed=7"), ("--rerun-failed",), ("--set", "seed=8"), ("--rerun-failed",),
             ("--rerun-all",))


def test_a_run_into_a_read_only_folder_is_one_line_and_nothing_after(doe, namespaces, finished):
    """The workers are started early (the start call sent to the pool) and stopped at once when the
    folder cannot be locked: a call still on loky's queue at the shutdown made its manager thread
    print a KeyError traceback after the line (a race), so there are several tries."""
    study, folder = finished
    before = digest(folder)
    for flags in FLAG_SETS:
        done = read_only(doe, folder, "run", study, "--no-rrd", "--out", "results", "--jobs", "2", *flags)
        assert done.returncode == 3, done.stdout + done.stderr
        assert done.stdout == ""
        assert done.stderr.count("\n") == 1, (flags, done.stderr)
        assert done.stderr.startswith("error: ") and "Read-only file system" in done.stderr
    assert digest(folder) == before
