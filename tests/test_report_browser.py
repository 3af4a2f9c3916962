"""report.html in a real headless browser (Debian's chromium): it renders, with figures.

Skipped when no chromium binary is installed (CI installs Python packages only).
The page is made by postprocess_case on the synthetic case directory of
test_post_report.py; the screenshot must show the page's text and its embedded figures:
the figures' red (the FE curves, the natural-handedness colour of the renderings) is
on the screenshot, and not on that of the same page with the figures' data removed.
"""

import shutil
import subprocess
import tempfile

import numpy as np
import pytest

from postprocess.report import postprocess_case

CHROMIUM = next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome")
                 if shutil.which(b)), None)

pytestmark = pytest.mark.skipif(CHROMIUM is None,
                                reason="no chromium binary (apt-get install chromium)")


def _screenshot(page, out, size=(1200, 2400)):
    with tempfile.TemporaryDirectory() as profile:
        cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
               f"--window-size={size[0]},{size[1]}", f"--screenshot={out}",
               page.resolve().as_uri()]
        subprocess.run(cmd, check=True, timeout=120, capture_output=True)
    from PIL import Image

    with Image.open(out) as im:
        return np.asarray(im.convert("RGB"), dtype=float) / 255.0


def _red(rgb):
    """Fraction of strongly red pixels (matplotlib's C3 is (0.84, 0.15, 0.16)); nothing in
    the page's own styling is red: text is black or grey, warnings orange (g = 0.63)."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return float(((r > 0.7) & (g < 0.35) & (b < 0.35)).mean())


def _ink(rgb):
    return float((rgb.mean(axis=-1) < 0.5).mean())


def test_report_renders_with_its_figures(tmp_path):
    from test_post_report import build_case_dir

    cdir, case, _ = build_case_dir(tmp_path / "case")
    postprocess_case(case, cdir)
    shot = _screenshot(cdir.report, tmp_path / "report.png")
    assert shot.shape == (2400, 1200, 3)
    # a stripped copy: the same text, the figures' data replaced by nothing
    import re

    stripped = tmp_path / "stripped.html"
    stripped.write_text(re.sub(r'src="data:[^"]*"', 'src=""', cdir.report.read_text()),
                        encoding="utf-8")
    bare = _screenshot(stripped, tmp_path / "stripped.png")
    assert _ink(bare) > 0.005  # the text (title, warnings, table) is drawn
    assert _red(bare) < 1e-5
    assert _red(shot) > 1e-3
