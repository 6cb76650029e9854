"""The documentation site builds: the guides and the API reference generated from the
docstrings (mkdocs with mkdocstrings, ``mkdocs.yml``), strictly, so that a broken reference, a
docstring naming a parameter the signature lacks, or a link to a missing page or heading fails
here."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_the_docs_and_api_reference_build_strictly(tmp_path):
    site = tmp_path / "site"
    out = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=600,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    pages = {p: (site / "api" / p / "index.html").read_text() for p in ("stcmot", "tracking")}
    # the reference shows the signatures and the docstrings' sections, not just names
    assert "load_model" in pages["stcmot"] and "checkpoint" in pages["stcmot"]
    assert re.search(r"Raises", pages["stcmot"])
    for name in ("ByteTrack", "OCSort", "BoTSORT", "Sort", "open_model", "save_detections"):
        assert name in pages["tracking"], name
    # every guide of docs/ is a page of the site (none left out of the navigation)
    guides = {p.stem for p in (REPO / "docs").glob("*.md")}
    built = {p.parent.name for p in site.glob("*/index.html")} | {"index"}
    assert guides <= built, guides - built
