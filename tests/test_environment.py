"""Issue 19 class 5: what the environment does (an encoding, a closed stdout, MPLBACKEND, deep TOML) is never a
traceback: the output degrades (ASCII spellings, the Agg backend) or one line says what is wrong."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from sandbox.cli import _spelled, main

SANDBOX = [sys.executable, "-m", "sandbox"]


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONIOENCODING", "LC_ALL", "LANG", "PYTHONUTF8")}
    return {**env, **extra}


IN_ONE_PROCESS = """
import sys
from sandbox.cli import main

codes = []
for argv in (["list"], ["fields"], ["model", "--ratio", "5"], ["--help"], ["run", "--help"],
             ["run", "smoke", "--set", "intruder.density_ratio=1e-40"]):
    try:
        codes.append(main(argv))
    except SystemExit as exc:  # --help
        codes.append(exc.code)
    print("=" * 8, flush=True)
print(codes, file=sys.stderr)
"""


@pytest.mark.parametrize("env, encoding", [({"PYTHONIOENCODING": "ascii"}, "ascii"),
                                           ({"PYTHONIOENCODING": "latin-1"}, "latin-1"),
                                           ({"LC_ALL": "POSIX", "PYTHONUTF8": "0"}, "ascii")])
def test_a_stdout_that_cannot_encode_utf8_gets_ascii_spellings(tmp_path, env, encoding):
    done = subprocess.run([sys.executable, "-c", IN_ONE_PROCESS], capture_output=True, env=_env(**env), cwd=tmp_path,
                          timeout=120)
    out, err = done.stdout.decode(encoding), done.stderr.decode(encoding)  # each is that encoding, whole
    assert done.returncode == 0 and "Traceback" not in err, err[-500:]
    assert err.strip().splitlines()[-1] == "[0, 0, 0, 0, 0, 2]"
    listed, fields, model = out.split("=" * 8)[:3]
    assert "Gamma = 4.7" in listed and "rhoi/rhom" in model and "nu0 = 840 s^-1" in model
    refused = err.strip().splitlines()[0]
    assert refused.startswith("sandbox: error:") and "bead masses" in refused
    if encoding == "ascii":
        assert "+/-" in fields
        run = subprocess.run([*SANDBOX, "run", "smoke", "--set", "duration_s=0.5", "--quiet"], capture_output=True,
                             env=_env(**env), cwd=tmp_path, timeout=120)
        assert run.returncode == 0 and not run.stderr and run.stdout.decode("ascii")


def test_the_spellings():
    assert _spelled("Γ = 4.7, ν0 = 840 s⁻¹, ρi/ρm ± 2·3 → −1 µm", "ascii") == (
        "Gamma = 4.7, nu0 = 840 s^-1, rhoi/rhom +/- 2*3 -> -1 um")
    assert _spelled("± ² ⁻¹ Γ é", "latin-1") == "± ² ^-1 Gamma é"
    assert _spelled("é ☃", "ascii") == "e ?"


def test_a_closed_stdout_is_one_line(tmp_path):
    for argv in (["list"], ["--help"], ["model", "--ratio", "5"]):
        command = " ".join([*SANDBOX, *argv]) + " >&-"
        done = subprocess.run(command, shell=True, capture_output=True, text=True, cwd=tmp_path, timeout=60)
        assert done.returncode == 2 and done.stderr.startswith("sandbox: error: standard output: cannot write (it is "
                                                               "closed"), (argv, done.stderr)
        assert len(done.stderr.strip().splitlines()) == 1
    closed_stderr = subprocess.run(" ".join([*SANDBOX, "list"]) + " 2>&-", shell=True, capture_output=True,
                                   text=True, cwd=tmp_path, timeout=60)
    assert closed_stderr.returncode == 0 and "reverse_buoyancy_heavy" in closed_stderr.stdout


def test_a_backend_matplotlib_does_not_know_still_draws_the_comparison(tmp_path):
    done = subprocess.run([*SANDBOX, "sweep", "smoke", "--ratios", "2", "--seeds", "1", "--set", "duration_s=0.5",
                           "--workers", "1", "--out", "s", "--quiet"], capture_output=True, text=True, cwd=tmp_path,
                          env=_env(MPLBACKEND="nonsense"), timeout=120)
    assert done.returncode == 0 and "Traceback" not in done.stderr and not done.stderr, done.stderr
    assert (tmp_path / "s" / "comparison.png").stat().st_size > 1000


def test_deeply_nested_toml_is_one_line(tmp_path, capsys):
    tables = tmp_path / "tables.toml"
    tables.write_text("[" + ".".join(["a"] * 1000) + "]\n", encoding="utf-8")
    arrays = tmp_path / "arrays.toml"
    arrays.write_text("seed = " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    deep = "[" * 5000 + "]" * 5000
    cases = [(["run", str(tables)], "a.a.a.a.a.a.a.a.a: nested more than 8 levels deep"),
             (["run", str(arrays)], "nested too deeply to read"),
             (["run", "smoke", "--set", f"seed={deep}"], "--set seed=[[["),
             (["sweep", "smoke", "--ratios", "2", "--vary", f"seed={deep}", "--out", str(tmp_path / "s")],
              "--vary seed=[[[")]
    for argv, phrase in cases:
        assert main([*argv, "--quiet"]) == 2, argv
        line = capsys.readouterr().err.strip()
        assert "\n" not in line and phrase in line and len(line) < 400, (argv, line)
