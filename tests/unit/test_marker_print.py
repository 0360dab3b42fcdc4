"""tandem marker: the printed rhombus has its model's size on paper (measured in the PNG with OpenCV)."""

from __future__ import annotations

import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from shared.models import FloorGrid, MarkerModel
from tandem.marker import INCH_M, write
from tests.integration.harness import ROOT


def test_the_png_marker_is_at_its_physical_size_and_the_floor_drawing_is_beside_it(tmp_path):
    marker, dpi = MarkerModel(diag_v_m=0.12, diag_h_m=0.08), 200
    out, floor = write(tmp_path / "marker.png", marker, FloorGrid(), dpi)
    assert floor == tmp_path / "marker-floor.png" and floor.exists()
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    px_per_m = dpi / INCH_M
    assert np.allclose(img.shape, (0.297 * px_per_m, 0.210 * px_per_m), atol=1)   # an A4 page
    dark = (img < 60).astype(np.uint8)
    contours, _ = cv2.findContours(dark, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    rhombus = max(contours, key=cv2.contourArea)
    _, _, w, h = cv2.boundingRect(rhombus)
    assert w == pytest.approx(marker.diag_h_m * px_per_m, abs=2) and h == pytest.approx(marker.diag_v_m * px_per_m, abs=2)
    assert cv2.contourArea(rhombus) == pytest.approx(0.5 * w * h, rel=0.03)        # a rhombus, not a box
    patch = ((img > 225) & (img < 245)).astype(np.uint8)                          # the light patch's grey
    _, _, pw, ph = cv2.boundingRect(max(cv2.findContours(patch, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0],
                                        key=cv2.contourArea))
    assert pw == pytest.approx(marker.patch_width_m * px_per_m, abs=3)
    assert ph == pytest.approx(marker.patch_height_m * px_per_m, abs=3)


def test_the_pdf_has_the_marker_and_the_floor_on_two_a4_pages(tmp_path):
    out = subprocess.run([sys.executable, "-m", "tandem", "marker", "--out", str(tmp_path / "m.pdf"),
                          "--deploy", "deploy/sim.toml"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == str(tmp_path / "m.pdf"), out.stderr
    pdf = (tmp_path / "m.pdf").read_bytes()
    boxes = re.findall(rb"/MediaBox \[ ?0 0 ([\d.]+) ([\d.]+) ?\]", pdf)
    assert len(boxes) == 2
    assert {tuple(round(float(v)) for v in b) for b in boxes} == {(595, 842), (842, 595)}   # A4 portrait, landscape


def test_a_wrong_output_is_one_line():
    out = subprocess.run([sys.executable, "-m", "tandem", "marker", "--out", "marker.svg"], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.strip() == "tandem: marker.svg: write a .pdf or a .png"
