"""Sweeps (helixfem.sweep): sweep files, variants, markers, summaries, and a real sweep of
the ci case on a dask LocalCluster with 2 workers."""

from __future__ import annotations

import io
import json
import math
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from casemodel.case import CaseError, case_from_dict, case_hash, physics_hash
from casemodel.case_toml import case_toml_text
from helixfem.sweep_spec import expand_values, load_sweep, sweep_from_dict, variant_name
from helixfem.sweep_summary import (
    boundary_crossing,
    row_segments,
    row_states,
    summarise_table,
    vanish_height,
)
from helixfem.sweep_task import marker_status, run_variant

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def base_dir(tmp_path):
    """A copy of the ci case beside a sweeps/ folder, as in the repository's cases/."""
    shutil.copy(CASES / "ci" / "case.toml", write(tmp_path / "ci" / "case.toml", ""))
    return tmp_path


def sweep_of(tmp_path, body: str, name="s.toml"):
    return load_sweep(write(tmp_path / "sweeps" / name,
                            'base = "../ci"\noutput = "out"\n' + body))


# ---------------------------------------------------------------------------- sweep files


def test_ranges_lists_and_integers():
    assert expand_values([0.8, 0.9], "w") == [0.8, 0.9]
    # linspace, both ends included, tidied to what a person writes (0.85, not 0.850…01)
    assert expand_values({"start": 0.8, "stop": 0.9, "num": 3}, "w") == [0.8, 0.85, 0.9]
    assert expand_values({"start": 4, "stop": 10, "num": 4}, "w") == [4, 6, 8, 10]
    # step: stop included when it falls on the grid within round-off
    assert expand_values({"start": 0.1, "stop": 0.4, "step": 0.1}, "w") == [0.1, 0.2, 0.3, 0.4]
    assert expand_values({"start": 10, "stop": 4, "step": -3}, "w") == [10, 7, 4]
    for bad, words in [({"start": 1, "stop": 2}, "exactly one of"),
                       ({"start": 1, "stop": 2, "num": 0}, "num"),
                       ({"start": 1, "stop": 2, "step": -1}, "step"),
                       ({"start": 1, "stop": 2, "nun": 3}, "unknown range key 'nun'"),
                       ([], "empty"), ("0.8", "expected a list")]:
        with pytest.raises(CaseError, match=words):
            expand_values(bad, "[vary] 'protocol.z_over_L'")


def test_grid_and_zip_variants(base_dir):
    s = sweep_of(base_dir, '[vary]\n"protocol.z_over_L" = [0.8, 0.9]\n'
                           '"mesh.elements_per_coil" = { start = 8, stop = 12, step = 4 }\n')
    assert [v.name for v in s.variants] == [
        "z_over_L=0.8__elements_per_coil=8", "z_over_L=0.8__elements_per_coil=12",
        "z_over_L=0.9__elements_per_coil=8", "z_over_L=0.9__elements_per_coil=12"]
    v = s.variants[3]
    assert (v.case.protocol.z_over_L, v.case.mesh.elements_per_coil) == (0.9, 12)
    assert v.case.geometry.coils == 3.0  # the rest is the base case
    assert len({v.hash for v in s.variants}) == 4
    z = sweep_of(base_dir, 'mode = "zip"\n[vary]\n"protocol.z_over_L" = [0.8, 0.9]\n'
                           '"mesh.elements_per_coil" = [8, 12]\n')
    assert [v.name for v in z.variants] == ["z_over_L=0.8__elements_per_coil=8",
                                            "z_over_L=0.9__elements_per_coil=12"]
    # names are a function of the values only: the same in a grid and a zip
    assert z.variants[1].hash == s.variants[3].hash


def test_trajectory_makes_the_vertical_path(base_dir):
    s = sweep_of(base_dir, '[set]\ntrajectory = { z_start = 0.5, z_end = 0.95 }\n'
                           '[vary]\n"trajectory.n_over_n0" = [-0.3, 0.5]\n')
    v = s.variants[0]
    n0 = v.case.geometry.coils
    assert v.case.protocol.waypoints(v.case.geometry)[1:] == [
        (n0, 0.5), (pytest.approx(-0.3 * n0), 0.5), (pytest.approx(-0.3 * n0), 0.95)]
    assert v.trajectory == {"z_start": 0.5, "z_end": 0.95, "n_over_n0": -0.3}


