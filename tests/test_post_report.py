"""``helixfem post``: postprocess_case on a case directory holding what a run leaves.

The case directory is built here without a solve (seconds instead of minutes): the
frames come from the real FrameWriter on a real 1-coil FE mesh at prescribed
displacement fields, history.csv from the real HistoryFile, and small biphasic and
phase-diagram tables. Physics of the numbers is not the point here (other tests do
that); the point is that every output is made from those files, that the comparison
table carries the values of the tables, and that the warnings report what is wrong.
"""

import json
import re

import numpy as np
import pytest

from casemodel.layout import CaseDir
from helixfem.casedir import open_case
from mesh.helix import build_rod_mesh
from postprocess.report import frame_centerline, postprocess_case
from solver.frames import FrameWriter
from solver.hyperelastic import FERod
from solver.model import Loads
from solver.output import HistoryFile
from solver.path import StepRecord

CASE_TOML = """
[geometry]
coils = 1.0
[mesh]
core_divisions = 1
ring_divisions = 1
elements_per_coil = 6
[protocol]
z_over_L = 0.5
"""


def _write_csv(path, table):
    cols = list(table)
    lines = [",".join(cols)]
    for i in range(len(table[cols[0]])):
        lines.append(",".join(str(table[c][i]) for c in cols))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def build_case_dir(root, *, with_fe=True, collapse_last=True):
    """A case directory with FE frames/history, biphasic.csv and phase_diagram.csv."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "case.toml").write_text(CASE_TOML, encoding="utf-8")
    cdir, case = open_case(root)
    g = case.geometry
    results = cdir.results
    results.mkdir()
    z1 = 0.5 * g.length
    n = np.concatenate([[1.0, 1.0, 1.0], np.linspace(0.9, -1.0, 20)])
    z = np.concatenate([[g.z0, 0.5 * (g.z0 + z1), z1], np.full(20, z1)])
    stage = np.concatenate([[0, 0, 0], np.ones(20, dtype=int)])
    i_inj, i_abs = 7, 17
    perv = np.where((np.arange(n.size) >= i_inj) & (np.arange(n.size) < i_abs), 1, 0)
    torque = np.where(perv == 1, -0.02, 0.01 * n)
    tension = 0.01 + 0.002 * (z - g.z0) - 0.001 * n
    event = [""] * n.size
    event[i_inj], event[i_abs] = "injection", "absorption"
    if with_fe:
        rod_mesh = build_rod_mesh(g, case.mesh)
        model = FERod(rod_mesh, g, case.material)
        writer = FrameWriter(results, rod_mesh, model)
        history = HistoryFile(cdir.history)
        for k in range(n.size):
            # lift the rod to height z; the last state squashed to a quarter of its
            # height, so that its coils (pitch ≈ 1.2 mm < d) interpenetrate
            scale = (z[k] / g.z0 - 1.0) if not (collapse_last and k == n.size - 1) else -0.75
            u = np.zeros_like(rod_mesh.points)
            u[:, 2] = scale * rod_mesh.points[:, 2]
            x = u.ravel()
            loads = Loads(torque[k], tension[k], -torque[k], -tension[k])
            rec = StepRecord(step=k, stage=int(stage[k]), n=float(n[k]), z=float(z[k]), x=x,
                             energy=float(k), loads=loads, iterations=3, min_eigenvalue=0.1,
                             event=event[k])
            history.append({"step": k, "stage": int(stage[k]), "n": n[k], "z": z[k],
                            "z_over_L": z[k] / g.length, "torque": torque[k],
                            "tension": tension[k], "torque_bottom": -torque[k],
                            "tension_bottom": -tension[k],
                            "torque_traction": torque[k] * 1.003,
                            "tension_traction": tension[k], "energy": float(k),
                            "alpha": 1.0 - 0.05 * k * perv[k], "perversion":
                            (0.1 + 0.08 * (k - i_inj)) if perv[k] else None,
                            "perversions": int(perv[k]), "iterations": 3,
                            "min_eigenvalue": 0.1, "event": event[k]})
            writer.write(rec, model.chirality(x))
        # two solve sessions, the first one from before the profile was recorded
        time = {"tangent": {"seconds": 0.5, "calls": 20},
                "factorise": {"seconds": 0.25, "calls": 20}}
        sessions = [{"steps": 10, "wall_time": 1.0, "stopped": "interrupted"},
                    {"steps": int(n.size) - 10, "wall_time": 1.0, "time": time}]
        (results / "solve.json").write_text(json.dumps(
            {"steps": int(n.size), "completed": True, "stopped": "", "wall_time": 2.0,
             "iterations": 3 * int(n.size), "time": time, "sessions": sessions,
             "events": [{"step": i_inj, "event": "injection", "n": n[i_inj]}]}))
    # the Kirchhoff rod: the FE's profile shifted by 0.05 turn, with a state column
    rows = np.flatnonzero(stage == 1)
    _write_csv(results / "rod.csv", {
        "n": n[rows] - 0.05, "z": z[rows], "torque": torque[rows] * 0.9,
        "tension": tension[rows], "energy": np.arange(rows.size, dtype=float),
        "alpha": np.where(perv[rows] == 1, 0.5, 1.0),
        "state": np.where(perv[rows] == 1, "mixed", "+"),
        "perversion": np.where(perv[rows] == 1, 0.5, np.nan),
        "event": [event[i] for i in rows]})
    nb = np.linspace(1.0, -1.0, 41)
    bmixed = (nb <= 0.6) & (nb >= -0.5)
    _write_csv(results / "biphasic.csv", {
        "stage": np.ones(nb.size, dtype=int), "n": nb, "z": np.full(nb.size, z1),
        "torque": np.where(bmixed, -0.025, 0.01 * nb), "tension": 0.01 - 0.001 * nb,
        "energy": np.linspace(0, 1, nb.size), "alpha": np.clip((nb + 0.5) / 1.1, 0, 1),
        "state": np.where(bmixed, "mixed", np.where(nb > 0, "+", "-")),
        "event": ["injection" if abs(v - 0.6) < 1e-9 else "absorption" if abs(v + 0.5) < 1e-9
                  else "" for v in nb]})
    zl = np.linspace(0.2, 0.95, 16)
    _write_csv(results / "phase_diagram.csv", {
        "z_over_L": zl, "n_over_n0_upper": 1 - zl, "n_over_n0_lower": -(1 - zl),
        "n_over_n0_contact": -0.5 * (1 - zl)})
    return cdir, case, {"n": n, "i_inj": i_inj, "i_abs": i_abs, "torque": torque}


@pytest.fixture(scope="module")
def posted(tmp_path_factory):
    root = tmp_path_factory.mktemp("post") / "case"
    cdir, case, truth = build_case_dir(root)
    # a picture left by an earlier post of the same run, when it had got less far
    cdir.plots.mkdir(parents=True, exist_ok=True)
    (cdir.plots / "state_3_end_of_the_path.png").write_bytes(b"stale")
    written = postprocess_case(case, cdir)
    return cdir, case, truth, written


def test_every_output_is_written(posted):
    cdir, _, _, written = posted
    names = {p.name for p in written}
    for name in ("loads.png", "chirality.png", "energy.png", "phase_diagram_models.png",
                 "traction_check.png", "states.png", "unwinding.gif", "summary.json",
                 "contact.csv", "report.html"):
        assert name in names, name
    assert all(p.exists() and p.stat().st_size > 0 for p in written)
    # the six insets of Fig. 3 (natural, stretched, after injection, mid-plateau,
    # before absorption, inverted)
    assert len([p for p in written if p.name.startswith("state_")]) == 6
    # and only those: the earlier post's 'end of the path' is gone
    assert sorted(p.name for p in cdir.plots.glob("state_*.png")) == sorted(
        p.name for p in written if p.name.startswith("state_"))
    from PIL import Image

    with Image.open(cdir.plots / "unwinding.gif") as gif:
        assert gif.n_frames >= 20  # all 23 frames (≤ 48 are kept)


def test_summary_carries_the_tables_values(posted):
    cdir, case, truth, _ = posted
    s = json.loads((cdir.results / "summary.json").read_text())
    fe = s["models"]["fe"]
    assert fe["injection"]["n"] == pytest.approx(truth["n"][truth["i_inj"]])
    assert fe["absorption"]["n"] == pytest.approx(truth["n"][truth["i_abs"]])
    assert fe["plateau_torque_mean"] == pytest.approx(-0.02)
    assert s["models"]["biphasic"]["injection"]["n"] == pytest.approx(0.6)
    assert s["models"]["biphasic"]["plateau_torque_mean"] == pytest.approx(-0.025)
    assert s["traction_check"]["torque"]["max_relative_difference"] == pytest.approx(0.003)
    assert s["self_contact"]["states_in_contact"] == 1
    rod = s["models"]["rod"]
    assert rod["injection"]["n"] == pytest.approx(truth["n"][truth["i_inj"]] - 0.05)
    assert rod["plateau_torque_mean"] == pytest.approx(-0.018)


def test_report_is_self_contained_and_warns(posted):
    cdir, _, truth, _ = posted
    page = cdir.report.read_text(encoding="utf-8")
    sources = re.findall(r'src="([^"]*)"', page)
    assert sources and all(s.startswith("data:image/") for s in sources)
    assert "<link" not in page and "http" not in page.split("<body>")[0]
    last = len(truth["n"]) - 1
    assert f"step {last}" in page and "Self-contact" in page  # the squashed last state
    assert "No Kirchhoff rod results" not in page
    assert "plateau torque" in page and "-0.02" in page
    # the solve's sessions and its profile, as shares of the profiled session's wall time
    assert "2 solve sessions" in page
    assert "tangent 50 % (20 calls), factorise 25 % (20 calls) of 1 s profiled" in page


def test_post_without_fe_results_still_reports_the_models(tmp_path):
    cdir, case, _ = build_case_dir(tmp_path / "case", with_fe=False)
    written = postprocess_case(case, cdir)
    assert cdir.report in written
    page = cdir.report.read_text(encoding="utf-8")
    assert "No FE results" in page
    assert "Self-contact" not in page
    assert not (cdir.plots / "unwinding.gif").exists()


def test_frame_centerline_is_the_helix_in_the_natural_state(posted):
    # the mean of each O-grid section's nodes is its centre: on the natural helix,
    # the centerline r(θ) = (R0 cos θ, R0 sin θ, c θ) to round-off
    import meshio

    cdir, case, _, _ = posted
    g = case.geometry
    frame = meshio.read(cdir.results / "solution_00000.vtu")
    s, c = frame_centerline(frame.points, frame.point_data["arclength"])
    theta = s / np.hypot(g.radius, g.c)
    helix = np.column_stack([g.radius * np.cos(theta), g.radius * np.sin(theta), g.c * theta])
    assert c == pytest.approx(helix, abs=1e-9)
    assert isinstance(cdir, CaseDir)


def test_post_leaves_no_closed_plotter_for_a_gallery_build(tmp_path, monkeypatch):
    # while sphinx-gallery builds the docs (pyvista.BUILDING_GALLERY, docs/conf.py) pyvista
    # keeps every closed plotter for its image scraper, which failed on the renderings'
    # closed plotters in the gallery's ci example when it ran the post stage itself:
    # "This plotter is closed and unable to save a screenshot"
    import pyvista as pv
    from pyvista.plotting import plotter as pv_plotter

    monkeypatch.setattr(pv, "BUILDING_GALLERY", True)
    before = set(pv_plotter._ALL_PLOTTERS)
    cdir, case, _ = build_case_dir(tmp_path / "case")
    written = postprocess_case(case, cdir)
    assert any(p.name.startswith("state_") for p in written)  # the renderings ran
    left = [p for k, p in pv_plotter._ALL_PLOTTERS.items() if k not in before]
    assert not [p for p in left if p._closed]
