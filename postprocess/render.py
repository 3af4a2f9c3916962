"""Off-screen pictures of the deformed rod coloured by handedness, and the unwinding film.

Reads the VTU frames the solver wrote (results/solution_NNNNN.vtu, listed in
solution.pvd; point data ``displacement`` and ``handedness``), moves the reference
points by the displacement and draws the outer surface with pyvista off screen. Red is
the natural handedness, blue the inverted one, grey undecided (straight parts).

The helix axis is drawn horizontal (the rod is ~25 times longer than wide at the
paper's heights), z increasing to the right, seen from the side, with the same camera
for every picture so that pictures of different states compare directly.

Snapshots (the insets of the paper's Fig. 3): natural state, stretched, just after
injection, mid-plateau, just before absorption, inverted (end of the unwinding).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["select_snapshots", "render_states", "render_animation", "snapshot_panel",
           "frame_for_step"]

# handedness −1, 0, +1 → blue, grey, red
_COLOURS = np.array([[0.17, 0.35, 0.80], [0.62, 0.62, 0.62], [0.82, 0.16, 0.14]])


def select_snapshots(history: dict) -> list[tuple[str, int]]:
    """(label, step) of the six states of the Fig. 3 insets that the history holds.

    natural: step 0; stretched: last row of protocol stage 0; just after injection: the
    injection event row; mid-plateau: the mixed row whose n is nearest the middle of the
    injection and absorption windings; just before absorption: the row before the
    absorption event; inverted: the last row. States the run did not reach are omitted.
    """
    steps = np.asarray(history["step"], dtype=float).astype(int)
    n = np.asarray(history["n"], dtype=float)
    stage = np.asarray(history.get("stage", np.zeros(steps.size)), dtype=float)
    event = [str(e) for e in history.get("event", [""] * steps.size)]
    out = [("natural state", int(steps[0]))]
    first = np.flatnonzero(stage == stage[0])
    if stage.max() > stage[0]:
        out.append(("stretched", int(steps[first[-1]])))
    inj = [i for i, e in enumerate(event) if e == "injection"]
    ab = [i for i, e in enumerate(event) if e == "absorption"]
    if inj:
        out.append(("just after injection", int(steps[inj[0]])))
    if inj and ab and ab[0] > inj[0] + 1:
        middle = 0.5 * (n[inj[0]] + n[ab[0] - 1])
        k = inj[0] + 1 + int(np.argmin(np.abs(n[inj[0] + 1:ab[0]] - middle)))
        out.append(("mid-plateau", int(steps[k])))
    if ab and ab[0] > 0:
        out.append(("just before absorption", int(steps[ab[0] - 1])))
    if len(steps) > 1 and (not out or out[-1][1] != int(steps[-1])):
        out.append(("end of the path" if not ab else "inverted", int(steps[-1])))
    seen, unique = set(), []
    for label, s in out:
        if s not in seen:
            seen.add(s)
            unique.append((label, s))
    return unique


def frame_for_step(frames: list[tuple[float, str]], step: int) -> str | None:
    """The VTU file of the frame nearest ``step`` (frames: the PVD's (time, file))."""
    if not frames:
        return None
    t = np.array([f[0] for f in frames])
    return frames[int(np.argmin(np.abs(t - step)))][1]


def _surface(path: Path):
    import pyvista as pv

    grid = pv.read(str(path))
    disp = np.asarray(grid.point_data["displacement"])
    grid.points = np.asarray(grid.points) + disp
    hand = (np.asarray(grid.point_data["handedness"], dtype=float)
            if "handedness" in grid.point_data else np.zeros(grid.n_points))
    grid.point_data["rgb"] = _COLOURS[np.clip(np.rint(hand).astype(int) + 1, 0, 2)]
    # one level of subdivision shows the quadratic faces curved at little cost
    return grid.extract_surface(nonlinear_subdivision=1, algorithm="dataset_surface")


class _Camera:
    """One side view for all pictures: the axis horizontal, the whole protocol in frame."""

    def __init__(self, z_max: float, width: float, window=(1400, 260)):
        self.z_max = max(z_max, 1e-9)
        self.width = width
        self.window = window

    def apply(self, plotter) -> None:
        zc = 0.5 * self.z_max
        plotter.camera.focal_point = (0.0, 0.0, zc)
        plotter.camera.position = (0.0, -10.0 * self.z_max, zc)
        plotter.camera.up = (-1.0, 0.0, 0.0)  # +z to the right of the picture
        plotter.camera.parallel_projection = True
        aspect = self.window[0] / self.window[1]
        plotter.camera.parallel_scale = 0.55 * max(self.width, self.z_max / aspect)


def _plotter(camera: _Camera):
    import pyvista as pv

    p = pv.Plotter(off_screen=True, window_size=list(camera.window))
    p.set_background("white")
    return p


def _close(plotter) -> None:
    """Close a rendering's plotter and let it go. Why not plotter.close() alone: while
    sphinx-gallery builds the docs (pyvista.BUILDING_GALLERY, docs/conf.py), pyvista
    keeps every closed plotter for the gallery's image scraper, which then fails on it
    ('This plotter is closed and unable to save a screenshot') in any gallery example
    that runs the post stage; these renderings are the run's own files, not figures."""
    import pyvista as pv

    building = pv.BUILDING_GALLERY
    pv.BUILDING_GALLERY = False
    try:
        plotter.close()
    finally:
        pv.BUILDING_GALLERY = building


def _draw(plotter, surface, camera: _Camera, text: str) -> np.ndarray:
    plotter.clear()
    plotter.add_mesh(surface, scalars="rgb", rgb=True, smooth_shading=True,
                     specular=0.3)
    plotter.add_text(text, position="upper_left", font_size=10, color="black")
    camera.apply(plotter)
    return plotter.screenshot(return_img=True)


def render_states(results: Path, frames: list[tuple[float, str]], history: dict,
                  snapshots: list[tuple[str, int]], out: Path, z_max: float,
                  width: float) -> list[Path]:
    """One PNG per snapshot, plots/state_<k>_<label>.png; returns the paths. The
    state_*.png of an earlier post-processing are removed first: the snapshots of a run
    that went on are others (an 'end of the path' becomes 'mid-plateau'), and a stale
    picture beside the new ones would be taken for a state of this run."""
    from PIL import Image

    for old in out.glob("state_*.png"):
        old.unlink()
    camera = _Camera(z_max, width)
    plotter = _plotter(camera)
    steps = np.asarray(history["step"], dtype=float).astype(int)
    written = []
    try:
        for k, (label, step) in enumerate(snapshots):
            name = frame_for_step(frames, step)
            if name is None:
                continue
            i = int(np.flatnonzero(steps == step)[0]) if np.any(steps == step) else None
            text = label
            if i is not None:
                text += (f": n = {history['n'][i]:.3f}, z = {history['z'][i]:.1f} mm, "
                         f"M = {history['torque'][i]:.3g} N·mm, T = {history['tension'][i]:.3g} N")
            img = _draw(plotter, _surface(results / name), camera, text)
            path = out / f"state_{k}_{label.replace(' ', '_').replace('-', '_')}.png"
            Image.fromarray(img).save(path)
            written.append(path)
    finally:
        _close(plotter)
    return written


def snapshot_panel(images: list[Path], labels: list[str], out: Path) -> Path:
    """The snapshots stacked in one figure (the analog of Fig. 3's insets)."""
    from PIL import Image, ImageDraw, ImageFont

    tiles = [Image.open(p).convert("RGB") for p in images]
    w = max(t.width for t in tiles)
    header = 34
    panel = Image.new("RGB", (w, header + sum(t.height for t in tiles)), "white")
    draw = ImageDraw.Draw(panel)
    font = ImageFont.load_default(size=16)
    # the colour key and the orientation, once for all the pictures
    x0 = 10
    for rgb, text in ((_COLOURS[2], "natural handedness"), (_COLOURS[0], "inverted"),
                      (_COLOURS[1], "undecided (straight)")):
        draw.rectangle([x0, 10, x0 + 18, 26], fill=tuple(int(255 * c) for c in rgb))
        draw.text((x0 + 24, 9), text, fill="black", font=font)
        x0 += 30 + int(draw.textlength(text, font=font)) + 20
    draw.text((x0 + 20, 9), "helix axis z horizontal, bottom clamp (z = 0) on the left, "
              "same scale in every picture", fill="black", font=font)
    y = header
    for t in tiles:
        panel.paste(t, (0, y))
        y += t.height
    path = out / "states.png"
    panel.save(path)
    return path


def render_animation(results: Path, frames: list[tuple[float, str]], history: dict,
                     out: Path, z_max: float, width: float, max_frames: int = 48,
                     duration_ms: int = 120) -> Path | None:
    """plots/unwinding.gif: the whole protocol, at most ``max_frames`` frames evenly
    spread over the PVD's frames (event frames always included)."""
    from PIL import Image

    if not frames:
        return None
    steps = np.asarray(history["step"], dtype=float).astype(int)
    event_steps = {int(s) for s, e in zip(steps, history.get("event", []), strict=False)
                   if str(e)}
    idx = np.unique(np.linspace(0, len(frames) - 1, min(max_frames, len(frames))).astype(int))
    chosen = sorted(set(idx.tolist()) | {k for k, f in enumerate(frames)
                                         if int(f[0]) in event_steps})
    camera = _Camera(z_max, width, window=(900, 170))
    plotter = _plotter(camera)
    images = []
    try:
        for k in chosen:
            step, name = int(frames[k][0]), frames[k][1]
            i = np.flatnonzero(steps == step)
            text = f"step {step}"
            if i.size:
                i = int(i[0])
                text = (f"n = {history['n'][i]:6.2f}  z = {history['z'][i]:.1f} mm  "
                        f"M = {history['torque'][i]:+.3f} N·mm  {history['event'][i]}"
                        if "event" in history else f"n = {history['n'][i]:6.2f}")
            img = _draw(plotter, _surface(results / name), camera, text)
            images.append(Image.fromarray(img).convert("P", palette=Image.ADAPTIVE, colors=64))
    finally:
        _close(plotter)
    path = out / "unwinding.gif"
    images[0].save(path, save_all=True, append_images=images[1:], duration=duration_ms,
                   loop=0, optimize=True)
    return path