BAD_SWEEPS = [
    ('[vary]\n"geometry.colis" = [3, 4]\n', "did you mean 'geometry.coils'"),
    ('[vary]\n"protocol.z_over_L" = [0.8, 1.2]\n', "variant 'z_over_L=1.2'"),
    ('mode = "zip"\n[vary]\n"protocol.z_over_L" = [0.8, 0.9]\n"geometry.coils" = [3]\n',
     "one length"),
    ('stages = ["solve", "plot"]\n[vary]\n"geometry.coils" = [3]\n', "unknown stage 'plot'"),
    ('[vary]\n', r"\[vary\] is empty"),
    ('[vary]\n"mesh.core_divisions" = [1.5]\n', "takes integers"),
    ('[vary]\n"protocol.z_over_L" = [0.8, 0.8000001]\n', "same name"),
    ('[vary]\n"trajectory.n_over_n0" = [0.3]\n', "needs trajectory.z_start"),
    ('[set]\n"trajectory.z_start" = 0.5\n"trajectory.z_end" = 0.4\n'
     '[vary]\n"trajectory.n_over_n0" = [0.3]\n', "must be above"),
    ('[vary]\n"trajectory.n" = [0.3]\n', "unknown key 'trajectory.n'"),
    ('bsae = 1\n[vary]\n"geometry.coils" = [3]\n', "unknown key 'bsae'"),
]


@pytest.mark.parametrize("body,words", BAD_SWEEPS, ids=[w for _, w in BAD_SWEEPS])
def test_bad_sweep_files_name_the_key(base_dir, body, words):
    with pytest.raises(CaseError, match=words):
        sweep_of(base_dir, body)


def test_missing_base_is_named(tmp_path):
    with pytest.raises(CaseError, match="no case.toml"):
        sweep_from_dict({"base": "nowhere", "output": "o", "vary": {"geometry.coils": [3]}},
                        tmp_path / "s.toml")


