"""Each benchmark case in --quick form: well-formed output, validation errors below their stated tolerances."""

import json
import math

import pytest

from sandbox.cli import main
from sandbox.studies.bench import CASES
from sandbox.studies.bench.validation import exact_bounces


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    import contextlib
    import io

    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert main(["bench", "--quick", "--json", "--out", str(out)]) == 0
    return json.loads(buffer.getvalue()), out


def test_every_case_runs_quick_and_writes_its_file(quick_results):
    results, out = quick_results
    assert set(CASES) <= set(results)
    for name in CASES:
        on_disk = json.loads((out / f"{name}-quick.json").read_text())
        assert on_disk["machine"]["cores"] >= 1 and on_disk["quick"] is True
        assert on_disk["case_wall_time_s"] > 0


def test_validation_errors_are_below_their_tolerances(quick_results):
    v = quick_results[0]["validation"]
    assert v["free_fall"]["passed"] and abs(v["free_fall"]["order"] - 1) < 0.05
    assert v["bouncing_disc"]["passed"], v["bouncing_disc"]["per_case"]
    assert v["settled_column"]["passed"] and v["settled_column"]["max_overlap_ratio"] < 0.05
    assert v["elastic_gas"]["passed"] and v["elastic_gas"]["max_energy_drift"] < 0.05


def test_overhead_scaling_pareto_and_time_to_answer_are_well_formed(quick_results):
    r = quick_results[0]
    # timings are only checked for shape: their size is the benchmark's business, not a unit test's
    overhead = r["overhead"]
    assert overhead["identical_physics"], "the bare loop must integrate the same physics"
    assert math.isfinite(overhead["overhead_ratio"]) and overhead["overhead_ratio"] > 0
    assert overhead["sandbox_ms_per_step"] > 0 and overhead["bare_ms_per_step"] > 0
    rows = r["scaling"]["rows"]
    assert [row["discs"] for row in rows] == [101, 301]
    assert all(row["us_per_disc_step"] > 0 and row["bytes_per_disc"] > 0 for row in rows)
    assert r["pareto"]["front"]["smoke"], "the front has at least one setting"
    for row in r["pareto"]["rows"]:
        assert row["wall_s_per_sim_s"] > 0 and set(row) >= {"bias_mm_s", "spread_se_mm_s", "error_mm_s"}
    tta = r["time-to-answer"]
    assert tta["sandbox"]["wall_time_s"] > 0 and "first_attempt_pymunk" in tta and "box2d_v3" in tta
    # through `sandbox measure`: one worker, every core and Dask give the same answer (times are the bench's business)
    scaling = tta["scaling"]
    assert scaling["same_answer"] and scaling["dask_same_answer"] and scaling["workers"] >= 1
    assert tta["sandbox_1_worker"]["velocities_mm_s"] == tta["sandbox"]["velocities_mm_s"] != []
    assert tta["sandbox_1_worker"]["workers"] == 1 and tta["first_attempt_pymunk"]["workers"] == scaling["workers"]


def test_the_event_driven_reference_itself_is_right():
    # e = 0 on a plate at Γ = 2.5: every flight leaves at cos ωt = 1/Γ, so impacts repeat each period
    omega = 2 * math.pi * 11.7
    amplitude = 2.5 * 9.81 / omega**2
    hits = exact_bounces(amplitude, omega, 0.0, 0.005, math.pi / omega, impacts=4)
    gaps = [b[0] - a[0] for a, b in zip(hits, hits[1:])]
    assert all(abs(g - 1 / 11.7) < 1e-9 for g in gaps)
    assert all(abs(h[2] - (-amplitude * omega * math.sin(omega * h[0]))) < 1e-12 for h in hits)  # sticks


def test_unknown_case_prints_the_list(capsys):
    assert main(["bench", "nonsense"]) == 2
    err = capsys.readouterr().err
    assert "validation" in err and "pareto" in err and len(err.strip().splitlines()) == 1


def test_quick_results_never_land_in_the_committed_results(tmp_path, monkeypatch, capsys):
    from sandbox.studies.bench import DEFAULT_OUT, default_out

    monkeypatch.chdir(tmp_path)
    assert main(["bench", "validation", "--quick", "--out", str(DEFAULT_OUT)]) == 2
    assert "committed results" in capsys.readouterr().err
    assert not (tmp_path / DEFAULT_OUT).exists()
    assert default_out(quick=True).resolve() != DEFAULT_OUT.resolve()


def test_list_names_each_case_and_its_module(capsys):
    assert main(["bench", "--list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(CASES)
    for line, (name, module) in zip(lines, CASES.items()):
        assert line.split()[:2] == [name, module.__name__.rsplit(".", 1)[-1] + ".py"]
        assert callable(module.run) and callable(module.headline)


def test_quick_results_never_replace_a_full_runs_results_anywhere(tmp_path, capsys):
    full = tmp_path / "results"
    full.mkdir()
    (full / "scaling.json").write_text("{}")
    (full / "scaling.png").write_bytes(b"committed")
    assert main(["bench", "scaling", "--quick", "--out", str(full)]) == 2
    assert "committed results" in capsys.readouterr().err
    assert (full / "scaling.png").read_bytes() == b"committed" and sorted(p.name for p in full.iterdir()) == [
        "scaling.json", "scaling.png"]
