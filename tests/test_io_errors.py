"""I/O errors are input errors (issue 12): one line naming the path and the OS's reason, exit 2, nothing left behind.

Real devices, no mocks: /dev/full for a full device (writes fail with ENOSPC), /sys for a read-only
place (sysfs takes no new files, not even from root), /proc for a path that cannot exist.
"""

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from sandbox.cli import main

linux_only = pytest.mark.skipif(not (os.path.exists("/dev/full") and os.path.isdir("/sys/kernel")),
                                reason="needs Linux's /dev/full and /sys")


def _sandbox(*argv, stdout=subprocess.PIPE, cwd=None):
    return subprocess.run([sys.executable, "-m", "sandbox", *argv], stdout=stdout, stderr=subprocess.PIPE,
                          text=True, timeout=60, cwd=cwd)


def _one_line(stderr):
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@linux_only
def test_stdout_on_a_full_device_is_one_line_and_exit_2():
    for argv in (["list"], ["fields", "--markdown"], ["model", "--ratio", "5", "--json"]):
        with open("/dev/full", "w") as full:
            done = _sandbox(*argv, stdout=full)
        assert done.returncode == 2, (argv, done.stderr)
        assert _one_line(done.stderr) == "sandbox: error: standard output: cannot write (No space left on device)"


@linux_only
def test_an_out_that_cannot_be_written_is_refused_before_the_run_and_names_the_path(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    cases = [
        (["run", "smoke", "--set", "duration_s=0.2", "--out", "/sys/sandbox-out"], "/sys/sandbox-out: cannot write"),
        (["run", "smoke", "--set", "duration_s=0.2", "--out", str(blocker / "run")], "is not a directory"),
        (["render", "smoke", "--duration", "0.1", "--size", "160x120", "--out", "/sys/clip.mp4"],
         "/sys/clip.mp4: cannot write"),
        (["render", "smoke", "--duration", "0.1", "--size", "160x120", "--out", "/proc/no/clip.mp4"],
         "/proc/no/clip.mp4: cannot write"),
        (["render", "smoke", "--duration", "0.1", "--size", "160x120", "--out", "/sys/frames"],
         "/sys/frames: cannot write"),
        (["sweep", "smoke", "--ratios", "0.5", "--seeds", "1", "--set", "duration_s=0.2", "--out", "/sys/sweep"],
         "/sys/sweep: cannot write"),
        (["stress", "--quick", "--out", "/sys/stress"], "/sys/stress: cannot write"),
    ]
    for argv, phrase in cases:
        assert main([*argv, "--quiet"]) == 2, argv
        line = _one_line(capsys.readouterr().err)
        assert phrase in line, (argv, line)
    assert [p.name for p in tmp_path.iterdir()] == ["a_file"]


def test_a_csv_that_is_not_utf8_is_one_line(tmp_path, capsys):
    latin = tmp_path / "points.csv"
    latin.write_bytes("density_ratio,velocity_mm_s\n0.2,-9.6\n5,48 \xb5m\n".encode("latin-1"))
    assert main(["model", "--fit", str(latin)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(latin) in line and "not UTF-8" in line
    # a sweep directory whose results.csv is not UTF-8 either
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "results.csv").write_bytes(b"task_id,\xff\xfe\n")
    assert main(["sweep", "smoke", "--ratios", "0.5", "--seeds", "1", "--out", str(sweep), "--quiet"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "results.csv" in line and "not UTF-8" in line
    assert sorted(p.name for p in sweep.iterdir()) == ["results.csv"]


def test_a_refused_command_leaves_no_empty_output_folder(tmp_path, capsys):
    deep = tmp_path / "new" / "deeper"
    for argv in (["run", "smoke", "--set", "duration_s=1e9", "--out", str(deep)],
                 ["sweep", "smoke", "--ratios", "0.5", "--set", "duration_s=1e9", "--out", str(deep)],
                 ["render", "smoke", "--fps", "1e9", "--out", str(deep / "clip.mp4")]):
        assert main([*argv, "--quiet"]) == 2, argv
        capsys.readouterr()
        assert not (tmp_path / "new").exists(), argv


def test_output_files_are_0644(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "smoke", "--set", "duration_s=0.3", "--out", str(out), "--quiet"]) == 0
    mask = os.umask(0o022)
    os.umask(mask)
    for name in ("summary.json", "trajectory.csv"):
        assert stat.S_IMODE((out / name).stat().st_mode) == 0o666 & ~mask, name
    assert not list(Path(out).glob(".*"))  # no temporary left


@pytest.fixture
def full_dir(tmp_path):
    """A real full filesystem: a 64 kB tmpfs, filled (needs the right to mount; skipped without it)."""
    mount = tmp_path / "full"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here (needs root)")
    try:
        with open(mount / "filler", "wb") as handle:
            try:
                handle.write(b"x" * 1_000_000)
                handle.flush()
            except OSError:
                pass
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


@linux_only
def test_a_full_disk_is_one_line_naming_the_path_and_leaves_nothing(full_dir, capsys):
    cases = [["run", "smoke", "--set", "duration_s=0.2", "--out", str(full_dir / "run")],
             ["sweep", "smoke", "--ratios", "0.5", "--seeds", "1", "--set", "duration_s=0.2", "--out",
              str(full_dir / "sweep")],
             ["render", "smoke", "--duration", "0.2", "--size", "160x120", "--out", str(full_dir / "clip.mp4")],
             ["render", "smoke", "--duration", "0.2", "--size", "160x120", "--out", str(full_dir / "clip.gif")],
             ["render", "smoke", "--duration", "0.2", "--size", "160x120", "--out", str(full_dir / "frames")]]
    for argv in cases:
        done = _sandbox(*argv, "--quiet")
        assert done.returncode == 2, (argv, done.stderr)
        line = _one_line(done.stderr)
        assert str(full_dir) in line and "No space left on device" in line, line
    assert [p.name for p in full_dir.iterdir()] == ["filler"]