def test_cli_bad_sweep_exit_2(base_dir):
    f = write(base_dir / "sweeps" / "bad.toml",
              'base = "../ci"\noutput = "out"\n[vary]\n"geometry.colis" = [3]\n')
    proc = subprocess.run([sys.executable, "-m", "helixfem", "sweep", str(f)],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert "geometry.colis" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (base_dir / "sweeps" / "out").exists()  # nothing was created


def test_variant_names_are_deterministic():
    assert variant_name({"protocol.z_over_L": 0.85, "geometry.coils": 6}) == \
        "z_over_L=0.85__coils=6"
    # two keys with one last part keep their tables
    assert variant_name({"mesh.elements_per_coil": 8, "rod.elements_per_coil": 24}) == \
        "mesh.elements_per_coil=8__rod.elements_per_coil=24"


def test_case_toml_reproduces_the_case(base_dir):
    s = sweep_of(base_dir, '[set]\n"protocol.path" = [[3.0, 0.6], [-1.5, 0.6]]\n'
                           '[vary]\n"material.poisson_ratio" = [0.3, 0.5]\n')
    for v in s.variants:
        text = case_toml_text(v.case, "header\nline two")
        again = case_from_dict(tomllib.loads(text))
        assert again == v.case and physics_hash(again) == v.hash
        # every key is written, defaults included, so a change of default cannot change it
        assert "bulk_ratio" in text and "linear_solver" in text


# ---------------------------------------------------------------------------- summaries


def test_vanish_height_is_exact_for_linear_alpha():
    # α = 1 − 4(z − 0.9) reaches 1 at z = 0.9 (mixed below): rows every 0.03 from 0.8
    z = np.arange(0.8, 1.0, 0.03)
    alpha = np.minimum(1.0, 0.6 + 4 * (z - 0.8))
    states = np.where(alpha < 1, "mixed", "+").astype(object)
    zv, width, to = vanish_height(z, alpha, states)
    assert zv == pytest.approx(0.9, abs=1e-12) and to == "+"
    assert width == pytest.approx(0.03)
    # a snap (α jumps from 0.5 to 0) is kept inside its bracket
    alpha2 = np.array([0.5, 0.5, 0.5, 0.0])
    zv2, _, to2 = vanish_height([0.1, 0.2, 0.3, 0.4], alpha2,
                                np.array(["mixed"] * 3 + ["-"], dtype=object))
    assert 0.3 <= zv2 <= 0.4 and to2 == "-"
    assert math.isnan(vanish_height([0, 1], [1, 1], np.array(["+", "+"], dtype=object))[0])


def test_boundary_crossing():
    z = np.linspace(0.2, 1.0, 9)
    upper = 1.0 - z  # crosses 0.35 at z = 0.65
    assert boundary_crossing(z, upper, 0.35) == pytest.approx(0.65)
    assert boundary_crossing(z, upper, 0.35, z_from=0.7) != boundary_crossing(z, upper, 0.35)
    assert math.isnan(boundary_crossing(z, upper, 2.0))


def test_segments_and_states_along_a_vertical_trajectory():
    case = case_from_dict({"geometry": {"coils": 3.0},
                           "protocol": {"path": [[3, 0.5], [1, 0.5], [1, 0.9]]}})
    L = case.geometry.length
    zl = np.array([case.geometry.z0 / L, 0.3, 0.5, 0.5, 0.5, 0.7, 0.9])
    n = np.array([3, 3, 3, 2, 1, 1, 1.0])
    assert row_segments(n, zl, case.protocol.waypoints(case.geometry), 3.0).tolist() == \
        [0, 0, 0, 1, 1, 2, 2]
    alpha = np.array([1, 1, 1, 0.8, 0.6, 0.9, 1.0])
    table = {"n": n, "z": zl * L, "alpha": alpha, "torque": -np.arange(7.0),
             "tension": np.ones(7), "energy": np.ones(7)}
    assert row_states(table).tolist() == ["+", "+", "+", "mixed", "mixed", "mixed", "+"]
    s = summarise_table(table, case, {"n_over_n0": 1 / 3, "z_start": 0.5, "z_end": 0.9})
    assert s["n_injection"] == 2 and math.isnan(s["n_absorption"])
    assert s["torque_plateau"] == pytest.approx(-3.5)  # the mixed rows at fixed z: 3, 4
    # α = 0.6 at z/L = 0.5 and 0.9 at 0.7 reaches 1 at 0.7 + 0.2/3, inside the bracket
    assert s["z_vanish_over_L"] == pytest.approx(0.7 + 0.2 / 3, rel=1e-12)
    assert s["z_vanish_bracket"] == pytest.approx(0.2)
    assert s["mixed_at_start"] and s["vanish_to"] == "+"


def test_a_failing_variant_returns_its_error(tmp_path):
    cdir = tmp_path / "v"  # no case.toml: the stage raises CaseError
    cdir.mkdir()
    res = run_variant({"name": "v", "case_dir": str(cdir), "case_hash": "x",
                       "stages": ["kirchhoff"], "requested": ["kirchhoff"]})
    assert not res["ok"] and "no case.toml" in res["error"] and res["stages"] == []
    assert "Traceback" in (cdir / "sweep.log").read_text()
    assert marker_status(cdir, "x", ["kirchhoff"])[0] == "new"


def test_an_interrupted_variant_is_reported_with_its_last_state(base_dir):
    """sweep.csv's row of a variant whose solve saved states before the sweep was stopped
    says so, and where it stopped; without a checkpoint, or with one of other physics,
    the variant is 'not run'."""
    from helixfem.sweep import sweep_rows

    s = sweep_of(base_dir, '[vary]\n"protocol.z_over_L" = [0.8, 0.85, 0.9]\n')
    stopped, fresh, other = s.variants
    for v, marker_hash in ((stopped, stopped.hash), (other, "other physics")):
        cdir = s.output / v.name
        write(cdir / "sweep.json", json.dumps({"case_hash": marker_hash, "name": v.name,
                                               "stages": ["mesh"]}))
        (cdir / "results").mkdir(parents=True)
        np.savez(cdir / "results" / "checkpoint.npz", step=np.int64(7), n=1.25,
                 x=np.zeros(12))
    rows = {r["variant"]: r for r in sweep_rows(s, {}, {})}
    assert rows[stopped.name]["status"] == "interrupted"
    assert rows[stopped.name]["error"] == ("solve stopped at state 7 (n = 1.25); the sweep "
                                           "resumes it")
    assert rows[fresh.name]["status"] == rows[other.name]["status"] == "not run"


# ---------------------------------------------------------------------------- real sweeps

# The biphasic model's own trajectory rows locate the boundary by bracketing on its tie
# lines; phase_diagram.csv tabulates the same boundary every 0.01 in z/L and is read here
# with linear interpolation, whose error on this smooth curve is far below a tenth of that
# spacing (measured: 6e-5). 1e-3 allows that and still fails for a wrong branch, sign or
# segment (the trajectories' boundaries differ by 0.03 between n/n0 = 0.3 and 0.45).
BOUNDARY_TOL = 1e-3


@pytest.fixture(scope="module")
def ci_sweep(tmp_path_factory):
    """The repository's cases/sweeps/ci.toml, run once in a copy of cases/ (so that its
    relative base and output resolve), on a LocalCluster of 2 worker processes."""
    from helixfem.sweep import run_sweep

    root = tmp_path_factory.mktemp("cases")
    shutil.copy(CASES / "ci" / "case.toml", write(root / "ci" / "case.toml", ""))
    sweep_file = root / "sweeps" / "ci.toml"
    shutil.copy(CASES / "sweeps" / "ci.toml", write(sweep_file, ""))
    said: list[str] = []
    bar = io.StringIO()
    code = run_sweep(sweep_file, workers=2, say=said.append, progress_stream=bar)
    said.append(bar.getvalue())  # the sweep's progress bar, as a log gets it, last
    return sweep_file, code, said


def read_rows(path: Path) -> list[dict]:
    import csv

    with open(path, encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_ci_sweep_on_a_local_cluster(ci_sweep):
    sweep_file, code, said = ci_sweep
    assert code == 0, said
    assert any("LocalCluster with 2 worker" in s for s in said)
    # the sweep's bar (helixfem.sweep_progress): from nothing done to all three variants
    bar = said[-1].splitlines()
    assert bar[0].startswith("sweep   0.0%")
    assert bar[-1].startswith("sweep 100.0%") and bar[-1].endswith("3/3 done")
    sweep = load_sweep(sweep_file)
    assert len(sweep.variants) == 3
    rows = read_rows(sweep.output / "sweep.csv")
    assert [r["variant"] for r in rows] == [v.name for v in sweep.variants]
    assert {r["status"] for r in rows} == {"ok"}
    for v, r in zip(sweep.variants, rows, strict=True):
        cdir = sweep.output / v.name
        # the variant directory alone reproduces the variant
        from casemodel.case import load_case

        assert physics_hash(load_case(cdir)) == v.hash
        marker = json.loads((cdir / "sweep.json").read_text())
        assert marker["case_hash"] == v.hash and marker["stages"] == ["kirchhoff"]
        assert (cdir / "results" / "biphasic.csv").exists()
        # the perversion vanishes on the biphasic boundary at this n/n0, on the side of n
        zb = float(r["boundary_z_over_L"])
        assert float(r["biphasic_z_vanish_over_L"]) == pytest.approx(zb, abs=BOUNDARY_TOL)
        assert r["biphasic_vanish_to"] == ("+" if v.trajectory["n_over_n0"] > 0 else "-")
        assert v.trajectory["z_start"] < zb < v.trajectory["z_end"]
    assert (sweep.output / "plots" / "phase_diagram.png").stat().st_size > 10_000
    assert (sweep.output / "sweep.md").read_text().count("| n_over_n0=") == 3


def test_a_second_run_skips_finished_variants(ci_sweep):
    from helixfem.sweep import run_sweep

    sweep_file, code, _ = ci_sweep
    sweep = load_sweep(sweep_file)
    stamps = [(sweep.output / v.name / "sweep.json").stat().st_mtime_ns for v in sweep.variants]
    said: list[str] = []
    assert run_sweep(sweep_file, workers=2, say=said.append) == 0
    assert any("3 variant(s) already finished" in s for s in said)
    assert not any("LocalCluster" in s for s in said)  # no cluster is started for nothing
    assert stamps == [(sweep.output / v.name / "sweep.json").stat().st_mtime_ns
                      for v in sweep.variants]
    assert {r["status"] for r in read_rows(sweep.output / "sweep.csv")} == {"skipped"}


def test_the_api_reads_the_sweep_back_and_runs_it_again(ci_sweep):
    """helixfem.open_sweep: sweep.csv as columns in the sweep's order, and each variant's
    results; helixfem.run_sweep of the finished sweep skips every variant and returns
    the same table."""
    import helixfem

    sweep_file, _, _ = ci_sweep
    sweep = helixfem.open_sweep(sweep_file)
    spec = load_sweep(sweep_file)
    assert sweep.variants == tuple(v.name for v in spec.variants)
    assert sweep.directory == spec.output
    assert list(sweep.table["variant"]) == list(sweep.variants)
    # 'skipped': test_a_second_run_skips_finished_variants, above, ran the sweep again
    # (run alone, this test sees the first run's 'ok'); the tests below edit the sweep
    assert set(sweep.table["status"]) in ({"ok"}, {"skipped"})
    assert len(sweep.table["status"]) == 3
    rows = read_rows(spec.output / "sweep.csv")
    for k, r in enumerate(rows):
        assert sweep.table["biphasic_z_vanish_over_L"][k] == float(r["biphasic_z_vanish_over_L"])
        assert sweep.table["trajectory.n_over_n0"][k] == float(r["trajectory.n_over_n0"])
    first = sweep.variant(sweep.variants[0])
    assert first.directory == spec.output / sweep.variants[0] and first.biphasic is not None
    assert first.history is None  # the kirchhoff stage alone: no FE solve
    with pytest.raises(KeyError, match="is not a variant"):
        sweep.variant("n_over_n0=9")
    assert "3 variants" in repr(sweep) and f"3 {sweep.table['status'][0]}" in repr(sweep)
    again = helixfem.run_sweep(sweep_file, progress=False)
    assert list(again.table["status"]) == ["skipped"] * 3
    assert np.array_equal(again.table["biphasic_z_vanish_over_L"],
                          sweep.table["biphasic_z_vanish_over_L"])


def test_an_existing_scheduler_and_a_failing_variant(ci_sweep):
    """--scheduler ADDRESS goes through the same code; one variant failing (its results/ is
    a file, so no stage can write) is reported by name and does not stop the others."""
    from distributed import LocalCluster

    from helixfem.sweep import run_sweep

    sweep_file, _, _ = ci_sweep
    text = sweep_file.read_text().replace("[-0.45, 0.3, 0.45]", "[-0.45, 0.3, 0.45, 0.5]")
    assert text != sweep_file.read_text()
    four = write(sweep_file.with_name("ci4.toml"), text)
    sweep = load_sweep(four)
    write(sweep.output / "n_over_n0=0.5" / "results", "not a folder\n")
    said: list[str] = []
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        code = run_sweep(four, scheduler=cluster.scheduler_address, say=said.append)
    assert code == 1
    assert any("connected to the dask scheduler" in s for s in said)
    assert any("n_over_n0=0.5: FAILED" in s and "results" in s for s in said)
    rows = {r["variant"]: r for r in read_rows(sweep.output / "sweep.csv")}
    assert rows["n_over_n0=0.5"]["status"] == "failed" and rows["n_over_n0=0.5"]["error"]
    # the failed stage's time is the variant's cost too (it was 0 before)
    assert float(rows["n_over_n0=0.5"]["seconds"]) > 0
    assert [rows[v.name]["status"] for v in sweep.variants[:3]] == ["skipped"] * 3


def test_a_changed_base_case_is_rerun(ci_sweep, tmp_path):
    from helixfem.sweep import plan_sweep

    sweep_file, _, _ = ci_sweep
    root = tmp_path / "copy"
    shutil.copytree(sweep_file.parents[1], root)
    base = root / "ci" / "case.toml"
    base.write_text(base.read_text() + "\n[material]\nbulk_ratio = 3000.0\n")
    sweep = load_sweep(root / "sweeps" / "ci.toml")
    said: list[str] = []
    tasks, finished = plan_sweep(sweep, said.append)
    assert not finished and len(tasks) == 3 and all(t["fresh"] for t in tasks)
    assert sum("case changed" in s for s in said) == 3
    # the new case.toml is in place for the workers, with the new hash
    from casemodel.case import load_case

    for v in sweep.variants:
        assert load_case(sweep.output / v.name).material.bulk_ratio == 3000.0
        assert marker_status(sweep.output / v.name, v.hash, ["kirchhoff"])[0] == "changed"


def test_a_run_only_change_keeps_the_variants_results(ci_sweep, tmp_path):
    # threads, output and step-control keys change how a run proceeds, not what it finds:
    # a finished variant stays finished (no result removed), also under a marker written
    # with the whole case's hash (the sweeps before physics_hash)
    from helixfem.sweep import plan_sweep

    sweep_file, _, _ = ci_sweep
    root = tmp_path / "copy"
    shutil.copytree(sweep_file.parents[1], root)
    base = root / "ci" / "case.toml"
    text = base.read_text()
    assert "[solver]\n" in text and "[output]" not in text
    base.write_text(text.replace("[solver]\n", "[solver]\nthreads = 1\n")
                    + "\n[output]\nvtu_every = 7\n")
    sweep = load_sweep(root / "sweeps" / "ci.toml")
    for v in sweep.variants:
        marker_file = sweep.output / v.name / "sweep.json"
        marker = json.loads(marker_file.read_text())
        marker["case_hash"] = case_hash(load_case_of(sweep.output / v.name))
        marker_file.write_text(json.dumps(marker))
    said: list[str] = []
    tasks, finished = plan_sweep(sweep, said.append)
    assert not tasks and sorted(finished) == sorted(v.name for v in sweep.variants)
    assert not any("case changed" in s for s in said)
    # the markers took the physics hash, so they match after case.toml is rewritten
    for v in sweep.variants:
        assert json.loads((sweep.output / v.name / "sweep.json").read_text())[
            "case_hash"] == v.hash
    assert all((sweep.output / v.name / "results" / "biphasic.csv").exists()
               for v in sweep.variants)
    # a partial variant under an old-style marker continues, also when planned again
    # after its case.toml was rewritten with the new run-only values
    v = sweep.variants[0]
    marker_file = sweep.output / v.name / "sweep.json"
    marker = json.loads(marker_file.read_text())
    marker.update(stages=[], case_hash=case_hash(load_case_of(sweep.output / v.name)))
    marker_file.write_text(json.dumps(marker))
    for _ in range(2):
        said.clear()
        tasks, _ = plan_sweep(sweep, said.append)
        assert [t["name"] for t in tasks] == [v.name] and not tasks[0]["fresh"]
        assert not any("case changed" in s for s in said)
    assert load_case_of(sweep.output / v.name).solver.threads == 1
    # a physics key is another case, a run-only one is not
    import dataclasses

    case = sweep.variants[0].case
    stiffer = dataclasses.replace(case, material=dataclasses.replace(case.material,
                                                                     bulk_ratio=3000.0))
    assert physics_hash(stiffer) != physics_hash(case)
    more = dataclasses.replace(case, solver=dataclasses.replace(case.solver, threads=2))
    assert physics_hash(more) == physics_hash(case) and case_hash(more) != case_hash(case)


def load_case_of(cdir):
    from casemodel.case import load_case

    return load_case(cdir)


def test_a_sweep_not_run_reads_as_not_run(tmp_path):
    import helixfem

    shutil.copy(CASES / "ci" / "case.toml", write(tmp_path / "ci" / "case.toml", ""))
    f = write(tmp_path / "sweeps" / "s.toml", 'base = "../ci"\noutput = "out"\n'
              'stages = ["kirchhoff"]\n[vary]\n"geometry.coils" = [3, 4]\n')
    sweep = helixfem.open_sweep(f)
    assert sweep.table is None and sweep.variants == ("coils=3", "coils=4")
    assert "not run" in repr(sweep)
    with pytest.raises(helixfem.CaseError):
        sweep.variant("coils=3")  # no case directory yet
